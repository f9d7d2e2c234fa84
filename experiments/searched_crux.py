"""Searched CRUX in MuJoCo: its robust success against the baseline's per beam width, the time a decision takes,
and, in a regime of dynamics spreads, the plan rollouts choose against the plan the abstract model ranks best.

On the robustness benchmark's tasks (task ``i`` of seed 0, its streams; 6x6 grid, 3 objects, horizon 30), per
regime and beam width W, per task:

* ``decision``: one whole CRUX decision as ``crux-mj episode --decompose --search --scoring oracle`` makes it
  (:func:`~crux_mj.agents.decision.decide_crux`): K = 8 interpretations, the searched plans of the base parse
  (4, a beam of W, in the abstract model of the regime's slip and start noise), all decompositions, N = 200
  rollouts each on the task's selection draws, the noise-free rule and the choice; timed from cold (the
  optimal policy the search bounds with computed afresh), on the engine's threads (``--threads``, default 2);
* ``crux_searched``: the chosen plan's successes on M = 200 fresh draws (the evaluation stream);
* ``baseline``: the base plan's on the same draws;
* ``abstract_best``: among the same candidates and under the same noise-free rule, the plan of highest exact
  success in the abstract model (its slip and start noise), on the same draws.

Prints one JSON object: per regime and width, the means over tasks, the ratio of searched CRUX to the baseline
and their paired difference with its 95 % CI (:func:`crux_mj.study.stats.difference_ci`), rollouts against the
abstract model's ranking, the time per decision (mean, largest) and that of the search alone (the base parse's
searched plans, seeds and bound included, from cold, on one thread).

Usage: python experiments/searched_crux.py [--tasks 30] [--widths 16,64,256] [--regimes moderate,more,...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np

from crux_mj.agents.decision import (
    abstract_model,
    decide_baseline,
    decide_crux,
    searched_candidates,
    select_index,
    true_automaton,
)
from crux_mj.config import MAX_CANDIDATES, NoiseConfig, noise_preset
from crux_mj.environment import prepare
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.abstract_model import exact_success, optimal_policy
from crux_mj.rollouts.models import make_world_model
from crux_mj.rollouts.native import disable_mujoco_timers
from crux_mj.rollouts.request import OpenLoop, RolloutRequest
from crux_mj.study.protocol import task_setting
from crux_mj.study.robustness import RobustnessConfig
from crux_mj.study.stats import difference_ci
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics
from crux_mj.world.seeding import STREAM_CANDIDATES, STREAM_EVALUATION, STREAM_SELECTION, STREAM_TASK, child, generator

REGIMES = {
    "moderate": noise_preset("moderate"),
    "more": noise_preset("more"),
    "sweep_0.30": NoiseConfig(0.3, 2),
    "sweep_0.40": NoiseConfig(0.4, 2),
    # the widest spreads accepted, each rollout its own servo gain, mass and damping: the abstract model knows none
    "spread": NoiseConfig(0.1, 2, gain_spread=0.3, mass_spread=0.3, damping_spread=0.3),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=30)
    ap.add_argument("--widths", default="16,64,256")
    ap.add_argument("--regimes", default=",".join(REGIMES))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    widths = [int(w) for w in args.widths.split(",")]
    regimes = {name: REGIMES[name] for name in args.regimes.split(",") if name in REGIMES}
    if args.tasks < 1 or min(widths) < 1 or not regimes:
        sys.exit("searched_crux.py: error: --tasks and --widths must be positive, --regimes among " + ",".join(REGIMES))
    prepare()
    disable_mujoco_timers()
    cfg = RobustnessConfig(tasks=args.tasks)
    world_model = make_world_model("mujoco", nthread=args.threads)
    out = {"tasks": args.tasks, "threads": args.threads, "per_regime": {}}
    try:
        _warm(cfg, world_model)
        for name, noise in regimes.items():
            out["per_regime"][name] = {str(w): _summary(_run(cfg, noise, w, world_model)) for w in widths}
            out["per_regime"][name]["noise"] = noise.to_json()
            print(json.dumps({name: out["per_regime"][name]}), file=sys.stderr)
    finally:
        world_model.close()
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


def _warm(cfg, world_model) -> None:
    """Compile the engine and the search once, outside the timings."""
    _decide(cfg, 0, REGIMES["moderate"], 4, world_model)


def _decide(cfg, index, noise, width, world_model):
    arena, task_cfg, agent_cfg, horizon, streams = task_setting(cfg, index)
    task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    searching = replace(
        agent_cfg, max_candidates=MAX_CANDIDATES, decompose=True, search=True, search_width=width, scoring="oracle"
    )
    selection = draw_noise_batch(child(streams, STREAM_SELECTION), cfg.selection_rollouts, horizon)
    optimal_policy.cache_clear()  # from cold: the search alone, the bound computed afresh
    t0 = time.perf_counter()
    searched_candidates(task, [decide_baseline(task, horizon).chosen], noise, horizon, width, searching.search_best)
    search_s = time.perf_counter() - t0
    optimal_policy.cache_clear()  # from cold again: the whole decision, as for a new task
    t0 = time.perf_counter()
    decision = decide_crux(
        physics, world_model, noise, searching, generator(streams, STREAM_CANDIDATES), selection, horizon
    )
    return task, physics, streams, horizon, decision, time.perf_counter() - t0, search_s


def _run(cfg, noise, width, world_model) -> list[dict]:
    rows = []
    for index in range(cfg.tasks):
        task, physics, streams, horizon, decision, spent, search_s = _decide(cfg, index, noise, width, world_model)
        truth = true_automaton(task)
        model = abstract_model(task, noise, physics_ignored=True)
        t0 = time.perf_counter()
        exact = np.array([exact_success(model, OpenLoop(s.plan.actions), truth, horizon) for s in decision.scores])
        safe = np.array(decision.noise_free)
        ranked = select_index(np.where(safe if safe.any() else True, exact, -np.inf))
        ranking = time.perf_counter() - t0
        chosen = (0, decision.chosen_index, ranked)
        fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), cfg.eval_rollouts, horizon)
        policies = tuple(OpenLoop(decision.scores[c].plan.actions) for c in chosen)
        run = world_model.evaluate(
            RolloutRequest(physics, physics.get_state(), policies, (truth,), (noise,), fresh, horizon)
        )
        ok = run.successes()[:, 0, 0] / cfg.eval_rollouts
        searched = [s for s in decision.scores if s.candidate.origin.endswith("+searched")]
        rows.append(
            {
                "task": index,
                "baseline": float(ok[0]),
                "crux_searched": float(ok[1]),
                "abstract_best": float(ok[2]),
                "chose_searched": decision.chosen.candidate.origin.endswith("+searched"),
                "same_choice": decision.chosen_index == ranked,
                "exact_chosen": float(exact[decision.chosen_index]),
                "exact_searched_best": max((s.value for s in searched), default=None),
                "candidates": len(decision.scores),
                "decision_s": spent,
                "search_s": search_s,
                "ranking_s": ranking,
            }
        )
    return rows


def _summary(rows: list[dict]) -> dict:
    base = np.array([r["baseline"] for r in rows])
    crux = np.array([r["crux_searched"] for r in rows])
    ranked = np.array([r["abstract_best"] for r in rows])
    paired, physics = difference_ci(crux - base), difference_ci(crux - ranked)
    spent = np.array([r["decision_s"] for r in rows])
    return {
        "baseline": round(float(base.mean()), 4),
        "crux_searched": round(float(crux.mean()), 4),
        "ratio": round(float(crux.mean() / base.mean()), 2) if base.mean() > 0 else None,
        "paired_diff": round(paired.mean, 4),
        "paired_ci95": [round(paired.lo, 4), round(paired.hi, 4)],
        "abstract_best": round(float(ranked.mean()), 4),
        "rollouts_minus_abstract": round(physics.mean, 4),
        "rollouts_minus_abstract_ci95": [round(physics.lo, 4), round(physics.hi, 4)],
        "chose_differently": round(float(np.mean([not r["same_choice"] for r in rows])), 3),
        "chose_searched": round(float(np.mean([r["chose_searched"] for r in rows])), 3),
        "exact_of_chosen": round(float(np.mean([r["exact_chosen"] for r in rows])), 4),
        "candidates": round(float(np.mean([r["candidates"] for r in rows])), 1),
        "decision_s_mean": round(float(spent.mean()), 3),
        "decision_s_max": round(float(spent.max()), 3),
        "search_s_mean": round(float(np.mean([r["search_s"] for r in rows])), 3),
        "search_s_max": round(float(np.max([r["search_s"] for r in rows])), 3),
        "per_task": rows,
    }


if __name__ == "__main__":
    sys.exit(main())

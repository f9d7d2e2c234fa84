"""Searched open-loop plans against the baseline's plan, the decompositions and V*, in exact values, with their cost.

On the robustness benchmark's setting (6x6 grid, 3 objects, horizon 30; tasks sampled as the
studies sample task ``i`` of seed 0), under each slip-and-start regime, per task:

* ``baseline``: the exact success of the baseline's plan (the base parse's shortest plan);
* ``decompositions``: the best exact success among the base parse's decompositions
  (:mod:`crux_mj.logic.decompose`), the baseline's plan included;
* ``searched@W``: the best plan a beam of width W finds for the base parse
  (:func:`~crux_mj.rollouts.plan_search.search_plans`, seeded with those plans), its exact success;
* ``v_star``: the optimal closed-loop value, the ceiling of every policy.

Every success is judged against the true task, in the abstract model (exact, no sampling).
A search's time is that of one call from cold (the optimal policy it bounds with computed
afresh, as for a new meaning), on one thread; a decision weighing m meanings makes m calls.

Prints one JSON object: per regime and width, the means over tasks, the ratio of the searched
mean to the baseline's, the search's mean and largest time per call, and the tasks one by one.

Usage: python experiments/searched_plans.py [--tasks 30] [--widths 16,64,256,1024] [--best 4]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from crux_mj.agents.decision import decide_baseline, true_automaton
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.environment import prepare
from crux_mj.language.tasks import sample_task
from crux_mj.logic.decompose import decompositions
from crux_mj.rollouts.abstract_model import AbstractModel, exact_success, optimal_policy
from crux_mj.rollouts.plan_search import search_plans
from crux_mj.rollouts.request import OpenLoop
from crux_mj.world.seeding import STREAM_TASK, child, generator, root

REGIMES = {"moderate": NoiseConfig(0.2, 3), "more": NoiseConfig(0.3, 3), "p_slip_0.4": NoiseConfig(0.4, 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=30)
    ap.add_argument("--widths", default="16,64,256,1024")
    ap.add_argument("--best", type=int, default=4, help="plans each search returns")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    widths = [int(w) for w in args.widths.split(",")]
    if args.tasks < 1 or min(widths) < 1 or args.best < 1:
        sys.exit("searched_plans.py: error: --tasks, --widths and --best must be positive")
    prepare()
    arena, task_cfg = ArenaConfig(), TaskConfig()
    horizon = task_cfg.horizon(arena)
    # compile the search once, outside the timings
    warm = sample_task(arena, task_cfg, np.random.default_rng(12345))
    search_plans(AbstractModel.of(6, warm.start, REGIMES["moderate"]), true_automaton(warm), horizon, width=4)
    out = {"tasks": args.tasks, "horizon": horizon, "best": args.best, "per_regime": {}}
    for name, nz in REGIMES.items():
        per_task = []
        for index in range(args.tasks):
            task = sample_task(arena, task_cfg, generator(child(root(args.seed), index), STREAM_TASK))
            truth = true_automaton(task)
            base = decide_baseline(task, horizon).chosen
            model = AbstractModel.of(arena.grid_size, task.start, nz)
            seeds = [base.plan.actions] + [
                d.plan.actions for d in decompositions(base.automaton, task.start, nz.start_radius, horizon)
            ]
            row = {
                "task": index,
                "baseline": exact_success(model, OpenLoop(base.plan.actions), truth, horizon),
                "decompositions": max(exact_success(model, OpenLoop(s), truth, horizon) for s in seeds),
                "v_star": optimal_policy(model, truth, horizon).value,
            }
            for w in widths:
                optimal_policy.cache_clear()  # from cold: the bound computed afresh
                t0 = time.perf_counter()
                found = search_plans(model, base.automaton, horizon, width=w, best=args.best, seeds=seeds)
                row[f"time@{w}"] = time.perf_counter() - t0
                row[f"searched@{w}"] = exact_success(model, OpenLoop(found[0].actions), truth, horizon)
                row[f"length@{w}"] = len(found[0].actions)
            per_task.append(row)
        mean = {key: float(np.mean([r[key] for r in per_task])) for key in per_task[0] if key != "task"}
        out["per_regime"][name] = {
            "regime": nz.to_json(),
            "baseline": round(mean["baseline"], 4),
            "decompositions": round(mean["decompositions"], 4),
            "v_star": round(mean["v_star"], 4),
            "searched": {
                str(w): {
                    "mean": round(mean[f"searched@{w}"], 4),
                    "ratio_to_baseline": round(mean[f"searched@{w}"] / mean["baseline"], 2),
                    "ratio_to_decompositions": round(mean[f"searched@{w}"] / mean["decompositions"], 2),
                    "share_of_v_star": round(mean[f"searched@{w}"] / mean["v_star"], 3),
                    "mean_plan_length": round(mean[f"length@{w}"], 1),
                    "time_per_call_mean_s": round(mean[f"time@{w}"], 4),
                    "time_per_call_max_s": round(max(r[f"time@{w}"] for r in per_task), 4),
                }
                for w in widths
            },
            "tasks": [
                {
                    k: (round(v, 4) if isinstance(v, float) and not k.startswith("time") else v)
                    for k, v in r.items()
                    if not k.startswith("time") and not k.startswith("length")
                }
                for r in per_task
            ],
        }
        print(f"{name}: done", file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

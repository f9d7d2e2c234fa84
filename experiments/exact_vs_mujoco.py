"""The abstract model's exact success against MuJoCo's Monte Carlo estimate, on the studies' tasks.

For each task (sampled as the studies sample task ``i`` of seed 0: ``sample_task`` from child
``i`` of the root seed, stream ``STREAM_TASK``), under each slip-and-start regime, on M draws
of the task's evaluation stream:

* ``open``: open-loop plans, the baseline's and the best the search finds for the true task;
* ``closed``: the true task's automaton closed loop (:class:`~crux_mj.rollouts.request.ClosedLoop`);
* ``optimal``: the optimal policy's move table of each regime (:func:`optimal_policy`), run under every regime.

Each policy's MuJoCo successes are compared with its exact value p: z = (successes - M p) /
sqrt(M p (1 - p)), agreeing when |z| <= 1.96 (the 95 % interval of M draws; about 5 % of
comparisons fall outside by chance). The same draws also run in the ``grid`` world model, the
abstract model sampled with the same uniforms; a draw whose MuJoCo verdict differs from it is
a place where the physics leaves the abstract model, counted per kind.

Prints one JSON object: per regime and kind, the comparisons, how many agree, the share
expected to, the mean of z and of z squared (0 and 1 when the model holds), the largest |z|
with the worst cases, and the draws where MuJoCo and the grid differ.

Usage: python experiments/exact_vs_mujoco.py [--tasks 100] [--draws 1000] [--width 64]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from statistics import NormalDist

import numpy as np

from crux_mj.agents.decision import decide_baseline, true_automaton
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.environment import prepare
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.abstract_model import AbstractModel, exact_successes, optimal_policy
from crux_mj.rollouts.engine import GridWorldModel, MujocoEngine
from crux_mj.rollouts.plan_search import search_plans
from crux_mj.rollouts.request import ClosedLoop, OpenLoop, RolloutRequest
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics
from crux_mj.world.seeding import STREAM_EVALUATION, STREAM_TASK, child, generator, root

#: The slip-and-start regimes: moderate, more, and the robustness sweep's p_slip 0.4.
REGIMES = {"moderate": NoiseConfig(0.2, 3), "more": NoiseConfig(0.3, 3), "p_slip_0.4": NoiseConfig(0.4, 2)}
Z95 = 1.959964


def z_score(successes: int, m: int, p: float) -> float:
    """The standard score of ``successes`` in ``m`` Bernoulli(``p``) draws (infinite where p is 0 or 1 and
    the draws disagree: no sampling error can explain that)."""
    if p <= 0.0 or p >= 1.0:
        return 0.0 if successes == round(m * p) else math.inf
    return (successes - m * p) / math.sqrt(m * p * (1.0 - p))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--draws", type=int, default=1000, help="MuJoCo rollouts per policy, task and regime")
    ap.add_argument("--width", type=int, default=64, help="the plan search's beam width")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if min(args.tasks, args.draws, args.width) < 1:
        sys.exit("exact_vs_mujoco.py: error: --tasks, --draws and --width must be positive")
    prepare()
    arena, task_cfg = ArenaConfig(), TaskConfig()
    horizon = task_cfg.horizon(arena)
    names, regimes = list(REGIMES), tuple(REGIMES.values())
    rows = []  # (regime, kind, task, policy, exact, successes, z, mujoco != grid draws)
    t0 = time.time()
    with MujocoEngine() as engine, GridWorldModel() as grid:
        for index in range(args.tasks):
            streams = child(root(args.seed), index)
            task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
            physics, truth = Physics(arena, task), true_automaton(task)
            draws = draw_noise_batch(child(streams, STREAM_EVALUATION), args.draws, horizon)
            models = [AbstractModel.of(arena.grid_size, task.start, nz) for nz in regimes]
            searched = search_plans(models[0], truth, horizon, width=args.width, best=1)[0].actions
            kinds = {
                "open": (
                    ("baseline", OpenLoop(decide_baseline(task, horizon).chosen.plan.actions)),
                    ("searched", OpenLoop(searched)),
                ),
                "closed": (("closed_loop", ClosedLoop(truth)),),
                "optimal": tuple(
                    (f"optimal@{n}", optimal_policy(m, truth, horizon).table) for n, m in zip(names, models)
                ),
            }
            for kind, named in kinds.items():
                policies = tuple(p for _, p in named)
                request = RolloutRequest(physics, physics.get_state(), policies, (truth,), regimes, draws, horizon)
                real = engine.evaluate(request).success[:, 0]  # (K, R, M)
                abstract = grid.evaluate(request).success[:, 0]
                exact = exact_successes(request)[:, 0]
                for k, (label, _) in enumerate(named):
                    for r in range(len(regimes)):
                        s = int(real[k, r].sum())
                        rows.append(
                            (
                                names[r],
                                kind,
                                index,
                                label,
                                float(exact[k, r]),
                                s,
                                z_score(s, args.draws, exact[k, r]),
                                int((real[k, r] != abstract[k, r]).sum()),
                            )
                        )
            print(f"task {index}: done, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    out = {
        "tasks": args.tasks,
        "draws": args.draws,
        "horizon": horizon,
        "regimes": {n: nz.to_json() for n, nz in REGIMES.items()},
        "agree_if": f"|z| <= {Z95:.2f} (95 % interval of {args.draws} draws)",
        "per_regime_and_kind": [],
        "wall_s": round(time.time() - t0, 1),
    }
    for name in names:
        for kind in ("open", "closed", "optimal"):
            sel = [row for row in rows if row[0] == name and row[1] == kind]
            zs = np.array([row[6] for row in sel])
            finite = zs[np.isfinite(zs)]
            worst = sorted(sel, key=lambda row: -abs(row[6]))[:3]
            out["per_regime_and_kind"].append(
                {
                    "regime": name,
                    "kind": kind,
                    "comparisons": len(sel),
                    "agree": int((np.abs(zs) <= Z95).sum()),
                    "expected_to_agree": round(0.95 * len(sel), 1),
                    "mean_z": round(float(finite.mean()), 3) if len(finite) else None,
                    "mean_z_squared": round(float((finite**2).mean()), 3) if len(finite) else None,
                    "max_abs_z": round(float(np.abs(zs).max()), 3),
                    "bonferroni_z": round(_bonferroni(len(sel)), 3),
                    "draws_mujoco_differs_from_grid": int(sum(row[7] for row in sel)),
                    "worst": [
                        {
                            "task": row[2],
                            "policy": row[3],
                            "exact": round(row[4], 5),
                            "mujoco": round(row[5] / args.draws, 5),
                            "z": round(row[6], 3),
                        }
                        for row in worst
                    ],
                }
            )
    print(json.dumps(out, indent=1))
    return 0


def _bonferroni(n: int, alpha: float = 0.05) -> float:
    """The |z| that ``n`` comparisons exceed with probability ``alpha`` in all, were the model exact."""
    return NormalDist().inv_cdf(1.0 - alpha / (2.0 * n))


if __name__ == "__main__":
    sys.exit(main())

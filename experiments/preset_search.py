"""The search that chose the noise presets: the baseline alone on a grid of (p_slip, start_radius).

The paper gives no noise parameters. The presets (``moderate`` 0.2/3, ``more`` 0.3/3 and
the Table 2 sweep at radius 2) were chosen by measuring the *baseline* alone on such a
grid, before CRUX was run on them. This script repeats that search: for each task it
plans the baseline's parse with BFS and scores it open loop on fresh draws (the
reproduction's evaluation streams, so the tasks and draws are those of ``crux-mj
reproduce`` with the same seed), under every (p_slip, start_radius) at once.

Usage:
    python experiments/preset_search.py [--tasks 400] [--rollouts 300] [--world-model grid]
        [--p-slip 0 0.1 0.2 0.3 0.4] [--radius 1 2 3] [--seed 0] [--json]

Prints a Markdown table of robust success with a 95 % CI per setting (or one JSON object),
with the paper's baseline figures beside the settings it reports. The ``grid`` world model
(default, no physics) agrees with MuJoCo rollout for rollout when the agent settles, which
the default action duration guarantees; ``--world-model mujoco`` runs the same in physics.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from crux_mj.agents.decision import crux_request, decide_baseline
from crux_mj.config import WORLD_MODELS, ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import CruxError
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.models import make_world_model
from crux_mj.study.stats import success_ci
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics
from crux_mj.world.seeding import STREAM_EVALUATION, STREAM_TASK, child, generator, root

#: The paper's baseline robust success where it reports one: (p_slip, radius) is ours to
#: choose, so these are matched by value, not by setting.
PAPER_BASELINE = {"Table 1 moderate": 0.032, "Table 1 more": 0.011, "Table 2 p_slip 0.0": 0.340}


def search(
    tasks: int, rollouts: int, p_slips: list[float], radii: list[int], world_model: str, seed: int
) -> list[dict]:
    """Baseline robust success under each (p_slip, radius), over the same tasks and draws."""
    arena, task_cfg = ArenaConfig(), TaskConfig()
    horizon = task_cfg.horizon(arena)
    noises = tuple(NoiseConfig(p, r) for r in radii for p in p_slips)
    wins = np.zeros((len(noises), tasks))
    model = make_world_model(world_model)
    try:
        for i in range(tasks):
            streams = child(root(seed), i)
            task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
            baseline = decide_baseline(task, horizon).chosen
            fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), rollouts, horizon)
            result = model.evaluate(crux_request(Physics(arena, task), [baseline], False, noises, fresh, horizon))
            wins[:, i] = result.success[0, 0].mean(axis=1)
            if sys.stderr.isatty():
                sys.stderr.write(f"\r{i + 1}/{tasks} tasks")
    finally:
        model.close()
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    rows = []
    for nz, w in zip(noises, wins):
        ci = success_ci(w)
        rows.append(
            {"p_slip": nz.p_slip, "start_radius": nz.start_radius, "robust_success": ci.mean, "ci95": [ci.lo, ci.hi]}
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", type=int, default=400)
    ap.add_argument("--rollouts", type=int, default=300)
    ap.add_argument("--p-slip", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4])
    ap.add_argument("--radius", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--world-model", default="grid", choices=WORLD_MODELS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.tasks < 1 or args.rollouts < 1:
        ap.error("--tasks and --rollouts must be at least 1")
    try:
        rows = search(args.tasks, args.rollouts, args.p_slip, args.radius, args.world_model, args.seed)
    except CruxError as exc:  # e.g. a probability outside [0, 1] or a negative radius
        print(f"preset_search: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(
            json.dumps(
                {
                    "tasks": args.tasks,
                    "rollouts": args.rollouts,
                    "world_model": args.world_model,
                    "rows": rows,
                    "paper": PAPER_BASELINE,
                }
            )
        )
        return 0
    print(
        f"Baseline robust success, {args.tasks} tasks x {args.rollouts} fresh rollouts, world model {args.world_model}\n"
    )
    print("| start_radius | p_slip | robust success [95 % CI] |\n|---|---|---|")
    for r in rows:
        print(
            f"| {r['start_radius']} | {r['p_slip']:g} | {r['robust_success']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] |"
        )
    print("\nPaper's baseline: " + ", ".join(f"{k} {v:.3f}" for k, v in PAPER_BASELINE.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Theorem 3 as it is: the selection gap p_k* - p_k-hat against its bound 2 sqrt(log(2K/delta) / (2N)).

For each sampled task (the reproduction's, seed 0), CRUX's candidates with decompositions
(so that their success probabilities differ) are rolled out under the moderate regime on
a large pool of draws, whose shares estimate each candidate's true p_k. Then, for each N,
the selection is repeated on disjoint blocks of N further draws: choose the best empirical
candidate (ties to the earliest), and record the gap between the best true p and the
chosen one's. Prints one JSON object: per N, the mean and largest gap, the bound, and how
often the gap exceeded it (Theorem 3 says: at most delta of the time).

Usage: python experiments/theorem3.py [--tasks 6] [--truth 4000] [--pool 10000] [--delta 0.05]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace

import numpy as np

from crux_mj.agents.decision import crux_candidates, crux_request
from crux_mj.config import AgentConfig, ArenaConfig, TaskConfig, noise_preset
from crux_mj.environment import prepare
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics
from crux_mj.world.seeding import STREAM_CANDIDATES, STREAM_TASK, child, generator, root

NS = (10, 30, 100, 300, 1000)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", type=int, default=6)
    p.add_argument("--truth", type=int, default=4000, help="draws that estimate each true p_k")
    p.add_argument("--pool", type=int, default=10000, help="draws cut into blocks of N for the repeated selections")
    p.add_argument("--delta", type=float, default=0.05)
    args = p.parse_args()
    if min(args.tasks, args.truth, args.pool) < 1 or not 0 < args.delta < 1 or args.pool < max(NS):
        sys.exit("theorem3.py: error: --tasks, --truth must be positive, --pool at least 1000, 0 < --delta < 1")
    prepare()
    arena, task_cfg, noise = ArenaConfig(), TaskConfig(), noise_preset("moderate")
    horizon = task_cfg.horizon(arena)
    agent = replace(AgentConfig(), decompose=True)
    gaps = {n: [] for n in NS}
    bounds, ks = {}, []
    with MujocoEngine() as engine:
        for index in range(args.tasks):
            streams = child(root(0), index)
            task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
            physics = Physics(arena, task)
            scores = crux_candidates(
                task, agent, generator(streams, STREAM_CANDIDATES), horizon, (), noise.start_radius
            )
            ks.append(len(scores))
            stream = child(streams, 77)  # draws of their own: not those of any study
            truth_draws = draw_noise_batch(stream, args.truth, horizon)
            pool = draw_noise_batch(stream, args.pool, horizon, first=args.truth)
            p_true = engine.evaluate(crux_request(physics, scores, False, (noise,), truth_draws, horizon)).success
            p_true = p_true[:, 0, 0].mean(axis=1)
            ok = engine.evaluate(crux_request(physics, scores, False, (noise,), pool, horizon)).success[:, 0, 0]
            for n in NS:
                blocks = ok[:, : (args.pool // n) * n].reshape(len(scores), -1, n).sum(axis=2)  # (K, blocks)
                chosen = blocks.argmax(axis=0)  # the first of the best: ties to the earliest
                gaps[n].extend((p_true.max() - p_true[chosen]).tolist())
                bounds.setdefault(n, []).append(2 * math.sqrt(math.log(2 * len(scores) / args.delta) / (2 * n)))
            print(f"task {index}: K = {len(scores)}, best p = {p_true.max():.3f}", file=sys.stderr, flush=True)
    out = {
        "tasks": args.tasks,
        "delta": args.delta,
        "regime": {"p_slip": noise.p_slip, "start_radius": noise.start_radius},
        "candidates": ks,
        "truth_draws": args.truth,
        "per_n": [
            {
                "N": n,
                "selections": len(gaps[n]),
                "mean_gap": round(float(np.mean(gaps[n])), 5),
                "max_gap": round(float(np.max(gaps[n])), 5),
                "bound_min": round(min(bounds[n]), 5),
                "exceed_rate": round(
                    float(np.mean([g > b for g, b in zip(gaps[n], np.repeat(bounds[n], len(gaps[n]) // args.tasks))])),
                    5,
                ),
            }
            for n in NS
        ],
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

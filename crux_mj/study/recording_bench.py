"""``crux-mj bench --recording``: what writing an episode's recording costs next to running the episode."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..agents.episode import run_episode
from ..config import ROLLOUT_SAMPLE, RunConfig, noise_preset
from ..io.episode_recording import record_episode
from ..rollouts.engine import MujocoEngine


@dataclass(frozen=True)
class RecordingBenchConfig:
    """The recording benchmark: default CRUX episodes, each run and then written to an ``.rrd``.

    Attributes:
        episodes: Episodes (seeds ``seed .. seed + episodes - 1``); figures are medians.
        seed: The first seed.
        noise: Regime name.
        rounds: Interleaved rounds of the loop measurement (each: the loop of all episodes
            without recordings, keeping paths, and writing every recording); its figures
            are medians over rounds.
    """

    episodes: int = 12
    seed: int = 0
    noise: str = "moderate"
    rounds: int = 5

    @classmethod
    def smoke(cls) -> "RecordingBenchConfig":
        """A tiny run for tests: correct keys and types, meaningless numbers."""
        return cls(episodes=2, rounds=1)


def run_recording_bench(cfg: RecordingBenchConfig | None = None) -> dict:
    """What writing an episode's recording costs next to running the episode.

    Per episode, in one process with rerun already imported (as in ``reproduce``):
    the episode as run without a recording, the same episode keeping the rollout paths
    a recording shows, and ``record_episode``. The overhead is (keep-paths episode -
    plain episode + recording) / plain episode. Importing rerun, paid once per process,
    is measured apart in a fresh interpreter.

    Then the loop figures, which also count the CPU Rerun's own threads take from the
    episodes that follow: the wall time of running all episodes one after the other
    without recordings, against the same loop keeping paths, and keeping paths and
    writing every recording. The loop overhead is (recorded loop - plain loop) / plain loop.
    """
    cfg = cfg or RecordingBenchConfig()
    run_cfg = RunConfig(noise=noise_preset(cfg.noise))
    nthread = min(2, os.cpu_count() or 1)
    plain, keep, rec, sizes = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp, MujocoEngine(nthread=nthread) as eng:
        record_episode(run_episode(run_cfg, "crux", cfg.seed, eng, keep_paths=ROLLOUT_SAMPLE), Path(tmp) / "warm.rrd")
        for i in range(cfg.episodes):
            seed = cfg.seed + i
            t0 = time.perf_counter()
            run_episode(run_cfg, "crux", seed, eng)
            t1 = time.perf_counter()
            result = run_episode(run_cfg, "crux", seed, eng, keep_paths=ROLLOUT_SAMPLE)
            t2 = time.perf_counter()
            path = record_episode(result, Path(tmp) / f"ep{i}.rrd", rollout_sample=ROLLOUT_SAMPLE)
            t3 = time.perf_counter()
            plain.append(t1 - t0)
            keep.append(t2 - t1)
            rec.append(t3 - t2)
            sizes.append(path.stat().st_size / 1024.0)

        def loop(mode: str) -> float:
            t0 = time.perf_counter()
            for i in range(cfg.episodes):
                result = run_episode(
                    run_cfg, "crux", cfg.seed + i, eng, keep_paths=0 if mode == "plain" else ROLLOUT_SAMPLE
                )
                if mode == "recorded":
                    record_episode(result, Path(tmp) / f"loop{i}.rrd", rollout_sample=ROLLOUT_SAMPLE)
            return time.perf_counter() - t0

        modes = ("plain", "keep", "recorded")
        loops: dict[str, list[float]] = {m: [] for m in modes}
        for r in range(cfg.rounds):
            for m in modes[r % 3 :] + modes[: r % 3]:  # rotate the order: the machine's speed drifts
                loops[m].append(loop(m))

    def fresh(code: str) -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        return time.perf_counter() - t0

    empty = min(fresh("pass") for _ in range(3))
    rerun_import = min(fresh("import rerun") for _ in range(3)) - empty
    med = {k: float(np.median(v)) * 1e3 for k, v in (("plain", plain), ("keep", keep), ("rec", rec))}
    per_episode = [(k - p + r) / p for p, k, r in zip(plain, keep, rec)]
    loop_over = {m: [(t - p) / p for p, t in zip(loops["plain"], loops[m])] for m in ("keep", "recorded")}
    loop_ms = {m: float(np.median(v)) * 1e3 / cfg.episodes for m, v in loops.items()}
    return {
        "workload": {
            "episodes": cfg.episodes,
            "agent": "crux",
            "noise": cfg.noise,
            "rollout_sample": ROLLOUT_SAMPLE,
            "threads": nthread,
        },
        "episode_ms": med["plain"],
        "episode_keeping_paths_ms": med["keep"],
        "record_ms": med["rec"],
        "logging_overhead": float(np.median(per_episode)),
        "logging_overhead_spread": [min(per_episode), max(per_episode)],
        "file_kb_median": float(np.median(sizes)),
        "file_kb_max": max(sizes),
        "rerun_import_s": rerun_import,
        "loop": {"episodes": cfg.episodes, "rounds": cfg.rounds},
        "loop_ms_per_episode_plain": loop_ms["plain"],
        "loop_ms_per_episode_keeping_paths": loop_ms["keep"],
        "loop_ms_per_episode_recorded": loop_ms["recorded"],
        "loop_overhead_keeping_paths": float(np.median(loop_over["keep"])),
        "loop_overhead": float(np.median(loop_over["recorded"])),
        "loop_overhead_spread": [min(loop_over["recorded"]), max(loop_over["recorded"])],
    }

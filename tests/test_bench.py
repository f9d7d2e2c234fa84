"""The bench commands in smoke mode: the documented keys with the right types, and the properties that are not timings."""

import json
import os
import subprocess
import sys

import pytest

FLOAT_KEYS = (
    "steps_per_s_engine",
    "steps_per_s_limit",
    "steps_per_s_limit_full_model",
    "lean_model_speedup",
    "steps_per_s_limit_1thread",
    "ratio_to_limit",
    "ratio_to_limit_closed_loop",
    "thread_scaling",
    "ms_per_decision",
    "rollouts_per_s",
    "speedup_vs_reference",
    "warm_up_s",
    "peak_rss_mb",
)


def _bench(*args):
    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    r = subprocess.run(
        [sys.executable, "-m", "crux_mj", "bench", "--smoke", "--json", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_bench_smoke_json():
    figures = _bench()
    for key in FLOAT_KEYS:
        assert isinstance(figures[key], float) and figures[key] > 0, (key, figures[key])
    for key in ("ratio_to_limit_spread", "thread_scaling_spread", "ms_per_decision_spread"):
        assert len(figures[key]) == 2 and all(isinstance(v, float) for v in figures[key]), key
    # determinism is a property, not a timing: it must hold even on the smoke workload
    assert figures["identical_across_threads_and_chunks"] is True
    assert figures["identical_to_reference"] is True
    assert figures["workload"]["threading_layer"] in ("omp", "tbb", "workqueue")
    assert figures["workload"]["gomp_spincount"] == "10000"  # the CLI sets it before numba loads OpenMP
    assert figures["workload"]["mujoco_timers"] is False  # and switches MuJoCo's unread timers off
    assert figures["peak_rss_mb"] >= figures["peak_rss_mb_before_large_decision"]


@pytest.mark.slow
def test_recording_bench_smoke_json():
    figures = _bench("--recording")
    for key in (
        "episode_ms",
        "episode_keeping_paths_ms",
        "record_ms",
        "file_kb_median",
        "file_kb_max",
        "rerun_import_s",
        "loop_ms_per_episode_plain",
        "loop_ms_per_episode_keeping_paths",
        "loop_ms_per_episode_recorded",
    ):
        assert isinstance(figures[key], float) and figures[key] > 0, key
    assert figures["workload"]["episodes"] == 2 and figures["loop"]["rounds"] == 1

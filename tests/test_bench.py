"""The bench command in smoke mode: the documented keys with the right types (no thresholds)."""

import json
import subprocess
import sys

KEYS = {
    "steps_per_s_engine": float,
    "steps_per_s_limit": float,
    "steps_per_s_naive": float,
    "ratio_to_limit": float,
    "speedup_vs_naive": float,
    "thread_scaling": float,
    "limit_thread_scaling": float,
    "thread_scaling_share_of_limit": float,
    "physics_time_fraction": float,
    "python_ms_per_evaluation": float,
    "noise_ms_per_evaluation": float,
    "ratio_ceiling_from_python": float,
    "rollouts_per_s": float,
    "ms_per_decision": float,
    "peak_rss_mb": float,
    "identical_across_threads": bool,
    "ms_per_task_separate": float,
    "ms_per_task_together": float,
    "speedup_from_regime_sharing": float,
    "ratio_to_limit_together": float,
    "closed_loop_speedup_from_regime_sharing": float,
    "ratio_to_limit_batch_path": float,
    "thread_scaling_batch_path": float,
    "speedup_from_compiled_kernel": float,
    "ratio_to_limit_closed_loop_batch_path": float,
    "speedup_from_compiled_kernel_closed_loop": float,
    "warm_up_s": float,
}


def test_bench_smoke_json():
    r = subprocess.run([sys.executable, "-m", "crux_mj", "bench", "--smoke", "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    figures = json.loads(r.stdout)
    for key, kind in KEYS.items():
        assert isinstance(figures[key], kind), (key, figures[key])
        if kind is float:
            assert figures[key] > 0
    assert figures["physics_time_fraction"] <= 1.0
    # noise is drawn by the calling thread outside the physics: part of its Python time
    assert figures["noise_ms_per_evaluation"] < figures["python_ms_per_evaluation"]
    assert figures["ratio_ceiling_from_python"] < 1.0
    low, high = figures["ratio_to_limit_spread"]
    assert low <= figures["ratio_to_limit"] <= high
    # determinism is a property, not a timing: it must hold even on the smoke workload
    assert figures["identical_across_threads"] is True
    assert figures["identical_compiled_and_batch_path"] is True
    # and that compared two paths: the kernel ran wherever the bindings' libmujoco is found
    from crux_mj import kernels

    assert figures["workload"]["threading_layer"] in ("omp", "tbb", "workqueue")
    assert figures["workload"]["compiled_kernel"] is kernels.mujoco_functions_found()
    assert figures["identical_with_and_without_prefix_sharing"] is True
    assert figures["identical_with_regime_sharing"] is True
    for key in ("regime_sharing_saving", "closed_loop_regime_sharing_saving"):
        assert 0.0 <= figures[key] < 1.0, key
    low, high = figures["ratio_to_limit_together_spread"]
    assert low <= figures["ratio_to_limit_together"] <= high
    assert figures["thread_scaling_together"] > 0
    assert figures["ms_per_task_closed_loop_together"] > 0 and figures["ms_per_task_closed_loop_separate"] > 0


def test_recording_bench_smoke_json():
    r = subprocess.run(
        [sys.executable, "-m", "crux_mj", "bench", "--recording", "--smoke", "--json"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    figures = json.loads(r.stdout)
    for key in ("episode_ms", "episode_keeping_paths_ms", "record_ms", "file_kb_median", "file_kb_max", "rerun_import_s"):
        assert isinstance(figures[key], float) and figures[key] > 0, key
    low, high = figures["logging_overhead_spread"]
    assert low <= figures["logging_overhead"] <= high
    for key in ("loop_ms_per_episode_plain", "loop_ms_per_episode_keeping_paths", "loop_ms_per_episode_recorded"):
        assert isinstance(figures[key], float) and figures[key] > 0, key
    low, high = figures["loop_overhead_spread"]
    assert low <= figures["loop_overhead"] <= high
    assert figures["workload"]["episodes"] == 2

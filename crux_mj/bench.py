"""``crux-mj bench``: the rollout engine against MuJoCo's own speed and the naive loop.

All figures come from one run on one machine, so compare the ratios, not the
absolute numbers (machines here are shared and noisy).
"""

from __future__ import annotations

import os
import resource
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numba
import numpy as np

from . import kernels
from .agents import decide_crux
from .config import AgentConfig, ArenaConfig, NoiseConfig, TaskConfig, noise_preset
from .engine import MujocoBatchEngine, ReferenceWorldModel
from .interpret import generate_candidates
from .noise import draw_noise_batch
from .physics import STATE_SPEC, Physics
from .planner import plan_for
from .seeding import STREAM_SELECTION, child, generator, root
from .tasks import sample_task


@dataclass(frozen=True)
class BenchConfig:
    """The benchmark workload.

    Attributes:
        tasks: Sampled tasks the workload cycles through.
        candidates: K.
        rollouts: N.
        naive_rollouts: Rollouts per candidate for the (slow) naive loop.
        memory_candidates: K of the memory check (needs enough objects for K candidates).
        memory_rollouts: N of the memory check.
        seed: Fixes tasks and noise.
        noise: Regime name.
        repeats: Rounds of passes; each figure is their median.
    """

    tasks: int = 4
    candidates: int = 8
    rollouts: int = 200
    naive_rollouts: int = 10
    memory_candidates: int = 10
    memory_rollouts: int = 1000
    seed: int = 0
    noise: str = "moderate"
    repeats: int = 9

    @classmethod
    def smoke(cls) -> "BenchConfig":
        """A tiny workload for tests: correct keys and types, meaningless numbers."""
        return cls(
            tasks=1, candidates=2, rollouts=10, naive_rollouts=2, memory_candidates=3, memory_rollouts=20, repeats=1
        )


def _workload(cfg: BenchConfig, arena: ArenaConfig, n_objects: int, k: int):
    out = []
    streams = root(cfg.seed)
    for i in range(cfg.tasks):
        task = sample_task(arena, TaskConfig(n_objects=n_objects), generator(streams, i, 0))
        ph = Physics(arena, task)
        cands = generate_candidates(task.true_order, k, generator(streams, i, 1))
        plans = [plan_for(c.goal, task.start, task.object_cells, arena.grid_size) for c in cands]
        out.append((ph, plans, child(streams, i, STREAM_SELECTION)))
    return out


class _CLoop:
    """MuJoCo's own speed: ``mj_step(nstep=...)`` in ``nthread`` concurrent threads, no Python between steps.

    Each thread steps its own copy of the live state the engine's rollouts start from (the
    same model; about 2 % faster here than from the model's reference pose). The benchmark
    runs a piece of it right after each evaluation it times, with as many steps as that
    evaluation simulated, so the two are measured within milliseconds of each other on a
    machine whose speed drifts by tens of percent within a second.

    The limit is the sum of the threads' own rates: a thread slowed by other load on its
    core does not hold the others back, as the engine's workers, which share out their
    work, are not held back either. :attr:`wall_rate` is the other reading, all steps over
    the time until the last thread of each piece finished (lower when the threads' cores
    run at different speeds).
    """

    def __init__(self, physics: Physics, nthread: int):
        self.model, self.state = physics.model, physics.get_state()
        self.datas = [mujoco.MjData(self.model) for _ in range(nthread)]
        self.seconds = [0.0] * nthread
        self.steps = 0  # per thread
        self.wall_seconds = 0.0

    def run(self, steps: int) -> None:
        """``steps`` physics steps in each thread, from the live state."""
        piece = [0.0] * len(self.datas)

        def run(i: int) -> None:
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, self.datas[i], nstep=steps)
            piece[i] = time.perf_counter() - t0

        for d in self.datas:
            mujoco.mj_setState(self.model, d, self.state, STATE_SPEC)
        threads = [threading.Thread(target=run, args=(i,)) for i in range(len(self.datas))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        self.seconds = [a + b for a, b in zip(self.seconds, piece)]
        self.steps += steps
        self.wall_seconds += max(piece)

    def after(self, evaluation_steps: int) -> None:
        """The piece after an evaluation: its steps shared over the threads, between two idle gaps."""
        _pause(_GAP_S)
        self.run(max(1, -(-evaluation_steps // len(self.datas))))
        _pause(_GAP_S)

    @property
    def rate(self) -> float:
        """Steps per second: the sum of the threads' rates."""
        return sum(self.steps / s for s in self.seconds)

    @property
    def wall_rate(self) -> float:
        """Steps per second: all steps over the time until each piece's last thread finished."""
        return len(self.datas) * self.steps / self.wall_seconds


def _pause(seconds: float = 0.1) -> None:
    """Idle before each timed run, so that no thread of the run before (the compiled
    kernel's OpenMP workers spin for up to about a millisecond after each call, see
    :mod:`crux_mj.kernels`) takes a core from this one."""
    time.sleep(seconds)


_GAP_S = 0.003  # the idle between an evaluation and its C-loop piece, and before the next evaluation


class _Pass(NamedTuple):
    """One engine pass: wall seconds, physics steps, the results, wall seconds inside
    the engine's physics calls (``Batch.rollout``, or the compiled kernel, which also
    does the bookkeeping between actions), and CPU seconds of the calling thread outside
    them (the engine's own Python and numpy, noise included) and drawing noise alone;
    and the C loop's rate, its two readings (:class:`_CLoop`), over the pieces run between
    the pass's evaluations. CPU time of one thread is less inflated than wall time when
    other processes take the cores, though not immune (the cores share caches)."""

    seconds: float
    steps: int
    results: list
    physics_seconds: float
    python_cpu_s: float
    noise_cpu_s: float
    limit: float
    limit_wall: float

    @property
    def ratio(self) -> float:
        """The pass's speed over the C loop's, measured between its evaluations."""
        return self.steps / self.seconds / self.limit


def _engine_pass(eng: MujocoBatchEngine, work, noise: NoiseConfig, rollouts: int, horizon: int, closed_loop: bool = False) -> _Pass:
    """One full evaluation pass through ``eng``: noise sampling, controls, stepping, judging.

    After each evaluation the C loop runs as many steps, shared over as many threads as
    the engine has (:class:`_CLoop`); only the evaluations count in the pass's time. The
    engine is reused from pass to pass, as a reproduction uses one for the whole run, so
    its threads and buffers are made once; only the work of evaluations is timed.
    """
    results = []
    noise_cpu = seconds = cpu = 0.0
    loop = _CLoop(work[0][0], eng.nthread)
    steps0, phys0, phys_cpu0 = eng.steps_simulated, eng.physics_seconds, eng.physics_thread_seconds
    _pause()
    for ph, plans, stream in work:
        t0, c0 = time.perf_counter(), time.thread_time()
        batch = draw_noise_batch(stream, rollouts, horizon)
        noise_cpu += time.thread_time() - c0
        before = eng.steps_simulated
        results.append(eng.evaluate(ph, ph.get_state(), plans, ph.task.true_order, noise, batch, closed_loop=closed_loop))
        seconds, cpu = seconds + time.perf_counter() - t0, cpu + time.thread_time() - c0
        loop.after(eng.steps_simulated - before)
    phys_cpu = eng.physics_thread_seconds - phys_cpu0
    return _Pass(
        seconds, eng.steps_simulated - steps0, results, eng.physics_seconds - phys0, cpu - phys_cpu, noise_cpu, loop.rate, loop.wall_rate
    )


def _task_pass(
    eng: MujocoBatchEngine, work, regimes, rollouts: int, horizon: int, together: bool, closed_loop: bool = False, loop: _CLoop | None = None
):
    """The engine work of one reproduction task per workload task: every regime on a selection and a fresh batch.

    Closed loop scores the base plan on the fresh batch, as the reproduction's extension
    does. ``together`` makes one ``evaluate_many`` call per task instead of one
    ``evaluate`` per regime and batch. With a ``loop``, a piece of the C loop runs after
    each task (as in :func:`_engine_pass`), outside the time.

    Returns:
        Wall seconds, physics steps and the results.
    """
    results = []
    _pause()
    steps0 = eng.steps_simulated
    seconds = 0.0
    for ph, plans, stream in work:
        t0, before = time.perf_counter(), eng.steps_simulated
        selection = draw_noise_batch(child(stream, 0), rollouts, horizon)
        fresh = draw_noise_batch(child(stream, 1), rollouts, horizon)
        batches = (fresh,) if closed_loop else (selection, fresh)
        runs = [(noise, batch) for batch in batches for noise in regimes]
        mine = plans[:1] if closed_loop else plans
        state = ph.get_state()
        if together:
            results.extend(eng.evaluate_many(ph, state, mine, ph.task.true_order, runs, closed_loop=closed_loop))
        else:
            results.extend(eng.evaluate(ph, state, mine, ph.task.true_order, nz, b, closed_loop=closed_loop) for nz, b in runs)
        seconds += time.perf_counter() - t0
        if loop is not None:
            loop.after(eng.steps_simulated - before)
    return seconds, eng.steps_simulated - steps0, results


def _regime_sharing(cfg: BenchConfig, work, horizon: int, nthread: int, engines) -> dict:
    """Figures of the reproduction's per-task workload, with and without simulating regimes together.

    ``engines``: warm engines of ``nthread`` threads and of one thread.
    """
    from .reproduce import ReproduceConfig  # imports rerun (for its reports): only after the memory figures

    regimes = list(ReproduceConfig().regimes().values())
    runs: dict[str, list[float]] = {k: [] for k in ("speedup", "ratio", "ms_sep", "ms_tog", "cl_speedup", "scaling", "cl_sep", "cl_tog")}
    two, one = engines
    for _ in range(max(1, min(3, cfg.repeats))):
        s_sep, steps_sep, res_sep = _task_pass(two, work, regimes, cfg.rollouts, horizon, together=False)
        loop = _CLoop(work[0][0], nthread)
        s_tog, steps_tog, res_tog = _task_pass(two, work, regimes, cfg.rollouts, horizon, together=True, loop=loop)
        s_one, _, res_one = _task_pass(one, work, regimes, cfg.rollouts, horizon, together=True)
        c_sep, csteps_sep, cres_sep = _task_pass(two, work, regimes, cfg.rollouts, horizon, together=False, closed_loop=True)
        c_tog, csteps_tog, cres_tog = _task_pass(two, work, regimes, cfg.rollouts, horizon, together=True, closed_loop=True)
        runs["speedup"].append(s_sep / s_tog)
        runs["ratio"].append(steps_tog / s_tog / loop.rate)
        runs["ms_sep"].append(s_sep * 1e3 / len(work))
        runs["ms_tog"].append(s_tog * 1e3 / len(work))
        runs["cl_speedup"].append(c_sep / c_tog)
        runs["scaling"].append(s_one / s_tog)
        runs["cl_sep"].append(c_sep * 1e3 / len(work))
        runs["cl_tog"].append(c_tog * 1e3 / len(work))
    med = {k: float(np.median(v)) for k, v in runs.items()}
    same = all(np.array_equal(a, b) for a, b in zip(res_sep + cres_sep + res_one, res_tog + cres_tog + res_tog))
    return {
        "reproduction_task": {"regimes": len(regimes), "draw_batches": 2, "rollouts": cfg.rollouts, "candidates": len(work[0][1])},
        "ms_per_task_separate": med["ms_sep"],
        "ms_per_task_together": med["ms_tog"],
        "speedup_from_regime_sharing": med["speedup"],
        "regime_sharing_saving": 1.0 - steps_tog / steps_sep,
        "ratio_to_limit_together": med["ratio"],
        "ratio_to_limit_together_spread": [min(runs["ratio"]), max(runs["ratio"])],
        "thread_scaling_together": med["scaling"],
        "ms_per_task_closed_loop_separate": med["cl_sep"],
        "ms_per_task_closed_loop_together": med["cl_tog"],
        "closed_loop_speedup_from_regime_sharing": med["cl_speedup"],
        "closed_loop_regime_sharing_saving": 1.0 - csteps_tog / csteps_sep,
        "identical_with_regime_sharing": bool(same),
    }


def run_bench(cfg: BenchConfig | None = None) -> dict:
    """Measure the engine; returns the figures ``crux-mj bench --json`` prints."""
    cfg = cfg or BenchConfig()
    arena = ArenaConfig()
    noise = noise_preset(cfg.noise)
    task_cfg = TaskConfig()
    horizon = task_cfg.horizon(arena)
    nthread = min(2, os.cpu_count() or 1)
    work = _workload(cfg, arena, task_cfg.n_objects, cfg.candidates)
    full_steps = sum(p.length for _, plans, _ in work for p in plans) * cfg.rollouts * arena.steps_per_action
    n_rollouts = cfg.tasks * len(work[0][1]) * cfg.rollouts

    # One engine per setting, reused from pass to pass (as a reproduction uses one), each
    # warmed up first: its threads, buffers and compiled code are ready before timing.
    settings = {
        "two": {"nthread": nthread},
        "one": {"nthread": 1},
        "full": {"nthread": nthread, "early_stop": False},
        "unshared": {"nthread": nthread, "share_prefixes": False},
        "batch": {"nthread": nthread, "compiled": False},
        "batch_one": {"nthread": 1, "compiled": False},
        "chunked": {"nthread": nthread, "max_sims": 97},
    }
    t0 = time.perf_counter()
    engines = {name: MujocoBatchEngine(**kw) for name, kw in settings.items()}
    for eng in engines.values():
        _engine_pass(eng, work[:1], noise, min(cfg.rollouts, 20), horizon)
    warm_up_s = time.perf_counter() - t0
    # The machines here are shared and their speed drifts by tens of percent within a
    # second, so every pass measures its own limit between its evaluations (_CLoop), each
    # ratio is a pass's speed over its own limit, and each figure is the median over
    # ``repeats`` rounds of passes; the spread is reported beside it.
    keys = (
        "e2", "l2", "e1", "l1", "cl", "full", "ratio", "ratio_cl", "ratio_full", "ratio_unshared", "scaling", "lscaling", "phys",
        "speedup_sharing", "py", "nz", "ceiling", "ratio_wall", "ratio_batch", "scaling_batch", "speedup_compiled",
        "ratio_cl_batch", "speedup_compiled_cl", "scaling_vs_limit",
    )
    runs: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(cfg.repeats):
        two = _engine_pass(engines["two"], work, noise, cfg.rollouts, horizon)
        one = _engine_pass(engines["one"], work, noise, cfg.rollouts, horizon)
        closed = _engine_pass(engines["two"], work, noise, cfg.rollouts, horizon, closed_loop=True)
        full = _engine_pass(engines["full"], work, noise, cfg.rollouts, horizon)
        unshared = _engine_pass(engines["unshared"], work, noise, cfg.rollouts, horizon)
        batch = _engine_pass(engines["batch"], work, noise, cfg.rollouts, horizon)
        batch_one = _engine_pass(engines["batch_one"], work, noise, cfg.rollouts, horizon)
        closed_batch = _engine_pass(engines["batch"], work, noise, cfg.rollouts, horizon, closed_loop=True)
        s2, steps2, py2 = two.seconds, two.steps, two.python_cpu_s
        for key, value in (
            ("e2", steps2 / s2), ("l2", two.limit), ("e1", one.steps / one.seconds), ("l1", one.limit),
            ("cl", closed.steps / closed.seconds), ("full", full.steps / full.seconds),
            ("ratio", two.ratio), ("ratio_wall", steps2 / s2 / two.limit_wall), ("ratio_cl", closed.ratio), ("ratio_full", full.ratio),
            # wall-time speed-ups between passes made at different moments, each pass's time
            # times the speed of its own C loop (so the machine's drift cancels): sharing on the
            # Batch path against no sharing (also Batch), and the kernel against the Batch path
            ("ratio_unshared", unshared.ratio), ("speedup_sharing", (unshared.seconds * unshared.limit) / (batch.seconds * batch.limit)),
            ("scaling", one.seconds / s2), ("lscaling", two.limit / one.limit), ("phys", two.physics_seconds / s2),
            ("py", py2 * 1e3 / len(work)), ("nz", two.noise_cpu_s * 1e3 / len(work)), ("ceiling", (steps2 / two.limit) / (steps2 / two.limit + py2)),
            ("ratio_batch", batch.ratio), ("scaling_batch", batch_one.seconds / batch.seconds),
            ("speedup_compiled", (batch.seconds * batch.limit) / (s2 * two.limit)),
            ("ratio_cl_batch", closed_batch.ratio),
            # the 2-thread pass's ratio over the 1-thread pass's, each against its own C loop: the
            # engine's scaling as a share of the C loop's, free of the drift between the two passes
            ("scaling_vs_limit", two.ratio / one.ratio),
            ("speedup_compiled_cl", (closed_batch.seconds * closed_batch.limit) / (closed.seconds * closed.limit)),
        ):
            runs[key].append(value)
    res1, res2, res_un, res_b, steps_un, steps_b = one.results, two.results, unshared.results, batch.results, unshared.steps, batch.steps
    med = {k: float(np.median(v)) for k, v in runs.items()}
    sec2 = steps2 / med["e2"]  # the median pass, for the per-rollout figures
    res_chunked = _engine_pass(engines["chunked"], work, noise, cfg.rollouts, horizon).results
    identical = all(np.array_equal(a, b) and np.array_equal(a, c) for a, b, c in zip(res1, res2, res_chunked))
    identical_compiled = (steps_b, closed_batch.steps) == (steps2, closed.steps) and all(
        np.array_equal(a, b) for a, b in zip(res2 + closed.results, res_b + closed_batch.results)
    )
    identical_sharing = all(np.array_equal(a, u) for a, u in zip(res2, res_un))

    # the naive loop on a subset, scaled per rollout
    naive = ReferenceWorldModel()
    t0 = time.perf_counter()
    naive_steps = 0
    for ph, plans, stream in work:
        batch = draw_noise_batch(stream, cfg.naive_rollouts, horizon)
        naive.evaluate(ph, ph.get_state(), plans, ph.task.true_order, noise, batch)
        naive_steps += sum(p.length for p in plans) * cfg.naive_rollouts * arena.steps_per_action
    naive_sec = time.perf_counter() - t0
    naive_rollouts = cfg.tasks * len(work[0][1]) * cfg.naive_rollouts

    # a whole decision, as CRUX makes it (candidates, plans, noise, rollouts, selection)
    agent_cfg = AgentConfig(max_candidates=cfg.candidates, rollouts=cfg.rollouts)
    t0 = time.perf_counter()
    for ph, _, stream in work:
        batch = draw_noise_batch(stream, cfg.rollouts, horizon)
        decide_crux(ph, engines["two"], noise, agent_cfg, generator(stream, 99), batch, horizon)
    ms_decision = (time.perf_counter() - t0) * 1e3 / len(work)

    # memory of a large decision: K candidates need more objects than the default three
    mem_objects = 4 if cfg.memory_candidates > 8 else 3
    rss_before = _peak_rss_mb()
    big = _workload(BenchConfig(tasks=1, seed=cfg.seed + 1), arena, mem_objects, cfg.memory_candidates)
    big_horizon = TaskConfig(n_objects=mem_objects).horizon(arena)
    with MujocoBatchEngine(nthread=nthread) as eng:
        ph, plans, stream = big[0]
        eng.evaluate(ph, ph.get_state(), plans, ph.task.true_order, noise, draw_noise_batch(stream, cfg.memory_rollouts, big_horizon))
    peak_rss = _peak_rss_mb()
    sharing = _regime_sharing(cfg, work, horizon, nthread, (engines["two"], engines["one"]))
    for eng in engines.values():
        eng.close()
    return {
        "workload": {
            "grid_size": arena.grid_size,
            "tasks": cfg.tasks,
            "candidates": len(work[0][1]),
            "rollouts": cfg.rollouts,
            "steps_per_action": arena.steps_per_action,
            "timestep_s": arena.timestep_s,
            "noise": cfg.noise,
            "threads": nthread,
            "repeats": cfg.repeats,
            "mujoco": mujoco.__version__,
            "numba": numba.__version__,
            "threading_layer": kernels.threading_layer(),
            "compiled_kernel": engines["two"].uses_kernel,
            # the spin of OpenMP's workers after each call (crux_mj.kernels): a long one takes a
            # core from the C loop's piece after an evaluation, and would flatter the ratios
            "gomp_spincount": os.environ.get("GOMP_SPINCOUNT"),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        },
        "steps_per_s_engine": med["e2"],
        "steps_per_s_limit": med["l2"],
        "steps_per_s_limit_1thread": med["l1"],
        "steps_per_s_naive": naive_steps / naive_sec,
        "ratio_to_limit": med["ratio"],
        "ratio_to_limit_spread": [min(runs["ratio"]), max(runs["ratio"])],
        # against the C loop timed until its slower thread finished (session 5's first
        # measure): higher whenever the two cores run at different speeds
        "ratio_to_limit_wall_clock_limit": med["ratio_wall"],
        "physics_time_fraction": med["phys"],
        "python_ms_per_evaluation": med["py"],
        "noise_ms_per_evaluation": med["nz"],
        "ratio_ceiling_from_python": med["ceiling"],
        "effective_steps_per_s": full_steps / sec2,
        "ratio_to_limit_batch_path": med["ratio_batch"],
        "thread_scaling_batch_path": med["scaling_batch"],
        "speedup_from_compiled_kernel": med["speedup_compiled"],
        "identical_compiled_and_batch_path": bool(identical_compiled),
        "warm_up_s": warm_up_s,
        "ratio_to_limit_without_early_stop": med["ratio_full"],
        "steps_per_s_engine_closed_loop": med["cl"],
        "ratio_to_limit_closed_loop": med["ratio_cl"],
        "ratio_to_limit_closed_loop_batch_path": med["ratio_cl_batch"],
        "speedup_from_compiled_kernel_closed_loop": med["speedup_compiled_cl"],
        "early_stop_saving": 1.0 - steps_un / full_steps,
        "prefix_sharing_saving": 1.0 - steps2 / steps_un,
        "physics_saving": 1.0 - steps2 / full_steps,
        "ratio_to_limit_without_prefix_sharing": med["ratio_unshared"],
        "speedup_from_prefix_sharing": med["speedup_sharing"],
        "speedup_vs_naive": (n_rollouts / sec2) / (naive_rollouts / naive_sec),
        "thread_scaling": med["scaling"],
        "thread_scaling_spread": [min(runs["scaling"]), max(runs["scaling"])],
        "limit_thread_scaling": med["lscaling"],
        "thread_scaling_share_of_limit": med["scaling_vs_limit"],
        "rollouts_per_s": n_rollouts / sec2,
        "ms_per_decision": ms_decision,
        "peak_rss_mb": peak_rss,
        "peak_rss_mb_before_large_decision": rss_before,
        "large_decision": {"candidates": len(plans), "rollouts": cfg.memory_rollouts, "objects": mem_objects},
        "identical_across_threads": bool(identical),
        "identical_with_and_without_prefix_sharing": bool(identical_sharing),
        **sharing,
    }


def _peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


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
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from .config import ROLLOUT_SAMPLE, RunConfig
    from .episode import run_episode
    from .recording import record_episode  # imports rerun

    cfg = cfg or RecordingBenchConfig()
    run_cfg = RunConfig(noise=noise_preset(cfg.noise))
    nthread = min(2, os.cpu_count() or 1)
    plain, keep, rec, sizes = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp, MujocoBatchEngine(nthread=nthread) as eng:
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
                result = run_episode(run_cfg, "crux", cfg.seed + i, eng, keep_paths=0 if mode == "plain" else ROLLOUT_SAMPLE)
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
        "workload": {"episodes": cfg.episodes, "agent": "crux", "noise": cfg.noise, "rollout_sample": ROLLOUT_SAMPLE, "threads": nthread},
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

"""``crux-mj bench``: the rollout engine against MuJoCo's own speed and the one-step reference.

All figures come from one run on one machine, so compare the ratios, not the absolute
numbers (machines here are shared and noisy). How the figures are measured, and their
latest values with their spread, are in ``experiments/README.md``.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..agents.decision import CandidateScore, crux_candidates, crux_request, decide_crux
from ..config import AgentConfig, ArenaConfig, NoiseConfig, TaskConfig, check_int, noise_preset
from ..language.tasks import sample_task
from ..rollouts import native
from ..rollouts.engine import MujocoEngine
from ..rollouts.limit import CLoop
from ..rollouts.reference import ReferenceWorldModel
from ..world.noise import draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import child, generator, root


@dataclass(frozen=True)
class BenchConfig:
    """The benchmark workload.

    Attributes:
        tasks: Sampled tasks the workload cycles through.
        candidates: K.
        rollouts: N.
        reference_rollouts: Rollouts per candidate for the (slow) one-step reference.
        memory_candidates: K of the memory check (needs enough objects for K candidates).
        memory_rollouts: N of the memory check.
        seed: Fixes tasks and noise.
        noise: Regime name.
        repeats: Rounds of passes; each figure is their median.
    """

    tasks: int = 4
    candidates: int = 8
    rollouts: int = 200
    reference_rollouts: int = 10
    memory_candidates: int = 10
    memory_rollouts: int = 1000
    seed: int = 0
    noise: str = "moderate"
    repeats: int = 9

    def __post_init__(self) -> None:
        for name in (
            "tasks",
            "candidates",
            "rollouts",
            "reference_rollouts",
            "memory_candidates",
            "memory_rollouts",
            "repeats",
        ):
            check_int(name, getattr(self, name), 1)
        noise_preset(self.noise)

    @classmethod
    def smoke(cls) -> BenchConfig:
        """A tiny workload for tests: correct keys and types, meaningless numbers."""
        return cls(
            tasks=1, candidates=2, rollouts=10, reference_rollouts=2, memory_candidates=3, memory_rollouts=20, repeats=1
        )


class _Work(NamedTuple):
    physics: Physics
    scores: list[CandidateScore]
    stream: np.random.SeedSequence


def _workload(cfg: BenchConfig, arena: ArenaConfig, n_objects: int, k: int, seed: int) -> list[_Work]:
    streams = root(seed)
    horizon = TaskConfig(n_objects=n_objects).horizon(arena)
    out = []
    for i in range(cfg.tasks):
        task = sample_task(arena, TaskConfig(n_objects=n_objects), generator(streams, i, 0))
        scores = crux_candidates(task, AgentConfig(max_candidates=k), generator(streams, i, 1), horizon)
        out.append(_Work(Physics(arena, task), scores, child(streams, i, 2)))
    return out


class _Pass(NamedTuple):
    """One pass over the workload: wall seconds and physics steps of its evaluations, their
    results, and the C loop's rate on the lean and on the full model, measured between them."""

    seconds: float
    steps: int
    results: list
    limit: float
    limit_full: float

    @property
    def ratio(self) -> float:
        """The pass's speed over the C loop's, measured between its evaluations."""
        return self.steps / self.seconds / self.limit


def _pass(
    engine: MujocoEngine,
    work: list[_Work],
    noises: tuple[NoiseConfig, ...],
    rollouts: int,
    horizon: int,
    closed_loop: bool = False,
    full_model: bool = False,
) -> _Pass:
    """One evaluation per task (noise drawn inside the timing), a piece of the C loop after each."""
    ph0 = work[0].physics
    loop = CLoop(ph0.rollout_model, ph0.get_state(), engine.nthread)
    full = CLoop(ph0.model, ph0.get_state(), engine.nthread) if full_model else None
    seconds, steps, results = 0.0, 0, []
    time.sleep(0.1)  # idle first, so no thread of the pass before takes a core from this one
    for w in work:
        t0 = time.perf_counter()
        draws = draw_noise_batch(w.stream, rollouts, horizon)
        result = engine.evaluate(crux_request(w.physics, w.scores, closed_loop, noises, draws, horizon))
        seconds += time.perf_counter() - t0
        steps += result.steps
        results.append(result.success)
        loop.after(result.steps)
        if full is not None:
            full.after(result.steps)
    return _Pass(seconds, steps, results, loop.rate, full.rate if full is not None else float("nan"))


def _spread(values: list[float]) -> list[float]:
    return [float(min(values)), float(max(values))]


def run_bench(cfg: BenchConfig | None = None) -> dict:
    """Measure the engine; returns the figures ``crux-mj bench --json`` prints."""
    cfg = cfg or BenchConfig()
    arena, noise = ArenaConfig(), noise_preset(cfg.noise)
    horizon = TaskConfig().horizon(arena)
    nthread = min(2, os.cpu_count() or 1)
    work = _workload(cfg, arena, TaskConfig().n_objects, cfg.candidates, cfg.seed)
    t0 = time.perf_counter()
    two, one, chunked = (
        MujocoEngine(nthread=nthread),
        MujocoEngine(nthread=1),
        MujocoEngine(nthread=nthread, max_members=97),
    )
    for eng in (two, one, chunked):  # threads, buffers and compiled code ready before timing
        _pass(eng, work[:1], (noise,), min(cfg.rollouts, 20), horizon)
    warm_up_s = time.perf_counter() - t0
    runs: dict[str, list[float]] = {
        k: [] for k in ("ratio", "ratio_cl", "scaling", "e2", "l2", "full", "l1", "lean", "decision")
    }
    for _ in range(cfg.repeats):
        p2 = _pass(two, work, (noise,), cfg.rollouts, horizon, full_model=True)
        p1 = _pass(one, work, (noise,), cfg.rollouts, horizon)
        pc = _pass(two, work, (noise,), cfg.rollouts, horizon, closed_loop=True)
        for key, value in (
            ("ratio", p2.ratio),
            ("ratio_cl", pc.ratio),
            ("scaling", p1.seconds / p2.seconds),
            ("e2", p2.steps / p2.seconds),
            ("l2", p2.limit),
            ("full", p2.limit_full),
            ("l1", p1.limit),
            ("lean", p2.limit / p2.limit_full),
            ("decision", _decisions_ms(two, work, noise, cfg, horizon)),
        ):
            runs[key].append(value)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    identical = all(np.array_equal(a, b) for a, b in zip(p1.results, p2.results))
    identical &= all(
        np.array_equal(a, b) for a, b in zip(_pass(chunked, work, (noise,), cfg.rollouts, horizon).results, p2.results)
    )
    reference_rate, identical_to_reference = _reference(work, noise, cfg, horizon)
    rss_before, peak = _memory(cfg, arena, noise, nthread)
    for eng in (two, one, chunked):
        eng.close()
    engine_rate = len(work) * len(work[0].scores) * cfg.rollouts / (p2.steps / med["e2"])  # rollouts per second
    return {
        "workload": {
            "grid_size": arena.grid_size,
            "tasks": cfg.tasks,
            "candidates": len(work[0].scores),
            "rollouts": cfg.rollouts,
            "steps_per_action": arena.steps_per_action,
            "timestep_s": arena.timestep_s,
            "noise": cfg.noise,
            "threads": nthread,
            "repeats": cfg.repeats,
            "threading_layer": native.threading_layer(),
            "mujoco_timers": native.mujoco_timers_on(),
            "gomp_spincount": os.environ.get("GOMP_SPINCOUNT"),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        },
        "steps_per_s_engine": med["e2"],
        "steps_per_s_limit": med["l2"],
        "steps_per_s_limit_full_model": med["full"],
        "lean_model_speedup": med["lean"],
        "steps_per_s_limit_1thread": med["l1"],
        "ratio_to_limit": med["ratio"],
        "ratio_to_limit_spread": _spread(runs["ratio"]),
        "ratio_to_limit_closed_loop": med["ratio_cl"],
        "ratio_to_limit_closed_loop_spread": _spread(runs["ratio_cl"]),
        "thread_scaling": med["scaling"],
        "thread_scaling_spread": _spread(runs["scaling"]),
        "ms_per_decision": med["decision"],
        "ms_per_decision_spread": _spread(runs["decision"]),
        "rollouts_per_s": engine_rate,
        "speedup_vs_reference": engine_rate / reference_rate,
        "identical_across_threads_and_chunks": bool(identical),
        "identical_to_reference": identical_to_reference,
        "warm_up_s": warm_up_s,
        "peak_rss_mb_before_large_decision": rss_before,
        "peak_rss_mb": peak,
        "large_decision": {"candidates": cfg.memory_candidates, "rollouts": cfg.memory_rollouts},
    }


def _decisions_ms(engine: MujocoEngine, work: list[_Work], noise: NoiseConfig, cfg: BenchConfig, horizon: int) -> float:
    """A whole CRUX decision per task (candidates, plans, noise, rollouts, selection), in ms, as an episode makes it
    with the paper's (oracle) scoring."""
    agent_cfg = AgentConfig(max_candidates=cfg.candidates, rollouts=cfg.rollouts, scoring="oracle")
    t0 = time.perf_counter()
    for w in work:
        draws = draw_noise_batch(w.stream, cfg.rollouts, horizon)
        decide_crux(w.physics, engine, noise, agent_cfg, generator(w.stream, 99), draws, horizon)
    return (time.perf_counter() - t0) * 1e3 / len(work)


def _reference(work: list[_Work], noise: NoiseConfig, cfg: BenchConfig, horizon: int) -> tuple[float, bool]:
    """Rollouts per second of the one-step Python reference on a few draws, and whether the engine agrees with it."""
    seconds, rollouts, identical = 0.0, 0, True
    with MujocoEngine(nthread=1) as engine:
        for w in work:
            draws = draw_noise_batch(w.stream, cfg.reference_rollouts, horizon)
            request = crux_request(w.physics, w.scores, False, (noise,), draws, horizon)
            t0 = time.perf_counter()
            ref = ReferenceWorldModel().evaluate(request)
            seconds += time.perf_counter() - t0
            rollouts += ref.success.size
            identical &= bool(np.array_equal(ref.success, engine.evaluate(request).success))
    return rollouts / seconds, identical


def _memory(cfg: BenchConfig, arena: ArenaConfig, noise: NoiseConfig, nthread: int) -> tuple[float, float]:
    """Peak resident memory (MiB) before and after one large decision (K candidates need four objects past eight)."""
    objects = 4 if cfg.memory_candidates > 8 else 3
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    big = _workload(BenchConfig(tasks=1), arena, objects, cfg.memory_candidates, cfg.seed + 1)[0]
    horizon = TaskConfig(n_objects=objects).horizon(arena)
    with MujocoEngine(nthread=nthread) as engine:
        engine.evaluate(
            crux_request(
                big.physics,
                big.scores,
                False,
                (noise,),
                draw_noise_batch(big.stream, cfg.memory_rollouts, horizon),
                horizon,
            )
        )
    return before, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

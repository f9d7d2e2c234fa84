"""Shared fixtures and helpers: small configurations that keep the suite fast."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from crux_mj import cli as crux_cli
from crux_mj.agents.decision import CandidateScore, crux_candidates, true_automaton
from crux_mj.config import AgentConfig, ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import compile_task
from crux_mj.logic.formulas import ordered_visit
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.request import RolloutRequest
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics


@pytest.fixture(scope="session")
def arena() -> ArenaConfig:
    return ArenaConfig()


@pytest.fixture(scope="session")
def engine():
    eng = MujocoEngine(nthread=2)
    yield eng
    eng.close()


@pytest.fixture
def physics(arena) -> Physics:
    task = sample_task(arena, TaskConfig(), np.random.default_rng(1234))
    return Physics(arena, task)


def candidates(arena: ArenaConfig, seed: int, k: int = 3, n_objects: int = 3) -> tuple[Physics, list[CandidateScore]]:
    """A sampled task's live physics and CRUX's first ``k`` candidates for it (plans cut to the horizon)."""
    task_cfg = TaskConfig(n_objects=n_objects)
    task = sample_task(arena, task_cfg, np.random.default_rng(seed))
    scores = crux_candidates(task, AgentConfig(max_candidates=k), np.random.default_rng(seed), task_cfg.horizon(arena))
    return Physics(arena, task), scores


def request(
    physics: Physics, scores: list[CandidateScore], regimes, draws, closed_loop=False, judges=None, **kw
) -> RolloutRequest:
    """A request of ``scores``' policies from the live state, judged by the true task unless ``judges`` are given."""
    horizon = kw.pop("horizon", draws.horizon)
    judges = (true_automaton(physics.task),) if judges is None else tuple(judges)
    policies = tuple(s.policy(closed_loop) for s in scores)
    return RolloutRequest(physics, physics.get_state(), policies, judges, tuple(regimes), draws, horizon, **kw)


def draws(seed: int, count: int, horizon: int = 30):
    """``count`` noise draws of ``horizon`` actions from a seed of their own."""
    return draw_noise_batch(np.random.SeedSequence(seed), count, horizon)


MILD = NoiseConfig(0.15, 1)


def visit_automaton(order, layout, grid_size):
    """The ordered visit of ``order`` compiled over ``layout``."""
    return compile_task(ordered_visit(tuple(order)), tuple(layout), grid_size)


@dataclass(frozen=True)
class CliResult:
    """What a ``crux-mj`` command returned and printed."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(monkeypatch, capsys):
    """``crux-mj ARGS`` run in this process (``cli.main``), as ``cli("episode", "--seed", "3")``.

    It leaves the test process's environment and MuJoCo's timers as they are (test_native
    relies on them); what a real process adds is checked by the few tests that start one.
    """
    monkeypatch.setattr("crux_mj.rollouts.native.disable_mujoco_timers", lambda: False)
    monkeypatch.setattr("crux_mj.environment.prepare", lambda render=False: None)

    def run(*args: str) -> CliResult:
        capsys.readouterr()
        try:
            code = crux_cli.main([str(a) for a in args])
        except SystemExit as stop:  # argparse: --help, or a bad argument
            code = stop.code
        out = capsys.readouterr()
        return CliResult(int(code or 0), out.out, out.err)

    return run

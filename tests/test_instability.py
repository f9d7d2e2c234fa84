"""MuJoCo blowing up is reported, never counted as a failed rollout."""

import copy

import numpy as np
import pytest
from conftest import candidates, draws, request

from crux_mj.config import ArenaConfig, NoiseConfig
from crux_mj.errors import SimulationUnstableError
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel, simulate

UNSTABLE = ArenaConfig(natural_frequency_rad_s=3000.0)  # w * dt = 60: the explicit servo stiffness diverges


def test_an_unstable_arena_is_reported_by_the_engine_and_the_reference_every_time():
    physics, scores = candidates(UNSTABLE, 1, k=2)
    req = request(physics, scores, (NoiseConfig(0.1, 1),), draws(0, 4))
    with MujocoEngine(nthread=2) as engine:
        for _ in range(2):  # the same engine again: MuJoCo's reset leaves its warning count at 1
            with pytest.raises(SimulationUnstableError, match="natural_frequency"):
                engine.evaluate(req)
    with pytest.raises(SimulationUnstableError, match="unstable"):
        ReferenceWorldModel().evaluate(req)
    data = copy.copy(physics.data)
    for _ in range(2):  # the live data too, as an episode steps it
        with pytest.raises(SimulationUnstableError):
            simulate(req, 0, 0, 0, data)


def test_an_engine_that_reported_an_instability_runs_a_stable_request_after(arena):
    physics, scores = candidates(arena, 1, k=2)
    stable = request(physics, scores, (NoiseConfig(0.1, 1),), draws(0, 4))
    bad_physics, bad_scores = candidates(UNSTABLE, 1, k=2)
    with MujocoEngine(nthread=2) as engine, MujocoEngine(nthread=2) as fresh:
        with pytest.raises(SimulationUnstableError):
            engine.evaluate(request(bad_physics, bad_scores, (NoiseConfig(0.1, 1),), draws(0, 4)))
        assert np.array_equal(engine.evaluate(stable).success, fresh.evaluate(stable).success)


def test_a_stable_rollout_raises_nothing(arena):
    physics, scores = candidates(arena, 2, k=1)
    traj = simulate(request(physics, scores, (NoiseConfig(0.3, 2),), draws(1, 1)), 0, 0, 0, copy.copy(physics.data))
    assert np.isfinite(traj.positions).all()

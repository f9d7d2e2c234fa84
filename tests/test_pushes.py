"""Pushes: an external force on the agent, the disturbance only physics can express."""

import copy
import dataclasses

import numpy as np
import pytest
from conftest import candidates, draws, request

from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.rollouts.engine import GridWorldModel
from crux_mj.rollouts.reference import ReferenceWorldModel, simulate

PUSHED = NoiseConfig(0.1, 1, push_rate=0.4, push_newtons=900.0)  # a push moves the agent about a cell


@pytest.mark.parametrize("closed_loop", [False, True])
def test_the_kernel_pushes_as_the_reference_does(arena, engine, closed_loop):
    physics, scores = candidates(arena, 3, k=3)
    req = request(physics, scores, (PUSHED, NoiseConfig(0.1, 1)), draws(4, 16), closed_loop, keep=16, early_stop=False)
    fast, ref = engine.evaluate(req), ReferenceWorldModel().evaluate(req)
    assert np.array_equal(fast.success, ref.success)
    assert np.array_equal(fast.paths, ref.paths, equal_nan=True)
    # the pushed regime's paths differ from the unpushed one's on the same draws, and the verdicts somewhere too
    assert not np.array_equal(fast.paths[:, 0], fast.paths[:, 1], equal_nan=True)


def test_early_stopping_waits_for_pushes_that_can_carry_a_settled_agent_cells_away(arena, engine):
    physics, scores = candidates(arena, 3, k=3)
    strong = NoiseConfig(0.0, 1, push_rate=1.0, push_newtons=2000.0)
    req = request(physics, scores, (strong, PUSHED), draws(7, 40), early_stop=False)
    full = engine.evaluate(req).success
    assert np.array_equal(engine.evaluate(dataclasses.replace(req, early_stop=True)).success, full)
    assert full.any() and not full.all()


def test_a_regime_without_pushes_is_the_unpushed_physics_bit_for_bit(arena, engine):
    physics, scores = candidates(arena, 2, k=2)
    plain = request(physics, scores, (NoiseConfig(0.2, 2),), draws(1, 12), keep=12, early_stop=False)
    for off in (NoiseConfig(0.2, 2, 0.0, 900.0), NoiseConfig(0.2, 2, 1.0, 0.0)):
        got = engine.evaluate(dataclasses.replace(plain, regimes=(off,)))
        assert np.array_equal(got.paths, engine.evaluate(plain).paths, equal_nan=True)


def test_a_strong_late_push_leaves_the_agent_off_its_target_and_visits_count(arena):
    physics, scores = candidates(arena, 1, k=1)
    batch = draws(0, 1)
    late = dataclasses.replace(batch, push_u=np.full_like(batch.push_u, 0.999), angle_u=np.zeros_like(batch.angle_u))
    req = request(physics, scores, (NoiseConfig(0.0, 0, 1.0, 2000.0),), late, keep=1, early_stop=False)
    traj = simulate(req, 0, 0, 0, copy.copy(physics.data))
    steps = arena.steps_per_action
    ends = traj.positions[steps::steps]
    off = np.linalg.norm(ends - physics.centres_xy[traj.targets[1:]], axis=1)
    assert (off > arena.settle_tolerance_m).all()  # pushed in the last step of every action: never settled


def test_pushes_need_physics(arena):
    physics, scores = candidates(arena, 0, k=1)
    with GridWorldModel(nthread=1) as grid, pytest.raises(ConfigError, match="push"):
        grid.evaluate(request(physics, scores, (PUSHED,), draws(0, 2)))


@pytest.mark.parametrize("kw", [{"push_rate": 1.5}, {"push_rate": -0.1}, {"push_newtons": -1.0}, {"push_newtons": 1e9}])
def test_bad_pushes_are_refused(kw):
    with pytest.raises(ConfigError, match="push"):
        NoiseConfig(0.1, 1, **kw)

"""Dynamics drawn per rollout: servo gain, agent mass and joint damping, the second disturbance only physics has."""

import copy
import dataclasses

import numpy as np
import pytest
from conftest import candidates, draws, request

from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.rollouts.engine import GridWorldModel, MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel, simulate

VARIED = NoiseConfig(0.1, 1, gain_spread=0.3, mass_spread=0.3, damping_spread=0.3)
VARIED_PUSHED = NoiseConfig(0.1, 1, push_rate=0.3, push_newtons=700.0, gain_spread=0.2, mass_spread=0.3)


@pytest.mark.parametrize("closed_loop", [False, True])
def test_the_kernel_varies_dynamics_as_the_reference_does(arena, engine, closed_loop):
    physics, scores = candidates(arena, 4, k=3)
    regimes = (VARIED, NoiseConfig(0.1, 1), VARIED_PUSHED)
    req = request(physics, scores, regimes, draws(6, 12), closed_loop, keep=12, early_stop=False)
    fast, ref = engine.evaluate(req), ReferenceWorldModel().evaluate(req)
    assert np.array_equal(fast.success, ref.success)
    assert np.array_equal(fast.paths, ref.paths, equal_nan=True)
    # early stopping changes no verdict under varied dynamics either
    assert np.array_equal(engine.evaluate(dataclasses.replace(req, early_stop=True, keep=0)).success, fast.success)
    # the varied regime's paths differ from the nominal one's on the same draws
    assert not np.array_equal(fast.paths[:, 0], fast.paths[:, 1], equal_nan=True)


def test_no_spread_is_the_nominal_physics_bit_for_bit_and_an_engine_is_nominal_again_after(arena):
    physics, scores = candidates(arena, 2, k=2)
    plain = request(physics, scores, (NoiseConfig(0.2, 2),), draws(1, 10), keep=10, early_stop=False)
    with MujocoEngine(nthread=2) as used, MujocoEngine(nthread=2) as fresh:
        want = fresh.evaluate(plain).paths
        used.evaluate(dataclasses.replace(plain, regimes=(VARIED,)))
        assert np.array_equal(used.evaluate(plain).paths, want, equal_nan=True)
        zero = NoiseConfig(0.2, 2, gain_spread=0.0, mass_spread=0.0, damping_spread=0.0)
        assert np.array_equal(used.evaluate(dataclasses.replace(plain, regimes=(zero,))).paths, want, equal_nan=True)


def test_varied_dynamics_are_reproducible_and_independent_of_threads_and_chunks(arena):
    physics, scores = candidates(arena, 3, k=3)
    req = request(physics, scores, (VARIED, VARIED_PUSHED), draws(9, 24), keep=24)
    with MujocoEngine(nthread=1) as one, MujocoEngine(nthread=2, max_members=7) as two:
        a = one.evaluate(req)
        b = two.evaluate(dataclasses.replace(req, draws=draws(9, 24)))
    assert np.array_equal(a.success, b.success) and np.array_equal(a.paths, b.paths, equal_nan=True)


def test_a_heavier_agent_on_softer_servos_lags_behind_the_nominal_one(arena):
    physics, scores = candidates(arena, 0, k=1)
    batch = draws(0, 1)
    req = request(physics, scores, (NoiseConfig(gain_spread=0.3, mass_spread=0.3),), batch, keep=1, early_stop=False)
    slow = dataclasses.replace(req, draws=dataclasses.replace(batch, dynamics_u=np.array([[0.0, 1.0, 0.5]])))
    nominal = dataclasses.replace(req, regimes=(NoiseConfig(),))
    first = [simulate(r, 0, 0, 0, copy.copy(physics.data)).positions[:4] for r in (slow, nominal)]
    moved = [np.linalg.norm(p[-1] - p[0]) for p in first]
    assert 0.0 < moved[0] < moved[1]  # kp 0.7x and mass 1.3x: a slower start of the first move


def test_varied_dynamics_need_physics(arena):
    physics, scores = candidates(arena, 0, k=1)
    with GridWorldModel(nthread=1) as grid, pytest.raises(ConfigError, match="mass"):
        grid.evaluate(request(physics, scores, (VARIED,), draws(0, 2)))


@pytest.mark.parametrize("kw", [{"gain_spread": 0.31}, {"mass_spread": -0.1}, {"damping_spread": "0.1"}])
def test_bad_spreads_are_refused(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        NoiseConfig(0.1, 1, **kw)

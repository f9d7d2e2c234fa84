"""The world model from data: MuJoCo logs, the slip and radius estimators, their intervals' coverage."""

import math

import numpy as np
import pytest

from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import ConfigError
from crux_mj.language.tasks import sample_task
from crux_mj.modules import AssumedWorld, LearnedWorld, Situation
from crux_mj.modules.world_log import (
    TransitionLog,
    clopper_pearson,
    collect_log,
    radius_estimate,
    slip_estimate,
)
from crux_mj.rollouts.abstract_model import AbstractModel
from crux_mj.rollouts.engine import GridWorldModel
from crux_mj.world.grid import neighbour_table
from crux_mj.world.physics import Physics


def _binomial_tail(k, n, p, upper):
    terms = [math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(n + 1)]
    return sum(terms[k:]) if upper else sum(terms[: k + 1])


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (7, 40), (1, 3)])
def test_clopper_pearson_ends_solve_the_binomial_tails(k, n):
    lo, hi = clopper_pearson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if k > 0:
        assert _binomial_tail(k, n, lo, upper=True) == pytest.approx(0.025, abs=1e-9)
    else:
        assert lo == 0.0
    if k < n:
        assert _binomial_tail(k, n, hi, upper=False) == pytest.approx(0.025, abs=1e-9)
    else:
        assert hi == 1.0
    assert clopper_pearson(0, 0) == (0.0, 1.0)


@pytest.fixture(scope="module")
def physics():
    arena = ArenaConfig()
    return Physics(arena, sample_task(arena, TaskConfig(), np.random.default_rng(5)))


def test_a_mujoco_log_sees_what_the_grid_model_sees_on_the_same_draws(physics, engine):
    regime = NoiseConfig(0.3, 2)
    stream = np.random.SeedSequence(11)
    mujoco = collect_log(physics, engine, regime, stream, 300, 10)
    with GridWorldModel(nthread=1) as grid:
        abstract = collect_log(physics, grid, regime, stream, 300, 10)
    assert mujoco.transitions == 300 and mujoco.episodes == 30
    np.testing.assert_array_equal(mujoco.cells, abstract.cells)
    np.testing.assert_array_equal(mujoco.commanded, abstract.commanded)
    # every observed move is one cell, or none (a wall)
    nbr = neighbour_table(6)
    before, _, after = mujoco.steps()
    assert all(a in nbr[b] or a == b for b, a in zip(before, after))


def test_a_shorter_log_is_a_prefix_of_a_longer_one(physics, engine):
    log = collect_log(physics, engine, NoiseConfig(0.2, 3), np.random.SeedSequence(3), 100, 10)
    short = log.first(25)
    assert short.transitions == 25 and short.episodes == 3
    np.testing.assert_array_equal(short.steps()[0], log.steps()[0][:25])
    with pytest.raises(ConfigError):
        log.first(101)


def test_the_slip_interval_covers_the_true_p_slip_in_at_least_90_of_200_repetitions(physics, engine):
    p = 0.2
    regime = NoiseConfig(p, 1)
    covered = 0
    for rep in range(200):
        log = collect_log(physics, engine, regime, np.random.SeedSequence([7, rep]), 60, 10)
        lo, hi = slip_estimate(log).ci95
        covered += lo <= p <= hi
    assert covered >= 180, covered


def _log_of_starts(starts, nominal, g=6):
    cells = np.array([[s, s] for s in starts], dtype=np.int64).reshape(-1, 2)
    return TransitionLog(g, nominal, cells, np.zeros((len(starts), 1), dtype=np.int64), len(starts))


def test_the_radius_estimate_is_the_likeliest_ball_and_its_set_contains_it():
    nominal = 2 * 6 + 2
    log = _log_of_starts([nominal, nominal + 1, nominal - 6, nominal + 12 + 1, nominal], nominal)  # offsets up to 3
    est = radius_estimate(log)
    assert est.r_hat == 3  # the farthest start is 3 away: a smaller ball cannot hold it, a larger one spreads thinner
    assert est.ci95[0] == 3 and est.ci95[1] >= 3
    assert radius_estimate(_log_of_starts([nominal] * 50, nominal)).r_hat == 0
    assert radius_estimate(_log_of_starts([], nominal)).r_hat is None


def test_a_learned_world_converges_to_the_truth_and_keeps_the_prior_without_data(physics, engine):
    truth = NoiseConfig(0.3, 2)
    log = collect_log(physics, engine, truth, np.random.SeedSequence(2), 4000, 10)
    task = physics.task
    situation = Situation(task, 30, AbstractModel.of(6, task.start, truth), log)
    prior = AssumedWorld(0.05, 1)
    fit = LearnedWorld(4000, prior).fit(situation)
    assert fit.model.start_radius == 2 and fit.radius.ci95 == (2, 2)
    lo, hi = fit.slip.ci95
    assert lo < 0.3 < hi and hi - lo < 0.06  # about 3,400 trials: half-width near 0.015
    empty = LearnedWorld(0, prior).model(situation)
    assert (empty.p_slip, empty.start_radius) == (0.05, 1)
    with pytest.raises(ConfigError, match="needs that many transitions"):
        LearnedWorld(5000, prior).fit(situation)

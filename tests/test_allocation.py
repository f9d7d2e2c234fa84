"""Successive elimination: its guarantee on Bernoulli arms with known means, and what it saves."""

import numpy as np
import pytest

from crux_mj.agents.allocation import bounds, successive_elimination, uniform_rollouts
from crux_mj.errors import ConfigError


def bernoulli(means, rng):
    means = np.asarray(means)

    def scores(active, first, count):
        return rng.random((len(active), count)) < means[active, None]

    return scores


@pytest.mark.slow
@pytest.mark.parametrize(
    "means",
    [
        [0.1, 0.5, 0.55, 0.3, 0.0, 0.05, 0.52, 0.2],  # a close race at the top
        [0.9] + [0.1] * 15,  # one clear winner
        [0.3] * 6,  # all alike: any is within epsilon
    ],
)
def test_the_choice_is_within_epsilon_of_the_best_at_least_one_minus_delta_of_the_time(means):
    eps, delta, runs = 0.1, 0.1, 200
    rng = np.random.default_rng(7)
    bad = used = 0
    for _ in range(runs):
        a = successive_elimination(bernoulli(means, rng), len(means), eps, delta, batch=100)
        bad += max(means) - means[a.chosen] > eps
        used += a.rollouts
    # the guarantee is delta; the bound is loose, so the rate is far below it
    assert bad / runs <= delta
    uniform = uniform_rollouts(len(means), eps, delta) * len(means)
    if means[0] == 0.9:  # most arms clearly worse: at least three times fewer rollouts than the uniform rule
        assert used / runs < uniform / 3
    # never more than the cap: uniform_rollouts(K, eps, delta / 2) per candidate, about 1.1 times the uniform rule
    assert used / runs <= uniform_rollouts(len(means), eps, delta / 2) * len(means) < 1.15 * uniform


def test_a_clear_winner_is_found_in_few_rounds_and_alike_arms_are_not_dropped():
    rng = np.random.default_rng(0)
    a = successive_elimination(bernoulli([0.95, 0.05, 0.05], rng), 3, 0.05, 0.05)
    assert a.chosen == 0 and a.rounds <= 3 and a.rollouts < uniform_rollouts(3, 0.05, 0.05) * 3 / 10
    b = successive_elimination(bernoulli([0.5, 0.5], rng), 2, 0.2, 0.05)
    assert b.draws[1] == b.draws[0] > 25  # alike: neither is dropped, and it takes more than a round to tell
    d = successive_elimination(bernoulli([0.5, 0.5], rng), 2, 0.02, 0.05)  # too close to tell: stops at the cap
    assert d.draws[0] == d.draws[1] == uniform_rollouts(2, 0.02, 0.025)
    c = successive_elimination(bernoulli([1.0] * 20, rng), 20, 0.1, 0.05)
    assert c.rollouts < uniform_rollouts(20, 0.1, 0.05) * 20 / 5  # alike at 1: tight bounds, few rounds


def test_chernoff_bounds_hold_their_level_and_hug_the_extremes():
    means = np.array([0.0, 0.3, 0.5, 1.0])
    lo, up = bounds(means, 100, np.log(20))
    assert (lo <= means).all() and (means <= up).all() and lo[0] == 0 and up[-1] == 1
    assert up[0] < 0.05 and lo[-1] > 0.95  # far tighter than Hoeffding's sqrt(log(20)/200) = 0.12 at the ends
    rng = np.random.default_rng(3)
    x = rng.random((20000, 50)) < 0.3  # 20,000 experiments of 50 draws: coverage of a one-sided 1/20 bound
    lo, up = bounds(x.mean(axis=1), 50, np.log(20))
    assert (lo > 0.3).mean() <= 0.05 and (up < 0.3).mean() <= 0.05


def test_uniform_rollouts_meet_theorem_3_exactly():
    n = uniform_rollouts(8, 0.1, 0.05)
    gap = lambda m: 2 * np.sqrt(np.log(2 * 8 / 0.05) / (2 * m))  # noqa: E731
    assert gap(n) <= 0.1 < gap(n - 1)


@pytest.mark.parametrize("eps,delta", [(0, 0.1), (1.5, 0.1), (0.1, 0), (0.1, 1)])
def test_bad_parameters_are_refused(eps, delta):
    with pytest.raises(ConfigError):
        successive_elimination(bernoulli([0.5], np.random.default_rng(0)), 1, eps, delta)

"""Successive elimination: its guarantee on Bernoulli arms with known means, and what it saves."""

import numpy as np
import pytest

from crux_mj.agents.allocation import radius, successive_elimination, uniform_rollouts
from crux_mj.errors import ConfigError


def bernoulli(means, rng):
    means = np.asarray(means)

    def scores(active, first, count):
        return rng.random((len(active), count)) < means[active, None]

    return scores


@pytest.mark.parametrize(
    "means",
    [
        [0.1, 0.5, 0.55, 0.3, 0.0, 0.05, 0.52, 0.2],  # a close race at the top
        [0.9] + [0.1] * 15,  # one clear winner
        [0.3] * 6,  # all alike: any is within epsilon
    ],
)
def test_the_choice_is_within_epsilon_of_the_best_at_least_one_minus_delta_of_the_time(means):
    eps, delta, runs = 0.1, 0.1, 300
    rng = np.random.default_rng(7)
    bad = used = 0
    for _ in range(runs):
        a = successive_elimination(bernoulli(means, rng), len(means), eps, delta)
        bad += max(means) - means[a.chosen] > eps
        used += a.rollouts
    # the guarantee is delta; the bound is loose, so the rate is far below it
    assert bad / runs <= delta
    uniform = uniform_rollouts(len(means), eps, delta) * len(means)
    if means[0] == 0.9:  # most arms clearly worse: at least three times fewer rollouts than the uniform rule
        assert used / runs < uniform / 3


def test_a_clear_winner_is_found_in_few_rounds_and_alike_arms_stop_by_the_radius():
    rng = np.random.default_rng(0)
    a = successive_elimination(bernoulli([0.95, 0.05, 0.05], rng), 3, 0.05, 0.05)
    assert a.chosen == 0 and a.rounds <= 3 and a.rollouts < uniform_rollouts(3, 0.05, 0.05) * 3 / 10
    b = successive_elimination(bernoulli([0.5, 0.5], rng), 2, 0.2, 0.05)
    n = int(b.draws[0])
    assert b.draws[1] == n and 2 * radius(2, n, 0.05) < 0.3  # stopped once the two bounds overlap within epsilon


def test_uniform_rollouts_meet_theorem_3_exactly():
    n = uniform_rollouts(8, 0.1, 0.05)
    gap = lambda m: 2 * np.sqrt(np.log(2 * 8 / 0.05) / (2 * m))  # noqa: E731
    assert gap(n) <= 0.1 < gap(n - 1)


@pytest.mark.parametrize("eps,delta", [(0, 0.1), (1.5, 0.1), (0.1, 0), (0.1, 1)])
def test_bad_parameters_are_refused(eps, delta):
    with pytest.raises(ConfigError):
        successive_elimination(bernoulli([0.5], np.random.default_rng(0)), 1, eps, delta)

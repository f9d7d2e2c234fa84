import math

import numpy as np
import pytest

from crux_mj.agents.decision import hoeffding_gap, select_index
from crux_mj.errors import ConfigError
from crux_mj.study.stats import Z95, mean_ci95


def test_ci_against_a_hand_checked_case():
    # values 0, 0.5, 1: mean 0.5, sample sd 0.5, half-width 1.96 * 0.5 / sqrt(3) = 0.5658
    ci = mean_ci95([0.0, 0.5, 1.0])
    assert ci.mean == 0.5 and ci.n == 3
    assert math.isclose(ci.half_width, Z95 * 0.5 / math.sqrt(3))
    assert math.isclose(ci.half_width, 0.56580, abs_tol=1e-5)


def test_ci_covers_the_mean_at_about_95_percent():
    # per-task robust-success estimates: a task's p from a Beta, then M rollouts
    rng = np.random.default_rng(0)
    trials, n, m = 2000, 200, 50
    true_mean = 2.0 / (2.0 + 5.0)
    hits = 0
    for _ in range(trials):
        ci = mean_ci95(rng.binomial(m, rng.beta(2.0, 5.0, size=n)) / m)
        hits += ci.lo <= true_mean <= ci.hi
    # binomial sd of the coverage count is about 10; allow 4.5 sd
    assert abs(hits / trials - 0.95) < 4.5 * math.sqrt(0.95 * 0.05 / trials) + 0.01


def test_theorem3_gap_holds_empirically_for_bernoulli_arms():
    rng = np.random.default_rng(1)
    # arms far enough apart that a wrong selection rule (e.g. argmin) breaks the gap
    p = np.array([0.10, 0.35, 0.40, 0.60, 0.90])
    k, n, delta = len(p), 100, 0.1
    gap = hoeffding_gap(k, n, delta)
    assert math.isclose(gap, 2 * math.sqrt(math.log(2 * k / delta) / (2 * n)))
    trials = 3000
    violations = 0
    for _ in range(trials):
        chosen = select_index(rng.binomial(n, p))
        violations += p.max() - p[chosen] > gap
    assert violations / trials <= delta
    assert p.max() - p.min() > gap  # the test has teeth: the worst arm violates the gap


def test_gap_shrinks_with_n_and_grows_with_k():
    assert hoeffding_gap(8, 400, 0.05) < hoeffding_gap(8, 100, 0.05)
    assert hoeffding_gap(16, 100, 0.05) > hoeffding_gap(8, 100, 0.05)
    with pytest.raises(ConfigError):
        hoeffding_gap(0, 10, 0.05)
    with pytest.raises(ConfigError):
        hoeffding_gap(2, 10, 1.0)

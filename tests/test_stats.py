import math

import numpy as np
import pytest

from crux_mj.agents.decision import hoeffding_gap, select_index
from crux_mj.errors import ConfigError
from crux_mj.study.stats import Z95, difference_ci, success_ci, t95, wilson


def test_t_quantiles_against_tables():
    # two-sided 95 %: 12.7062 (1), 4.3027 (2), 2.0452 (29), 1.9600 in the limit
    for dof, value in ((1, 12.706204736), (2, 4.302652730), (29, 2.045229642), (10_000, 1.960201)):
        assert math.isclose(t95(dof), value, abs_tol=2e-6), dof
    with pytest.raises(ConfigError):
        t95(0)


def test_a_success_rate_ci_against_a_hand_checked_case():
    # values 0, 0.5, 1 (not all 0 or 1): mean 0.5, sample sd 0.5, half-width t95(2) * 0.5 / sqrt(3) = 1.2421
    ci = success_ci([0.0, 0.5, 1.0])
    assert ci.mean == 0.5 and ci.n == 3
    assert (ci.lo, ci.hi) == (0.0, 1.0)  # cut to [0, 1]
    ci = success_ci([0.4, 0.5, 0.6])
    assert math.isclose(ci.half_width, t95(2) * 0.1 / math.sqrt(3))


def test_all_zero_or_all_one_gets_a_wilson_interval_of_positive_width_inside_0_1():
    for values, n in (([1.0] * 30, 30), ([0.0] * 400, 400), ([1, 0, 1, 1], 4), ([0.5] * 20, 20)):
        ci = success_ci(values)
        assert 0.0 <= ci.lo < ci.hi <= 1.0 and ci.lo <= ci.mean <= ci.hi
        assert (ci.lo, ci.hi) == wilson(float(np.mean(values)), n)
    near = success_ci([1.0 - 2e-16, 1.0, 1.0 - 1e-12])  # exact values a rounding error below 1
    assert near.lo < 0.9 and near.hi == pytest.approx(1.0)
    lo, hi = wilson(1.0, 30)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(30 / (30 + Z95**2))  # Wilson's closed form at p = 1


def test_every_interval_lies_inside_its_range():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 40))
        x = rng.binomial(20, rng.choice([0.0, 0.02, 0.5, 0.98, 1.0]), size=n) / 20
        ci = success_ci(x)
        assert 0.0 <= ci.lo <= ci.mean <= ci.hi <= 1.0
        d = difference_ci(x - rng.permutation(x))
        assert -1.0 <= d.lo <= d.mean <= d.hi <= 1.0


def test_success_ci_covers_the_mean_at_about_95_percent():
    # per-task robust-success estimates: a task's p from a Beta, then M rollouts; also few tasks (t, not z)
    rng = np.random.default_rng(0)
    for n, trials in ((200, 2000), (10, 4000)):
        m, true_mean, hits = 50, 2.0 / (2.0 + 5.0), 0
        for _ in range(trials):
            ci = success_ci(rng.binomial(m, rng.beta(2.0, 5.0, size=n)) / m)
            hits += ci.lo <= true_mean <= ci.hi
        # binomial sd of the coverage count; allow 4.5 sd
        assert abs(hits / trials - 0.95) < 4.5 * math.sqrt(0.95 * 0.05 / trials) + 0.01, n


def test_wilson_covers_a_rare_proportion_where_the_normal_approximation_does_not():
    rng = np.random.default_rng(1)
    p, n, trials = 0.01, 30, 4000
    hits = sum(wilson(k / n, n)[0] <= p <= wilson(k / n, n)[1] for k in rng.binomial(n, p, size=trials))
    wald = sum(abs(k / n - p) <= Z95 * math.sqrt(k / n * (1 - k / n) / n) for k in rng.binomial(n, p, size=trials))
    assert hits / trials > 0.93 and wald / trials < 0.35  # Wald's has no width at 0 successes, 74 % of the time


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

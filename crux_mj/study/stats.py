"""Statistics over tasks: 95 % confidence intervals made for the quantity they bound.

* A **success rate** over tasks (each task's value its share of successful rollouts, in
  [0, 1]) gets the Student t interval over tasks, cut to [0, 1]. Where every task's value
  is 0 or 1 (a per-task verdict, or rollouts that all agree), or every task has the same
  value, the t interval says nothing true (no width at 0 or at 1); the Wilson score
  interval over tasks is given instead. It is valid for any outcome in [0, 1], whose
  variance is at most mu (1 - mu) (:func:`success_ci`).
* A **paired difference** of two success rates per task, in [-1, 1], gets the Student t
  interval over tasks, cut to [-1, 1] (:func:`difference_ci`).

:data:`CI_METHODS` says so in words, for the tables' captions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054
#: How close to 0 or 1 a success rate counts as at the bound (exact values carry rounding errors).
BOUND_TOLERANCE = 1e-9
#: How the intervals are made, for a table's caption.
CI_METHODS = (
    "95 % CIs over tasks: Student t, within [0, 1] for success rates and [-1, 1] for paired differences; "
    "a success rate whose tasks all score 0 or 1, or all alike, gets the Wilson score interval instead"
)


@dataclass(frozen=True)
class MeanCI:
    """A mean over tasks with its 95 % interval."""

    mean: float
    lo: float
    hi: float
    n: int

    @property
    def half_width(self) -> float:
        """Half the interval's width."""
        return (self.hi - self.lo) / 2.0


def _values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ConfigError("a confidence interval needs at least one value")
    return x


def t95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with ``dof`` degrees of freedom (exact to 1e-12).

    Found by bisection on the closed form of ``P(|T| < t)`` for whole degrees of freedom.
    """
    if dof < 1:
        raise ConfigError(f"Student's t needs at least one degree of freedom, got {dof}")
    lo, hi = 0.0, 1000.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_central(mid, dof) < 0.95 else (lo, mid)
        if hi - lo < 1e-13:
            break
    return (lo + hi) / 2


def _t_central(t: float, dof: int) -> float:
    """``P(|T| < t)`` for Student's t with ``dof`` degrees of freedom (Abramowitz and Stegun 26.7.3 and 26.7.4)."""
    theta = math.atan(t / math.sqrt(dof))
    c2, s = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for k in range(2, dof, 2):
            term *= c2 * (k - 1) / k
            total += term
        return s * total
    if dof == 1:
        return 2.0 * theta / math.pi
    term, total = 1.0, 1.0
    for k in range(3, dof, 2):
        term *= c2 * (k - 1) / k
        total += term
    return 2.0 / math.pi * (theta + s * math.cos(theta) * total)


def wilson(mean: float, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a proportion ``mean`` over ``n`` trials."""
    z2 = Z95 * Z95
    centre = (mean + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(mean * (1 - mean) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, min(centre - half, mean)), min(1.0, max(centre + half, mean))  # exact at 0 and 1


def _t_interval(x: np.ndarray, low: float, high: float) -> MeanCI:
    mean = float(x.mean())
    if x.size == 1:
        return MeanCI(mean, mean, mean, 1)
    half = t95(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return MeanCI(mean, max(low, mean - half), min(high, mean + half), int(x.size))


def success_ci(values: Sequence[float] | np.ndarray) -> MeanCI:
    """Mean and 95 % interval of per-task success rates in [0, 1] (module docstring).

    Raises:
        ConfigError: If there are no values, or one lies outside [0, 1].
    """
    x = _values(values)
    if ((x < 0) | (x > 1)).any():
        raise ConfigError("a success rate lies in [0, 1]")
    # exact values (V*, by dynamic programming) may sit a rounding error off 0 or 1: that is still at the bound
    at_bound = (np.abs(x) <= BOUND_TOLERANCE) | (np.abs(1.0 - x) <= BOUND_TOLERANCE)
    if at_bound.all() or (np.abs(x - x[0]) <= BOUND_TOLERANCE).all():
        mean = float(x.mean())
        return MeanCI(mean, *wilson(mean, int(x.size)), int(x.size))
    return _t_interval(x, 0.0, 1.0)


def difference_ci(values: Sequence[float] | np.ndarray) -> MeanCI:
    """Mean and 95 % Student t interval over tasks of paired differences in [-1, 1], cut to [-1, 1].

    Raises:
        ConfigError: If there are no values.
    """
    return _t_interval(_values(values), -1.0, 1.0)

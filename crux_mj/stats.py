"""Statistics: Theorem 3's gap and normal-approximation confidence intervals."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054


def hoeffding_gap(n_candidates: int, rollouts: int, delta: float) -> float:
    """Theorem 3: with probability at least 1 - delta, p_best - p_chosen <= this.

    ``2 * sqrt(log(2K / delta) / (2N))``.
    """
    if n_candidates < 1 or rollouts < 1:
        raise ConfigError("K and N must be at least 1")
    if not 0.0 < delta < 1.0:
        raise ConfigError(f"delta must lie strictly between 0 and 1, got {delta}")
    return 2.0 * math.sqrt(math.log(2.0 * n_candidates / delta) / (2.0 * rollouts))


@dataclass(frozen=True)
class MeanCI:
    """A mean over tasks with its 95 % normal-approximation interval."""

    mean: float
    lo: float
    hi: float
    n: int

    @property
    def half_width(self) -> float:
        """Half the interval's width."""
        return (self.hi - self.lo) / 2.0


def mean_ci95(values: Sequence[float] | np.ndarray) -> MeanCI:
    """Mean and 95 % CI by the normal approximation over tasks (the paper's method).

    Uses the sample standard deviation (ddof = 1); with one value the interval is the point.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ConfigError("a confidence interval needs at least one value")
    mean = float(x.mean())
    if x.size == 1:
        return MeanCI(mean, mean, mean, 1)
    half = Z95 * float(x.std(ddof=1)) / math.sqrt(x.size)
    return MeanCI(mean, mean - half, mean + half, int(x.size))

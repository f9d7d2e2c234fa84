"""Statistics over tasks: means with normal-approximation 95 % confidence intervals (the paper's method)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054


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

"""How many rollouts each candidate gets: N for every one (the paper), or successive elimination.

Both rules come with the same kind of guarantee: with probability at least 1 − δ, the
chosen candidate's expected score is within ε of the best one's.

* **Uniform** (Theorem 3): N rollouts each; the chosen one is within
  ``2 sqrt(log(2K/δ) / (2N))`` of the best, so ε needs ``N = ceil(2 log(2K/δ) / ε²)``
  (:func:`uniform_rollouts`).
* **Successive elimination** (Even-Dar, Mannor and Mansour, 2006): all surviving candidates
  get the same batch of draws, round after round; after n draws each, every score is within
  ``c(n) = sqrt(log(4 K n² / δ) / (2n))`` of its expectation, for every candidate and every
  round at once, with probability at least 1 − δ (a union bound over candidates and over
  n, since Σ 1/n² < 2). A candidate whose upper bound falls below the best lower bound is
  dropped; the rule stops when one is left or when the best empirical score's lower bound is
  within ε of every other's upper bound, and then chooses that best (ties to the earliest).
  On that event the best candidate is never dropped, and the chosen one's expectation is at
  least its lower bound, so within ε of every upper bound, the best's included. When the
  candidates are all alike it needs a little more than the uniform N (``log 4Kn²`` against
  ``log 2K``); when most are clearly worse, far fewer.

Each round is one rollout request for the surviving candidates on the same draws, so the
engine shares their physics as it shares that of a uniform request.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

#: Draws per round of successive elimination.
ROUND = 25


def uniform_rollouts(n_candidates: int, epsilon: float, delta: float) -> int:
    """N such that Theorem 3's gap ``2 sqrt(log(2K/δ)/(2N))`` is at most ε."""
    _check(epsilon, delta)
    return math.ceil(2.0 * math.log(2.0 * n_candidates / delta) / epsilon**2)


def radius(n_candidates: int, n: int, delta: float) -> float:
    """``c(n)``: the anytime confidence radius of every score after n draws (module docstring)."""
    return math.sqrt(math.log(4.0 * n_candidates * n * n / delta) / (2.0 * n))


@dataclass(frozen=True)
class Allocation:
    """What successive elimination did.

    Attributes:
        chosen: The chosen candidate.
        draws: Draws each candidate received, (K,).
        sums: Sum of each candidate's per-draw scores over its draws, (K,).
        rounds: Rounds run.
    """

    chosen: int
    draws: np.ndarray
    sums: np.ndarray
    rounds: int

    @property
    def rollouts(self) -> int:
        """Rollouts run in all."""
        return int(self.draws.sum())


def successive_elimination(
    scores: Callable[[np.ndarray, int, int], np.ndarray],
    n_candidates: int,
    epsilon: float,
    delta: float,
    batch: int = ROUND,
) -> Allocation:
    """Choose among ``n_candidates`` by successive elimination (module docstring).

    Args:
        scores: ``scores(active, first, count)``: the per-draw scores in [0, 1] of the
            candidates ``active`` on draws ``first .. first + count - 1``, (len(active), count).
        epsilon: How far from the best the chosen candidate may be.
        delta: The probability with which it may be farther.
        batch: Draws per round.
    """
    _check(epsilon, delta)
    if n_candidates < 1 or batch < 1:
        raise ConfigError("successive elimination needs at least one candidate and one draw per round")
    active = np.arange(n_candidates)
    draws = np.zeros(n_candidates, dtype=np.int64)
    sums = np.zeros(n_candidates)
    n = rounds = 0
    while True:
        if len(active) > 1:
            values = np.asarray(scores(active, n, batch), dtype=np.float64)
            sums[active] += values.sum(axis=1)
            draws[active] += batch
            n += batch
            rounds += 1
            c = radius(n_candidates, n, delta)
            means = sums[active] / n
            active = active[means + c >= (means - c).max()]
        means = sums[active] / max(n, 1)
        best = int(np.argmax(means))
        if len(active) == 1 or means[best] - c >= np.delete(means, best).max() + c - epsilon:
            return Allocation(int(active[best]), draws, sums, rounds)


def _check(epsilon: float, delta: float) -> None:
    if not (0.0 < epsilon <= 1.0):
        raise ConfigError(f"epsilon must lie in (0, 1], got {epsilon!r}")
    if not (0.0 < delta < 1.0):
        raise ConfigError(f"delta must lie strictly between 0 and 1, got {delta!r}")

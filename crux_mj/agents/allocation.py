"""How many rollouts each candidate gets: N for every one (the paper), or successive elimination.

Both rules come with the same kind of guarantee: with probability at least 1 − δ, the
chosen candidate's expected score is within ε of the best one's.

* **Uniform** (Theorem 3): N rollouts each; the chosen one is within
  ``2 sqrt(log(2K/δ) / (2N))`` of the best, so ε needs ``N = ceil(2 log(2K/δ) / ε²)``
  (:func:`uniform_rollouts`).
* **Successive elimination** (Even-Dar, Mannor and Mansour, 2006) with Chernoff bounds
  (the Bernoulli KL, valid for any score in [0, 1]; Garivier and Cappé, 2011): all
  surviving candidates get the same batch of draws, round after round. After round r, a
  candidate's expectation lies in ``[lower, upper]``, the scores q with
  ``n kl(mean, q) ≤ log(4 K r (r + 1) / δ)`` (:func:`bounds`); by a union bound over the
  candidates, both sides and the rounds (Σ 1/(r(r+1)) = 1) that holds for all of them at
  once with probability at least 1 − δ/2. A candidate whose upper bound falls below the best
  lower bound is dropped; the rule stops when one is left or when the best empirical
  score's lower bound is within ε of every other upper bound, and chooses that best (ties
  to the earliest). On that event the best candidate is never dropped, and the chosen one's
  expectation, at least its lower bound, is within ε of the best's.
  The rule also stops once the survivors have had ``uniform_rollouts(K, ε, δ/2)`` draws
  each, and chooses the best empirical score among them: Theorem 3's argument at that N
  (probability at least 1 − δ/2) puts it within ε of the best survivor, which on the first
  event is the best. So the rule never costs more than about 1.1 times the uniform N.

Scores near 0 or 1 (plans that nearly always fail, or always succeed) have tight Chernoff
bounds, so clearly worse and clearly equal candidates cost few rounds; candidates that are
close in the middle run to the cap.

Each round is one rollout request for the surviving candidates on the same draws, so the
engine shares their physics as it shares that of a uniform request.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import NoiseConfig
from ..errors import ConfigError
from ..rollouts.request import Policy, RolloutRequest, WorldModel
from ..world.noise import draw_noise_batch
from ..world.physics import Physics

#: Draws per round of successive elimination.
ROUND = 25


def uniform_rollouts(n_candidates: int, epsilon: float, delta: float) -> int:
    """N such that Theorem 3's gap ``2 sqrt(log(2K/δ)/(2N))`` is at most ε."""
    _check(epsilon, delta)
    return math.ceil(2.0 * math.log(2.0 * n_candidates / delta) / epsilon**2)


def bounds(means: np.ndarray, n: int, log_inverse: float) -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper Chernoff bounds of scores in [0, 1] with empirical ``means`` after ``n`` draws:
    the q with ``n kl(mean, q) ≤ log_inverse``, by bisection (exact to 1e-9)."""
    level = log_inverse / n
    p = np.clip(means, 0.0, 1.0)
    lo_a, lo_b = np.zeros_like(p), p.copy()  # lower bound in [0, p]
    up_a, up_b = p.copy(), np.ones_like(p)  # upper bound in [p, 1]
    for _ in range(40):
        mid = (lo_a + lo_b) / 2
        inside = _kl(p, mid) <= level
        lo_a, lo_b = np.where(inside, lo_a, mid), np.where(inside, mid, lo_b)
        mid = (up_a + up_b) / 2
        inside = _kl(p, mid) <= level
        up_a, up_b = np.where(inside, mid, up_a), np.where(inside, up_b, mid)
    return lo_a, up_b


def _kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Bernoulli KL(p || q), with 0 log 0 = 0."""
    q = np.clip(q, 1e-15, 1 - 1e-15)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0, p * np.log(p / q), 0.0)
        b = np.where(p < 1, (1 - p) * np.log((1 - p) / (1 - q)), 0.0)
    return a + b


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
    cap = uniform_rollouts(n_candidates, epsilon, delta / 2.0)
    n = rounds = 0
    while True:
        count = min(batch, cap - n)
        values = np.asarray(scores(active, n, count), dtype=np.float64)
        sums[active] += values.sum(axis=1)
        draws[active] += count
        n += count
        rounds += 1
        lower, upper = bounds(sums[active] / n, n, math.log(4.0 * n_candidates * rounds * (rounds + 1) / delta))
        keep = upper >= lower.max()
        active, lower, upper = active[keep], lower[keep], upper[keep]
        means = sums[active] / n
        best = int(np.argmax(means))
        if len(active) == 1 or n >= cap or lower[best] >= np.delete(upper, best).max() - epsilon:
            return Allocation(int(active[best]), draws, sums, rounds)


def rollout_scores(
    world_model: WorldModel,
    physics: Physics,
    policies: tuple[Policy, ...],
    judges: tuple,
    weights: tuple[float, ...],
    noise: NoiseConfig,
    stream: np.random.SeedSequence,
    horizon: int,
) -> Callable[[np.ndarray, int, int], np.ndarray]:
    """``scores(active, first, count)`` for :func:`successive_elimination`: each policy in ``active`` rolled out
    from the live state on draws ``first ..`` of ``stream``, its per-draw score the ``weights``' sum of the
    judges' verdicts."""
    state, w = physics.get_state(), np.asarray(weights, dtype=np.float64)

    def scores(active: np.ndarray, first: int, count: int) -> np.ndarray:
        draws = draw_noise_batch(stream, count, horizon, first)
        request = RolloutRequest(physics, state, tuple(policies[i] for i in active), judges, (noise,), draws, horizon)
        return np.tensordot(w, world_model.evaluate(request).success[:, :, 0, :], axes=([0], [1]))

    return scores


def _check(epsilon: float, delta: float) -> None:
    if not (0.0 < epsilon <= 1.0):
        raise ConfigError(f"epsilon must lie in (0, 1], got {epsilon!r}")
    if not (0.0 < delta < 1.0):
        raise ConfigError(f"delta must lie strictly between 0 and 1, got {delta!r}")

"""The data D a world model learns from: transitions observed in MuJoCo, and the maximum-likelihood estimates they give.

A log is a set of exploration episodes run in MuJoCo under the true regime, each from the
task's nominal start: the observed start cell (after the start perturbation), then per
action the commanded move and the cell the agent settled in (:func:`collect_log`). Its
transitions, in episode order, are what |D| counts; a log of |D| transitions is the
first |D| of a longer one (:meth:`TransitionLog.first`), so logs of growing size are nested.

Two parameters are estimated (Eq. 6's M_world(D)):

* **p_slip** (:func:`slip_estimate`). Where the commanded move does not run into a wall,
  the agent ends in the commanded neighbour exactly when the action did not slip (every
  other move leads elsewhere), so each such transition is one Bernoulli(p_slip) trial.
  Transitions commanded into a wall tell a slip apart only partly and are left out. The
  estimate is the share of slips, with the exact Clopper-Pearson 95 % interval.
* **start_radius** (:func:`radius_estimate`). The start offset is uniform on the L1 ball of
  the radius, clamped per axis at the walls, so the likelihood of the observed starts is a
  product of ``(offsets landing on the cell) / (offsets in the ball)``; the estimate is the
  radius of highest likelihood (the smallest among ties) and its 95 % set the radii within
  ``chi2_1(0.95) / 2`` of the best log-likelihood (a likelihood-ratio interval; radii are
  whole numbers, so it is approximate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..config import NoiseConfig, check_int
from ..logic.automata import TaskAutomaton
from ..rollouts.request import MoveTable, RolloutRequest, WorldModel
from ..world.grid import cells_of, neighbour_table
from ..world.noise import draw_noise_batch, l1_offsets
from ..world.physics import Physics
from ..world.seeding import child, generator

#: Half the 95 % quantile of chi-squared with one degree of freedom: the likelihood-ratio interval's drop.
LR_DROP_95 = 3.841458820694124 / 2.0
#: Largest start radius the estimator considers: beyond twice the grid every offset is clamped alike.
MAX_RADIUS_FACTOR = 2


@dataclass(frozen=True)
class TransitionLog:
    """Exploration episodes observed in MuJoCo (module docstring).

    Attributes:
        grid_size: Cells per side.
        nominal: The nominal start cell (row-major) every episode began from.
        cells: int (episodes, actions + 1): the observed start cell, then the cell after each action.
        commanded: int (episodes, actions): the move commanded before each action.
        transitions: How many of them count, in episode order (the log's |D|).
    """

    grid_size: int
    nominal: int
    cells: np.ndarray
    commanded: np.ndarray
    transitions: int

    @property
    def episodes(self) -> int:
        """Episodes with at least one transition that counts (each shows one start)."""
        per = self.commanded.shape[1]
        return -(-self.transitions // per) if per else 0

    def first(self, transitions: int) -> TransitionLog:
        """The log of its first ``transitions`` transitions.

        Raises:
            ConfigError: If it holds fewer.
        """
        check_int("transitions", transitions, 0, self.transitions)
        return TransitionLog(self.grid_size, self.nominal, self.cells, self.commanded, transitions)

    def steps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The transitions that count, as (cell before, commanded move, cell after), each (|D|,)."""
        before = self.cells[:, :-1].reshape(-1)[: self.transitions]
        after = self.cells[:, 1:].reshape(-1)[: self.transitions]
        return before, self.commanded.reshape(-1)[: self.transitions], after

    def starts(self) -> np.ndarray:
        """The observed start cell of each episode that counts."""
        return self.cells[: self.episodes, 0]


def exploration_automaton(grid_size: int) -> TaskAutomaton:
    """A task of one state that is never met: what an exploration table reads (it never stops early)."""
    return _exploration(grid_size)


@lru_cache(maxsize=16)
def _exploration(grid_size: int) -> TaskAutomaton:
    cells = grid_size * grid_size
    return TaskAutomaton.build("explore", grid_size, 0, np.zeros((1, cells), dtype=np.int64), np.array([False]))


def collect_log(
    physics: Physics,
    world_model: WorldModel,
    regime: NoiseConfig,
    stream: np.random.SeedSequence,
    transitions: int,
    actions_per_episode: int,
) -> TransitionLog:
    """Run exploration episodes in ``world_model`` (MuJoCo) under ``regime`` and log what was observed.

    The exploration policy commands a random move for each (action, cell), drawn once from
    ``stream`` (child 0): a closed-loop table, so each episode's commands depend on where it
    really is. Each episode draws its noise from its own child of ``stream``'s child 1.

    Args:
        physics: The live simulation of the task (its nominal start and live state).
        transitions: |D|; ``ceil(|D| / actions_per_episode)`` episodes are run.

    Raises:
        ConfigError: If ``transitions`` is negative or ``actions_per_episode`` below 1.
    """
    check_int("transitions", transitions, 0)
    check_int("actions_per_episode", actions_per_episode, 1)
    g, a = physics.arena.grid_size, actions_per_episode
    episodes = -(-transitions // a)
    if episodes == 0:
        empty = np.zeros((0, a + 1), dtype=np.int64)
        return TransitionLog(g, physics.start_index, empty, np.zeros((0, a), dtype=np.int64), 0)
    automaton = exploration_automaton(g)
    moves = generator(stream, 0).integers(0, 4, size=(a, 1, g * g))
    table = MoveTable(automaton, moves)
    draws = draw_noise_batch(child(stream, 1), episodes, a)
    request = RolloutRequest(
        physics, physics.get_state(), (table,), (automaton,), (regime,), draws, a, keep=episodes, early_stop=False
    )
    result = world_model.evaluate(request)
    steps = physics.arena.steps_per_action
    samples = result.paths[0, 0]  # (episodes, samples, 2)
    if samples.shape[1] == a + 1:  # a world model without physics keeps one sample per action end
        ends = samples
    else:
        ends = samples[:, ::steps][:, : a + 1]
    cells = cells_of(ends.reshape(-1, 2), g, physics.arena.cell_size_m).reshape(episodes, a + 1).astype(np.int64)
    commanded = moves[np.arange(a)[None, :], 0, cells[:, :-1]]
    return TransitionLog(g, physics.start_index, cells, commanded.astype(np.int64), transitions)


@dataclass(frozen=True)
class SlipEstimate:
    """The maximum-likelihood p_slip of a log, with its exact 95 % interval.

    Attributes:
        slips: Trials in which the agent did not end in the commanded neighbour.
        trials: Transitions whose commanded move does not run into a wall.
        p_hat: ``slips / trials`` (None without trials).
        ci95: Clopper-Pearson interval ((0, 1) without trials).
    """

    slips: int
    trials: int
    p_hat: float | None
    ci95: tuple[float, float]


def slip_estimate(log: TransitionLog) -> SlipEstimate:
    """p_slip from ``log`` (module docstring)."""
    before, commanded, after = log.steps()
    nbr = neighbour_table(log.grid_size)
    target = nbr[before, commanded]
    trial = target != before
    trials, slips = int(trial.sum()), int((trial & (after != target)).sum())
    p_hat = slips / trials if trials else None
    return SlipEstimate(slips, trials, p_hat, clopper_pearson(slips, trials))


def clopper_pearson(successes: int, trials: int, alpha: float = 0.05) -> tuple[float, float]:
    """The exact (Clopper-Pearson) ``1 - alpha`` interval of a binomial proportion; ``(0, 1)`` for no trials.

    Each end solves a binomial tail equal to ``alpha / 2``, found by bisection on the tail
    summed from log-factorials (exact to about 1e-12).
    """
    k, n = int(successes), int(trials)
    if n == 0:
        return (0.0, 1.0)
    lf = _log_factorials(n)
    ks = np.arange(n + 1)
    log_choose = lf[n] - lf[ks] - lf[n - ks]

    def tail_at_least(p: float) -> float:  # P(X >= k)
        if p <= 0.0:
            return 0.0 if k > 0 else 1.0
        if p >= 1.0:
            return 1.0
        logs = log_choose[k:] + ks[k:] * math.log(p) + (n - ks[k:]) * math.log1p(-p)
        return float(np.exp(logs).sum())

    def tail_at_most(p: float) -> float:  # P(X <= k)
        if p <= 0.0:
            return 1.0
        if p >= 1.0:
            return 0.0 if k < n else 1.0
        logs = log_choose[: k + 1] + ks[: k + 1] * math.log(p) + (n - ks[: k + 1]) * math.log1p(-p)
        return float(np.exp(logs).sum())

    half = alpha / 2.0
    lower = 0.0 if k == 0 else _bisect(lambda p: tail_at_least(p) - half)  # increasing in p
    upper = 1.0 if k == n else _bisect(lambda p: half - tail_at_most(p))  # tail_at_most decreases in p
    return (lower, upper)


def _bisect(f, lo: float = 0.0, hi: float = 1.0) -> float:
    """The root of an increasing ``f`` on [lo, hi]."""
    for _ in range(60):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if f(mid) < 0.0 else (lo, mid)
    return (lo + hi) / 2.0


@lru_cache(maxsize=8)
def _log_factorials(n: int) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.log(np.arange(1, n + 1, dtype=np.float64)))])


@dataclass(frozen=True)
class RadiusEstimate:
    """The maximum-likelihood start radius of a log, with its likelihood-ratio 95 % set.

    Attributes:
        starts: Observed starts.
        r_hat: The radius of highest likelihood (None without starts).
        ci95: The smallest and largest radius within :data:`LR_DROP_95` of the best log-likelihood
            (``(0, largest considered)`` without starts).
    """

    starts: int
    r_hat: int | None
    ci95: tuple[int, int]


def radius_estimate(log: TransitionLog) -> RadiusEstimate:
    """The start radius from ``log``'s observed starts (module docstring)."""
    g = log.grid_size
    largest = MAX_RADIUS_FACTOR * (g - 1)
    starts = log.starts()
    if len(starts) == 0:
        return RadiusEstimate(0, None, (0, largest))
    counts = np.bincount(starts, minlength=g * g)
    loglik = np.array([_log_likelihood(counts, log.nominal, g, r) for r in range(largest + 1)])
    best = int(np.argmax(loglik))  # the first maximum: the smallest radius among ties
    inside = np.flatnonzero(loglik >= loglik[best] - LR_DROP_95)
    return RadiusEstimate(len(starts), best, (int(inside.min()), int(inside.max())))


def _log_likelihood(counts: np.ndarray, nominal: int, grid_size: int, radius: int) -> float:
    """Sum over observed starts of log P(start | radius): offsets of the L1 ball, clamped per axis, alike."""
    offsets = l1_offsets(radius)
    row = np.clip(nominal // grid_size + offsets[:, 0], 0, grid_size - 1)
    col = np.clip(nominal % grid_size + offsets[:, 1], 0, grid_size - 1)
    p = np.bincount(row * grid_size + col, minlength=grid_size * grid_size) / len(offsets)
    seen = counts > 0
    if (p[seen] == 0).any():
        return -math.inf
    return float((counts[seen] * np.log(p[seen])).sum())

"""Searched open-loop plans: the action sequences of highest exact success in the abstract model.

A beam search over action sequences, one action deeper per round, each sequence carrying its
exact distribution over (automaton state, cell) in the abstract model
(:mod:`crux_mj.rollouts.abstract_model`; the same transition table and propagation as
:func:`~crux_mj.rollouts.abstract_model.exact_success`). Every sequence is itself a plan,
whose success is the accepted mass of its distribution; the best few distinct ones found
are kept.

One bound prunes it: no completion of a sequence, open loop or not, can do better than the
optimal closed-loop value of the actions left from where it stands (V* of
:func:`~crux_mj.rollouts.abstract_model.optimal_policy`, averaged over its distribution), so a
sequence whose bound is below the worst of the plans kept is dropped. Of the others, the
``width`` most promising go on to the next round, ranked by the same V* with ``slack`` actions
fewer: a sequence ahead of time first.

The search is deterministic: sequences are expanded in a fixed order, ties in a ranking go
to the sequence first made (the earlier beam entry, then UP, DOWN, LEFT, RIGHT), and equal
values to the shorter plan, then the first in that order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..config import check_int
from ..logic.automata import TaskAutomaton
from .abstract_model import AbstractModel, exact_success, optimal_policy, product_successors
from .request import OpenLoop


@dataclass(frozen=True)
class SearchedPlan:
    """A plan the search found, with its exact success in the abstract model.

    Attributes:
        actions: The action sequence.
        value: The probability that the task automaton accepts after its last action
            (:func:`~crux_mj.rollouts.abstract_model.exact_success`).
    """

    actions: tuple[int, ...]
    value: float


@numba.njit(cache=True)
def _expand(mus, dest, moves, accepting, bound, ahead, children, values, bounds, ranks):
    """Every beam entry's four children (one action more each): their distributions, successes, bounds
    (the mass-weighted ``bound``) and ranks (the same of ``ahead``).

    Each entry's mass is moved once by each executed move (the images), and the child commanding ``a``
    mixes the images by ``moves[a]``: the distribution :func:`~crux_mj.rollouts.abstract_model.advance`
    gives, summed in another order. Every sum runs in a fixed order, so the results are the same on every run.
    """
    n = mus.shape[1]
    image = np.empty((4, n))
    for b in range(mus.shape[0]):
        image[:, :] = 0.0
        for s in range(n):
            w = mus[b, s]
            if w != 0.0:
                for m in range(4):
                    image[m, dest[s, m]] += w
        for a in range(4):
            i = b * 4 + a
            v, u, r = 0.0, 0.0, 0.0
            for s in range(n):
                x = moves[a, 0] * image[0, s] + moves[a, 1] * image[1, s] + moves[a, 2] * image[2, s]
                x += moves[a, 3] * image[3, s]
                children[i, s] = x
                if accepting[s]:
                    v += x
                u += x * bound[s]
                r += x * ahead[s]
            values[i], bounds[i], ranks[i] = v, u, r


def search_plans(
    model: AbstractModel,
    automaton: TaskAutomaton,
    horizon: int,
    width: int = 64,
    best: int = 4,
    seeds: Sequence[Sequence[int]] = (),
    slack: int = 2,
) -> tuple[SearchedPlan, ...]:
    """The ``best`` distinct plans of highest exact success for ``automaton`` within ``horizon`` actions that a
    beam of ``width`` finds in ``model``, best first (module docstring).

    Args:
        width: Sequences carried from one round to the next; the time taken grows in proportion.
        best: Plans returned (fewer where fewer exist).
        seeds: Plans to start from (say the shortest plan and its decompositions): they count among the
            plans found, so the best returned is at least as good as the best of them.
        slack: The beam ranks a sequence by V* with ``slack`` actions fewer than it has left, the bound
            itself breaking ties: a sequence ahead of time ranks first. (On 20 sampled tasks, at p_slip
            0.2, 0.3 and 0.4, 2 reached higher values than 0, 3 or 4 at every width tried.)

    Raises:
        ConfigError: If ``width`` or ``best`` is below 1, ``slack`` below 0, a seed does not fit the
            horizon, or the automaton reads another grid.
    """
    check_int("horizon", horizon, 0)
    check_int("width", width, 1)
    check_int("best", best, 1)
    check_int("slack", slack, 0)
    optimal = optimal_policy(model, automaton, horizon)  # checks the grid
    dest, moves = product_successors((automaton,)), model.move_distribution()
    accepting = np.repeat(automaton.accepting, model.n_cells)
    start = model.start_distribution()
    mu = np.zeros((automaton.n_states, model.n_cells))
    for c in np.flatnonzero(start):
        mu[automaton.start(int(c)), c] += start[c]
    beam, plans = mu.reshape(1, -1), np.zeros((1, 0), dtype=np.int64)
    kept = _Kept(best)
    for seed in seeds:
        plan = tuple(int(a) for a in seed)
        kept.offer(exact_success(model, OpenLoop(plan), automaton, horizon), plan)
    kept.offer(float(beam[0][accepting].sum()), ())
    for t in range(horizon):
        left = horizon - t - 1  # actions left after the children's last
        bound = np.ascontiguousarray(optimal.values[left].reshape(-1))
        ahead = np.ascontiguousarray(optimal.values[max(left - slack, 0)].reshape(-1))
        k = len(plans)
        children = np.empty((4 * k, beam.shape[1]))
        values, bounds, ranks = np.empty(4 * k), np.empty(4 * k), np.empty(4 * k)
        _expand(beam, dest, moves, accepting, bound, ahead, children, values, bounds, ranks)
        child_plans = np.concatenate([np.repeat(plans, 4, axis=0), np.tile(np.arange(4), k)[:, None]], axis=1)
        better = np.flatnonzero(values > kept.floor)
        for i in better[np.lexsort((better, -values[better]))][:best]:
            kept.offer(float(values[i]), tuple(int(a) for a in child_plans[i]))
        # no completion of a child whose bound is below the worst plan kept can be kept
        alive = np.flatnonzero(bounds >= kept.floor)
        if not len(alive):
            break
        order = alive[np.lexsort((alive, -bounds[alive], -ranks[alive]))][:width]  # rank, bound, then first made
        beam, plans = children[order], child_plans[order]
    # the values reported are exact_success's own, to the last bit (the beam sums in another order)
    out = [SearchedPlan(p, exact_success(model, OpenLoop(p), automaton, horizon)) for _, p in kept.plans]
    return tuple(sorted(out, key=lambda sp: -sp.value))  # stable: equal values keep the order found


class _Kept:
    """The best plans found so far, at most ``size``, best first; a plan equal in value to one kept comes after it."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.plans: list[tuple[float, tuple[int, ...]]] = []

    @property
    def floor(self) -> float:
        """The value a plan must beat to be kept: the worst kept when full, else minus infinity."""
        return self.plans[-1][0] if len(self.plans) == self.size else -np.inf

    def offer(self, value: float, plan: tuple[int, ...]) -> None:
        """Keep ``plan`` if it is among the best (a plan kept already is not kept twice)."""
        if value <= self.floor or any(p == plan for _, p in self.plans):
            return
        at = next((i for i, (v, _) in enumerate(self.plans) if value > v), len(self.plans))
        self.plans.insert(at, (value, plan))
        del self.plans[self.size :]

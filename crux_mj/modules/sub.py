"""Subgoal decomposition, M_sub: φ̂ -> ψ̂ (the paper's Eq. 5), and its ideal M*_sub.

ψ̂ is the subgoal sequence the agent commits to: the objects to visit, in steps whose objects
may come in any order, and the objects never to enter (:class:`Subgoals`, compiled by
:func:`~crux_mj.logic.steps.steps_automaton`). Here a step is one object, so ψ̂ is an order of
visits with φ̂'s avoidances kept; the tree tasks of Theorem 2 have steps of two
(:class:`TreeDecomposition`).

* :class:`PlanOrder`: the order the BFS plan of φ̂ visits: the objects at which φ̂'s automaton
  moves on along the shortest plan from the nominal start (what a shortest-path agent commits to);
* :class:`IdealSub`, M*_sub(φ̂): among the visit sequences that satisfy φ̂
  (:func:`visit_sequences`), the one of highest optimal value V* in the true model (exact,
  :func:`~crux_mj.rollouts.abstract_model.optimal_policy`); the first in enumeration order
  (fewest visits first) among values within :data:`~crux_mj.rollouts.abstract_model.TIE`.

A visit sequence *satisfies* φ̂ when every trace its automaton accepts satisfies φ̂
(:func:`~crux_mj.logic.automata.implies`); its avoidances are the fewest of φ̂'s other objects
(then the first in order) that make it so.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..errors import ConfigError, UnsatisfiableTaskError
from ..logic.automata import TaskAutomaton, implies
from ..logic.formulas import Formula, atoms
from ..logic.planner import plan
from ..logic.steps import Steps, steps_automaton, steps_formula
from ..rollouts.abstract_model import TIE, optimal_policy
from ..world.grid import cell_index
from .situation import Situation


@dataclass(frozen=True)
class Subgoals:
    """ψ: steps of objects (each step's in any order, the steps in order) and objects never entered.

    Attributes:
        steps: The steps, e.g. ``(("A",), ("B",))`` for "A, then B".
        avoid: Objects the agent must never enter.
        satisfies: Whether ψ implies the task it was made for (a sub module may fail to find one that does).
    """

    steps: Steps
    avoid: tuple[str, ...] = ()
    satisfies: bool = True

    @property
    def order(self) -> tuple[str, ...]:
        """The objects in the order the steps name them."""
        return tuple(o for step in self.steps for o in step)

    @property
    def formula(self) -> Formula:
        """ψ as LTLf (:func:`~crux_mj.logic.steps.steps_formula`)."""
        return steps_formula(self.steps, self.avoid)

    def automaton(self, situation: Situation) -> TaskAutomaton:
        """ψ's automaton over the situation's layout."""
        return steps_automaton(self.steps, self.avoid, situation.task.objects, situation.grid_size)

    def describe(self) -> str:
        """``A -> B -> C``, any-order steps in braces, avoided objects after ``avoid``."""
        text = " -> ".join(s[0] if len(s) == 1 else "{" + ",".join(s) + "}" for s in self.steps) or "(nothing)"
        return text + (f", avoid {','.join(self.avoid)}" if self.avoid else "")

    def to_json(self) -> dict:
        """Plain data."""
        return {"steps": [list(s) for s in self.steps], "avoid": list(self.avoid), "satisfies": self.satisfies}


class SubModule(Protocol):
    """M_sub: the subgoal sequence an agent commits to for a task."""

    name: str

    def decompose(self, goal: Formula, situation: Situation) -> Subgoals:
        """ψ̂ for φ̂ = ``goal``."""
        ...


def with_avoidances(order: tuple[str, ...], goal: Formula, situation: Situation) -> Subgoals | None:
    """The visit sequence ``order`` with the fewest of ``goal``'s other objects avoided that makes it satisfy
    ``goal`` (then the first in order), or None if none does."""
    target = situation.automaton(goal)
    others = [a for a in atoms(goal) if a not in order]
    for size in range(len(others) + 1):
        for avoid in itertools.combinations(others, size):
            psi = Subgoals(tuple((o,) for o in order), avoid)
            if implies(psi.automaton(situation), target):
                return psi
    return None


def visit_sequences(goal: Formula, situation: Situation) -> list[Subgoals]:
    """Every visit sequence of ``goal``'s objects, each object at most once, that satisfies ``goal``, fewest
    visits first, then in the order of the objects' first mention (module docstring)."""
    names = atoms(goal)
    out = []
    for length in range(1, len(names) + 1):
        for order in itertools.permutations(names, length):
            psi = with_avoidances(order, goal, situation)
            if psi is not None:
                out.append(psi)
    return out


@dataclass(frozen=True)
class PlanOrder:
    """The order of visits of φ̂'s BFS plan from the nominal start: the objects where φ̂'s automaton moves on.

    Where that order, with the fewest avoidances, does not satisfy φ̂ (a task that is not a set of visits),
    ψ̂ is the order alone, marked as not satisfying; where φ̂ cannot be met from the start, ψ̂ has no steps.
    """

    name: str = "BFS plan's order"

    def decompose(self, goal: Formula, situation: Situation) -> Subgoals:
        """The BFS plan's order of visits, its avoidances added (reads the layout and the start)."""
        try:
            automaton = situation.automaton(goal)
            path = plan(automaton, situation.task.start).cells
        except UnsatisfiableTaskError:
            return Subgoals((), (), False)
        g = situation.grid_size
        at = {cell_index(cell, g): label for label, cell in situation.task.objects}
        cells = [cell_index(c, g) for c in path]
        q, order = automaton.start(cells[0]), []
        for prev, c in itertools.pairwise(cells):
            if c == prev:
                continue
            nxt = int(automaton.delta[q, c])
            if nxt != q and c in at and at[c] not in order:
                order.append(at[c])
            q = nxt
        found = with_avoidances(tuple(order), goal, situation)
        return found if found is not None else Subgoals(tuple((o,) for o in order), (), False)


@dataclass(frozen=True)
class IdealSub:
    """M*_sub: the visit sequence of highest optimal value in the true model among those that satisfy φ̂."""

    name: str = "ideal: best visit sequence"

    def decompose(self, goal: Formula, situation: Situation) -> Subgoals:
        """M*_sub(φ̂) (reads the truth: the values are the true model's)."""
        candidates = visit_sequences(goal, situation)
        if not candidates:
            return PlanOrder().decompose(goal, situation)
        values = [subgoal_value(psi, situation) for psi in candidates]
        best = max(values)
        return candidates[next(i for i, v in enumerate(values) if v >= best - TIE)]


def subgoal_value(psi: Subgoals, situation: Situation) -> float:
    """V* of ψ in the true model within the horizon: the best any policy does that commits to ψ."""
    return optimal_policy(situation.truth, psi.automaton(situation), situation.horizon).value


@dataclass(frozen=True)
class TreeDecomposition:
    """Theorem 2's decomposition module: the ideal tree of steps, each node mislabelled at rate ``rate``.

    The ideal decomposition of a tree task is its own steps (every leaf an object, every inner
    node a step of objects in any order). Each leaf is mislabelled with probability ``rate``:
    its object is replaced by another of the arena's, uniformly. With ``inner``, each step of a
    task of two steps or more is mislabelled too, with the same probability: it takes the label
    of the step after it (the last step, of the one before), so one step is pursued twice and
    another not at all. The draws are the situation's uniforms (one per node, one per
    replacement), so the same uniforms give nested mislabellings at growing rates.

    Attributes:
        rate: ε̄, each node's probability of being mislabelled (0: the ideal decomposition).
        inner: Whether inner nodes (steps) are mislabelled too, or the leaves only.
    """

    rate: float
    inner: bool = False
    name: str = "tree, mislabelled"

    def __post_init__(self) -> None:
        if not (0.0 <= self.rate <= 1.0):
            raise ConfigError(f"a mislabelling rate is a probability in [0, 1], got {self.rate!r}")

    def decompose(self, goal: Formula, situation: Situation) -> Subgoals:
        """The tree's steps, mislabelled (reads the tree situation's ideal steps and uniforms; ``goal`` is not read)."""
        return self.mislabelled(situation)[0]

    def mislabelled(self, situation: TreeSituation) -> tuple[Subgoals, int]:
        """ψ̂ and how many nodes were mislabelled."""
        steps = [list(s) for s in situation.tree]
        u = situation.mislabel_u
        labels = situation.task.labels
        wrong, leaf = 0, 0
        for s in steps:
            for i, obj in enumerate(s):
                if u[leaf, 0] < self.rate:
                    others = [o for o in labels if o != obj]
                    s[i] = others[min(int(u[leaf, 1] * len(others)), len(others) - 1)]
                    wrong += 1
                leaf += 1
        if self.inner and len(steps) > 1:
            relabelled = list(steps)
            for k in range(len(steps)):
                if situation.step_u[k] < self.rate:
                    relabelled[k] = steps[k + 1 if k + 1 < len(steps) else k - 1]  # a neighbour's label
                    wrong += 1
            steps = relabelled
        return Subgoals(tuple(tuple(s) for s in steps)), wrong


@dataclass(frozen=True, eq=False)
class TreeSituation(Situation):
    """A tree task's situation: its ideal steps, and the uniforms that decide each node's mislabelling.

    Attributes:
        tree: The ideal steps (the ideal decomposition's tree).
        mislabel_u: float (leaves, 2): per leaf, "is it mislabelled" and "by which object".
        step_u: float (steps,): per step, "is it mislabelled".
    """

    tree: Steps = ()
    mislabel_u: np.ndarray = None
    step_u: np.ndarray = None

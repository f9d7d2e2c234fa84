"""The planner, M_plan: (ψ̂, M̂) -> π (the paper's Eq. 7), and its ideal M*_plan, the optimal policy for ψ̂ on M̂.

Every policy is one the rollout engine executes (:mod:`crux_mj.rollouts.request`):

* :class:`BfsOpenLoop`: the paper's planner, the shortest plan of ψ̂ from the nominal start
  (:func:`~crux_mj.logic.planner.plan`), executed open loop; it ignores M̂, being optimal for
  a world without noise;
* :class:`ClosedLoopPlanner`: ψ̂'s automaton closed loop, the shortest way on from wherever
  the agent is (:class:`~crux_mj.rollouts.request.ClosedLoop`); it ignores M̂ too;
* :class:`SearchedOpenLoop`: the open-loop plan of highest exact success on M̂ that a beam
  search finds (:func:`~crux_mj.rollouts.plan_search.search_plans`), seeded with the BFS plan;
* :class:`OptimalPlan` (ideal): the time-indexed policy of highest success for ψ̂ on M̂
  within the horizon (:func:`~crux_mj.rollouts.abstract_model.optimal_policy`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from ..config import check_int
from ..errors import UnsatisfiableTaskError
from ..logic.planner import plan
from ..rollouts.abstract_model import AbstractModel, optimal_policy
from ..rollouts.plan_search import search_plans
from ..rollouts.request import ClosedLoop, OpenLoop, Policy
from .situation import Situation
from .sub import Subgoals


class PlanModule(Protocol):
    """M_plan: the policy an agent executes for its subgoals in its model."""

    name: str

    def policy(self, subgoals: Subgoals, model: AbstractModel, situation: Situation) -> Policy:
        """π for ψ̂ = ``subgoals`` on M̂ = ``model``, within the situation's horizon."""
        ...


def bfs_actions(subgoals: Subgoals, situation: Situation) -> tuple[int, ...]:
    """The shortest plan of ψ̂ from the nominal start, cut to the horizon (no actions if ψ̂ cannot be met)."""
    try:
        return plan(subgoals.automaton(situation), situation.task.start).truncated(situation.horizon).actions
    except UnsatisfiableTaskError:
        return ()


@dataclass(frozen=True)
class BfsOpenLoop:
    """The paper's planner: the BFS plan of ψ̂, open loop."""

    name: str = "BFS, open loop"

    def policy(self, subgoals: Subgoals, model: AbstractModel, situation: Situation) -> Policy:
        """The BFS plan of ψ̂ as an open-loop policy (M̂ is not read)."""
        return OpenLoop(bfs_actions(subgoals, situation))


@dataclass(frozen=True)
class ClosedLoopPlanner:
    """ψ̂'s automaton closed loop: before each action, the first move of a shortest way on from the agent's cell."""

    name: str = "automaton, closed loop"

    def policy(self, subgoals: Subgoals, model: AbstractModel, situation: Situation) -> Policy:
        """ψ̂'s automaton closed loop (M̂ is not read)."""
        return ClosedLoop(subgoals.automaton(situation))


@dataclass(frozen=True)
class SearchedOpenLoop:
    """The best open-loop plan for ψ̂ on M̂ that a beam of ``width`` finds, seeded with the BFS plan.

    Raises:
        ConfigError: If ``width`` is below 1.
    """

    width: int = 16
    name: str = "searched, open loop"

    def __post_init__(self) -> None:
        check_int("width", self.width, 1)

    def policy(self, subgoals: Subgoals, model: AbstractModel, situation: Situation) -> Policy:
        """The best plan the beam finds in M̂."""
        automaton = subgoals.automaton(situation)
        seeds = (bfs_actions(subgoals, situation),)
        found = search_plans(model, automaton, situation.horizon, self.width, best=1, seeds=seeds)
        return OpenLoop(found[0].actions)


@dataclass(frozen=True)
class OptimalPlan:
    """M*_plan: the optimal policy for ψ̂ on M̂ (dynamic programming over the horizon)."""

    name: str = "ideal: optimal policy"

    def policy(self, subgoals: Subgoals, model: AbstractModel, situation: Situation) -> Policy:
        """The optimal time-indexed policy for ψ̂ in M̂."""
        return optimal_policy(model, subgoals.automaton(situation), situation.horizon).table

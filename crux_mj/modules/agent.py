"""An agent is a choice of four parts, and a hybrid A^S is the same agent with the parts in S ideal (Section 3.1).

``Agent(goal, sub, world, plan)`` runs the paper's pipeline (Eqs. 8-11) on a situation
(:meth:`Agent.act`): φ̂ = goal(ℓ), ψ̂ = sub(φ̂), M̂ = world(D), π = plan(ψ̂, M̂). ``agent.hybrid(S)``
swaps in the ideal part of each module named in S (:data:`IDEAL`), so the sixteen hybrids of
a diagnosis are sixteen constructor calls (:func:`subsets`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, replace

from ..errors import ConfigError
from ..logic.formulas import Formula
from ..rollouts.abstract_model import AbstractModel
from ..rollouts.request import Policy
from .goal import GoalModule, IdealGoal
from .plan import OptimalPlan, PlanModule
from .situation import Situation
from .sub import IdealSub, Subgoals, SubModule
from .world import TrueWorld, WorldModule

#: The four modules, in the paper's order.
MODULES = ("goal", "sub", "world", "plan")


@dataclass(frozen=True)
class Pipeline:
    """What an agent made of a situation, stage by stage.

    Attributes:
        goal: φ̂, the task it took the instruction to mean.
        subgoals: ψ̂, the subgoal sequence it committed to.
        model: M̂, the world model it planned in.
        policy: π, what it executes.
    """

    goal: Formula
    subgoals: Subgoals
    model: AbstractModel
    policy: Policy


@dataclass(frozen=True)
class Agent:
    """The paper's modular agent: one part per module."""

    goal: GoalModule
    sub: SubModule
    world: WorldModule
    plan: PlanModule

    def act(self, situation: Situation) -> Pipeline:
        """Run the pipeline on ``situation``; each stage is computed once per situation for equal parts and inputs."""
        phi = situation.memo(("goal", self.goal), lambda: self.goal.interpret(situation))
        psi = situation.memo(("sub", self.sub, phi), lambda: self.sub.decompose(phi, situation))
        model = situation.memo(("world", self.world), lambda: self.world.model(situation))
        policy = situation.memo(("plan", self.plan, psi, model), lambda: self.plan.policy(psi, model, situation))
        return Pipeline(phi, psi, model, policy)

    def hybrid(self, ideal: Iterable[str]) -> Agent:
        """A^S: this agent with the ideal part of each module in ``ideal``.

        Raises:
            ConfigError: If a name is not one of :data:`MODULES`.
        """
        names = tuple(ideal)
        unknown = [m for m in names if m not in MODULES]
        if unknown:
            raise ConfigError(f"unknown module {unknown[0]!r}; the modules are {', '.join(MODULES)}")
        return replace(self, **{m: getattr(IDEAL, m) for m in names})

    def describe(self) -> dict[str, str]:
        """Each module's part by name."""
        return {m: getattr(self, m).name for m in MODULES}


#: The ideal agent A^{goal, sub, world, plan}: φ*, the best visit sequence, the true model, the optimal policy.
IDEAL = Agent(IdealGoal(), IdealSub(), TrueWorld(), OptimalPlan())


def subsets() -> list[tuple[str, ...]]:
    """Every S ⊆ MODULES, the empty set first, then by size, each in the paper's order of the modules."""
    return [s for k in range(len(MODULES) + 1) for s in itertools.combinations(MODULES, k)]


def subset_name(s: Iterable[str]) -> str:
    """``{}`` for the empty set, else the names joined by ``+`` (``goal+plan``)."""
    names = tuple(s)
    return "+".join(names) if names else "{}"


def comparable_pairs() -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """Every pair S ⊊ T of subsets (65 of them), in the order of :func:`subsets`."""
    all_s = subsets()
    return [(s, t) for s in all_s for t in all_s if set(s) < set(t)]

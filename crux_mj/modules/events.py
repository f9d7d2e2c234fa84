"""The error events of one episode (the paper's Eqs. 13-16), decided exactly in the abstract model.

For an agent's pipeline (φ̂, ψ̂, M̂, π) on a situation with true task φ*, true model M and
horizon H, with ψ* = M*_sub(φ*) and a tolerance τ (values are probabilities of success;
``value_X(π; ψ)`` is the probability in model X that ψ's automaton accepts when π ends):

* **E_goal**: φ̂ ≢ φ*, their automata on the layout accepting different traces
  (:func:`~crux_mj.logic.automata.equivalent`); a φ̂ that cannot be satisfied is an error too.
* **E_sub**: ψ̂ is not as good as ψ* for φ*: it does not imply φ* (a trace it accepts may fail
  φ*), or its optimal value V*_M(ψ̂) is below V*_M(ψ*) by more than τ. This is the paper's
  "equivalence with respect to the value of φ*".
* **E_world**: M̂ differs from M in a way that matters, either of
  - *for φ** (the paper's Eq. 15, as the issue states it): |V*_M̂(φ*) - V*_M(φ*)| > τ, or the
    policy M̂ would choose for φ* (its optimal one), run on M, falls more than τ short of V*_M(φ*);
  - *for the agent*: M̂ mispredicts what the agent does, |value_M̂(π; ψ̂) - value_M(π; ψ̂)| > τ,
    or the best it could do, |V*_M̂(ψ̂) - V*_M(ψ̂)| > τ.
  The second part is needed because the optimal policy on M̂ is rarely unique: on the
  noise-free model the paper's open-loop plan and the closed-loop policy are both optimal,
  so the first part alone holds for neither while the open-loop plan fails nearly always.
* **E_plan**: π is suboptimal for ψ̂ on M̂: value_M̂(π; ψ̂) < V*_M̂(ψ̂) - τ.

Where none holds, value_M(π; φ*) >= value_M(π; ψ̂) >= value_M̂(π; ψ̂) - τ >= V*_M̂(ψ̂) - 2τ
>= V*_M(ψ̂) - 3τ >= V*_M(ψ*) - 4τ (ψ̂ implies φ*, and every policy here stops when ψ̂'s
automaton accepts or its plan ends), so an episode without module errors fails with
probability at most 1 - V*_M(ψ*) (the ideal agent's failure for ψ*; its failure for φ* is at
most that) plus 4τ. Averaged over tasks this is Theorem 1 as it can hold:
ε_task <= Σ ε + (1 - V*_M(ψ*)) + 4τ (:func:`theorem1_bound`). The paper's form, ε_task <= Σ ε,
drops the ideal agent's failure, which is not 0 where noise makes every policy fail sometimes
(its proof bounds the second term of Eq. 24 by ε_task where it needs ε_task of the ideal agent).

None of the events depends on the noise of the episode: each is a property of the task and
the agent (and of the data D its world model learned from), so its probability is the share
of tasks where it holds. E_fail, the episode's failure, is what MuJoCo says.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UnsatisfiableTaskError
from ..logic.automata import TaskAutomaton, equivalent, implies
from ..logic.formulas import Formula
from ..rollouts.abstract_model import exact_success, optimal_policy
from .agent import Pipeline
from .situation import Situation
from .sub import IdealSub, Subgoals

#: The default tolerance τ on values (probabilities of success).
TOLERANCE = 0.01


@dataclass(frozen=True)
class Yardsticks:
    """What every agent on a situation is measured against.

    Attributes:
        truth: φ*'s automaton.
        best_for_goal: V*_M(φ*), the best any policy does for φ* within the horizon.
        ideal_subgoals: ψ* = M*_sub(φ*).
        best_for_subgoals: V*_M(ψ*): the ideal agent's success.
    """

    truth: TaskAutomaton
    best_for_goal: float
    ideal_subgoals: Subgoals
    best_for_subgoals: float


def yardsticks(situation: Situation) -> Yardsticks:
    """The situation's :class:`Yardsticks` (computed once per situation)."""

    def make() -> Yardsticks:
        truth = situation.truth_goal()
        psi = IdealSub().decompose(situation.task.true_goal, situation)
        best_psi = optimal_policy(situation.truth, psi.automaton(situation), situation.horizon).value
        return Yardsticks(truth, optimal_policy(situation.truth, truth, situation.horizon).value, psi, best_psi)

    return situation.memo("yardsticks", make)


@dataclass(frozen=True)
class ErrorEvents:
    """One agent's error events on one situation, with the exact values behind them (module docstring).

    Attributes:
        goal, sub, world, plan: Whether E_goal, E_sub, E_world, E_plan hold.
        world_for_goal: Whether E_world's part for φ* holds.
        world_for_agent: Whether E_world's part for the agent holds.
        sub_implies: Whether ψ̂ implies φ*.
        sub_value: V*_M(ψ̂).
        world_value: V*_M̂(φ*).
        world_choice: The success on M, for φ*, of the optimal policy for φ* on M̂.
        predicted: value_M̂(π; ψ̂), π's success for ψ̂ as M̂ predicts it.
        realised: value_M(π; ψ̂), the same on M.
        plan_best: V*_M̂(ψ̂).
        success: π's exact success for φ* on M: 1 - the episode's exact failure probability.
    """

    goal: bool
    sub: bool
    world: bool
    plan: bool
    world_for_goal: bool
    world_for_agent: bool
    sub_implies: bool
    sub_value: float
    world_value: float
    world_choice: float
    predicted: float
    realised: float
    plan_best: float
    success: float

    @property
    def flags(self) -> tuple[bool, bool, bool, bool]:
        """(E_goal, E_sub, E_world, E_plan)."""
        return (self.goal, self.sub, self.world, self.plan)


def error_events(pipeline: Pipeline, situation: Situation, tolerance: float = TOLERANCE) -> ErrorEvents:
    """The error events of ``pipeline`` on ``situation`` (module docstring)."""
    y = yardsticks(situation)
    h, truth_model, model = situation.horizon, situation.truth, pipeline.model
    goal_wrong = situation.memo(("E_goal", pipeline.goal), lambda: not _same_task(pipeline.goal, y.truth, situation))
    psi = pipeline.subgoals
    psi_automaton = psi.automaton(situation)
    sub_implies = situation.memo(("implies", psi), lambda: implies(psi_automaton, y.truth))
    sub_value = optimal_policy(truth_model, psi_automaton, h).value

    def world_values() -> tuple[float, float]:
        on_model = optimal_policy(model, y.truth, h)
        return on_model.value, exact_success(truth_model, on_model.table, y.truth, h)

    world_value, world_choice = situation.memo(("world values", model), world_values)
    plan_best = optimal_policy(model, psi_automaton, h).value
    predicted = exact_success(model, pipeline.policy, psi_automaton, h)
    realised = exact_success(truth_model, pipeline.policy, psi_automaton, h)
    for_goal = abs(world_value - y.best_for_goal) > tolerance or world_choice < y.best_for_goal - tolerance
    for_agent = abs(predicted - realised) > tolerance or abs(plan_best - sub_value) > tolerance
    return ErrorEvents(
        goal=goal_wrong,
        sub=not sub_implies or sub_value < y.best_for_subgoals - tolerance,
        world=for_goal or for_agent,
        plan=predicted < plan_best - tolerance,
        world_for_goal=for_goal,
        world_for_agent=for_agent,
        sub_implies=sub_implies,
        sub_value=sub_value,
        world_value=world_value,
        world_choice=world_choice,
        predicted=predicted,
        realised=realised,
        plan_best=plan_best,
        success=exact_success(truth_model, pipeline.policy, y.truth, h),
    )


def theorem1_bound(module_errors: float, ideal_failure: float, tolerance: float = TOLERANCE) -> float:
    """Theorem 1 as it holds for these events (module docstring): Σ ε + ``ideal_failure`` + 4τ, with
    ``ideal_failure`` = 1 - V*_M(ψ*) averaged over tasks."""
    return module_errors + ideal_failure + 4.0 * tolerance


def _same_task(goal: Formula, truth: TaskAutomaton, situation: Situation) -> bool:
    try:
        return equivalent(situation.automaton(goal), truth)
    except UnsatisfiableTaskError:
        return False

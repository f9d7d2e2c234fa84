"""The four modules as parts: hybrids, the ideal parts' optimality, what non-ideal parts may read, the error events,
Theorem 1 as it holds, and the ideal agent in MuJoCo against its exact value."""

from dataclasses import replace

import numpy as np
import pytest

from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import ConfigError
from crux_mj.language.tasks import sample_spoken_task
from crux_mj.logic.automata import implies
from crux_mj.logic.formulas import ordered_visit, parse_formula
from crux_mj.modules import (
    IDEAL,
    MODULES,
    TOLERANCE,
    Agent,
    AssumedWorld,
    BaselineParse,
    BfsOpenLoop,
    ClosedLoopPlanner,
    HeaviestReading,
    LearnedWorld,
    NoiseFreeWorld,
    OptimalPlan,
    PlanOrder,
    SearchedOpenLoop,
    Situation,
    TrueWorld,
    comparable_pairs,
    error_events,
    subsets,
    visit_sequences,
    yardsticks,
)
from crux_mj.modules.sub import IdealSub, subgoal_value
from crux_mj.rollouts.abstract_model import AbstractModel, exact_success, optimal_policy
from crux_mj.rollouts.request import RolloutRequest
from crux_mj.world.noise import draw_noise_batch
from crux_mj.world.physics import Physics

ARENA, TASKS = ArenaConfig(), TaskConfig()
HORIZON = TASKS.horizon(ARENA)
PRIOR = AssumedWorld(0.05, 1)
FAMILIES = {
    "open": Agent(BaselineParse(), PlanOrder(), NoiseFreeWorld(), BfsOpenLoop()),
    "closed": Agent(HeaviestReading(), PlanOrder(), PRIOR, ClosedLoopPlanner()),
    "searched": Agent(HeaviestReading(), PlanOrder(), AssumedWorld(0.3, 2), SearchedOpenLoop(8)),
}


MODERATE = NoiseConfig(0.2, 3)


def situation(seed: int, noise=MODERATE) -> Situation:
    task, _ = sample_spoken_task(ARENA, TASKS, np.random.default_rng(seed))
    return Situation(task, HORIZON, AbstractModel.of(6, task.start, noise))


def test_a_hybrid_swaps_in_exactly_the_ideal_parts_it_names():
    agent = FAMILIES["open"]
    assert len(subsets()) == 16 and len(comparable_pairs()) == 65
    for s in subsets():
        h = agent.hybrid(s)
        for m in MODULES:
            assert getattr(h, m) == (getattr(IDEAL, m) if m in s else getattr(agent, m))
    assert agent.hybrid(MODULES) == IDEAL
    with pytest.raises(ConfigError, match="unknown module 'memory'"):
        agent.hybrid(("memory",))


@pytest.mark.parametrize("seed", range(6))
def test_non_ideal_parts_never_read_the_truth(seed):
    sit = situation(seed)
    other = replace(sit.task, true_goal=ordered_visit(sit.task.labels))
    blind = Situation(other, HORIZON, AbstractModel(6, sit.start_index, 0.37, 1))  # another φ* and another M
    for agent in FAMILIES.values():
        a, b = agent.act(sit), agent.act(blind)
        assert (a.goal, a.subgoals, a.model) == (b.goal, b.subgoals, b.model)
        assert type(a.policy) is type(b.policy)
        if hasattr(a.policy, "actions"):
            assert a.policy.actions == b.policy.actions


@pytest.mark.parametrize("seed", range(8))
def test_the_ideal_sub_is_the_best_visit_sequence_and_each_satisfies_the_task(seed):
    sit = situation(seed)
    goal = sit.task.true_goal
    candidates = visit_sequences(goal, sit)
    assert candidates
    truth = sit.truth_goal()
    for psi in candidates:
        assert implies(psi.automaton(sit), truth)
    best = IdealSub().decompose(goal, sit)
    assert subgoal_value(best, sit) >= max(subgoal_value(p, sit) for p in candidates) - 1e-12


def test_the_plan_order_of_an_ordered_visit_is_its_order():
    sit = situation(0)
    order = sit.task.labels[::-1]
    psi = PlanOrder().decompose(ordered_visit(order), sit)
    assert psi.order == order and psi.avoid == () and psi.satisfies


def test_the_plan_order_keeps_an_avoidance_the_task_needs():
    sit = situation(1)
    a, b, c = sit.task.labels
    psi = PlanOrder().decompose(parse_formula(f"F({a} & F {b}) & G !{c}"), sit)
    assert psi.order == (a, b) and psi.avoid == (c,) and psi.satisfies


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("noise", [NoiseConfig(0.2, 3), NoiseConfig(0.4, 2)])
def test_the_ideal_agent_has_no_module_error_and_the_ideal_value(seed, noise):
    sit = situation(seed, noise)
    pipeline = IDEAL.act(sit)
    events = error_events(pipeline, sit)
    assert events.flags == (False, False, False, False)
    # it meets ψ* with V*(ψ*), and φ* at least as often (φ* may hold where ψ* does not), never beyond V*(φ*)
    y = yardsticks(sit)
    assert y.best_for_subgoals - 1e-9 <= events.success <= y.best_for_goal + 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_theorem1_as_it_holds_an_agent_without_module_errors_is_within_4_tau_of_the_ideal(seed):
    # the property the report's bound rests on, for every hybrid of every family: no event => near-ideal success
    for noise in (NoiseConfig(0.2, 3), NoiseConfig(0.1, 2)):
        sit = situation(seed, noise)
        ideal = yardsticks(sit).best_for_subgoals
        for agent in FAMILIES.values():
            for s in subsets():
                e = error_events(agent.hybrid(s).act(sit), sit)
                if not any(e.flags):
                    assert e.success >= ideal - 4 * TOLERANCE - 1e-12, (s, e)


def test_the_events_fire_where_they_should():
    sit = situation(0)  # "B and C, then A", meant in order: the reader takes it for any order
    reader = FAMILIES["closed"]
    e = error_events(reader.act(sit), sit)
    assert e.goal  # the heaviest reading is "B and C in any order", not the order meant
    open_loop = error_events(FAMILIES["open"].act(sit), sit)
    assert not open_loop.plan  # the BFS plan is optimal in the noise-free model it assumes ...
    assert open_loop.world and open_loop.world_for_agent  # ... which badly mispredicts it
    true_world = error_events(FAMILIES["open"].hybrid(("world",)).act(sit), sit)
    assert true_world.plan and not true_world.world  # in the true model the open-loop plan is far from optimal


def test_a_learned_world_without_its_data_is_refused():
    sit = situation(0)
    with pytest.raises(ConfigError, match="needs that many transitions"):
        LearnedWorld(100, PRIOR).model(sit)


def test_the_ideal_agent_in_mujoco_meets_its_exact_value(engine):
    # MuJoCo against exact: summed over tasks, successes within 4 binomial standard deviations of the exact sum
    noise, draws = NoiseConfig(0.3, 3), 400
    ok, expected, variance = 0, 0.0, 0.0
    for seed in range(6):
        sit = situation(seed, noise)
        pipeline = IDEAL.act(sit)
        physics = Physics(ARENA, sit.task)
        batch = draw_noise_batch(np.random.SeedSequence([seed, 1]), draws, HORIZON)
        truth = sit.truth_goal()
        request = RolloutRequest(physics, physics.get_state(), (pipeline.policy,), (truth,), (noise,), batch, HORIZON)
        ok += int(engine.evaluate(request).successes()[0, 0, 0])
        v = exact_success(sit.truth, pipeline.policy, truth, HORIZON)
        assert v >= optimal_policy(sit.truth, pipeline.subgoals.automaton(sit), HORIZON).value - 1e-9
        expected += draws * v
        variance += draws * v * (1 - v)
    assert abs(ok - expected) <= 4 * np.sqrt(variance) + 1, (ok, expected, variance)


def test_modules_are_interchangeable_by_construction():
    # any choice of four parts is an agent: one constructor call, no new code path
    sit = situation(2)
    for goal in (BaselineParse(), HeaviestReading(), IDEAL.goal):
        for plan in (BfsOpenLoop(), ClosedLoopPlanner(), OptimalPlan()):
            agent = Agent(goal, PlanOrder(), TrueWorld(), plan)
            assert 0.0 <= error_events(agent.act(sit), sit).success <= 1.0

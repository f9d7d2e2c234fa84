"""Decomposition candidates: other plans for the same task, and what they buy."""

import numpy as np
import pytest

from crux_mj.agents.decision import crux_candidates, true_automaton
from crux_mj.config import AgentConfig, ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import ConfigError
from crux_mj.language.tasks import sample_task
from crux_mj.logic.decompose import decompositions
from crux_mj.logic.planner import TIE_BREAKS, plan, tie_broken
from crux_mj.rollouts.request import OpenLoop, RolloutRequest
from crux_mj.world.grid import cell_index
from crux_mj.world.noise import NoiseBatch, l1_offsets
from crux_mj.world.physics import Physics

ARENA, HORIZON = ArenaConfig(), 30


def every_start(radius: int, horizon: int) -> NoiseBatch:
    """One draw per start offset within ``radius`` (start_u at the middle of each offset's share), no slip."""
    n = len(l1_offsets(radius))
    start_u = (np.arange(n) + 0.5) / n
    return NoiseBatch(start_u, np.ones((n, horizon)), np.zeros((n, horizon)))


@pytest.mark.parametrize("seed", range(4))
def test_localising_plans_succeed_from_every_perturbed_start_without_slip(engine, seed):
    task = sample_task(ARENA, TaskConfig(), np.random.default_rng(seed))
    truth = true_automaton(task)
    local = [d for d in decompositions(truth, task.start, 3, HORIZON) if d.name.startswith("localise:")]
    assert local, "some corner is within reach on the 6x6 arena"
    physics = Physics(ARENA, task)
    draws = every_start(3, HORIZON)
    base = OpenLoop(plan(truth, task.start).actions)
    policies = (base, *(OpenLoop(d.plan.actions) for d in local))
    request = RolloutRequest(physics, physics.get_state(), policies, (truth,), (NoiseConfig(0.0, 3),), draws, HORIZON)
    ok = engine.evaluate(request).successes()[:, 0, 0]
    assert (ok[1:] == draws.size).all(), [d.name for d, k in zip(local, ok[1:]) if k < draws.size]
    assert ok[0] < draws.size  # the base plan does not: the start offset shifts its whole path


def test_decompositions_plan_the_same_task_and_fit_the_horizon():
    for seed in range(10):
        task = sample_task(ARENA, TaskConfig(), np.random.default_rng(seed))
        truth = true_automaton(task)
        base = plan(truth, task.start)
        found = decompositions(truth, task.start, 3, HORIZON)
        assert len({d.plan.actions for d in found} | {base.actions}) == len(found) + 1
        for d in found:
            assert d.plan.length <= HORIZON
            assert truth.accepts(cell_index(c, ARENA.grid_size) for c in d.plan.cells), d.name
            if d.name.startswith("tie:"):
                assert d.plan.length == base.length  # another shortest plan


def test_tie_breaks_choose_among_shortest_moves_only():
    task = sample_task(ARENA, TaskConfig(), np.random.default_rng(3))
    truth = true_automaton(task)
    for rule in TIE_BREAKS:
        auto = tie_broken(truth, rule)
        assert (auto.dist == truth.dist).all() and ((auto.first_move < 0) == (truth.first_move < 0)).all()
        assert plan(truth, task.start, rule).length == plan(truth, task.start).length
    assert tie_broken(truth, "vertical") is truth
    with pytest.raises(ConfigError, match="tie-break"):
        tie_broken(truth, "diagonal")


def test_crux_weighs_decompositions_only_when_asked_and_keeps_the_interpretations_first():
    task = sample_task(ARENA, TaskConfig(), np.random.default_rng(5))
    plain = crux_candidates(task, AgentConfig(), np.random.default_rng(0), HORIZON, radius=3)
    wide = AgentConfig(decompose=True, max_candidates=64)
    more = crux_candidates(task, wide, np.random.default_rng(0), HORIZON, radius=3, interpretations=8)
    assert [s.plan.actions for s in more[: len(plain)]] == [s.plan.actions for s in plain]
    extra = more[len(plain) :]
    assert extra and all(s.candidate.origin.startswith("base+") for s in extra)
    assert len({s.plan.actions for s in more}) == len(more)
    # K caps every kind of candidate: the first K of the same list
    for k in (1, 8, 12):
        capped = crux_candidates(task, AgentConfig(decompose=True, max_candidates=k), np.random.default_rng(0), HORIZON, radius=3)
        assert [s.plan.actions for s in capped] == [s.plan.actions for s in more[:k]]
    with pytest.raises(ConfigError, match="closed_loop and decompose"):
        AgentConfig(decompose=True, closed_loop=True)

"""Searched open-loop plans: the brute-force best on tiny cases, at least their seeds, at most V*."""

import itertools

import numpy as np
import pytest

from crux_mj.agents.decision import decide_baseline, true_automaton
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import ConfigError
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import compile_task
from crux_mj.logic.decompose import decompositions
from crux_mj.logic.formulas import Always, And, Eventually, Not, Prop, ordered_visit
from crux_mj.rollouts.abstract_model import AbstractModel, exact_success, optimal_policy
from crux_mj.rollouts.plan_search import search_plans
from crux_mj.rollouts.request import OpenLoop
from crux_mj.world.grid import Cell

LAYOUT = (("A", Cell(0, 2)), ("B", Cell(2, 0)), ("C", Cell(2, 2)))


@pytest.mark.parametrize("p,r,horizon", [(0.3, 1, 4), (0.2, 2, 5)])
def test_a_beam_holding_every_sequence_finds_the_best_plans_of_all(p, r, horizon):
    model = AbstractModel(3, 4, p, r)
    for formula in (ordered_visit(("A", "B")), And(Eventually(Prop("C")), Always(Not(Prop("B"))))):
        automaton = compile_task(formula, LAYOUT, 3)
        every = sorted(
            (
                exact_success(model, OpenLoop(plan), automaton, horizon)
                for n in range(horizon + 1)
                for plan in itertools.product(range(4), repeat=n)
            ),
            reverse=True,
        )
        found = search_plans(model, automaton, horizon, width=4**horizon, best=5)
        assert np.allclose([f.value for f in found], every[:5], rtol=0, atol=1e-12)
        for f in found:
            assert f.value == exact_success(model, OpenLoop(f.actions), automaton, horizon)
        assert len({f.actions for f in found}) == 5 and all(len(f.actions) <= horizon for f in found)
        # a narrow beam still returns plans, in order, never better than the best of all
        narrow = search_plans(model, automaton, horizon, width=2, best=3)
        assert [f.value for f in narrow] == sorted((f.value for f in narrow), reverse=True)
        assert narrow[0].value <= every[0] + 1e-12


def test_searched_plans_beat_their_seeds_and_stay_below_the_optimal_value():
    arena, horizon = ArenaConfig(), 30
    for seed in range(5):
        task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
        truth = true_automaton(task)
        for nz in (NoiseConfig(0.2, 3), NoiseConfig(0.4, 2)):
            model = AbstractModel.of(6, task.start, nz)
            base = decide_baseline(task, horizon).chosen.plan.actions
            seeds = [base] + [d.plan.actions for d in decompositions(truth, task.start, nz.start_radius, horizon)]
            seeded = max(exact_success(model, OpenLoop(s), truth, horizon) for s in seeds)
            found = search_plans(model, truth, horizon, width=16, seeds=seeds)
            assert found[0].value >= seeded
            assert found[0].value <= optimal_policy(model, truth, horizon).value
            assert found == search_plans(model, truth, horizon, width=16, seeds=seeds)  # deterministic
            unseeded = search_plans(model, truth, horizon, width=16)
            assert unseeded[0].value > 2 * exact_success(model, OpenLoop(base), truth, horizon)


def test_bad_searches_are_refused():
    model = AbstractModel(3, 4, 0.2, 1)
    automaton = compile_task(ordered_visit(("A",)), LAYOUT, 3)
    for bad in ({"width": 0}, {"best": 0}, {"slack": -1}):
        with pytest.raises(ConfigError):
            search_plans(model, automaton, 4, **bad)
    with pytest.raises(ConfigError, match="does not fit"):
        search_plans(model, automaton, 2, seeds=[(0, 0, 0)])
    with pytest.raises(ConfigError, match="grid"):
        search_plans(AbstractModel(4, 4, 0.2, 1), automaton, 4)

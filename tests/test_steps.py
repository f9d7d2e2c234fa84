"""Subgoal sequences as automata: the direct construction against the compiler, on random steps and avoidances."""

import numpy as np
import pytest

from crux_mj.logic.automata import compile_task, equivalent
from crux_mj.logic.formulas import Always, And, Eventually, Not, Prop, ordered_visit
from crux_mj.logic.steps import steps_automaton, steps_formula
from crux_mj.world.grid import Cell

LABELS = "ABCDE"


def _layout(rng, k):
    cells = rng.choice(36, size=k, replace=False)
    return tuple((LABELS[i], Cell(int(c) // 6, int(c) % 6)) for i, c in enumerate(cells))


@pytest.mark.parametrize("seed", range(4))
def test_the_direct_automaton_accepts_what_the_compiled_formula_does(seed):
    # repeated objects within and across steps included: a mislabelled decomposition makes them
    rng = np.random.default_rng(seed)
    for _ in range(40):
        k = int(rng.integers(2, 6))
        layout = _layout(rng, k)
        objects = list(LABELS[:k])
        steps = tuple(
            tuple(str(o) for o in rng.choice(objects, size=int(rng.integers(1, 3)))) for _ in range(rng.integers(1, 4))
        )
        avoid = tuple(o for o in objects if rng.random() < 0.3 and all(o not in s for s in steps))
        direct = steps_automaton(steps, avoid, layout, 6)
        assert equivalent(direct, compile_task(steps_formula(steps, avoid), layout, 6)), (steps, avoid)


def test_the_formula_of_single_steps_is_the_ordered_visit_and_avoidance_is_always_not():
    assert steps_formula((("A",), ("B",), ("C",))) == ordered_visit(("A", "B", "C"))
    assert steps_formula((("A",),), ("C",)) == And(Eventually(Prop("A")), Always(Not(Prop("C"))))


def test_an_any_order_step_accepts_both_orders_and_a_later_step_waits_for_it():
    layout = (("A", Cell(0, 0)), ("B", Cell(0, 2)), ("C", Cell(2, 2)))
    a = steps_automaton((("A", "B"), ("C",)), (), layout, 6)
    cell = {label: c.row * 6 + c.col for label, c in layout}
    empty = 7
    assert a.accepts([empty, cell["A"], cell["B"], cell["C"]])
    assert a.accepts([empty, cell["B"], cell["A"], cell["C"]])
    assert not a.accepts([empty, cell["C"], cell["A"], cell["B"]])  # C before the step of A and B is done
    assert a.accepts([empty, cell["C"], cell["A"], cell["B"], empty, cell["C"]])

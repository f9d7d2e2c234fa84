"""The failure labeller on hand-built traces of every label, and the order in which the labels are tried."""

import numpy as np
import pytest

from crux_mj.logic.automata import compile_task
from crux_mj.logic.formulas import parse_formula
from crux_mj.study.failures import LABELS, Traces, final_states, label_failures
from crux_mj.world.grid import Cell

# A at (0, 0), B at (0, 2), C at (2, 2); the task: A, then B, never C
LAYOUT = (("A", Cell(0, 0)), ("B", Cell(0, 2)), ("C", Cell(2, 2)))
A, B, C, START, EMPTY = 0, 2, 14, 21, 1
TRUTH = compile_task(parse_formula("F(A & F B) & G !C"), LAYOUT, 6)
NEEDED = [frozenset({"A", "B"})]


def _label(cells, slipped=True, finished=True, nominal=False, misread=False, failed=True):
    row = np.array([cells], dtype=np.int64)
    traces = Traces(row, np.array([slipped]), np.array([finished]), nominal)
    return label_failures(traces, np.array([failed]), TRUTH, NEEDED, LAYOUT, misread)[0]


@pytest.mark.parametrize(
    "label, trace",
    [
        ("misread", {"cells": [START, 15, 9, 3, 2], "misread": True}),
        ("start perturbation", {"cells": [20, 19, 13, 7, 1], "slipped": False, "nominal": True}),
        ("forbidden visit", {"cells": [START, 15, C, 8, 2]}),
        ("wrong order", {"cells": [START, 15, 9, 3, B, EMPTY, A, -1]}),
        ("out of time while on course", {"cells": [START, 20, 19, 18, 12, 6, A], "finished": False}),
        ("missed goal", {"cells": [START, 20, 19, 13, 7, -1, -1]}),
    ],
)
def test_every_label_on_a_trace_built_for_it(label, trace):
    assert LABELS[_label(**trace)] == label


def test_the_traces_are_failures_of_the_task_and_a_success_gets_no_label():
    assert not TRUTH.accepting[final_states(TRUTH, np.array([[START, 15, 9, 3, B, EMPTY, A]]))[0]]
    assert TRUTH.accepting[final_states(TRUTH, np.array([[START, 15, 9, 3, 2, 1, A, 1, B, -1]]))[0]]
    assert _label([START, 15, 9, 3, 2, 1, A, 1, B], failed=False) == -1


def test_causes_come_before_what_the_trace_shows():
    # a forbidden visit from a perturbed start without slips is the start's doing ...
    assert LABELS[_label([20, 14, 8], slipped=False, nominal=True)] == "start perturbation"
    # ... and a misread goal outranks everything
    assert LABELS[_label([20, 14, 8], slipped=False, nominal=True, misread=True)] == "misread"
    # with a slip, the same trace is a forbidden visit; a slip-free start that also fails from the nominal one is not the start
    assert LABELS[_label([20, 14, 8], slipped=True, nominal=True)] == "forbidden visit"
    assert LABELS[_label([20, 14, 8], slipped=False, nominal=False)] == "forbidden visit"
    # entering both in the wrong order and running out of time is wrong order: the objects were all reached
    assert LABELS[_label([START, 15, 9, 3, B, EMPTY, A], finished=False)] == "wrong order"


def test_stutter_is_read_once():
    # standing on B, then A, then staying on A: B was never entered after A
    assert not TRUTH.accepting[final_states(TRUTH, np.array([[B, B, EMPTY, A, A, A]]))[0]]

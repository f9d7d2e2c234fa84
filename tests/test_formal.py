import itertools

import numpy as np
import pytest

from crux_mj.errors import UnsupportedTaskError
from crux_mj.formal import (
    Always,
    And,
    Eventually,
    Next,
    Not,
    Prop,
    Until,
    compress_trace,
    holds,
    ordered_visit,
    visit_order,
)


def lab(*names):
    return frozenset(names)


def test_ordered_visit_semantics():
    phi = ordered_visit(("A", "B", "C"))
    assert str(phi) == "F(A & F(B & F C))"
    assert holds(phi, [lab(), lab("A"), lab(), lab("B"), lab("C")])
    assert not holds(phi, [lab("B"), lab("A"), lab("C")])  # B before A does not count
    assert holds(phi, [lab("B"), lab("A"), lab("B"), lab("C")])
    assert not holds(phi, [lab("A"), lab("B")])
    assert not holds(phi, [])


def test_other_operators():
    a, b = Prop("A"), Prop("B")
    t = [lab("A"), lab("A"), lab("B"), lab()]
    assert holds(Until(a, b), t)
    assert not holds(Until(a, b), [lab("A"), lab(), lab("B")])
    assert holds(Next(a), t) and not holds(Next(Next(a)), t)
    assert not holds(Next(a), [lab("A")])  # strong next at the last position
    assert holds(Always(Not(Prop("C"))), t)
    assert not holds(Always(a), t)
    assert holds(Eventually(And(b, Next(Not(b)))), t)


def test_visit_order_round_trip_and_rejects_other_fragments():
    for order in [("A",), ("B", "A"), ("C", "A", "B", "D")]:
        assert visit_order(ordered_visit(order)) == order
    with pytest.raises(UnsupportedTaskError):
        visit_order(Always(Prop("A")))
    with pytest.raises(UnsupportedTaskError):
        ordered_visit(())


def test_vectorised_judge_matches_generic_evaluator_on_random_traces():
    from crux_mj.policies import VisitProgress

    rng = np.random.default_rng(5)
    cells_of = {"A": 3, "B": 7, "C": 11}
    by_cell = {v: k for k, v in cells_of.items()}
    traces = rng.choice([0, 3, 7, 11, 5], size=(400, 12))
    ids = np.arange(len(traces))
    for order in itertools.permutations("ABC", 3):
        progress = VisitProgress.shared([cells_of[x] for x in order], len(traces), 4)
        # fed in two pieces, as the engine feeds one action's steps at a time
        progress.observe(ids, traces[:, :5])
        progress.observe(ids, traces[:, 5:])
        fast = progress.complete()
        for trace, got in zip(traces, fast):
            labels = [lab(by_cell[c]) if c in by_cell else lab() for c in trace]
            assert holds(ordered_visit(order), labels) == got
            assert holds(ordered_visit(order), compress_trace(labels)) == got
    assert 0 < fast.sum() < len(fast)  # the random traces exercise both outcomes

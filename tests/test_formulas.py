import pytest

from crux_mj.errors import UnsupportedTaskError
from crux_mj.logic.formulas import Always, And, Eventually, Not, Prop, Until, compress_trace, holds, ordered_visit, visit_order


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
    assert holds(Always(Not(Prop("C"))), t)
    assert not holds(Always(a), t)
    assert holds(Eventually(And(b, Eventually(Not(b)))), t)
    assert not holds(Eventually(And(b, Always(b))), t)


def test_repeated_labels_change_no_verdict():
    phi = And(Until(Not(Prop("B")), Prop("A")), Eventually(Prop("B")))
    t = [lab(), lab(), lab("A"), lab("A"), lab(), lab("B"), lab("B")]
    assert holds(phi, t) and holds(phi, compress_trace(t))
    assert compress_trace(t) == [lab(), lab("A"), lab(), lab("B")]


def test_visit_order_round_trip_and_rejects_other_fragments():
    for order in [("A",), ("B", "A"), ("C", "A", "B", "D")]:
        assert visit_order(ordered_visit(order)) == order
    with pytest.raises(UnsupportedTaskError):
        visit_order(Always(Prop("A")))
    with pytest.raises(UnsupportedTaskError):
        ordered_visit(())

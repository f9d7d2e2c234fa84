import functools

import pytest

from crux_mj.errors import UnsupportedTaskError
from crux_mj.logic.formulas import (
    Always,
    And,
    Eventually,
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


# ---- the text syntax and the semantics, against an independent implementation ---------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from crux_mj.errors import FormulaSyntaxError  # noqa: E402
from crux_mj.logic.formulas import FALSE, TRUE, Implies, Or, parse_formula  # noqa: E402

ATOMS = ("A", "B", "C")


def formulas(atoms=ATOMS):
    """Random formulas of the whole fragment over ``atoms``."""
    leaves = st.sampled_from([Prop(a) for a in atoms] + [TRUE, FALSE])
    return st.recursive(
        leaves,
        lambda sub: st.one_of(
            st.builds(Not, sub),
            st.builds(Eventually, sub),
            st.builds(Always, sub),
            st.builds(And, sub, sub),
            st.builds(Or, sub, sub),
            st.builds(Implies, sub, sub),
            st.builds(Until, sub, sub),
        ),
        max_leaves=8,
    )


traces = st.lists(
    st.sampled_from([frozenset(), frozenset("A"), frozenset("B"), frozenset("C"), frozenset("AB")]),
    min_size=1,
    max_size=7,
)


@settings(max_examples=300, deadline=None)
@given(formulas(("A", "B", "F", "G", "U")))
def test_printing_and_parsing_round_trip_even_with_objects_named_f_g_u(f):
    assert parse_formula(str(f)) == f


def _flloat_text(f):
    if isinstance(f, Prop):
        return f.name.lower()
    if f == TRUE:
        return "true"
    if f == FALSE:
        return "false"
    unary = {Not: "!", Eventually: "F", Always: "G"}
    if type(f) in unary:
        return f"{unary[type(f)]}({_flloat_text(f.sub)})"
    op = {And: "&", Or: "|", Implies: "->", Until: "U"}[type(f)]
    return f"({_flloat_text(f.left)} {op} {_flloat_text(f.right)})"


@functools.lru_cache(maxsize=1)
def _flloat():
    from flloat.parser.ltlf import LTLfParser

    return LTLfParser()


@settings(max_examples=400, deadline=None)
@given(formulas(), traces)
def test_the_evaluator_agrees_with_flloat(f, trace):
    ours = holds(f, trace)
    theirs = _flloat()(_flloat_text(f)).truth([{a.lower(): a in label for a in ATOMS} for label in trace])
    assert ours == bool(theirs), (str(f), trace)


@pytest.mark.parametrize(
    "text,position",
    [("F(A &", 5), ("A B", 2), ("(A", 2), ("A % B", 2), ("", 0), ("A &", 3), ("G !", 3), ("A -> ", 5)],
)
def test_a_formula_that_does_not_parse_gets_the_position_of_the_error(text, position):
    with pytest.raises(FormulaSyntaxError, match=f"at position {position}$"):
        parse_formula(text)


def test_the_usual_syntax_binds_as_documented():
    assert str(parse_formula("F(A & F(B & F C)) & G !D")) == "F(A & F(B & F C)) & G !D"
    assert parse_formula("!A & B | C -> D") == Implies(Or(And(Not(Prop("A")), Prop("B")), Prop("C")), Prop("D"))
    assert parse_formula("A U B U C") == Until(Prop("A"), Until(Prop("B"), Prop("C")))
    assert parse_formula("F A & B") == And(Eventually(Prop("A")), Prop("B"))
    assert parse_formula("G F & U") == And(Always(Prop("F")), Prop("U"))  # F and U as objects

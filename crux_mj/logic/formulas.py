"""Formal tasks: linear temporal logic on finite traces (LTLf) without Next; its text syntax and evaluator.

A trace is a sequence of labels; a label is the set of object names whose cell contains
the agent. Formulas are built from object atoms (``A`` .. ``Z``), ``true``, ``false``,
``!`` (not), ``&``, ``|``, ``->`` (implies), ``F`` (eventually), ``G`` (always) and ``U``
(until). The paper's tasks are ordered visits, ``F(A & F(B & F C))`` (:func:`ordered_visit`);
"avoid D" is ``G !D``, "A or B" is ``F(A | B)``, "A before B" is ``F(A & F B)``.

There is no Next operator: without it a formula cannot tell how often a label repeats (it
is stutter-invariant), so a trace may be read per physics step or per cell change alike,
which is what lets the rollout engine judge only cell changes.

Text syntax (:func:`parse_formula`, printed back by ``str``): binding from tightest, the
unary ``!``, ``F``, ``G``; then ``U`` (right-associative); ``&``; ``|``; ``->``
(right-associative); parentheses group. ``F`` and ``G`` are operators where an operand
follows them and atoms otherwise, and ``U`` is the operator between operands and an atom
elsewhere, so objects may carry those letters too. ``parse_formula(str(f)) == f`` for every
formula (tested). The evaluator :func:`holds` is the reference the compiled task automata
are tested against.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import FormulaSyntaxError, UnsupportedTaskError


class Formula:
    """Base class of LTLf formulas. Subclasses are frozen dataclasses; ``str`` gives the text syntax."""

    def __str__(self) -> str:
        return _text(self, top=True)


@dataclass(frozen=True)
class Const(Formula):
    """``true`` or ``false``."""

    value: bool


@dataclass(frozen=True)
class Prop(Formula):
    """An atomic proposition: "the agent is at object ``name``"."""

    name: str


@dataclass(frozen=True)
class Not(Formula):
    """Negation."""

    sub: Formula


@dataclass(frozen=True)
class Eventually(Formula):
    """``sub`` holds at some position from now on."""

    sub: Formula


@dataclass(frozen=True)
class Always(Formula):
    """``sub`` holds at every position from now on."""

    sub: Formula


@dataclass(frozen=True)
class And(Formula):
    """Conjunction."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Or(Formula):
    """Disjunction."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Implies(Formula):
    """Implication: ``!left | right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Until(Formula):
    """``left`` holds until ``right`` does, and ``right`` eventually holds."""

    left: Formula
    right: Formula


TRUE, FALSE = Const(True), Const(False)
_UNARY = {Not: "!", Eventually: "F", Always: "G"}
_BINARY = {Until: "U", And: "&", Or: "|", Implies: "->"}


def _text(f: Formula, top: bool = False) -> str:
    if isinstance(f, Const):
        return "true" if f.value else "false"
    if isinstance(f, Prop):
        return f.name
    if type(f) in _UNARY:
        sub = _text(f.sub)
        if isinstance(f, (Eventually, Always)) and isinstance(f.sub, Prop) and f.sub.name == "U":
            sub = "(U)"  # "F U" would read as the atom F before the operator U
        sep = "" if sub.startswith("(") or isinstance(f, Not) else " "
        return _UNARY[type(f)] + sep + sub
    inner = f"{_text(f.left)} {_BINARY[type(f)]} {_text(f.right)}"
    return inner if top else f"({inner})"


def ordered_visit(labels: Sequence[str]) -> Formula:
    """The ordered-visit task ``F(l1 & F(l2 & ... F lk))``.

    Raises:
        UnsupportedTaskError: If ``labels`` is empty.
    """
    if not labels:
        raise UnsupportedTaskError("an ordered-visit task needs at least one label")
    formula: Formula = Eventually(Prop(labels[-1]))
    for name in reversed(labels[:-1]):
        formula = Eventually(And(Prop(name), formula))
    return formula


def conjunction(formulas: Sequence[Formula]) -> Formula:
    """``f1 & f2 & ...`` (left-nested), or ``true`` for none."""
    out: Formula | None = None
    for f in formulas:
        out = f if out is None else And(out, f)
    return TRUE if out is None else out


def subformulas(formula: Formula) -> Iterator[Formula]:
    """Every subformula, the formula itself first (depth first, left to right)."""
    yield formula
    for child in _children(formula):
        yield from subformulas(child)


def _children(f: Formula) -> tuple[Formula, ...]:
    if isinstance(f, (Not, Eventually, Always)):
        return (f.sub,)
    if isinstance(f, (And, Or, Implies, Until)):
        return (f.left, f.right)
    return ()


def atoms(formula: Formula) -> tuple[str, ...]:
    """The object names the formula mentions, in order of first mention."""
    return tuple(dict.fromkeys(f.name for f in subformulas(formula) if isinstance(f, Prop)))


def describe(formula: Formula) -> str:
    """A short reading of a task: ``A -> B -> C`` for an ordered visit, its text syntax otherwise."""
    try:
        return " -> ".join(visit_order(formula))
    except UnsupportedTaskError:
        return str(formula)


def visit_order(formula: Formula) -> tuple[str, ...]:
    """The labels of an ordered-visit formula, in order.

    Raises:
        UnsupportedTaskError: If the formula is not an ordered visit.
    """
    order: list[str] = []
    node = formula
    while isinstance(node, Eventually):
        inner = node.sub
        if isinstance(inner, Prop):
            return tuple(order + [inner.name])
        if not (isinstance(inner, And) and isinstance(inner.left, Prop)):
            break
        order.append(inner.left.name)
        node = inner.right
    raise UnsupportedTaskError(f"not an ordered-visit task: {formula}")


# ---- the evaluator ----------------------------------------------------------------------
def _sat(formula: Formula, trace: Sequence[frozenset[str]]) -> np.ndarray:
    """Boolean array: entry i says whether the suffix of ``trace`` from i satisfies ``formula``."""
    n = len(trace)
    if isinstance(formula, Const):
        return np.full(n, formula.value)
    if isinstance(formula, Prop):
        return np.array([formula.name in label for label in trace], dtype=bool)
    if isinstance(formula, Not):
        return ~_sat(formula.sub, trace)
    if isinstance(formula, Eventually):
        return np.logical_or.accumulate(_sat(formula.sub, trace)[::-1])[::-1]
    if isinstance(formula, Always):
        return np.logical_and.accumulate(_sat(formula.sub, trace)[::-1])[::-1]
    left, right = _sat(formula.left, trace), _sat(formula.right, trace)
    if isinstance(formula, And):
        return left & right
    if isinstance(formula, Or):
        return left | right
    if isinstance(formula, Implies):
        return ~left | right
    if isinstance(formula, Until):
        out, later = np.zeros(n, dtype=bool), False
        for i in range(n - 1, -1, -1):
            later = bool(right[i] or (left[i] and later))
            out[i] = later
        return out
    raise UnsupportedTaskError(f"unknown formula node {type(formula).__name__}")


def holds(formula: Formula, trace: Sequence[frozenset[str]]) -> bool:
    """Whether the finite trace satisfies ``formula`` at its first position. An empty trace satisfies nothing."""
    return len(trace) > 0 and bool(_sat(formula, trace)[0])


def compress_trace(trace: Sequence[frozenset[str]]) -> list[frozenset[str]]:
    """Drop consecutive repeated labels; the fragment is stutter-invariant, so no verdict changes."""
    out: list[frozenset[str]] = []
    for label in trace:
        if not out or out[-1] != label:
            out.append(label)
    return out


# ---- the text syntax ---------------------------------------------------------------------
#: Longest accepted formula text, far above any task; longer input is refused, not parsed.
MAX_FORMULA_CHARS = 10_000
#: Deepest formula accepted (operators nested in operators, parentheses or not), far above any task;
#: the parser, the printer and the compiler all recurse over the tree, so deeper input is refused.
MAX_FORMULA_DEPTH = 100


def parse_formula(text: str) -> Formula:
    """Read a formula in the text syntax (module docstring).

    Raises:
        FormulaSyntaxError: Naming the position (from 0) of the first character that does not fit,
            or the depth of a formula nested deeper than :data:`MAX_FORMULA_DEPTH`.
    """
    formula = _Parser(text).parse()
    deepest = depth(formula)
    if deepest > MAX_FORMULA_DEPTH:
        raise FormulaSyntaxError(f"the formula nests {deepest} operators deep, more than {MAX_FORMULA_DEPTH}")
    return formula


def depth(formula: Formula) -> int:
    """How many operators deep ``formula`` nests (an atom is 1), counted without recursion."""
    deepest, stack = 0, [(formula, 1)]
    while stack:
        f, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((child, d + 1) for child in _children(f))
    return deepest


class _Parser:
    """Recursive descent over the grammar in the module docstring, one token of lookahead."""

    def __init__(self, text: str) -> None:
        if not isinstance(text, str):
            raise FormulaSyntaxError(f"a formula must be text, got {type(text).__name__}")
        if len(text) > MAX_FORMULA_CHARS:
            raise FormulaSyntaxError(f"the formula has {len(text)} characters, more than {MAX_FORMULA_CHARS}")
        self.text = text
        self.tokens = list(self._tokenize(text))
        self.i = 0
        self.depth = 0

    def _tokenize(self, text: str) -> Iterator[tuple[str, int]]:
        i = 0
        while i < len(text):
            c = text[i]
            if c.isspace():
                i += 1
            elif text.startswith("->", i):
                yield "->", i
                i += 2
            elif c in "!&|()":
                yield c, i
                i += 1
            elif "A" <= c <= "Z":
                yield c, i
                i += 1
            elif text.startswith("true", i) or text.startswith("false", i):
                word = "true" if text.startswith("true", i) else "false"
                yield word, i
                i += len(word)
            else:
                self._fail(i, f"unexpected character {c!r}")
        yield "", len(text)

    def _fail(self, pos: int, what: str):
        shown = self.text if len(self.text) <= 80 else self.text[:77] + "..."
        raise FormulaSyntaxError(f"cannot read formula {shown!r}: {what} at position {pos}")

    def _peek(self, ahead: int = 0) -> str:
        return self.tokens[min(self.i + ahead, len(self.tokens) - 1)][0]

    def _take(self) -> tuple[str, int]:
        tok = self.tokens[self.i]
        self.i = min(self.i + 1, len(self.tokens) - 1)
        return tok

    def _starts_operand(self, tok: str) -> bool:
        return tok in ("!", "(", "true", "false") or (len(tok) == 1 and "A" <= tok <= "Z" and tok != "U")

    def parse(self) -> Formula:
        f = self._implies()
        tok, pos = self.tokens[self.i]
        if tok:
            self._fail(pos, f"expected an operator or the end, found {tok!r}")
        return f

    def _implies(self) -> Formula:
        left = self._or()
        if self._peek() == "->":
            self._take()
            return Implies(left, self._implies())
        return left

    def _or(self) -> Formula:
        f = self._and()
        while self._peek() == "|":
            self._take()
            f = Or(f, self._and())
        return f

    def _and(self) -> Formula:
        f = self._until()
        while self._peek() == "&":
            self._take()
            f = And(f, self._until())
        return f

    def _until(self) -> Formula:
        left = self._unary()
        if self._peek() == "U":
            self._take()
            return Until(left, self._until())
        return left

    def _unary(self) -> Formula:
        self.depth += 1
        if self.depth > MAX_FORMULA_DEPTH:  # refuse rather than exhaust the stack (a level is several frames)
            self._fail(self.tokens[self.i][1], f"nesting deeper than {MAX_FORMULA_DEPTH}")
        try:
            tok, pos = self.tokens[self.i]
            if tok == "!":
                self._take()
                return Not(self._unary())
            if tok in ("F", "G") and self._starts_operand(self._peek(1)):
                self._take()
                return (Eventually if tok == "F" else Always)(self._unary())
            return self._primary()
        finally:
            self.depth -= 1

    def _primary(self) -> Formula:
        tok, pos = self._take()
        if tok == "(":
            f = self._implies()
            close, at = self._take()
            if close != ")":
                self._fail(at, f"expected ')', found {close!r}" if close else "expected ')', found the end")
            return f
        if tok in ("true", "false"):
            return Const(tok == "true")
        if len(tok) == 1 and "A" <= tok <= "Z":
            return Prop(tok)
        self._fail(pos, f"expected an operand, found {tok!r}" if tok else "expected an operand, found the end")

"""Formal tasks: linear temporal logic on finite traces (LTLf) without Next, and its evaluator.

A trace is a sequence of labels; a label is the set of object names whose cell contains
the agent. The CRUX tasks of the paper are ordered visits, ``F(a & F(b & F c))``, built by
:func:`ordered_visit`. There is no Next operator: without it a formula cannot tell how
often a label repeats (it is stutter-invariant), so a trace may be read per physics step
or per cell change alike, which is what lets the rollout engine judge only cell changes.
The evaluator is the reference the compiled task automata are tested against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import UnsupportedTaskError


class Formula:
    """Base class of LTLf formulas. Subclasses are frozen dataclasses."""

    def __str__(self) -> str:  # pragma: no cover - overridden
        raise NotImplementedError


@dataclass(frozen=True)
class Prop(Formula):
    """An atomic proposition: "the agent is at object ``name``"."""

    name: str

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Not(Formula):
    """Negation."""

    sub: Formula

    def __str__(self) -> str:
        return f"!{self.sub}"


@dataclass(frozen=True)
class And(Formula):
    """Conjunction."""

    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} & {self.right})"


@dataclass(frozen=True)
class Or(Formula):
    """Disjunction."""

    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} | {self.right})"


@dataclass(frozen=True)
class Eventually(Formula):
    """``sub`` holds at some position from now on."""

    sub: Formula

    def __str__(self) -> str:
        return f"F {self.sub}" if isinstance(self.sub, Prop) else f"F{self.sub}"


@dataclass(frozen=True)
class Always(Formula):
    """``sub`` holds at every position from now on."""

    sub: Formula

    def __str__(self) -> str:
        return f"G {self.sub}"


@dataclass(frozen=True)
class Until(Formula):
    """``left`` holds until ``right`` does, and ``right`` eventually holds."""

    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} U {self.right})"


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


def visit_order(formula: Formula) -> tuple[str, ...]:
    """Decompose an ordered-visit formula into its sequence of labels (the subgoals).

    Raises:
        UnsupportedTaskError: If the formula is not of the ordered-visit fragment.
    """
    order: list[str] = []
    node = formula
    while True:
        if not isinstance(node, Eventually):
            break
        inner = node.sub
        if isinstance(inner, Prop):
            order.append(inner.name)
            return tuple(order)
        if isinstance(inner, And) and isinstance(inner.left, Prop):
            order.append(inner.left.name)
            node = inner.right
            continue
        break
    raise UnsupportedTaskError(f"not an ordered-visit task: {formula}")


def _sat(formula: Formula, trace: Sequence[frozenset[str]]) -> np.ndarray:
    """Boolean array: entry i says whether the suffix of ``trace`` from i satisfies ``formula``."""
    n = len(trace)
    if isinstance(formula, Prop):
        return np.array([formula.name in label for label in trace], dtype=bool)
    if isinstance(formula, Not):
        return ~_sat(formula.sub, trace)
    if isinstance(formula, And):
        return _sat(formula.left, trace) & _sat(formula.right, trace)
    if isinstance(formula, Or):
        return _sat(formula.left, trace) | _sat(formula.right, trace)
    if isinstance(formula, Eventually):
        sub = _sat(formula.sub, trace)
        return np.logical_or.accumulate(sub[::-1])[::-1]
    if isinstance(formula, Always):
        sub = _sat(formula.sub, trace)
        return np.logical_and.accumulate(sub[::-1])[::-1]
    if isinstance(formula, Until):
        left, right = _sat(formula.left, trace), _sat(formula.right, trace)
        out = np.zeros(n, dtype=bool)
        later = False
        for i in range(n - 1, -1, -1):
            later = bool(right[i] or (left[i] and later))
            out[i] = later
        return out
    raise UnsupportedTaskError(f"unknown formula node {type(formula).__name__}")


def holds(formula: Formula, trace: Sequence[frozenset[str]]) -> bool:
    """Whether the finite trace satisfies ``formula`` at its first position.

    An empty trace satisfies nothing.
    """
    if len(trace) == 0:
        return False
    return bool(_sat(formula, trace)[0])


def compress_trace(trace: Sequence[frozenset[str]]) -> list[frozenset[str]]:
    """Drop consecutive repeated labels.

    The fragment is stutter-invariant, so this leaves the truth of every formula unchanged.
    """
    out: list[frozenset[str]] = []
    for label in trace:
        if not out or out[-1] != label:
            out.append(label)
    return out

"""Judging a reading against the task meant: agreement on short visit sequences, and polarity errors.

A reader is measured (``experiments/gltl_eval.py``, the corpus tests) by comparing the formula it
reads with the one an instruction was written for. Two formulas *agree* when they accept the same
visit sequences of up to :data:`MAX_VISITS` visits over the arena's objects, no object twice in a
row (a repeat is the same as staying, since the tasks have no Next). A sequence is judged as the
trace that starts on an empty cell and then stands on each object in turn.

An object is *forbidden* by a formula when no accepted sequence visits it; a reading makes a
*polarity error* when it accepts a sequence through an object the task meant forbids: a plan
built for it may drive into what the user said to avoid.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from ..errors import InstructionError
from ..logic.formulas import Formula, holds
from .reading import read_instruction

#: The longest visit sequence judged.
MAX_VISITS = 4


@lru_cache(maxsize=16)
def visit_sequences(labels: tuple[str, ...], max_visits: int = MAX_VISITS) -> tuple[tuple[str, ...], ...]:
    """Every sequence of at most ``max_visits`` visits over ``labels`` with no immediate repeat, the empty one first."""
    out: list[tuple[str, ...]] = [()]
    frontier: list[tuple[str, ...]] = [()]
    for _ in range(max_visits):
        frontier = [seq + (o,) for seq in frontier for o in labels if not seq or seq[-1] != o]
        out += frontier
    return tuple(out)


def accepted(formula: Formula, labels: Sequence[str], max_visits: int = MAX_VISITS) -> frozenset[tuple[str, ...]]:
    """The visit sequences (:func:`visit_sequences`) that ``formula`` accepts."""
    return _accepted(formula, tuple(labels), max_visits)


@lru_cache(maxsize=4096)
def _accepted(formula: Formula, labels: tuple[str, ...], max_visits: int) -> frozenset[tuple[str, ...]]:
    return frozenset(
        seq
        for seq in visit_sequences(labels, max_visits)
        if holds(formula, [frozenset()] + [frozenset((o,)) for o in seq])
    )


def agrees(reading: Formula, meant: Formula, labels: Sequence[str]) -> bool:
    """Whether ``reading`` and ``meant`` accept the same visit sequences over ``labels``."""
    return accepted(reading, labels) == accepted(meant, labels)


def forbidden(formula: Formula, labels: Sequence[str]) -> tuple[str, ...]:
    """The objects of ``labels`` that no sequence ``formula`` accepts visits."""
    seen = set(itertools.chain.from_iterable(accepted(formula, labels)))
    return tuple(o for o in labels if o not in seen)


def polarity_errors(reading: Formula, meant: Formula, labels: Sequence[str]) -> tuple[str, ...]:
    """The objects ``meant`` forbids that ``reading`` accepts a route through (empty: no polarity error)."""
    banned = forbidden(meant, labels)
    through = set(itertools.chain.from_iterable(accepted(reading, labels)))
    return tuple(o for o in banned if o in through)


@dataclass(frozen=True)
class Verdict:
    """How the reader did on one instruction.

    Attributes:
        right: The heaviest reading agrees with the task meant.
        among: Some reading agrees with it.
        polarity: The objects the heaviest reading wrongly allows a route through (:func:`polarity_errors`).
        refused: The reader's error message, when it refused ("" otherwise).
        top: The heaviest reading's formula as text ("" when refused).
    """

    right: bool
    among: bool
    polarity: tuple[str, ...]
    refused: str
    top: str


def judge(instruction: str, meant: Formula, labels: Sequence[str]) -> Verdict:
    """Read ``instruction`` over ``labels`` and judge its readings against ``meant``; a refusal is a miss."""
    try:
        readings = read_instruction(instruction, labels)
    except InstructionError as e:
        return Verdict(False, False, (), str(e), "")
    top = readings[0].goal
    return Verdict(
        agrees(top, meant, labels),
        any(agrees(r.goal, meant, labels) for r in readings),
        polarity_errors(top, meant, labels),
        "",
        str(top),
    )

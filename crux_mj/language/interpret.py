"""Goal interpretation: the baseline's single parse and CRUX's candidate set (paper, Section 4.2)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, InstructionError
from ..logic.formulas import Formula, ordered_visit
from .lexicon import split_words
from .objects import find_objects


@dataclass(frozen=True)
class Candidate:
    """One candidate interpretation of an instruction.

    Attributes:
        goal: The formal task this candidate commits to.
        origin: How it was generated: the paper's ``base``, ``reverse``, ``truncated`` or
            ``shuffled``; a ``reading`` of the instruction; or a ``hedge`` of several readings.
    """

    goal: Formula
    origin: str


def parse_instruction(instruction: str, known_labels: Iterable[str]) -> tuple[str, ...]:
    """The paper's baseline parser: extract object labels and order them by first occurrence.

    Objects are found by the reader's detector (:func:`crux_mj.language.objects.find_objects`),
    so the baseline and the reader agree on which words name objects: "go to b then c" names B
    and C, "I want you to visit A" does not name I, and the article in "Take a look at C" is no A.

    Args:
        instruction: Natural-language instruction, e.g. "Please visit A, then B, then C."
        known_labels: Labels of the objects in the arena.

    Returns:
        The labels in order of first occurrence.

    Raises:
        InstructionError: If the instruction is empty, names no object, or names a
            label that is not in the arena.
    """
    known = tuple(known_labels)
    if not instruction or not instruction.strip():
        raise InstructionError("the instruction is empty; name the objects to visit, e.g. 'Please visit A, then B.'")
    found = find_objects(split_words(instruction), known)
    order = tuple(dict.fromkeys(found[i] for i in sorted(found)))
    if not order:
        raise InstructionError(
            f"the instruction {instruction!r} names no known object; the arena has {', '.join(known)}"
        )
    return order


def generate_candidates(base: tuple[str, ...], max_candidates: int, rng: np.random.Generator) -> list[Candidate]:
    """CRUX's candidate set: base order, reverse, truncations, then shuffles; de-duplicated, capped at K.

    Truncations keep the longest prefixes first. Shuffles are drawn from ``rng``; when
    few permutations exist they are all enumerated (in a random order) instead of
    drawn with replacement, so a small K is filled without wasted draws.

    Args:
        base: The base parse.
        max_candidates: K.
        rng: Source of the shuffles.

    Returns:
        At most K distinct candidates, the base first.

    Raises:
        ConfigError: If ``max_candidates`` is below 1.
    """
    if max_candidates < 1:
        raise ConfigError(f"the candidate cap K must be at least 1, got {max_candidates}")
    out: list[Candidate] = []
    seen: set[tuple[str, ...]] = set()

    def add(order: tuple[str, ...], origin: str) -> None:
        if len(out) < max_candidates and order and order not in seen:
            seen.add(order)
            out.append(Candidate(ordered_visit(order), origin))

    add(base, "base")
    add(tuple(reversed(base)), "reverse")
    for length in range(len(base) - 1, 0, -1):
        add(base[:length], "truncated")
    n = len(base)
    if n <= 6:  # 720 permutations at most: enumerate, then visit in random order
        perms = list(itertools.permutations(base))
        for i in rng.permutation(len(perms)):
            add(tuple(perms[int(i)]), "shuffled")
    else:
        attempts = 10 * max_candidates
        for _ in range(min(attempts, math.factorial(n))):
            add(tuple(base[int(i)] for i in rng.permutation(n)), "shuffled")
    return out

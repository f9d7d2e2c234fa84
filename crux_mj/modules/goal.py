"""Goal interpretation, M_goal: instruction -> φ̂ (the paper's Eq. 4), and its ideal M*_goal, which returns φ*.

Each implementation reads the instruction and the arena's labels only, except the ideal one,
which reads the true task. The parsers themselves live in :mod:`crux_mj.language`; these
are the parts an agent is made of.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from ..language.interpret import parse_instruction
from ..language.reading import read_instruction
from ..logic.formulas import Formula, ordered_visit
from .situation import Situation


class GoalModule(Protocol):
    """M_goal: the formal task an agent takes the instruction to mean."""

    name: str

    def interpret(self, situation: Situation) -> Formula:
        """φ̂ for the situation's instruction.

        Raises:
            InstructionError: If the instruction cannot be read.
        """
        ...


@dataclass(frozen=True)
class BaselineParse:
    """The paper's baseline (Section 4.2): the labels in order of first mention, as an ordered visit."""

    name: str = "baseline parse"

    def interpret(self, situation: Situation) -> Formula:
        """The labels the instruction names, in order of first mention (reads the instruction and the labels)."""
        task = situation.task
        return ordered_visit(parse_instruction(task.instruction, task.labels))


@dataclass(frozen=True)
class HeaviestReading:
    """The reader's heaviest reading (:func:`~crux_mj.language.reading.read_instruction`): its most probable
    meaning under the speaker model."""

    name: str = "heaviest reading"

    def interpret(self, situation: Situation) -> Formula:
        """The heaviest reading (reads the instruction and the labels)."""
        task = situation.task
        return read_instruction(task.instruction, task.labels)[0].goal


@dataclass(frozen=True)
class IdealGoal:
    """M*_goal: the true task φ*, which no agent sees."""

    name: str = "ideal: phi*"

    def interpret(self, situation: Situation) -> Formula:
        """φ* (reads the true goal)."""
        return situation.task.true_goal

"""Why a failed episode failed: one label each, from its visit trace and its noise record.

In the spirit of the Embodied Agent Interface's error types, every failed episode gets the
first of these that fits (the causes first, then what the trace shows):

1. ``misread``: the agent's goal was wrong (E_goal): it did what it took the instruction to mean.
2. ``start perturbation``: no action slipped, and the same policy succeeds from the nominal
   start without slip: the start offset alone made it fail.
3. ``forbidden visit``: the trace made φ* impossible (its automaton reached a state from which no
   cell sequence is accepted): it entered an object φ* forbids, or both of an exclusive pair.
4. ``wrong order``: the trace entered every object of some visit sequence that satisfies φ*, but
   not in an order φ* accepts.
5. ``out of time while on course``: the policy was still under way when the horizon came
   (closed loop: its own task not yet met; open loop: its plan cut by the horizon).
6. ``missed goal``: the policy ended on its own terms (its plan done, or its own task met)
   without entering an object the task needs.

The traces are the ``grid`` world model's on the same uniforms as the MuJoCo episodes (the
agent at its target cell after each action): on every draw where the two verdicts agree, the
trace is what MuJoCo did cell by cell (experiments/README.md finds no draw where they
differ); where they do not agree the episode is labelled ``physics`` and counted.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..logic.automata import UNREACHABLE, TaskAutomaton
from ..world.grid import cell_index

#: The labels, in the order they are tried; ``physics`` marks a trace the grid replay does not explain.
LABELS = (
    "misread",
    "start perturbation",
    "forbidden visit",
    "wrong order",
    "out of time while on course",
    "missed goal",
)
PHYSICS = "physics"


@dataclass(frozen=True)
class Traces:
    """The episodes of one policy, one row per draw.

    Attributes:
        cells: int (draws, actions + 1): the start cell, then the cell after each action; -1 after the policy ended.
        slipped: bool (draws,): some executed action slipped.
        finished: bool (draws,): the policy ended on its own terms before the horizon cut it short.
        nominal_success: The policy succeeds from the nominal start without slip.
    """

    cells: np.ndarray
    slipped: np.ndarray
    finished: np.ndarray
    nominal_success: bool


def final_states(automaton: TaskAutomaton, cells: np.ndarray) -> np.ndarray:
    """``automaton``'s state after each row of ``cells`` (-1 entries ended the row), one cell change read at a time."""
    q = automaton.delta[automaton.initial, cells[:, 0]]
    for t in range(1, cells.shape[1]):
        c, prev = cells[:, t], cells[:, t - 1]
        read = (c >= 0) & (c != prev)
        q = np.where(read, automaton.delta[q, np.maximum(c, 0)], q)
    return q


def label_failures(
    traces: Traces,
    failed: np.ndarray,
    truth: TaskAutomaton,
    needed: Iterable[frozenset[str]],
    layout: tuple,
    misread: bool,
) -> np.ndarray:
    """The label index (into :data:`LABELS`) of each failed draw, -1 where it did not fail (module docstring).

    Args:
        failed: bool (draws,): the episodes that failed φ*.
        truth: φ*'s automaton.
        needed: The sets of objects of the visit sequences that satisfy φ*.
        layout: The task's objects and cells.
        misread: Whether the agent's goal was wrong.
    """
    g = truth.grid_size
    out = np.full(len(failed), -1, dtype=np.int64)
    if misread:
        out[failed] = LABELS.index("misread")
        return out
    cells = traces.cells
    dead = (truth.dist >= UNREACHABLE).all(axis=1) & ~truth.accepting  # states nothing can rescue
    forbidden = dead[final_states(truth, cells)]
    entered = {label: (cells == cell_index(cell, g)).any(axis=1) for label, cell in layout}
    covers = np.zeros(len(failed), dtype=bool)
    for objects in needed:
        covers |= np.logical_and.reduce([entered[o] for o in objects]) if objects else True
    rules = (
        ("start perturbation", ~traces.slipped & traces.nominal_success),
        ("forbidden visit", forbidden),
        ("wrong order", covers),
        ("out of time while on course", ~traces.finished),
        ("missed goal", np.ones(len(failed), dtype=bool)),
    )
    for label, holds in reversed(rules):  # the first rule that holds wins: write them last to first
        out[failed & holds] = LABELS.index(label)
    return out

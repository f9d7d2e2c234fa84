"""Planning: the shortest action sequence that satisfies a task automaton, from a start cell.

The plan follows the automaton's ``first_move`` table from (its state after the start
cell, the start cell) until it accepts: a breadth-first search over the product of the
cell graph and the automaton, with ties broken by the fixed order UP, DOWN, LEFT, RIGHT
(see :mod:`crux_mj.logic.automata`). For an ordered visit that is the chain of BFS legs
through the objects' cells in order, each leg a shortest path, so the plan is a
shortest satisfying action sequence. The same inputs always give the same plan.

Other shortest plans break the ties by another rule (:data:`TIE_BREAKS`), and a plan may
begin with fixed moves (``prefix``) before its shortest completion: the decompositions of
:mod:`crux_mj.logic.decompose` are built so.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError, UnsatisfiableTaskError
from ..world.grid import Cell, cell_index, index_cell, neighbour_table
from .automata import UNREACHABLE, TaskAutomaton

#: How a plan chooses among equally short moves: ``vertical`` (the automaton's ``first_move``,
#: UP, DOWN, LEFT, RIGHT), ``horizontal`` (LEFT, RIGHT, UP, DOWN), ``inner`` (the move whose
#: cell is farthest from the border, keeping away from the walls) and ``border`` (the nearest,
#: hugging them); the last two break their own ties vertically.
TIE_BREAKS = ("vertical", "horizontal", "inner", "border")
_HORIZONTAL = (2, 3, 0, 1)


@dataclass(frozen=True)
class Plan:
    """An open-loop plan.

    Attributes:
        actions: The action sequence (``Action`` values).
        cells: The nominal cell path, ``len(actions) + 1`` cells starting at the start.
    """

    actions: tuple[int, ...]
    cells: tuple[Cell, ...]

    @property
    def length(self) -> int:
        """Number of actions."""
        return len(self.actions)

    def truncated(self, horizon: int) -> Plan:
        """The plan cut to its first ``horizon`` actions."""
        if self.length <= horizon:
            return self
        return Plan(self.actions[:horizon], self.cells[: horizon + 1])


def plan(
    automaton: TaskAutomaton,
    start: Cell,
    tie_break: str = "vertical",
    prefix: Sequence[int] = (),
    prefix_counts: bool = True,
) -> Plan:
    """The shortest plan from ``start`` after which ``automaton`` accepts, ties broken by ``tie_break``.

    Args:
        prefix: Moves made first, as given (a move into a wall stays put); the plan is then
            the shortest completion from where they lead, in the automaton's state there,
            or, if not ``prefix_counts``, as if the task began there (for a prefix whose
            visits depend on where the agent really started).

    Raises:
        UnsatisfiableTaskError: If no sequence of moves from ``start`` (after ``prefix``) satisfies the task.
        ConfigError: If ``tie_break`` is not one of :data:`TIE_BREAKS`.
    """
    first_move = tie_broken(automaton, tie_break).first_move
    g = automaton.grid_size
    here = cell_index(start, g)
    q = automaton.start(here)
    nbr = neighbour_table(g)
    actions, cells = [], [start]

    def move(a: int) -> None:
        nonlocal here, q
        nxt = int(nbr[here, a])
        q = q if nxt == here else int(automaton.delta[q, nxt])
        here = nxt
        actions.append(a)
        cells.append(index_cell(here, g))

    for a in prefix:
        move(int(a))
    if not prefix_counts:
        q = automaton.start(here)
    while not automaton.accepting[q]:
        if first_move[q, here] < 0:
            raise UnsatisfiableTaskError(f"no path from {tuple(start)} satisfies {automaton.name} on this layout")
        move(int(first_move[q, here]))
    return Plan(tuple(actions), tuple(cells))


@functools.lru_cache(maxsize=1024)
def tie_broken(automaton: TaskAutomaton, tie_break: str = "vertical") -> TaskAutomaton:
    """The automaton whose ``first_move`` chooses among equally short moves by ``tie_break`` (itself for
    ``vertical``, the order its own search uses); closed-loop policies and plans both read it.

    Raises:
        ConfigError: If ``tie_break`` is not one of :data:`TIE_BREAKS`.
    """
    if tie_break not in TIE_BREAKS:
        raise ConfigError(f"unknown tie-break {tie_break!r}; choose one of: {', '.join(TIE_BREAKS)}")
    if tie_break == "vertical":
        return automaton
    g = automaton.grid_size
    nbr = neighbour_table(g)
    order = _HORIZONTAL if tie_break == "horizontal" else (0, 1, 2, 3)
    sign = -1 if tie_break == "inner" else 1
    rows, cols = np.divmod(np.arange(g * g), g)
    to_border = np.minimum(np.minimum(rows, cols), np.minimum(g - 1 - rows, g - 1 - cols))
    dist, delta = automaton.dist, automaton.delta
    first = np.full_like(automaton.first_move, -1)
    for q, c in zip(*np.nonzero((dist > 0) & (dist < UNREACHABLE))):
        good = [a for a in order if nbr[c, a] != c and dist[delta[q, nbr[c, a]], nbr[c, a]] == dist[q, c] - 1]
        first[q, c] = good[0] if tie_break == "horizontal" else min(good, key=lambda a: sign * to_border[nbr[c, a]])
    first.setflags(write=False)
    return replace(automaton, first_move=first)


def noise_free_cells(automaton: TaskAutomaton, state: int, cell: int, limit: int) -> list[int]:
    """The cells (row-major indices) a closed-loop policy of ``automaton`` enters without noise, from its state
    ``state`` in cell ``cell``: its first moves, until it accepts or has made ``limit`` of them."""
    nbr = neighbour_table(automaton.grid_size)
    cells = []
    while len(cells) < limit and not automaton.accepting[state] and automaton.first_move[state, cell] >= 0:
        cell = int(nbr[cell, automaton.first_move[state, cell]])
        state = int(automaton.delta[state, cell])
        cells.append(cell)
    return cells

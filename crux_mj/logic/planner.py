"""Planning: the shortest action sequence that satisfies a task automaton, from a start cell.

The plan follows the automaton's ``first_move`` table from (its state after the start
cell, the start cell) until it accepts: a breadth-first search over the product of the
cell graph and the automaton, with ties broken by the fixed order UP, DOWN, LEFT, RIGHT
(see :mod:`crux_mj.logic.automata`). For an ordered visit that is the chain of BFS legs
through the objects' cells in order, each leg a shortest path, so the plan is a
shortest satisfying action sequence. The same inputs always give the same plan.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UnsatisfiableTaskError
from ..world.grid import Cell, cell_index, index_cell, neighbour_table
from .automata import TaskAutomaton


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


def plan(automaton: TaskAutomaton, start: Cell) -> Plan:
    """The shortest plan from ``start`` after which ``automaton`` accepts.

    Raises:
        UnsatisfiableTaskError: If no sequence of moves from ``start`` satisfies the task.
    """
    g = automaton.grid_size
    here = cell_index(start, g)
    q = automaton.start(here)
    nbr = neighbour_table(g)
    actions, cells = [], [start]
    while not automaton.accepting[q]:
        move = int(automaton.first_move[q, here])
        if move < 0:
            raise UnsatisfiableTaskError(f"no path from {tuple(start)} satisfies {automaton.name} on this layout")
        here = int(nbr[here, move])
        q = int(automaton.delta[q, here])
        actions.append(move)
        cells.append(index_cell(here, g))
    return Plan(tuple(actions), tuple(cells))

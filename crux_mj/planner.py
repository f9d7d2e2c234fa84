"""Subgoal decomposition and BFS planning over the cell graph.

Tie-breaking: BFS expands neighbours in the fixed order UP, DOWN, LEFT, RIGHT and keeps
the first parent that discovers each cell. Among equally short paths that makes the
choice a fixed function of (start, goal, grid): the same inputs always give the same
plan, on every machine and in every process.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

from .errors import InstructionError
from .formal import Formula, visit_order
from .grid import Action, Cell, in_grid, step_cell


@dataclass(frozen=True)
class Subgoal:
    """Reach the cell of one object."""

    label: str
    cell: Cell


@dataclass(frozen=True)
class Plan:
    """An open-loop plan.

    Attributes:
        subgoals: The decomposition the plan serves, in order.
        actions: The action sequence (``Action`` values).
        cells: The nominal cell path, ``len(actions) + 1`` cells starting at the start.
    """

    subgoals: tuple[Subgoal, ...]
    actions: tuple[int, ...]
    cells: tuple[Cell, ...]

    @property
    def length(self) -> int:
        """Number of actions."""
        return len(self.actions)


def decompose(goal: Formula, object_cells: Mapping[str, Cell]) -> tuple[Subgoal, ...]:
    """Turn a formal task into subgoals: reach each object's cell in order.

    Raises:
        UnsupportedTaskError: If the formula is not an ordered visit.
        InstructionError: If it names an object not in the arena.
    """
    subgoals = []
    for label in visit_order(goal):
        if label not in object_cells:
            raise InstructionError(f"the task names object {label!r}, which is not in the arena")
        subgoals.append(Subgoal(label, object_cells[label]))
    return tuple(subgoals)


def bfs_actions(start: Cell, goal: Cell, grid_size: int) -> list[int]:
    """Shortest action sequence from ``start`` to ``goal`` on the open grid.

    Moves that would leave the grid (clamped no-ops) are never part of a shortest path.
    """
    if not in_grid(start, grid_size) or not in_grid(goal, grid_size):
        raise ValueError(f"cells {start} and {goal} must lie on a {grid_size}x{grid_size} grid")
    return list(_bfs(Cell(*start), Cell(*goal), grid_size))


@lru_cache(maxsize=65536)
def _bfs(start: Cell, goal: Cell, grid_size: int) -> tuple[int, ...]:
    # A pure function of its arguments, asked the same legs again and again (every
    # regime of an experiment plans the same candidates): computed once each.
    parent: dict[Cell, tuple[Cell, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            break
        for action in Action:
            nxt = step_cell(cell, action, grid_size)
            if nxt not in parent:
                parent[nxt] = (cell, int(action))
                queue.append(nxt)
    actions: list[int] = []
    cell = goal
    while (link := parent[cell]) is not None:
        cell, action = link
        actions.append(action)
    actions.reverse()
    return tuple(actions)


def plan_for(goal: Formula, start: Cell, object_cells: Mapping[str, Cell], grid_size: int) -> Plan:
    """Decompose ``goal`` and chain BFS legs through its subgoals.

    Each leg is a shortest path, so the chain is a shortest action sequence that
    visits the subgoal cells in order (the ordered-visit optimum is additive).
    """
    subgoals = decompose(goal, object_cells)
    actions: list[int] = []
    cells = [start]
    here = start
    for sub in subgoals:
        for action in bfs_actions(here, sub.cell, grid_size):
            here = step_cell(here, action, grid_size)
            actions.append(action)
            cells.append(here)
    return Plan(subgoals=subgoals, actions=tuple(actions), cells=tuple(cells))

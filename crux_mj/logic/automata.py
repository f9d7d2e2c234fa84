"""Task automata over cells: a formal task compiled once, for one layout, to tables.

A task automaton reads the cells the agent occupies, one per cell change, and says
whether the task holds: ``q = delta[q, cell]`` from the state ``initial`` (before the
start cell is read), accepted when ``accepting[q]``. One breadth-first search over the
product of the cell graph and the automaton adds, for every (state, cell):

* ``dist``: the fewest one-cell moves after which the automaton accepts
  (:data:`UNREACHABLE` when it never can);
* ``first_move``: the first of them; among equally short ways, the first action in the
  order UP, DOWN, LEFT, RIGHT that stays on a shortest one (-1 where accepted or
  unreachable). On the open grid this is the tie-breaking of a BFS that expands
  neighbours in that order and keeps the first parent of each cell (tested);
* ``sink``: accepting states that every continuation keeps accepting, so a rollout
  that reaches one has succeeded whatever it does next.

The open-loop planner, the closed-loop command, early stopping and the judge all read
these tables, in Python and in the compiled rollout kernel alike.

Why cell changes suffice: the tasks are LTLf without Next (:mod:`crux_mj.logic.formulas`),
which is stutter-invariant, so reading a cell once or once per physics step gives the
same verdict.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numba
import numpy as np

from ..errors import InstructionError
from ..world.grid import Cell, cell_index, neighbour_table
from .formulas import Formula, ordered_visit, visit_order

#: ``dist`` of a (state, cell) from which the automaton can never accept.
UNREACHABLE = 1 << 40

#: A layout: the objects' labels and cells.
Layout = tuple[tuple[str, Cell], ...]


@dataclass(frozen=True, eq=False)
class TaskAutomaton:
    """A formal task compiled over the cells of one grid (see the module docstring).

    Attributes:
        name: The task's formula, as text.
        grid_size: Cells per side of the grid it reads.
        initial: The state before the first cell is read.
        delta: (states, cells) next state.
        accepting: (states,) whether the task holds.
        dist: (states, cells) fewest moves to acceptance.
        first_move: (states, cells) the first of them, or -1.
        sink: (states,) accepting whatever comes next.
    """

    name: str
    grid_size: int
    initial: int
    delta: np.ndarray
    accepting: np.ndarray
    dist: np.ndarray = field(repr=False)
    first_move: np.ndarray = field(repr=False)
    sink: np.ndarray = field(repr=False)

    @classmethod
    def build(cls, name: str, grid_size: int, initial: int, delta: np.ndarray, accepting: np.ndarray) -> TaskAutomaton:
        """Derive ``dist``, ``first_move`` and ``sink`` from the transitions, by one search over the product."""
        delta = np.ascontiguousarray(delta, dtype=np.int64)
        accepting = np.ascontiguousarray(accepting, dtype=np.bool_)
        if delta.ndim != 2 or delta.shape != (len(accepting), grid_size * grid_size) or not 0 <= initial < len(accepting):
            raise ValueError(f"an automaton over a {grid_size}x{grid_size} grid needs delta (states, {grid_size ** 2})")
        dist, first_move = _product_search(delta, accepting, neighbour_table(grid_size))
        tables = (delta, accepting, dist, first_move, _sinks(delta, accepting))
        for table in tables:
            table.setflags(write=False)
        return cls(name, grid_size, int(initial), *tables)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return len(self.accepting)

    def start(self, cell: int) -> int:
        """The state after reading the start cell ``cell`` (a row-major index)."""
        return int(self.delta[self.initial, cell])

    def run(self, cells: Iterable[int], state: int | None = None) -> int:
        """The state after reading ``cells`` from ``state`` (default: before the start cell), repeats skipped."""
        q, last = (self.initial, -1) if state is None else (state, -1)
        for c in cells:
            if c != last:
                q, last = int(self.delta[q, c]), c
        return q

    def accepts(self, cells: Iterable[int]) -> bool:
        """Whether the task holds on the trace of cells ``cells`` (the start cell first)."""
        return bool(self.accepting[self.run(cells)])


@numba.njit(cache=True)
def _product_search(delta, accepting, nbr):
    """``dist`` and ``first_move`` of every (state, cell), by relaxation to the fixed point (a BFS's distances)."""
    n_q, n_c = delta.shape
    dist = np.full((n_q, n_c), UNREACHABLE, dtype=np.int64)
    for q in range(n_q):
        if accepting[q]:
            dist[q, :] = 0
    changed = True
    while changed:
        changed = False
        for q in range(n_q):
            if accepting[q]:
                continue
            for c in range(n_c):
                for a in range(4):
                    c2 = nbr[c, a]
                    if c2 != c and dist[delta[q, c2], c2] + 1 < dist[q, c]:
                        dist[q, c] = dist[delta[q, c2], c2] + 1
                        changed = True
    first = np.full((n_q, n_c), -1, dtype=np.int64)
    for q in range(n_q):
        for c in range(n_c):
            if 0 < dist[q, c] < UNREACHABLE:
                for a in range(4):
                    c2 = nbr[c, a]
                    if c2 != c and dist[delta[q, c2], c2] == dist[q, c] - 1:
                        first[q, c] = a
                        break
    return dist, first


def _sinks(delta: np.ndarray, accepting: np.ndarray) -> np.ndarray:
    """Accepting states from which every cell read leads to such a state again (the greatest such set)."""
    sink = accepting.copy()
    while True:
        keep = sink & sink[delta].all(axis=1)
        if np.array_equal(keep, sink):
            return sink
        sink = keep


def layout_cells(layout: Layout, labels: Sequence[str], grid_size: int) -> list[int]:
    """The cell index of each label, in order.

    Raises:
        InstructionError: If a label names no object of the layout.
    """
    cells = dict(layout)
    missing = [label for label in labels if label not in cells]
    if missing:
        raise InstructionError(f"the task names object {missing[0]!r}, which is not in the arena ({', '.join(cells)})")
    return [cell_index(cells[label], grid_size) for label in labels]


@lru_cache(maxsize=4096)
def ordered_visit_automaton(order: tuple[str, ...], layout: Layout, grid_size: int) -> TaskAutomaton:
    """The ordered visit of ``order`` (``F(a & F(b & ...))``) over the cells of ``layout``.

    State j means the first j objects have been visited in order. Reading the cell of
    object j advances to j + 1, and on through any next objects in the same cell, as
    ``F(a & F b)`` holds at once where a and b coincide.
    """
    goals = layout_cells(layout, order, grid_size)
    m = len(goals)
    delta = np.empty((m + 1, grid_size * grid_size), dtype=np.int64)
    for q in range(m + 1):
        for c in range(grid_size * grid_size):
            nxt = q
            while nxt < m and goals[nxt] == c:
                nxt += 1
            delta[q, c] = nxt
    accepting = np.arange(m + 1) == m
    return TaskAutomaton.build(str(ordered_visit(order)), grid_size, 0, delta, accepting)


def compile_task(formula: Formula, layout: Layout, grid_size: int) -> TaskAutomaton:
    """The automaton of a formal task over ``layout``.

    Raises:
        UnsupportedTaskError: If the formula lies outside the fragment compiled here (ordered visits).
        InstructionError: If it names an object not in the layout.
    """
    return ordered_visit_automaton(visit_order(formula), layout, grid_size)

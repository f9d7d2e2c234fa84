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

from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import lru_cache

import numba
import numpy as np

from ..config import MAX_TEMPORAL
from ..errors import InstructionError, UnsatisfiableTaskError, UnsupportedTaskError
from ..world.grid import Cell, cell_index, neighbour_table
from .formulas import Always, And, Const, Eventually, Formula, Implies, Not, Or, Prop, Until, atoms, subformulas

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
        if (
            delta.ndim != 2
            or delta.shape != (len(accepting), grid_size * grid_size)
            or not 0 <= initial < len(accepting)
        ):
            raise ValueError(f"an automaton over a {grid_size}x{grid_size} grid needs delta (states, {grid_size**2})")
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

    def run(self, cells: Iterable[int], state: int | None = None, last: int = -1) -> int:
        """The state after reading the cell changes of ``cells`` from ``state`` (default: before the start cell).

        A cell equal to the one before it (``last`` for the first) is not read again: the
        tasks are stutter-invariant, and this is the judge every path applies.
        """
        q = self.initial if state is None else state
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


def implies(a: TaskAutomaton, b: TaskAutomaton) -> bool:
    """Whether every trace ``a`` accepts, ``b`` accepts too (both over the same grid and layout).

    A search over the pairs of states the two reach on the same cells (read in any order,
    not only along moves): ``a`` does not imply ``b`` where a pair accepted by ``a`` and not
    by ``b`` can be reached.
    """
    if a.grid_size != b.grid_size:
        raise ValueError("the two automata read different grids")
    columns = {(tuple(a.delta[:, c]), tuple(b.delta[:, c])) for c in range(a.delta.shape[1])}
    start = (a.initial, b.initial)
    seen, stack = {start}, [start]
    while stack:
        qa, qb = stack.pop()
        if a.accepting[qa] and not b.accepting[qb]:
            return False
        for col_a, col_b in columns:
            nxt = (col_a[qa], col_b[qb])
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return True


def equivalent(a: TaskAutomaton, b: TaskAutomaton) -> bool:
    """Whether ``a`` and ``b`` accept the same traces (the same task on this layout)."""
    return implies(a, b) and implies(b, a)


def compile_task(formula: Formula, layout: Layout, grid_size: int) -> TaskAutomaton:
    """The minimal automaton over the cells of ``layout`` of the LTLf task ``formula``.

    By formula progression: a state is the obligation the rest of the trace must meet, a
    boolean function of the formula's temporal subformulas (``F``, ``G`` and ``U``) that
    each say "this holds from the next position on". Reading a cell's label progresses
    every such subformula (``F p`` to ``p | next F p``, ``G p`` to ``p & next G p``, ``p U q``
    to ``q | (p & next p U q)``); a trace may end where the obligation holds with every
    ``G`` true and every ``F`` and ``U`` false. States are canonical truth tables, so there
    are finitely many; the automaton is then minimised over the layout's labels.

    Raises:
        InstructionError: If the formula names an object not in the layout.
        UnsatisfiableTaskError: If no trace over these objects satisfies it.
    """
    return _compile(formula, tuple(layout), grid_size)


@lru_cache(maxsize=4096)
def _compile(formula: Formula, layout: Layout, grid_size: int) -> TaskAutomaton:
    cells = dict(layout)
    missing = [a for a in atoms(formula) if a not in cells]
    if missing:
        raise InstructionError(f"the task names object {missing[0]!r}, which is not in the arena ({', '.join(cells)})")
    # the letters: what a cell's label can be (the objects in it, usually one, or none); cell -> letter
    label_of = [frozenset() for _ in range(grid_size * grid_size)]
    for name, cell in layout:
        label_of[cell_index(cell, grid_size)] |= {name}
    letters = list(dict.fromkeys([frozenset()] + label_of))
    letter_of = np.array([letters.index(label) for label in label_of], dtype=np.int64)
    temporal = list(dict.fromkeys(f for f in subformulas(formula) if isinstance(f, (Eventually, Always, Until))))
    if len(temporal) > MAX_TEMPORAL:
        raise UnsupportedTaskError(f"the task has {len(temporal)} temporal operators, more than {MAX_TEMPORAL}")
    n = len(temporal)
    assignments = np.arange(1 << n)
    var = [(assignments >> i) & 1 == 1 for i in range(n)]  # var[i][y]: subformula i holds next, in assignment y
    index = {t: i for i, t in enumerate(temporal)}
    memo: dict[tuple[int, frozenset], np.ndarray] = {}  # keyed by node identity: the formula tree is alive throughout

    def progress(f: Formula, letter: frozenset) -> np.ndarray:
        """The obligation ``f`` leaves after a position labelled ``letter``, as a truth table over the assignments."""
        key = (id(f), letter)
        if key not in memo:
            memo[key] = _progress(f, letter)
        return memo[key]

    def _progress(f: Formula, letter: frozenset) -> np.ndarray:
        if isinstance(f, Const):
            return np.full(1 << n, f.value)
        if isinstance(f, Prop):
            return np.full(1 << n, f.name in letter)
        if isinstance(f, Not):
            return ~progress(f.sub, letter)
        if isinstance(f, Eventually):
            return progress(f.sub, letter) | var[index[f]]
        if isinstance(f, Always):
            return progress(f.sub, letter) & var[index[f]]
        left, right = progress(f.left, letter), progress(f.right, letter)
        if isinstance(f, And):
            return left & right
        if isinstance(f, Or):
            return left | right
        if isinstance(f, Implies):
            return ~left | right
        return right | (left & var[index[f]])  # Until

    # each temporal subformula's obligation after each letter, as the next assignment of each y
    after = [
        sum(progress(t, letter).astype(np.int64) << i for i, t in enumerate(temporal)) if n else np.zeros(1, np.int64)
        for letter in letters
    ]
    end = sum(1 << i for i, t in enumerate(temporal) if isinstance(t, Always))  # where a trace may stop
    # states: 0 is the start (before the first label); the others are truth tables
    tables, keys, rows, frontier = [None], {}, {}, [0]
    while frontier:
        q = frontier.pop()
        rows[q] = []
        for li, letter in enumerate(letters):
            table = progress(formula, letter) if q == 0 else tables[q][after[li]]
            key = table.tobytes()
            if key not in keys:
                keys[key] = len(tables)
                tables.append(table)
                frontier.append(keys[key])
            rows[q].append(keys[key])
    letter_delta = np.array([rows[q] for q in range(len(tables))], dtype=np.int64)
    accepting = np.array([False] + [bool(t[end]) for t in tables[1:]])
    letter_delta, accepting, initial = _minimise(letter_delta, accepting)
    if not _reaches(letter_delta, accepting, initial):
        raise UnsatisfiableTaskError(f"the task {formula} can never be satisfied: it contradicts itself")
    return TaskAutomaton.build(str(formula), grid_size, initial, letter_delta[:, letter_of], accepting)


def _minimise(delta: np.ndarray, accepting: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Moore's partition refinement: states with the same future merged, numbered by first appearance (the start 0)."""
    rows = delta.tolist()
    block = [int(a) for a in accepting]
    while True:
        signatures = [(block[q], *(block[r] for r in row)) for q, row in enumerate(rows)]
        number = {sig: i for i, sig in enumerate(dict.fromkeys(signatures))}
        refined = [number[sig] for sig in signatures]
        if len(number) == len(set(block)):
            block = refined
            break
        block = refined
    size = max(block) + 1
    new_delta = np.zeros((size, delta.shape[1]), dtype=np.int64)
    new_accepting = np.zeros(size, dtype=bool)
    for q, row in enumerate(rows):
        new_delta[block[q]] = [block[r] for r in row]
        new_accepting[block[q]] = accepting[q]
    return new_delta, new_accepting, block[0]


def _reaches(delta: np.ndarray, accepting: np.ndarray, start: int) -> bool:
    """Whether some word leads from ``start`` to an accepting state."""
    seen, stack = {start}, [start]
    while stack:
        q = stack.pop()
        if accepting[q]:
            return True
        for nxt in delta[q].tolist():
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return False


def to_dot(automaton: TaskAutomaton, layout: Layout) -> str:
    """The automaton as a Graphviz DOT graph over the layout's letters: an edge per (state, label) read, the
    labels being the objects and ``none`` for a cell without one; accepting states doubly circled, sinks noted."""
    g = automaton.grid_size
    cells = {label: cell_index(cell, g) for label, cell in layout}
    empty = next((c for c in range(g * g) if c not in cells.values()), None)
    letters = list(cells.items()) + ([("none", empty)] if empty is not None else [])
    lines = [f'digraph "{automaton.name}" {{', "  rankdir=LR;", '  start [shape=point];']
    for q in range(automaton.n_states):
        shape = "doublecircle" if automaton.accepting[q] else "circle"
        note = " (sink)" if automaton.sink[q] else ""
        lines.append(f'  q{q} [shape={shape}, label="q{q}{note}"];')
    lines.append(f"  start -> q{automaton.initial};")
    for q in range(automaton.n_states):
        by_target: dict[int, list[str]] = {}
        for label, c in letters:
            by_target.setdefault(int(automaton.delta[q, c]), []).append(label)
        for r, labels in by_target.items():
            lines.append(f'  q{q} -> q{r} [label="{", ".join(labels)}"];')
    return "\n".join(lines) + "\n}\n"

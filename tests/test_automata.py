"""Task automata over cells against the LTLf evaluator, brute-force search, and the leg-by-leg BFS planner."""

from collections import deque

import numpy as np
import pytest
from conftest import visit_automaton

from crux_mj.errors import InstructionError, UnsatisfiableTaskError
from crux_mj.logic.automata import UNREACHABLE, TaskAutomaton, compile_task
from crux_mj.logic.formulas import holds, ordered_visit, parse_formula
from crux_mj.logic.planner import plan
from crux_mj.world.grid import Action, Cell, cell_index, step_cell


def _layout(rng, grid, n):
    picks = rng.choice(grid * grid, size=n + 1, replace=False)
    cells = [Cell(int(i) // grid, int(i) % grid) for i in picks]
    labels = "ABCDE"[:n]
    return tuple(zip(labels, cells[:n])), cells[n], labels


def _labels(cells, layout, grid):
    by_cell = {cell_index(c, grid): label for label, c in layout}
    return [frozenset({by_cell[c]}) if c in by_cell else frozenset() for c in cells]


def test_the_automaton_accepts_exactly_the_traces_the_formula_holds_on():
    rng = np.random.default_rng(5)
    grid, outcomes = 4, []
    for _ in range(30):
        n = int(rng.integers(1, 5))
        layout, _, labels = _layout(rng, grid, n)
        order = tuple(labels[i] for i in rng.permutation(n))[: int(rng.integers(1, n + 1))]
        automaton = visit_automaton(order, layout, grid)
        object_cells = [cell_index(c, grid) for _, c in layout]
        for _ in range(40):  # random traces, mostly over the objects' cells, with repeats
            trace = rng.choice(object_cells + [0, 5, 10], size=int(rng.integers(1, 14))).tolist()
            want = holds(ordered_visit(order), _labels(trace, layout, grid))
            assert automaton.accepts(trace) == want, (order, trace)
            outcomes.append(want)
    assert 0.1 < np.mean(outcomes) < 0.9  # both verdicts are exercised


def test_objects_sharing_a_cell_are_visited_at_once():
    # F(A & F B) holds where A and B coincide: the automaton advances through both
    layout = (("A", Cell(1, 1)), ("B", Cell(1, 1)))
    automaton = visit_automaton(("A", "B"), layout, 3)
    assert automaton.accepts([4]) and holds(ordered_visit(("A", "B")), [frozenset({"A", "B"})])


def _brute_force_moves(start, layout, order, grid, limit):
    """Fewest moves from ``start`` after which the formula holds, by breadth-first search over whole label histories."""
    phi = ordered_visit(order)
    by_cell = {c: label for label, c in layout}

    def label(c):
        return frozenset({by_cell[c]}) if c in by_cell else frozenset()

    first = (start, (label(start),))
    seen, frontier = {first}, deque([(first, 0)])
    while frontier:
        (cell, history), depth = frontier.popleft()
        if holds(phi, list(history)):
            return depth
        if depth == limit:
            continue
        for a in Action:
            nxt = step_cell(cell, a, grid)
            if nxt == cell:
                continue
            h = history if label(nxt) == history[-1] else history + (label(nxt),)
            node = (nxt, h)
            if node not in seen:
                seen.add(node)
                frontier.append((node, depth + 1))
    return None


@pytest.mark.parametrize("grid", [2, 3])
def test_dist_is_the_fewest_moves_found_by_brute_force(grid):
    rng = np.random.default_rng(grid)
    for _ in range(8):
        n = int(rng.integers(1, 4 if grid == 3 else 3))
        layout, _, labels = _layout(rng, grid, n)
        order = tuple(labels[i] for i in rng.permutation(n))
        automaton = visit_automaton(order, layout, grid)
        for c in range(grid * grid):
            start = Cell(c // grid, c % grid)
            want = _brute_force_moves(start, layout, order, grid, limit=4 * grid * n)
            assert automaton.dist[automaton.start(c), c] == want, (layout, order, start)


def _leg_by_leg_plan(start, layout, order, grid):
    """The planner this replaced: BFS legs through the objects in order, neighbours expanded UP, DOWN, LEFT, RIGHT,
    the first parent to discover a cell kept."""
    cells = dict(layout)
    actions, here = [], start
    for label in order:
        goal = cells[label]
        parent = {here: None}
        queue = deque([here])
        while queue:
            cell = queue.popleft()
            if cell == goal:
                break
            for a in Action:
                nxt = step_cell(cell, a, grid)
                if nxt not in parent:
                    parent[nxt] = (cell, int(a))
                    queue.append(nxt)
        leg, cell = [], goal
        while parent[cell] is not None:
            cell, a = parent[cell]
            leg.append(a)
        actions += reversed(leg)
        here = goal
    return tuple(actions)


def test_plans_are_those_of_the_leg_by_leg_bfs_planner():
    rng = np.random.default_rng(0)
    for _ in range(300):
        grid = int(rng.integers(2, 9))
        n = int(rng.integers(1, min(5, grid * grid - 1) + 1))
        layout, start, labels = _layout(rng, grid, n)
        order = tuple(labels[i] for i in rng.permutation(n))[: int(rng.integers(1, n + 1))]
        got = plan(visit_automaton(order, layout, grid), start)
        assert got.actions == _leg_by_leg_plan(start, layout, order, grid), (grid, layout, start, order)
        assert got.cells[0] == start and got.cells[-1] == dict(layout)[order[-1]]


@pytest.mark.parametrize("grid", [2, 3])
def test_plans_satisfy_their_task_and_are_shortest(grid):
    rng = np.random.default_rng(10 + grid)
    for _ in range(10):
        n = int(rng.integers(1, 3))
        layout, start, labels = _layout(rng, grid, n)
        order = tuple(labels[i] for i in rng.permutation(n))
        p = plan(visit_automaton(order, layout, grid), start)
        trace = [cell_index(c, grid) for c in p.cells]
        assert holds(ordered_visit(order), _labels(trace, layout, grid))
        assert p.length == _brute_force_moves(start, layout, order, grid, limit=p.length)


def test_first_move_leads_to_acceptance_in_dist_moves():
    rng = np.random.default_rng(3)
    layout, _, labels = _layout(rng, 5, 4)
    automaton = visit_automaton(tuple(labels), layout, 5)
    for q in range(automaton.n_states):
        for c in range(25):
            moves, state, cell = 0, q, c
            while not automaton.accepting[state]:
                cell = step_cell(Cell(cell // 5, cell % 5), int(automaton.first_move[state, cell]), 5)
                cell = cell_index(cell, 5)
                state = int(automaton.delta[state, cell])
                moves += 1
            assert moves == automaton.dist[q, c]
    assert automaton.sink.tolist() == [False] * 4 + [True]  # only the final state: nothing undoes a visit
    assert (automaton.first_move[automaton.accepting] == -1).all()


def test_a_task_that_cannot_be_met_is_reported():
    never = TaskAutomaton.build("never", 3, 0, np.zeros((1, 9), dtype=np.int64), np.array([False]))
    assert (never.dist == UNREACHABLE).all() and (never.first_move == -1).all()
    with pytest.raises(UnsatisfiableTaskError, match="no path"):
        plan(never, Cell(0, 0))
    # satisfiable, but not on this layout from this start: stay on A until B, A and B apart
    apart = compile_task(parse_formula("A U B"), (("A", Cell(0, 0)), ("B", Cell(2, 2))), 3)
    with pytest.raises(UnsatisfiableTaskError, match="no path"):
        plan(apart, Cell(0, 0))


def test_compile_refuses_unknown_objects_and_other_fragments():
    layout = (("A", Cell(0, 0)),)
    with pytest.raises(InstructionError, match="'Z'"):
        compile_task(ordered_visit(("Z",)), layout, 3)
    with pytest.raises(UnsatisfiableTaskError, match="contradicts itself"):
        compile_task(parse_formula("G !A & F A"), layout, 3)
    with pytest.raises(ValueError):
        TaskAutomaton.build("bad", 3, 0, np.zeros((2, 4), dtype=np.int64), np.array([False, True]))


def test_tables_are_read_only():
    automaton = visit_automaton(("A",), (("A", Cell(0, 0)),), 3)
    for table in (automaton.delta, automaton.dist, automaton.first_move, automaton.accepting, automaton.sink):
        with pytest.raises(ValueError):
            table[0] = 1


def test_the_tie_breaking_is_vertical_moves_first():
    # expansion order up, down, left, right with first-discoverer parents: (1, 0) is
    # found before (0, 1), so (1, 1) is reached through it
    one = (("A", Cell(1, 1)),)
    assert plan(visit_automaton(("A",), one, 4), Cell(0, 0)).actions == (Action.DOWN, Action.RIGHT)
    assert plan(visit_automaton(("A",), (("A", Cell(0, 0)),), 4), Cell(2, 2)).actions == (0, 0, 2, 2)
    assert plan(visit_automaton(("A",), one, 4), Cell(1, 1)).actions == ()


# ---- any formula of the fragment ----------------------------------------------------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_formulas import formulas  # noqa: E402

from crux_mj.logic.formulas import compress_trace  # noqa: E402

LAYOUT = (("A", Cell(0, 1)), ("B", Cell(2, 2)), ("C", Cell(1, 0)))


@settings(max_examples=300, deadline=None)
@given(formulas(), st.lists(st.integers(0, 8), min_size=1, max_size=10))
def test_compiled_automata_agree_with_the_evaluator_on_any_trace_of_cells(f, cells):
    labels = _labels(cells, LAYOUT, 3)
    try:
        automaton = compile_task(f, LAYOUT, 3)
    except UnsatisfiableTaskError:
        assert not holds(f, labels)  # nothing satisfies it, so neither does this trace
        return
    assert automaton.accepts(cells) == holds(f, labels) == holds(f, compress_trace(labels))


@settings(max_examples=150, deadline=None)
@given(formulas())
def test_plans_of_any_formula_satisfy_it_and_are_shortest(f):
    start = Cell(0, 0)
    try:
        p = plan(compile_task(f, LAYOUT, 3), start)
    except UnsatisfiableTaskError:
        assert _brute_force_formula(f, start, 7) is None  # not within a few moves either
        return
    assert holds(f, _labels([cell_index(c, 3) for c in p.cells], LAYOUT, 3))
    assert p.length == _brute_force_formula(f, start, p.length)


def _brute_force_formula(f, start, limit):
    """Fewest moves from ``start`` on the 3x3 layout after which ``f`` holds, trying every move sequence.

    Sequences that reach the same cell with the same trace of labels (repeats dropped, which
    changes no verdict: tested above) are the same to ``f``, so each such pair is tried once.
    """
    frontier = {(start, tuple(_labels([cell_index(start, 3)], LAYOUT, 3)))}
    for length in range(limit + 1):
        if any(holds(f, list(trace)) for _, trace in frontier):
            return length
        step = set()
        for here, trace in frontier:
            for a in range(4):
                nxt = step_cell(here, a, 3)
                lab = _labels([cell_index(nxt, 3)], LAYOUT, 3)[0]
                step.add((nxt, trace if lab == trace[-1] else trace + (lab,)))
        frontier = step
    return None

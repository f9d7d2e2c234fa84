import itertools

import numpy as np
import pytest

from crux_mj.errors import InstructionError
from crux_mj.formal import holds, ordered_visit
from crux_mj.grid import Action, Cell, step_cell
from crux_mj.planner import bfs_actions, plan_for


def _trace(start, actions, grid, by_cell):
    cell = start
    labels = [frozenset({by_cell[cell]}) if cell in by_cell else frozenset()]
    for a in actions:
        cell = step_cell(cell, a, grid)
        labels.append(frozenset({by_cell[cell]}) if cell in by_cell else frozenset())
    return labels


def _brute_force_min_length(start, objects, order, grid, max_len):
    by_cell = {c: l for l, c in objects.items()}
    phi = ordered_visit(order)
    for length in range(max_len + 1):
        for actions in itertools.product(range(4), repeat=length):
            if holds(phi, _trace(start, actions, grid, by_cell)):
                return length
    return None


@pytest.mark.parametrize("grid", [2, 3])
def test_bfs_plan_is_optimal_against_brute_force(grid):
    rng = np.random.default_rng(grid)
    for _ in range(12):
        n = 2 if grid == 2 else int(rng.integers(1, 4))
        picks = rng.choice(grid * grid, size=n + 1, replace=False)
        cells = [Cell(int(i) // grid, int(i) % grid) for i in picks]
        labels = "ABC"[:n]
        objects = dict(zip(labels, cells[:n]))
        order = tuple(labels[i] for i in rng.permutation(n))
        plan = plan_for(ordered_visit(order), cells[n], objects, grid)
        by_cell = {c: l for l, c in objects.items()}
        assert holds(ordered_visit(order), _trace(cells[n], plan.actions, grid, by_cell))
        assert plan.length == _brute_force_min_length(cells[n], objects, order, grid, max_len=plan.length)
        assert plan.cells[0] == cells[n] and plan.cells[-1] == objects[order[-1]]


def test_bfs_is_deterministic_and_shortest_on_open_grid():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = (Cell(int(x), int(y)) for x, y in rng.integers(0, 6, size=(2, 2)))
        first = bfs_actions(a, b, 6)
        assert first == bfs_actions(a, b, 6)
        assert len(first) == abs(a.row - b.row) + abs(a.col - b.col)


def test_plan_rejects_unknown_object():
    with pytest.raises(InstructionError):
        plan_for(ordered_visit(("Z",)), Cell(0, 0), {"A": Cell(1, 1)}, 4)


def test_documented_tie_breaking():
    # expansion order up, down, left, right with first-discoverer parents: (1, 0) is
    # found before (0, 1), so (1, 1) is reached through it
    assert bfs_actions(Cell(0, 0), Cell(1, 1), 4) == [Action.DOWN, Action.RIGHT]
    assert bfs_actions(Cell(2, 2), Cell(0, 0), 4) == [Action.UP, Action.UP, Action.LEFT, Action.LEFT]
    assert bfs_actions(Cell(1, 1), Cell(1, 1), 4) == []


def test_closed_loop_first_move_table_matches_the_planner():
    from crux_mj.policies import first_move_table

    g = 4
    table = first_move_table(g)
    for a in range(g * g):
        for b in range(g * g):
            expected = bfs_actions(Cell(a // g, a % g), Cell(b // g, b % g), g)
            assert table[a, b] == (expected[0] if expected else -1)

import numpy as np

from crux_mj.grid import (
    ACTION_DELTAS,
    OTHER_ACTIONS,
    STAY,
    Action,
    Cell,
    cell_rowcol_to_xy,
    cell_xy_to_rowcol,
    move_table,
    step_cell,
    xy_to_cell_index_array,
    xy_to_rowcol_array,
)


def test_cell_world_round_trip_every_cell_and_interior_points():
    rng = np.random.default_rng(0)
    for grid in (2, 5, 6):
        for size in (0.3, 1.0):
            for r in range(grid):
                for c in range(grid):
                    xy = cell_rowcol_to_xy(Cell(r, c), grid, size)
                    assert cell_xy_to_rowcol(xy, grid, size) == Cell(r, c)
                    jitter = rng.uniform(-0.49, 0.49, size=2) * size
                    assert cell_xy_to_rowcol(xy + jitter, grid, size) == Cell(r, c)


def test_up_is_plus_y_and_right_is_plus_x():
    a = cell_rowcol_to_xy(Cell(3, 3), 6, 1.0)
    up = cell_rowcol_to_xy(step_cell(Cell(3, 3), Action.UP, 6), 6, 1.0)
    right = cell_rowcol_to_xy(step_cell(Cell(3, 3), Action.RIGHT, 6), 6, 1.0)
    np.testing.assert_allclose(up - a, [0.0, 1.0])
    np.testing.assert_allclose(right - a, [1.0, 0.0])


def test_clamping_at_borders():
    assert step_cell(Cell(0, 0), Action.UP, 4) == Cell(0, 0)
    assert step_cell(Cell(0, 0), Action.LEFT, 4) == Cell(0, 0)
    assert step_cell(Cell(3, 3), Action.DOWN, 4) == Cell(3, 3)
    rows, cols = xy_to_rowcol_array(np.array([[100.0, -100.0]]), 4, 1.0)
    assert (rows[0], cols[0]) == (3, 3)


def test_other_actions_exclude_the_action():
    for a in range(4):
        assert a not in OTHER_ACTIONS[a] and len(set(OTHER_ACTIONS[a])) == 3
    assert np.abs(ACTION_DELTAS).sum(axis=1).tolist() == [1, 1, 1, 1]


def test_move_table_is_delta_then_clamp_and_stay_stays():
    g = 5
    table = move_table(g)
    for i in range(g * g):
        rc = np.array([i // g, i % g])
        for a in range(4):
            r, c = np.clip(rc + ACTION_DELTAS[a], 0, g - 1)
            assert table[i, a] == r * g + c
        assert table[i, STAY] == i


def test_cell_index_array_matches_rowcol_on_boundaries_and_outside():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-2.5, 2.5, size=(20000, 2))  # some points beyond the 6 x 0.5 m grid
    xy[:2000] = np.round(xy[:2000] * 2) / 2  # exactly on cell lines
    for g, size in ((6, 0.5), (5, 0.37)):
        rows, cols = xy_to_rowcol_array(xy, g, size)
        assert np.array_equal(xy_to_cell_index_array(xy.reshape(100, 200, 2), g, size), (rows * g + cols).reshape(100, 200))
    assert xy_to_cell_index_array(np.array([0.1, 0.2]), 6, 0.5) == 2 * 6 + 3

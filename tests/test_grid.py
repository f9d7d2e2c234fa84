import numpy as np

from crux_mj.world.grid import (
    ACTION_DELTAS,
    Action,
    Cell,
    cell_index,
    cell_of,
    cell_rowcol_to_xy,
    cells_of,
    centres_xy,
    index_cell,
    neighbour_table,
    step_cell,
)


def test_cell_world_round_trip_every_cell_and_interior_points():
    rng = np.random.default_rng(0)
    for grid in (2, 5, 6):
        for size in (0.3, 1.0):
            for r in range(grid):
                for c in range(grid):
                    xy = cell_rowcol_to_xy(Cell(r, c), grid, size)
                    assert cell_of(xy[0], xy[1], grid, size) == r * grid + c
                    jitter = rng.uniform(-0.49, 0.49, size=2) * size
                    assert cell_of(xy[0] + jitter[0], xy[1] + jitter[1], grid, size) == r * grid + c
            assert np.array_equal(cells_of(centres_xy(grid, size), grid, size), np.arange(grid * grid))


def test_cell_of_is_floor_then_clamp_on_boundaries_and_outside():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-2.5, 2.5, size=(20000, 2))  # some points beyond the grid
    xy[:2000] = np.round(xy[:2000] * 2) / 2  # exactly on cell lines
    for g, size in ((6, 0.5), (5, 0.37)):
        col = np.clip(np.floor(xy[:, 0] / size + g / 2), 0, g - 1)
        row = np.clip(np.floor(g / 2 - xy[:, 1] / size), 0, g - 1)
        assert np.array_equal(cells_of(xy, g, size), (row * g + col).astype(np.int64))
    assert cell_of(np.nan, 0.0, 6, 0.5) in range(36) and cell_of(np.inf, -np.inf, 6, 0.5) == 5 * 6 + 5


def test_up_is_plus_y_and_right_is_plus_x():
    a = cell_rowcol_to_xy(Cell(3, 3), 6, 1.0)
    up = cell_rowcol_to_xy(step_cell(Cell(3, 3), Action.UP, 6), 6, 1.0)
    right = cell_rowcol_to_xy(step_cell(Cell(3, 3), Action.RIGHT, 6), 6, 1.0)
    np.testing.assert_allclose(up - a, [0.0, 1.0])
    np.testing.assert_allclose(right - a, [1.0, 0.0])


def test_moves_are_delta_then_clamp():
    for g in (2, 5):
        table = neighbour_table(g)
        for i in range(g * g):
            rc = np.array(index_cell(i, g))
            for a in range(4):
                r, c = np.clip(rc + ACTION_DELTAS[a], 0, g - 1)
                assert table[i, a] == r * g + c == cell_index(step_cell(index_cell(i, g), a, g), g)
    assert step_cell(Cell(0, 0), Action.UP, 4) == Cell(0, 0) and step_cell(Cell(3, 3), Action.RIGHT, 4) == Cell(3, 3)

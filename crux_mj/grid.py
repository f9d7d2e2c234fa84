"""The cell grid: cells, cardinal actions, clamping, and cell <-> world conversions.

Convention: ``Cell(row, col)`` with row 0 at the top (largest y) and col 0 at the
left (smallest x). ``UP`` decreases the row, i.e. moves towards +y. The grid is
centred on the world origin.
"""

from __future__ import annotations

from enum import IntEnum
from functools import lru_cache
from typing import NamedTuple

import numpy as np


class Cell(NamedTuple):
    """A grid cell by row and column."""

    row: int
    col: int


class Action(IntEnum):
    """The four cardinal moves; the integer values index :data:`ACTION_DELTAS`."""

    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3


#: (d_row, d_col) of each action, indexed by ``Action``.
ACTION_DELTAS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)

#: For each action, the three other actions in increasing order; a slip picks one.
OTHER_ACTIONS = np.array(
    [[b for b in range(4) if b != a] for a in range(4)], dtype=np.int64
)


def clamp_cell(row: int, col: int, grid_size: int) -> Cell:
    """Clamp a (row, col) pair onto the grid."""
    return Cell(min(max(row, 0), grid_size - 1), min(max(col, 0), grid_size - 1))


def step_cell(cell: Cell, action: int, grid_size: int) -> Cell:
    """The cell reached by one action from ``cell``, clamped at the borders."""
    d_row, d_col = ACTION_DELTAS[action]
    return clamp_cell(cell.row + int(d_row), cell.col + int(d_col), grid_size)


#: The index of "stay" in :func:`move_table`: a target held after a plan has ended.
STAY = 4


@lru_cache(maxsize=16)
def move_table(grid_size: int) -> np.ndarray:
    """``table[i, a]``: the cell index one action ``a`` from cell index ``i``, clamped; ``a = STAY`` stays.

    One lookup per step replaces adding deltas and clamping, for whole batches at once.
    """
    g = grid_size
    table = np.empty((g * g, STAY + 1), dtype=np.int64)
    for i in range(g * g):
        for a in Action:
            nxt = step_cell(Cell(i // g, i % g), a, g)
            table[i, a] = cell_index(nxt, g)
        table[i, STAY] = i
    table.setflags(write=False)
    return table


@lru_cache(maxsize=16)
def manhattan_table(grid_size: int) -> np.ndarray:
    """``table[i, j]``: the fewest one-cell moves between cell indices i and j (their L1 distance)."""
    rows, cols = np.divmod(np.arange(grid_size * grid_size), grid_size)
    table = np.abs(rows[:, None] - rows[None, :]) + np.abs(cols[:, None] - cols[None, :])
    table.setflags(write=False)
    return table


def in_grid(cell: Cell, grid_size: int) -> bool:
    """Whether ``cell`` lies on a ``grid_size`` x ``grid_size`` grid."""
    return 0 <= cell.row < grid_size and 0 <= cell.col < grid_size


def cell_index(cell: Cell, grid_size: int) -> int:
    """Row-major index of a cell."""
    return cell.row * grid_size + cell.col


def cell_rowcol_to_xy(cell: Cell, grid_size: int, cell_size_m: float) -> np.ndarray:
    """World (x, y) of a cell's centre in metres."""
    half = grid_size / 2.0
    x = (cell.col + 0.5 - half) * cell_size_m
    y = (half - cell.row - 0.5) * cell_size_m
    return np.array([x, y], dtype=np.float64)


def cells_rowcol_to_xy(rowcol: np.ndarray, grid_size: int, cell_size_m: float) -> np.ndarray:
    """Vectorised :func:`cell_rowcol_to_xy` over an array ``(..., 2)`` of (row, col) cells."""
    rowcol = np.asarray(rowcol)
    half = grid_size / 2.0
    x = (rowcol[..., 1] + 0.5 - half) * cell_size_m
    y = (half - rowcol[..., 0] - 0.5) * cell_size_m
    return np.stack([x, y], axis=-1)


def cell_xy_to_rowcol(xy: np.ndarray, grid_size: int, cell_size_m: float) -> Cell:
    """The cell containing world point ``xy``; points outside are clamped to the border cell."""
    rows, cols = xy_to_rowcol_array(np.asarray(xy, dtype=np.float64)[None, :], grid_size, cell_size_m)
    return Cell(int(rows[0]), int(cols[0]))


def xy_to_rowcol_array(xy: np.ndarray, grid_size: int, cell_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`cell_xy_to_rowcol` over an array ``(..., 2)`` of points.

    Returns:
        Two integer arrays ``(rows, cols)`` of shape ``xy.shape[:-1]``.
    """
    half = grid_size / 2.0
    hi = grid_size - 1
    # np.minimum/np.maximum in place: np.clip's dispatch costs more than the work here
    cols = np.asarray(np.floor(xy[..., 0] / cell_size_m + half), dtype=np.int64)
    rows = np.asarray(np.floor(half - xy[..., 1] / cell_size_m), dtype=np.int64)
    for a in (cols, rows):
        np.minimum(np.maximum(a, 0, out=a), hi, out=a)
    return rows, cols


def xy_to_cell_index_array(xy: np.ndarray, grid_size: int, cell_size_m: float) -> np.ndarray:
    """Row-major cell index of each point in an array ``(..., 2)``.

    The same cells as :func:`xy_to_rowcol_array` (``x / s + half`` and ``half - y / s``,
    bit for bit, then clamped), in fewer passes: this runs on every physics step of
    every rollout. Truncation stands in for floor, which changes nothing after the
    clamp (both send (-1, 0) to 0).
    """
    xy = np.asarray(xy, dtype=np.float64)
    half = grid_size / 2.0
    x = np.divide(xy[..., 0], cell_size_m, out=np.empty(xy.shape[:-1]))  # explicit out: also for one point
    x += half
    y = np.divide(xy[..., 1], cell_size_m, out=np.empty(xy.shape[:-1]))
    np.subtract(half, y, out=y)
    cols, rows = x.astype(np.int64), y.astype(np.int64)
    for a in (cols, rows):
        np.minimum(np.maximum(a, 0, out=a), grid_size - 1, out=a)
    rows *= grid_size
    rows += cols
    return rows

"""The cell grid: cells, cardinal actions, clamped moves, and cell <-> world conversions.

Convention: ``Cell(row, col)`` with row 0 at the top (largest y) and col 0 at the
left (smallest x). ``UP`` decreases the row, i.e. moves towards +y. The grid is
centred on the world origin; cells are also addressed by their row-major index.

The two rules every rollout path applies, a clamped move and the cell under a
position, are compiled functions (:func:`step_index`, :func:`cell_of`), so the rollout
kernel, the Python reference and the planner all call the same code.
"""

from __future__ import annotations

from enum import IntEnum
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np


class Cell(NamedTuple):
    """A grid cell by row and column."""

    row: int
    col: int


class Action(IntEnum):
    """The four cardinal moves, in the planner's tie-breaking order."""

    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3


#: (d_row, d_col) of each action, indexed by ``Action``.
ACTION_DELTAS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)


@numba.njit(cache=True, inline="always")
def step_index(cell: int, action: int, grid_size: int) -> int:
    """The cell index one ``action`` away from cell index ``cell``, clamped at the borders."""
    row, col = cell // grid_size, cell % grid_size
    if action == 0:
        row = max(row - 1, 0)
    elif action == 1:
        row = min(row + 1, grid_size - 1)
    elif action == 2:
        col = max(col - 1, 0)
    else:
        col = min(col + 1, grid_size - 1)
    return row * grid_size + col


@numba.njit(cache=True, inline="always")
def _axis_cell(v: float, grid_size: int) -> int:
    """A coordinate already in cells from the grid's edge, truncated and clamped onto the grid."""
    if v >= 9.2e18:  # beyond any int64: a defined answer rather than an undefined cast
        return grid_size - 1
    if not v >= -9.2e18:  # below, or NaN
        return 0
    return min(max(np.int64(v), 0), grid_size - 1)  # truncation equals floor once clamped at 0


@numba.njit(cache=True, inline="always")
def cell_of(x: float, y: float, grid_size: int, cell_size_m: float) -> int:
    """Row-major index of the cell containing world point (x, y); points outside go to the border cell."""
    half = grid_size / 2.0
    col = _axis_cell(x / cell_size_m + half, grid_size)
    row = _axis_cell(half - y / cell_size_m, grid_size)
    return row * grid_size + col


@numba.njit(cache=True)
def cells_of(xy: np.ndarray, grid_size: int, cell_size_m: float) -> np.ndarray:
    """:func:`cell_of` of every point of an array (n, 2)."""
    out = np.empty(xy.shape[0], dtype=np.int64)
    for i in range(xy.shape[0]):
        out[i] = cell_of(xy[i, 0], xy[i, 1], grid_size, cell_size_m)
    return out


def cell_index(cell: Cell, grid_size: int) -> int:
    """Row-major index of a cell."""
    return cell.row * grid_size + cell.col


def index_cell(index: int, grid_size: int) -> Cell:
    """The cell of a row-major index."""
    return Cell(int(index) // grid_size, int(index) % grid_size)


def step_cell(cell: Cell, action: int, grid_size: int) -> Cell:
    """The cell reached by one action from ``cell``, clamped at the borders."""
    return index_cell(step_index(cell_index(cell, grid_size), int(action), grid_size), grid_size)


@lru_cache(maxsize=16)
def neighbour_table(grid_size: int) -> np.ndarray:
    """``table[i, a]``: :func:`step_index` of every cell index and action, shape (cells, 4)."""
    table = np.array(
        [[step_index(i, a, grid_size) for a in Action] for i in range(grid_size * grid_size)], dtype=np.int64
    )
    table.setflags(write=False)
    return table


def cells_rowcol_to_xy(rowcol: np.ndarray, grid_size: int, cell_size_m: float) -> np.ndarray:
    """World (x, y) of the centres of an array ``(..., 2)`` of (row, col) cells, in metres."""
    rowcol = np.asarray(rowcol)
    half = grid_size / 2.0
    x = (rowcol[..., 1] + 0.5 - half) * cell_size_m
    y = (half - rowcol[..., 0] - 0.5) * cell_size_m
    return np.stack([x, y], axis=-1)


def cell_rowcol_to_xy(cell: Cell, grid_size: int, cell_size_m: float) -> np.ndarray:
    """World (x, y) of a cell's centre in metres."""
    return cells_rowcol_to_xy(np.array(cell, dtype=np.int64), grid_size, cell_size_m)


@lru_cache(maxsize=16)
def centres_xy(grid_size: int, cell_size_m: float) -> np.ndarray:
    """World (x, y) of every cell centre, by row-major index, shape (cells, 2)."""
    rows, cols = np.divmod(np.arange(grid_size * grid_size), grid_size)
    table = cells_rowcol_to_xy(np.stack([rows, cols], axis=1), grid_size, cell_size_m)
    table.setflags(write=False)
    return table

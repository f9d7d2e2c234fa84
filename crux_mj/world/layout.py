"""Where things are: objects at distinct cells and the agent's start, and the shape the arena reads them in."""

from __future__ import annotations

import string
from typing import Protocol

import numpy as np

from ..config import ArenaConfig, TaskConfig
from .grid import Cell, index_cell


class Placement(Protocol):
    """What the arena and the physics need of a task: its grid, its objects and the agent's start."""

    grid_size: int
    objects: tuple[tuple[str, Cell], ...]
    start: Cell


def object_labels(n: int) -> tuple[str, ...]:
    """The first ``n`` labels: A, B, C, ..."""
    return tuple(string.ascii_uppercase[:n])


def sample_layout(
    arena: ArenaConfig, task_cfg: TaskConfig, rng: np.random.Generator
) -> tuple[tuple[tuple[str, Cell], ...], Cell]:
    """Objects A, B, ... at distinct random cells and an empty start cell, in one draw from ``rng``.

    Raises:
        ConfigError: If the objects and the agent do not fit on the grid.
    """
    task_cfg.check_fits(arena)
    g, n = arena.grid_size, task_cfg.n_objects
    cells = [index_cell(i, g) for i in rng.choice(g * g, size=n + 1, replace=False)]
    return tuple(zip(object_labels(n), cells[:n])), cells[n]

"""The live MuJoCo simulation of one task: state access, agent placement and open-loop execution."""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from .arena import build_model
from .config import ArenaConfig
from .grid import Cell, cell_index, cell_rowcol_to_xy, cells_rowcol_to_xy, xy_to_cell_index_array
from .tasks import Task

#: The state that defines a rollout's start: everything ``mj_step`` integrates from
#: (time, qpos, qvel, act, warm start, controls, applied forces, ...). It is also
#: what ``mujoco.batch.Batch`` keeps per simulation, so counterfactual rollouts copy
#: exactly this from the live data.
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class Physics:
    """A compiled arena with its live ``MjData``.

    Args:
        arena: Arena configuration.
        task: The task whose objects and start the arena shows.
        model: An already compiled model of this arena and task, to share.
    """

    def __init__(self, arena: ArenaConfig, task: Task, model: mujoco.MjModel | None = None) -> None:
        self.arena = arena
        self.task = task
        self.model = model if model is not None else build_model(arena, task)
        self.data = mujoco.MjData(self.model)
        self.place_agent(task.start)

    # ---- conversions -------------------------------------------------------------
    def cell_xy(self, cell: Cell) -> np.ndarray:
        """World (x, y) of a cell centre."""
        return cell_rowcol_to_xy(cell, self.arena.grid_size, self.arena.cell_size_m)

    def cells_xy(self, rowcol: np.ndarray) -> np.ndarray:
        """World (x, y) of an array ``(..., 2)`` of (row, col) cells."""
        return cells_rowcol_to_xy(rowcol, self.arena.grid_size, self.arena.cell_size_m)

    @functools.cached_property
    def centres_xy(self) -> np.ndarray:
        """World (x, y) of every cell centre, by row-major cell index, shape (cells, 2)."""
        g = self.arena.grid_size
        return self.cells_xy(np.stack(np.divmod(np.arange(g * g), g), axis=1))

    def cell_indices(self, xy: np.ndarray) -> np.ndarray:
        """Row-major cell index of each point in ``(..., 2)``."""
        return xy_to_cell_index_array(xy, self.arena.grid_size, self.arena.cell_size_m)

    def goal_cell_indices(self, order: tuple[str, ...]) -> list[int]:
        """Cell index of each labelled object in ``order``."""
        cells = self.task.object_cells
        return [cell_index(cells[label], self.arena.grid_size) for label in order]

    # ---- state ---------------------------------------------------------------------
    def place_agent(self, cell: Cell) -> None:
        """Put the agent at rest at a cell centre, with the servo target there."""
        xy = self.cell_xy(cell)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:2] = xy
        self.data.ctrl[:2] = xy
        mujoco.mj_forward(self.model, self.data)

    def state_size(self) -> int:
        """Length of a state vector under :data:`STATE_SPEC`."""
        return mujoco.mj_stateSize(self.model, STATE_SPEC)

    def get_state(self) -> np.ndarray:
        """A copy of the live state under :data:`STATE_SPEC`."""
        state = np.empty(self.state_size())
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Overwrite the live state; the shape must match :meth:`state_size`."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_size(),):
            raise ValueError(f"state must have shape ({self.state_size()},), got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def qpos_slice(self) -> slice:
        """Where the agent's (x, y) sits inside a state vector."""
        # Every state spec that holds time and qpos lays them out first: time, then qpos.
        return slice(1, 3)

    # ---- execution -----------------------------------------------------------------
    def shifted_state(self, base_state: np.ndarray, start_rowcol: np.ndarray) -> np.ndarray:
        """``base_state`` with the agent moved by (perturbed start - nominal start) cells.

        Velocities and any residual offset from the cell centre are kept, so the
        perturbation acts on the MuJoCo state itself.

        Args:
            base_state: One state vector.
            start_rowcol: One perturbed start cell (2,), or many (n, 2).

        Returns:
            The shifted state (nstate,), or one row per start (n, nstate).
        """
        start_rowcol = np.asarray(start_rowcol)
        shift = self.cells_xy(start_rowcol) - self.cell_xy(self.task.start)
        state = np.tile(np.asarray(base_state, dtype=np.float64), start_rowcol.shape[:-1] + (1,))
        state[..., self.qpos_slice()] += shift
        return state

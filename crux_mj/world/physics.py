"""The live MuJoCo simulation of one task: its full scene, its state, and the lean model rollouts step."""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from ..config import ArenaConfig
from ..errors import SimulationUnstableError
from .arena import build_model, rollout_model
from .grid import Cell, cell_index, cell_rowcol_to_xy, centres_xy
from .layout import Placement

#: The state that defines a rollout's start: everything ``mj_step`` integrates from
#: (time, qpos, qvel, act, warm start, controls, applied forces, ...). Counterfactual
#: rollouts copy exactly this from the live data.
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

#: Where the agent's x and y sit inside a state vector: every state spec that holds time
#: and qpos lays them out first, time then qpos.
STATE_X, STATE_Y = 1, 2


def dynamics_slots(model: mujoco.MjModel, agent_body: int) -> list[tuple[str, tuple[int, ...], int]]:
    """The model parameters a regime's dynamics scale, as (MjModel field, index, factor: 0 gain, 1 mass, 2 damping).

    The servos' stiffness (``gainprm[0]`` and ``biasprm[1]`` of every actuator, all of them
    the agent's servos), the agent's mass, and the damping of every dof (all of them the
    agent's joints). The rollout kernel writes the same slots at their addresses.
    """
    slots = []
    for a in range(model.nu):
        slots += [("actuator_gainprm", (a, 0), 0), ("actuator_biasprm", (a, 1), 0)]
    slots.append(("body_mass", (agent_body,), 1))
    slots += [("dof_damping", (v,), 2) for v in range(model.nv)]
    return slots


def with_dynamics(model: mujoco.MjModel, agent_body: int, factors: tuple[float, float, float]) -> mujoco.MjModel:
    """A copy of ``model`` with each :func:`dynamics_slots` parameter times its factor (gain, mass, damping)."""
    out = copy.copy(model)
    for name, index, which in dynamics_slots(model, agent_body):
        getattr(out, name)[index] = getattr(model, name)[index] * factors[which]
    return out


#: MuJoCo's warnings that mean the simulation blew up; MuJoCo then resets the data and goes on.
UNSTABLE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


def clear_instabilities(data: mujoco.MjData) -> None:
    """Zero MuJoCo's counts of :data:`UNSTABLE_WARNINGS` in ``data``, before stepping it.

    Counting on from the old counts would not do: a blow-up resets the data, counts
    included, and then counts itself once, so a second one leaves the count at 1.
    """
    for w in UNSTABLE_WARNINGS:
        data.warning[w].number = 0


def check_stable(data: mujoco.MjData, where: str) -> None:
    """Raise if ``data`` blew up since :func:`clear_instabilities`.

    Raises:
        SimulationUnstableError: Naming ``where`` and what to change.
    """
    if any(data.warning[w].number for w in UNSTABLE_WARNINGS):
        raise SimulationUnstableError(
            f"MuJoCo became unstable in {where} (NaN, Inf or huge accelerations, so MuJoCo reset the state); "
            "lower the arena's natural_frequency_rad_s or timestep_s"
        )


class Physics:
    """A compiled arena with its live ``MjData``, and the physics-only model of the same spec.

    Args:
        arena: Arena configuration.
        task: The task whose objects and start the arena shows.
    """

    def __init__(self, arena: ArenaConfig, task: Placement) -> None:
        self.arena = arena
        self.task = task
        self.model = build_model(arena, task)
        self.data = mujoco.MjData(self.model)
        #: The lean model counterfactual rollouts step (:func:`~crux_mj.world.arena.rollout_model`).
        self.rollout_model = rollout_model(arena)
        if mujoco.mj_stateSize(self.rollout_model, STATE_SPEC) != self.state_size():
            raise RuntimeError("the rollout model's state does not match the scene's; the two specs have drifted apart")
        #: The agent's body, the same in both models (pushes are applied to it).
        self.agent_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "agent")
        if self.agent_body != mujoco.mj_name2id(self.rollout_model, mujoco.mjtObj.mjOBJ_BODY, "agent"):
            raise RuntimeError("the agent's body differs between the scene and the rollout model")
        if not ((self.model.nu, self.model.nv) == (self.rollout_model.nu, self.rollout_model.nv) == (2, 2)):
            raise RuntimeError("the scene and the rollout model must both have the agent's two servos and joints alone")
        self.place_agent(task.start)

    @property
    def centres_xy(self) -> np.ndarray:
        """World (x, y) of every cell centre, by row-major cell index, shape (cells, 2)."""
        return centres_xy(self.arena.grid_size, self.arena.cell_size_m)

    @property
    def start_index(self) -> int:
        """Row-major index of the task's nominal start cell."""
        return cell_index(self.task.start, self.arena.grid_size)

    def place_agent(self, cell: Cell) -> None:
        """Put the agent at rest at a cell centre, with the servo target there."""
        xy = cell_rowcol_to_xy(cell, self.arena.grid_size, self.arena.cell_size_m)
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
        """Overwrite the live state.

        Raises:
            ValueError: If the state does not have :meth:`state_size` entries.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_size(),):
            raise ValueError(f"state must have shape ({self.state_size()},), got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

"""World models for counterfactual rollouts, behind one small interface.

A world model answers: starting from ``base_state`` (a copy of the live MuJoCo state),
if the open-loop plan ``actions`` is executed under the noise of each rollout in
``batch``, does the trace satisfy the ordered visit of ``goal_order``?

* ``mujoco`` — :class:`MujocoRolloutEngine`: real physics through ``mujoco.rollout``
  (C++ threads, no GIL, persistent pool), judged with numpy at every physics step.
* ``mujoco-reference`` — :class:`ReferenceWorldModel`: the straightforward version, one
  Python ``mj_step`` at a time on a ``copy.copy`` of the live ``MjData``, judged by the
  generic LTLf evaluator. Slow; it is the oracle the fast engine is tested against.
* ``grid`` — :class:`GridWorldModel`: the abstract gridworld of the paper, no physics.
  Only used when asked for by name.
"""

from __future__ import annotations

import copy
import os
from typing import Protocol

import mujoco
import mujoco.rollout
import numpy as np

from .config import NoiseConfig
from .errors import ConfigError
from .formal import compress_trace, holds, ordered_visit, ordered_visit_satisfied
from .noise import NoiseBatch, target_cells
from .physics import STATE_SPEC, Physics


class WorldModel(Protocol):
    """What CRUX needs from a world model."""

    name: str

    def success(
        self,
        physics: Physics,
        base_state: np.ndarray,
        actions: np.ndarray,
        goal_order: tuple[str, ...],
        noise: NoiseConfig,
        batch: NoiseBatch,
    ) -> np.ndarray:
        """Success indicator of each rollout, shape (B,) bool."""
        ...

    def close(self) -> None:
        """Release threads and buffers."""
        ...


def _labels_of_cells(physics: Physics, cells: np.ndarray) -> list[frozenset[str]]:
    """The label (set of objects in the agent's cell) of each step."""
    by_cell = {idx: label for label, idx in zip(physics.task.labels, physics.goal_cell_indices(physics.task.labels))}
    return [frozenset((by_cell[int(c)],)) if int(c) in by_cell else frozenset() for c in cells]


def trace_satisfies(physics: Physics, positions: np.ndarray, goal_order: tuple[str, ...]) -> bool:
    """Judge one trajectory of agent positions with the generic LTLf evaluator."""
    labels = _labels_of_cells(physics, physics.cell_indices(positions))
    return holds(ordered_visit(goal_order), compress_trace(labels))


class ReferenceWorldModel:
    """One rollout at a time in Python on a copy of the live data (the naive reference)."""

    name = "mujoco-reference"

    def success(self, physics, base_state, actions, goal_order, noise, batch):  # noqa: D102 - see WorldModel
        targets = target_cells(noise, batch, physics.task.start, np.asarray(actions, dtype=np.int64), physics.arena.grid_size)
        out = np.empty(batch.size, dtype=bool)
        for b in range(batch.size):
            scratch = copy.copy(physics.data)
            positions = physics.run_targets(base_state, targets[b], data=scratch)
            out[b] = trace_satisfies(physics, positions, goal_order)
        return out

    def close(self) -> None:  # noqa: D102
        pass


class GridWorldModel:
    """The paper's abstract gridworld: noise on cells, no physics, visits at action ends."""

    name = "grid"

    def success(self, physics, base_state, actions, goal_order, noise, batch):  # noqa: D102
        g = physics.arena.grid_size
        targets = target_cells(noise, batch, physics.task.start, np.asarray(actions, dtype=np.int64), g)
        cells = targets[..., 0] * g + targets[..., 1]
        return ordered_visit_satisfied(cells, physics.goal_cell_indices(goal_order))

    def close(self) -> None:  # noqa: D102
        pass


class MujocoRolloutEngine:
    """Counterfactual rollouts in real MuJoCo physics at close to MuJoCo's own speed.

    Each call builds the start states (copies of ``base_state`` with the start
    perturbation applied to qpos) and the per-step position targets with numpy, hands
    them to ``mujoco.rollout`` in chunks, and judges every physics step of the returned
    states. Physics stops where the open-loop plan ends, since nothing more can be
    visited after it. The result depends only on each rollout's own noise, never on
    the thread count or chunk size.

    Args:
        nthread: Worker threads; default ``os.cpu_count()``.
        chunk_rollouts: Rollouts per ``mujoco.rollout`` call, which bounds memory.
    """

    name = "mujoco"

    def __init__(self, nthread: int | None = None, chunk_rollouts: int = 1024) -> None:
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread must be at least 1, got {nthread}")
        if chunk_rollouts < 1:
            raise ConfigError(f"chunk_rollouts must be at least 1, got {chunk_rollouts}")
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self.chunk_rollouts = chunk_rollouts
        self._pool: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(nthread=self.nthread)
        self._model: mujoco.MjModel | None = None
        self._datas: list[mujoco.MjData] = []

    def _datas_for(self, model: mujoco.MjModel) -> list[mujoco.MjData]:
        if self._model is not model:
            self._model = model
            self._datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        return self._datas

    def success(self, physics, base_state, actions, goal_order, noise, batch):  # noqa: D102
        if self._pool is None:
            raise RuntimeError("the rollout engine was closed")
        actions = np.asarray(actions, dtype=np.int64)
        targets = target_cells(noise, batch, physics.task.start, actions, physics.arena.grid_size)
        goal_cells = physics.goal_cell_indices(goal_order)
        out = np.empty(batch.size, dtype=bool)
        for lo in range(0, batch.size, self.chunk_rollouts):
            hi = min(lo + self.chunk_rollouts, batch.size)
            out[lo:hi] = self._run_chunk(physics, base_state, targets[lo:hi], goal_cells)
        return out

    def positions(self, physics: Physics, base_state: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Agent (x, y) at the start and after every step of each rollout, shape (B, L * S + 1, 2)."""
        model = physics.model
        steps = physics.arena.steps_per_action
        n_actions = targets.shape[1] - 1
        starts_xy = physics.cells_xy(targets[:, 0])
        initial = np.repeat(np.asarray(base_state, dtype=np.float64)[None, :], len(targets), axis=0)
        qpos = physics.qpos_slice()
        initial[:, qpos] += starts_xy - physics.cell_xy(physics.task.start)
        xy0 = initial[:, qpos].copy()
        if n_actions == 0:
            return xy0[:, None, :]
        control = np.repeat(physics.cells_xy(targets[:, 1:]), steps, axis=1)  # (B, L*S, 2)
        state, _ = self._pool.rollout(
            model, self._datas_for(model), initial, np.ascontiguousarray(control),
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
        )
        return np.concatenate([xy0[:, None, :], state[:, :, qpos]], axis=1)

    def _run_chunk(self, physics: Physics, base_state: np.ndarray, targets: np.ndarray, goal_cells: list[int]) -> np.ndarray:
        xy = self.positions(physics, base_state, targets)
        return ordered_visit_satisfied(physics.cell_indices(xy), goal_cells)

    def close(self) -> None:
        """Shut the thread pool down."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self) -> "MujocoRolloutEngine":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


WORLD_MODELS = ("mujoco", "mujoco-reference", "grid")


def make_world_model(name: str, nthread: int | None = None) -> WorldModel:
    """Build a world model by its name.

    Raises:
        ConfigError: If the name is unknown.
    """
    if name == "mujoco":
        return MujocoRolloutEngine(nthread=nthread)
    if name == "mujoco-reference":
        return ReferenceWorldModel()
    if name == "grid":
        return GridWorldModel()
    raise ConfigError(f"unknown world model {name!r}; choose one of: {', '.join(WORLD_MODELS)}")


__all__ = [
    "GridWorldModel",
    "MujocoRolloutEngine",
    "ReferenceWorldModel",
    "STATE_SPEC",
    "WORLD_MODELS",
    "WorldModel",
    "make_world_model",
    "trace_satisfies",
]

"""World models for counterfactual rollouts, behind one small interface.

A world model answers: starting from ``base_state`` (a copy of the live MuJoCo state),
if each of the open-loop ``plans`` is executed under the noise of each rollout in
``batch``, does the trace satisfy the ordered visit of ``goal_order``? All plans are
scored on the same draws (common random numbers).

* ``mujoco`` - :class:`MujocoBatchEngine`: real physics for every rollout, many
  simulations stepped together by ``mujoco.batch.Batch`` on C++ threads without the
  GIL, targets set between actions with numpy, visits judged at every physics step.
* ``mujoco-reference`` - :class:`ReferenceWorldModel`: the straightforward version, one
  Python ``mj_step`` at a time on a ``copy.copy`` of the live ``MjData``, judged by the
  generic LTLf evaluator. Slow; it is the oracle the fast engine is tested against.
* ``grid`` - :class:`GridWorldModel`: the paper's abstract gridworld, no physics. Only
  used when asked for by name; tests use it as a second oracle.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np

from .config import NoiseConfig
from .errors import ConfigError
from .formal import compress_trace, holds, ordered_visit, ordered_visit_satisfied
from .noise import NoiseBatch, target_cells
from .physics import Physics


class WorldModel(Protocol):
    """What CRUX needs from a world model."""

    name: str

    def evaluate(
        self,
        physics: Physics,
        base_state: np.ndarray,
        plans: Sequence[np.ndarray],
        goal_order: tuple[str, ...],
        noise: NoiseConfig,
        batch: NoiseBatch,
    ) -> np.ndarray:
        """Success of each plan under each rollout's noise, shape (K, B) bool."""
        ...

    def close(self) -> None:
        """Release threads and buffers."""
        ...


def trace_satisfies(physics: Physics, positions: np.ndarray, goal_order: tuple[str, ...]) -> bool:
    """Judge one trajectory of agent positions with the generic LTLf evaluator.

    The label at each step is the set of objects whose cell contains the agent.
    """
    by_cell = dict(zip(physics.goal_cell_indices(physics.task.labels), physics.task.labels))
    labels = [frozenset((by_cell[c],)) if c in by_cell else frozenset() for c in physics.cell_indices(positions).tolist()]
    return holds(ordered_visit(goal_order), compress_trace(labels))


class ReferenceWorldModel:
    """One rollout at a time in Python on a copy of the live data (the naive reference)."""

    name = "mujoco-reference"

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch):  # noqa: D102 - see WorldModel
        out = np.empty((len(plans), batch.size), dtype=bool)
        for k, actions in enumerate(plans):
            targets = target_cells(noise, batch, physics.task.start, np.asarray(actions, dtype=np.int64), physics.arena.grid_size)
            for b in range(batch.size):
                scratch = copy.copy(physics.data)
                positions = physics.run_targets(base_state, targets[b], data=scratch)
                out[k, b] = trace_satisfies(physics, positions, goal_order)
        return out

    def close(self) -> None:  # noqa: D102
        pass


class GridWorldModel:
    """The paper's abstract gridworld: noise on cells, no physics, visits at action ends."""

    name = "grid"

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch):  # noqa: D102
        g = physics.arena.grid_size
        goal_cells = physics.goal_cell_indices(goal_order)
        out = np.empty((len(plans), batch.size), dtype=bool)
        for k, actions in enumerate(plans):
            targets = target_cells(noise, batch, physics.task.start, np.asarray(actions, dtype=np.int64), g)
            out[k] = ordered_visit_satisfied(targets[..., 0] * g + targets[..., 1], goal_cells)
        return out

    def close(self) -> None:  # noqa: D102
        pass


class _Progress:
    """Step-by-step ordered-visit progress of many simulations against one goal."""

    def __init__(self, physics: Physics, goal_order: tuple[str, ...], n: int) -> None:
        g = physics.arena.grid_size
        self.goal_cells = np.array(physics.goal_cell_indices(goal_order), dtype=np.int64)
        self.goal_rc = np.stack([self.goal_cells // g, self.goal_cells % g], axis=1)
        m = len(self.goal_cells)
        # moves still needed after goal j is reached: sum of L1 legs j -> j+1 -> ... -> m-1
        legs = np.abs(np.diff(self.goal_rc, axis=0)).sum(axis=1)
        self.tail = np.zeros(m + 1, dtype=np.int64)
        self.tail[: m - 1] = np.cumsum(legs[::-1])[::-1] if m > 1 else 0
        self.m = m
        self.done = np.zeros(n, dtype=np.int64)  # goals reached so far
        self._padded = np.append(self.goal_cells, -1)  # index m -> no further goal

    def observe(self, ids: np.ndarray, cells: np.ndarray) -> None:
        """Advance progress of simulations ``ids`` through cells (n_ids, steps) in time order."""
        done = self.done[ids]
        for s in range(cells.shape[1]):
            done += cells[:, s] == self._padded[done]
        self.done[ids] = done

    def min_moves(self, ids: np.ndarray, rowcol: np.ndarray) -> np.ndarray:
        """Fewest one-cell moves that could still finish the task from cells ``rowcol``."""
        done = self.done[ids]
        nxt = self.goal_rc[np.minimum(done, self.m - 1)]
        first = np.abs(rowcol - nxt).sum(axis=1)
        return np.where(done >= self.m, 0, first + self.tail[np.minimum(done, self.m)])


class MujocoBatchEngine:
    """Counterfactual rollouts in real MuJoCo physics at close to MuJoCo's own speed.

    All K x B rollouts of a decision are simulations of one ``mujoco.batch.Batch``.
    Each starts from a copy of ``base_state`` with the start perturbation applied to
    qpos; before each action the position targets of the still-running simulations
    are written with numpy, then the batch runs one action's physics steps on its
    threads and records qpos at every step, from which visits are judged.

    A simulation stops costing physics once its outcome is decided: the true goal
    has been satisfied; its open-loop plan has ended; or the agent is settled in a
    cell from which the remaining actions (each moves the target one cell at most)
    are fewer than the moves the unvisited goals still need. Outcomes are the same as
    running every rollout to the end (tested against the reference), and depend only
    on each rollout's own noise, never on the thread count or chunk size.

    Args:
        nthread: Worker threads, including the caller's; default ``os.cpu_count()``.
        max_sims: Simulations per batch; larger decisions run in chunks, bounding memory.
        early_stop: Stop simulating decided rollouts (default True).
    """

    name = "mujoco"

    def __init__(self, nthread: int | None = None, max_sims: int = 4096, early_stop: bool = True) -> None:
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread must be at least 1, got {nthread}")
        if max_sims < 1:
            raise ConfigError(f"max_sims must be at least 1, got {max_sims}")
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self.max_sims = max_sims
        self.early_stop = early_stop
        self._cache: tuple[mujoco.MjModel, int, mujoco.batch.Batch] | None = None
        self.steps_simulated = 0  #: physics steps run so far, for benchmarks
        self._closed = False

    def _batch_for(self, model: mujoco.MjModel, nsim: int) -> mujoco.batch.Batch:
        if self._cache is None or self._cache[0] is not model or self._cache[1] != nsim:
            self._cache = (model, nsim, mujoco.batch.Batch(model, nsim, nthread=self.nthread))
        return self._cache[2]

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch):  # noqa: D102
        if self._closed:
            raise RuntimeError("the rollout engine was closed")
        g = physics.arena.grid_size
        k_plans = len(plans)
        targets = [target_cells(noise, batch, physics.task.start, np.asarray(p, dtype=np.int64), g) for p in plans]
        lengths = np.array([len(p) for p in plans], dtype=np.int64)
        out = np.empty(k_plans * batch.size, dtype=bool)
        # simulation i is rollout i % B of plan i // B
        total = k_plans * batch.size
        for lo in range(0, total, self.max_sims):
            hi = min(lo + self.max_sims, total)
            sims = np.arange(lo, hi)
            plan_of, draw_of = sims // batch.size, sims % batch.size
            out[lo:hi] = self._run(physics, base_state, targets, lengths, plan_of, draw_of, goal_order)[0]
        return out.reshape(k_plans, batch.size)

    def trajectories(self, physics: Physics, base_state: np.ndarray, actions: np.ndarray, noise: NoiseConfig, batch: NoiseBatch) -> np.ndarray:
        """Agent (x, y) at the start and after every step of each rollout of one plan, no early stop.

        Returns:
            Shape (B, L * S + 1, 2).
        """
        targets = [target_cells(noise, batch, physics.task.start, np.asarray(actions, dtype=np.int64), physics.arena.grid_size)]
        sims = np.arange(batch.size)
        return self._run(
            physics, base_state, targets, np.array([len(actions)]), np.zeros_like(sims), sims,
            physics.task.true_order, record=True, early_stop=False,
        )[1]

    def _run(self, physics, base_state, targets, lengths, plan_of, draw_of, goal_order, record=False, early_stop=None):
        early_stop = self.early_stop if early_stop is None else early_stop
        model, arena = physics.model, physics.arena
        n = len(plan_of)
        steps = arena.steps_per_action
        sim = self._batch_for(model, n)
        sim.state[:] = np.asarray(base_state, dtype=np.float64)[None, :]
        qpos, ctrl = sim.bind("qpos"), sim.bind("ctrl")
        # per-simulation target cells, padded to the longest plan with the last target
        l_max = int(lengths.max())
        cells = np.empty((n, l_max + 1, 2), dtype=np.int64)
        for k, t in enumerate(targets):
            mine = plan_of == k
            cells[mine, : t.shape[1]] = t[draw_of[mine]]
            cells[mine, t.shape[1] :] = t[draw_of[mine], -1:]
        length = lengths[plan_of]
        qpos[:, :2] += physics.cells_xy(cells[:, 0]) - physics.cell_xy(physics.task.start)
        progress = _Progress(physics, goal_order, n)
        everyone = np.arange(n)
        progress.observe(everyone, physics.cell_indices(qpos[:, :2])[:, None])
        positions = None
        if record:
            positions = np.full((n, l_max * steps + 1, 2), np.nan)
            positions[:, 0] = qpos[:, :2]
        active = length > 0
        if early_stop:
            active &= progress.done < progress.m
        tol = arena.settle_tolerance_m
        for t in range(l_max):
            ids = np.flatnonzero(active)
            if ids.size == 0:
                break
            goal_xy = physics.cells_xy(cells[ids, t + 1])
            ctrl[ids, :2] = goal_xy
            rec = sim.rollout(steps, record=("qpos",), ids=ids)["qpos"][:, :, :2]
            self.steps_simulated += ids.size * steps
            progress.observe(ids, physics.cell_indices(rec))
            if record:
                positions[ids, 1 + t * steps : 1 + (t + 1) * steps] = rec
            still = length[ids] > t + 1
            if early_stop:
                end_xy = rec[:, -1]
                settled = np.linalg.norm(end_xy - goal_xy, axis=1) <= tol
                here = cells[ids, t + 1]
                hopeless = settled & (progress.min_moves(ids, here) > length[ids] - (t + 1))
                still &= (progress.done[ids] < progress.m) & ~hopeless
            active[ids] = still
        return progress.done >= progress.m, positions

    def close(self) -> None:
        """Release the batch and its threads."""
        self._cache = None
        self._closed = True

    def __enter__(self) -> "MujocoBatchEngine":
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
        return MujocoBatchEngine(nthread=nthread)
    if name == "mujoco-reference":
        return ReferenceWorldModel()
    if name == "grid":
        return GridWorldModel()
    raise ConfigError(f"unknown world model {name!r}; choose one of: {', '.join(WORLD_MODELS)}")

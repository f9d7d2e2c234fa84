"""World models for counterfactual rollouts, behind one small interface.

A world model answers: starting from ``base_state`` (a copy of the live MuJoCo state),
if each of the ``plans`` is executed (open loop, as in the paper, or closed loop; see
:mod:`crux_mj.policies`) under the noise of each rollout in ``batch``, does the trace
satisfy the ordered visit of ``goal_order``? All plans are scored on the same draws
(common random numbers).

* ``mujoco`` - :class:`MujocoBatchEngine`: real physics for every rollout, visits
  judged at every physics step. Rollouts stop once their outcome is decided, and
  rollouts that start in the same cell and execute the same moves share one
  simulation until their moves differ (split from exact state copies): across
  candidates, noise regimes and draws (common random numbers), open and closed loop.
  Shared rollouts, open and closed loop, run in one compiled call
  (:func:`crux_mj.kernels.run_shared`) that steps MuJoCo with its own ``mj_step`` on one
  ``MjData`` per thread (where the bindings' ``libmujoco.so`` is found, i.e. on Linux);
  rollouts whose paths are kept, and every rollout with ``compiled=False`` or without
  sharing, run in ``mujoco.batch.Batch`` on C++ threads without the GIL, their targets
  set between actions with numpy. Both give the same outcomes (tested).
* ``mujoco-reference`` - :class:`ReferenceWorldModel`: the straightforward version, one
  Python ``mj_step`` at a time on a ``copy.copy`` of the live ``MjData``, judged by the
  generic LTLf evaluator. Slow; it is the oracle the fast engine is tested against.
* ``grid`` - :class:`GridWorldModel`: the paper's abstract gridworld, no physics. Only
  used when asked for by name; tests use it as a second oracle.
"""

from __future__ import annotations

import copy
import functools
import os
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np

from .config import NoiseConfig
from .errors import ConfigError
from .formal import compress_trace, holds, ordered_visit
from .grid import OTHER_ACTIONS, cell_xy_to_rowcol, manhattan_table, move_table
from .noise import NoiseBatch, l1_offsets, slipped, start_cells
from .physics import STATE_SPEC, Physics
from .planner import Plan
from .policies import VisitProgress, first_move_table, make_controller


class WorldModel(Protocol):
    """What CRUX needs from a world model.

    A world model may also offer ``evaluate_many(physics, base_state, plans, goal_order,
    runs, closed_loop)``, one result per ``(noise, batch)`` of ``runs``, when it can do
    several runs more cheaply together; :func:`evaluate_many` falls back to one
    ``evaluate`` per run.
    """

    name: str

    def evaluate(
        self,
        physics: Physics,
        base_state: np.ndarray,
        plans: Sequence[Plan],
        goal_order: tuple[str, ...],
        noise: NoiseConfig,
        batch: NoiseBatch,
        closed_loop: bool = False,
    ) -> np.ndarray:
        """Success of each plan under each rollout's noise, shape (K, B) bool."""
        ...

    def close(self) -> None:
        """Release threads and buffers."""
        ...


def evaluate_many(world_model, physics, base_state, plans, goal_order, runs, closed_loop=False) -> list[np.ndarray]:
    """``world_model.evaluate_many``, or one ``evaluate`` per run for a world model that lacks it."""
    if hasattr(world_model, "evaluate_many"):
        return world_model.evaluate_many(physics, base_state, plans, goal_order, runs, closed_loop)
    return OneRunAtATime.evaluate_many(world_model, physics, base_state, plans, goal_order, runs, closed_loop)


class OneRunAtATime:
    """``evaluate_many`` as one ``evaluate`` per run, for world models with nothing to share."""

    def evaluate_many(self, physics, base_state, plans, goal_order, runs, closed_loop=False):
        """One :meth:`evaluate` per ``(noise, batch)`` of ``runs``."""
        return [self.evaluate(physics, base_state, plans, goal_order, noise, batch, closed_loop) for noise, batch in runs]


def trace_satisfies(physics: Physics, positions: np.ndarray, goal_order: tuple[str, ...]) -> bool:
    """Judge one trajectory of agent positions with the generic LTLf evaluator.

    The label at each step is the set of objects whose cell contains the agent.
    """
    by_cell = dict(zip(physics.goal_cell_indices(physics.task.labels), physics.task.labels))
    labels = [frozenset((by_cell[c],)) if c in by_cell else frozenset() for c in physics.cell_indices(positions).tolist()]
    return holds(ordered_visit(goal_order), compress_trace(labels))


def controller_for(physics, plans, plan_of, draw_of, noise, batch, closed_loop):
    """The controller of rollouts ``(plan_of[i], draw_of[i])`` in this arena, over the draws' horizon."""
    return make_controller(
        plans, plan_of, draw_of, physics.task.start, noise, batch, physics.arena.grid_size, closed_loop, batch.horizon
    )


def simulate_single(
    physics: Physics, base_state: np.ndarray, controller, data: mujoco.MjData | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Run the one rollout of ``controller`` with one ``mj_step`` at a time.

    Args:
        physics: The arena.
        base_state: The state to start from (before the start perturbation).
        controller: A controller of a single rollout.
        data: Where to simulate; the live data when omitted.

    Returns:
        Agent (x, y) at the start and after every physics step, shape (T, 2), and the
        cell targets, shape (actions + 1, 2): the perturbed start, then one per action.
    """
    data = physics.data if data is None else data
    start = controller.start_cells()
    mujoco.mj_setState(physics.model, data, physics.shifted_state(base_state, start[0]), STATE_SPEC)
    mujoco.mj_forward(physics.model, data)
    steps = physics.arena.steps_per_action
    ids = np.zeros(1, dtype=np.int64)
    out = [data.qpos[:2].copy()]
    controller.observe(ids, physics.cell_indices(out[0])[None, None])
    here = start.copy()
    targets = [start[0]]
    t = 0
    while t < controller.max_actions and controller.running(t, ids)[0]:
        targets.append(controller.targets(t, ids, here)[0])
        data.ctrl[:2] = physics.cells_xy(targets[-1])
        seg = np.empty((steps, 2))
        for s in range(steps):
            mujoco.mj_step(physics.model, data)
            seg[s] = data.qpos[:2]
        out.extend(seg)
        controller.observe(ids, physics.cell_indices(seg)[None, :])
        here = np.array([cell_xy_to_rowcol(seg[-1], physics.arena.grid_size, physics.arena.cell_size_m)])
        t += 1
    return np.array(out), np.array(targets)


class ReferenceWorldModel(OneRunAtATime):
    """One rollout at a time in Python on a copy of the live data (the naive reference)."""

    name = "mujoco-reference"

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch, closed_loop=False):  # noqa: D102
        out = np.empty((len(plans), batch.size), dtype=bool)
        for k in range(len(plans)):
            for b in range(batch.size):
                ctl = controller_for(physics, plans, np.array([k]), np.array([b]), noise, batch, closed_loop)
                positions, _ = simulate_single(physics, base_state, ctl, data=copy.copy(physics.data))
                out[k, b] = trace_satisfies(physics, positions, goal_order)
        return out

    def close(self) -> None:  # noqa: D102
        pass


class GridWorldModel(OneRunAtATime):
    """The paper's abstract gridworld: noise on cells, no physics, visits at action ends."""

    name = "grid"

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch, closed_loop=False):  # noqa: D102
        g = physics.arena.grid_size
        k, b = len(plans), batch.size
        sims = np.arange(k * b)
        ctl = controller_for(physics, plans, sims // b, sims % b, noise, batch, closed_loop)
        here = ctl.start_cells().copy()
        truth = VisitProgress.shared(physics.goal_cell_indices(goal_order), len(sims), g)
        truth.observe(sims, (here[:, 0] * g + here[:, 1])[:, None])
        ctl.observe(sims, (here[:, 0] * g + here[:, 1])[:, None])
        for t in range(ctl.max_actions):
            ids = sims[ctl.running(t, sims)]
            if ids.size == 0:
                break
            here[ids] = ctl.targets(t, ids, here[ids])
            cells = (here[ids, 0] * g + here[ids, 1])[:, None]
            truth.observe(ids, cells)
            ctl.observe(ids, cells)
        return truth.complete().reshape(k, b)

    def close(self) -> None:  # noqa: D102
        pass


@dataclass(frozen=True)
class _Members:
    """The rollouts of K plans under R regimes on d draws, plan-major: member m is
    plan ``plan[m]`` under regime ``regime[m]`` on draw ``draw[m]``, with that regime's
    ``p_slip[m]`` and perturbed ``start[m]`` cell index."""

    plan: np.ndarray
    regime: np.ndarray
    draw: np.ndarray
    p_slip: np.ndarray
    start: np.ndarray

    @classmethod
    def of(cls, k_plans: int, noises: Sequence[NoiseConfig], draws: NoiseBatch, start, g: int) -> _Members:
        """The members of ``k_plans`` plans under ``noises`` on ``draws``, from the nominal ``start``."""
        r, d = len(noises), draws.size
        plan = np.repeat(np.arange(k_plans), r * d)
        regime = np.tile(np.repeat(np.arange(r), d), k_plans)
        draw = np.tile(np.arange(d), k_plans * r)
        starts = np.stack([start_cells(nz, draws, start, g) for nz in noises]).reshape(r, d, 2)
        p_slip = np.array([nz.p_slip for nz in noises], dtype=np.float64)
        return cls(plan, regime, draw, p_slip[regime], (starts[..., 0] * g + starts[..., 1])[regime, draw])


def _sorted_unique(values: np.ndarray, bound: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(values, return_inverse=True)`` for integers in [0, bound), by marking instead of sorting."""
    seen = np.zeros(bound, dtype=bool)
    seen[values] = True
    rank = np.cumsum(seen) - 1
    return np.flatnonzero(seen), rank[values]


def _split(sim: mujoco.batch.Batch, sim_of: np.ndarray, running: np.ndarray, executed: np.ndarray, n: int, progress, copied):
    """Split simulations whose running members execute different moves.

    Each simulation's members are grouped by executed move; the group of the smallest
    move keeps the simulation, each other group gets a new one (ids from ``n`` on),
    started from an exact copy of the MuJoCo state, of the rows of the
    :class:`VisitProgress` trackers ``progress`` and of the per-simulation arrays
    ``copied``. Per-simulation state that is rewritten before it is next read (commands,
    settled flags) need not be copied. ``sim_of`` is updated for the members
    ``running``. The simulations returned are sorted and unique, as ``Batch.rollout``
    needs: those that stay are below ``n``, the new ones from ``n`` on, in order.

    Returns:
        The simulations to run this action, their executed moves, and the new ``n``.
    """
    key = sim_of[running] * 4 + executed
    groups, group_of = _sorted_unique(key, 4 * n)
    g_sim, g_move = groups // 4, groups % 4
    stays = np.ones(groups.size, dtype=bool)
    stays[1:] = g_sim[1:] != g_sim[:-1]
    extra = np.flatnonzero(~stays)
    new, origin = np.arange(n, n + extra.size), g_sim[extra]
    if extra.size:
        sim.state[new] = sim.state[origin]
        for tracker in progress:
            tracker.copy_rows(new, origin)
        for arr in copied:
            arr[new] = arr[origin]
    target_sim = g_sim.copy()
    target_sim[extra] = new
    sim_of[running] = target_sim[group_of]
    return np.concatenate([g_sim[stays], new]), np.concatenate([g_move[stays], g_move[extra]]), n + extra.size


#: The integer size fields of ``MjModel`` (nq, nv, nbody, ...), read once: two models
#: that agree on all of them have MjData of the same layout.
_LAYOUT_FIELDS: tuple[str, ...] | None = None


#: Each model's layout, computed once: a model's sizes never change, and reading its 98
#: sizes took 36 - 300 us, for every evaluation when a run moves from task to task.
_LAYOUTS: weakref.WeakKeyDictionary[mujoco.MjModel, tuple[int, ...]] = weakref.WeakKeyDictionary()


def _layout(model: mujoco.MjModel) -> tuple[int, ...]:
    """The sizes that fix the layout of ``model``'s MjData."""
    global _LAYOUT_FIELDS
    found = _LAYOUTS.get(model)
    if found is None:
        if _LAYOUT_FIELDS is None:
            _LAYOUT_FIELDS = tuple(a for a in dir(model) if a.startswith("n") and isinstance(getattr(model, a), int))
        found = _LAYOUTS[model] = tuple(getattr(model, a) for a in _LAYOUT_FIELDS)
    return found


@functools.lru_cache(maxsize=1)
def _compiled_modules():
    """numba and :mod:`crux_mj.kernels`, imported on first use (numba takes about 0.4 s to import)."""
    import numba

    from . import kernels

    return numba, kernels


@functools.lru_cache(maxsize=64)
def _start_offsets(radii: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The start offsets of each radius (:func:`crux_mj.noise.l1_offsets`), padded into one array, and their counts."""
    tables = [l1_offsets(r) for r in radii]
    out = np.zeros((len(tables), max(len(t) for t in tables), 2), dtype=np.int64)
    for i, t in enumerate(tables):
        out[i, : len(t)] = t
    return out, np.array([len(t) for t in tables], dtype=np.int64)


@functools.lru_cache(maxsize=64)
def _truth_tables(goal_cells: tuple[int, ...], grid_size: int) -> tuple[np.ndarray, np.ndarray]:
    """One goal sequence's cells in order and the moves still needed after each (:class:`VisitProgress`'s tables)."""
    progress = VisitProgress.shared(goal_cells, 1, grid_size)
    return np.ascontiguousarray(progress._table[0, : len(goal_cells)]), np.ascontiguousarray(progress._tail[0])


@functools.lru_cache(maxsize=64)
def _plan_goal_tables(goals: tuple[tuple[int, ...], ...], grid_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Each plan's subgoal cells in order, padded with -1, and their counts (:class:`VisitProgress`'s tables).

    Raises ValueError, as :class:`VisitProgress` does, for a plan whose subgoals repeat a cell in a row.
    """
    progress = VisitProgress(goals, np.zeros(0, dtype=np.int64), grid_size)
    return np.ascontiguousarray(progress._table), np.ascontiguousarray(progress._m)


_NO_PLAN_GOALS = (np.full((1, 1), -1, dtype=np.int64), np.zeros(1, dtype=np.int64))  # open loop: unused


class MujocoBatchEngine(OneRunAtATime):
    """Counterfactual rollouts in real MuJoCo physics at close to MuJoCo's own speed.

    All K x B rollouts of a decision run in one compiled call that steps MuJoCo itself
    (``compiled``, below), or in one ``mujoco.batch.Batch``. Each starts from a copy of
    ``base_state`` with the start perturbation applied to qpos. In the ``Batch``, before
    each action the position targets of the still-running simulations are written with
    numpy, then the batch runs one action's physics steps on its threads and records
    qpos at every step, from which visits are judged; the compiled call does the same
    for each simulation on a worker's own ``MjData``, with no Python between steps.

    Rollouts whose physics is identical so far share one simulation (``share_prefixes``,
    on by default): under common random numbers, those that start in the same cell and
    have executed the same moves, whichever candidate, noise regime or draw they
    belong to, open or closed loop. A simulation is split from exact
    copies of its state where its rollouts' moves part (see :meth:`_run_shared` and
    :meth:`_run_closed_shared`). Closed-loop rollouts whose paths are kept (for
    recordings) do not share.

    A simulation stops costing physics once its outcome is decided: the true goal
    has been satisfied; its policy has ended (open-loop plan done, closed-loop
    subgoals done, or the horizon reached); or the agent is settled in a cell from
    which the actions left (each moves the target one cell at most) are fewer than
    the moves the unvisited goals still need. Outcomes are the same as running every
    rollout to the end (tested against the reference), and depend only on each
    rollout's own noise, never on the thread count or chunk size.

    Args:
        nthread: Worker threads, including the caller's; default ``os.cpu_count()``.
        max_sims: Simulations per batch; larger decisions run in chunks, bounding memory.
            With sharing on, chunks hold whole noise draws (the rollouts of all K plans and
            all R regimes of a draw), so a chunk has room for at least K x R rollouts even when
            ``max_sims`` is smaller. Rollouts share physics only within a chunk, and each
            chunk ends with a tail of few simulations, which steps less efficiently, so
            fewer chunks are faster: the default holds a reproduction
            task's 7 regimes x 8 candidates x 200 draws (11 200 simulations, about 2 MB of state).
        early_stop: Stop simulating decided rollouts (default True).
        share_prefixes: Simulate rollouts together while their physics agrees (default
            True; see above). Off, every rollout is its own simulation.
        compiled: Run shared rollouts (open loop whose paths are not kept, and closed loop)
            in one compiled call (:func:`crux_mj.kernels.run_shared`), which steps MuJoCo from
            compiled code on one ``MjData`` per thread, with no Python between actions. False: they
            run in ``mujoco.batch.Batch`` with numpy between actions. None (default): the
            compiled call wherever the ``libmujoco`` the bindings loaded is found (Linux), on
            any of numba's thread pools (on its workqueue, one call at a time:
            :func:`crux_mj.kernels.launch_lock`); :attr:`uses_kernel` tells which. Both give
            the same outcomes and simulate the same steps (tested). The first compiled call
            in a process loads the compiled code (about 0.3 s; 10-20 s the first time on a
            machine, when it is compiled).
    """

    name = "mujoco"

    def __init__(
        self,
        nthread: int | None = None,
        max_sims: int = 16384,
        early_stop: bool = True,
        share_prefixes: bool = True,
        compiled: bool | None = None,
    ) -> None:
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread must be at least 1, got {nthread}")
        if max_sims < 1:
            raise ConfigError(f"max_sims must be at least 1, got {max_sims}")
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self.max_sims = max_sims
        self.early_stop = early_stop
        self.share_prefixes = share_prefixes
        self._uses_kernel: bool | None = compiled  # None: decided on first use
        #: the compiled path's MjData per worker thread, for models of one layout
        self._datas: tuple[tuple[int, ...], list[mujoco.MjData], np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._cache: tuple[mujoco.MjModel, int, mujoco.batch.Batch] | None = None
        self._views: tuple[mujoco.batch.Batch, np.ndarray, np.ndarray] | None = None  # a batch's qpos and ctrl
        self.steps_simulated = 0  #: physics steps run so far, for benchmarks
        #: wall time spent inside ``Batch.rollout`` and the compiled kernel, for benchmarks
        self.physics_seconds = 0.0
        #: CPU time of the calling thread inside ``Batch.rollout`` and the compiled kernel,
        #: for benchmarks: the rest of that thread's CPU time is the engine's own Python and numpy
        self.physics_thread_seconds = 0.0
        self._closed = False

    def _batch_for(self, model: mujoco.MjModel, nsim: int) -> mujoco.batch.Batch:
        """A batch of at least ``nsim`` simulations of ``model``; callers run ``ids < nsim`` only.

        One batch serves every task: a new task's model (same layout, other object
        places) is switched in with ``set_models`` (about 0.04 ms, against about 1.3 ms
        for a new batch), and the batch only grows.
        """
        if self._cache is not None and self._cache[1] >= nsim:
            current, size, sim = self._cache
            if current is model:
                return sim
            try:
                sim.set_models(model)
            except mujoco.FatalError:  # another layout (more objects, another grid): build anew
                pass
            else:
                self._cache = (model, size, sim)
                return sim
        size = max(nsim, 1, self._cache[1] if self._cache is not None else 0)  # a batch needs one simulation
        self._cache = (model, size, mujoco.batch.Batch(model, size, nthread=self.nthread))
        return self._cache[2]

    @property
    def uses_kernel(self) -> bool:
        """Whether shared rollouts (open loop without kept paths, and closed loop) run in the compiled kernel (see ``compiled``)."""
        if self._uses_kernel is None:
            kernels = _compiled_modules()[1]
            self._uses_kernel = kernels.mujoco_functions_found()
        return self._uses_kernel

    def _worker_datas(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The compiled path's MjData, one per worker thread, for ``model``.

        They are made once (an MjData costs about 0.7 ms) and reused for every model of the
        same layout: a task's model differs from another's only in where its objects are,
        and ``mj_setState`` overwrites everything a step reads from the data.

        Returns:
            The addresses of ``mj_step``, ``mj_setState`` and ``mj_getState``, and of each
            worker's MjData, its qpos and its ctrl.
        """
        layout = _layout(model)  # computed once per model
        if self._datas is None or self._datas[0] != layout:
            kernels = _compiled_modules()[1]
            datas = [mujoco.MjData(model) for _ in range(self.nthread)]
            self._datas = (
                layout,
                datas,
                kernels.mujoco_functions(),
                np.array([d._address for d in datas], dtype=np.int64),
                np.array([d.qpos.ctypes.data for d in datas], dtype=np.int64),
                np.array([d.ctrl.ctypes.data for d in datas], dtype=np.int64),
            )
        return self._datas[2:]

    def _bound(self, sim: mujoco.batch.Batch) -> tuple[np.ndarray, np.ndarray]:
        """``sim``'s qpos and ctrl: views of its state rows, which neither ``set_models`` nor a call replaces."""
        if self._views is None or self._views[0] is not sim:
            self._views = (sim, sim.bind("qpos"), sim.bind("ctrl"))
        return self._views[1], self._views[2]

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch, closed_loop=False):  # noqa: D102
        return self.evaluate_keeping_paths(physics, base_state, plans, goal_order, noise, batch, 0, closed_loop)[0]

    def evaluate_keeping_paths(
        self,
        physics: Physics,
        base_state: np.ndarray,
        plans: Sequence[Plan],
        goal_order: tuple[str, ...],
        noise: NoiseConfig,
        batch: NoiseBatch,
        keep: int,
        closed_loop: bool = False,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`evaluate`, also returning the paths of the first ``keep`` rollouts of each plan.

        The paths are the physics the engine ran anyway, so keeping them costs memory,
        not simulation. Each holds NaN after the step its outcome was decided.

        Returns:
            Success, shape (K, B), and paths, shape (K, keep, T, 2), or None when ``keep`` is 0.
        """
        if self._closed:
            raise RuntimeError("the rollout engine was closed")
        self._check_horizon(plans, batch, closed_loop)
        k_plans, b = len(plans), batch.size
        keep = min(keep, b)
        if self._shares(plans, closed_loop):
            ok, paths = self._evaluate_shared(physics, base_state, plans, goal_order, [noise], batch, keep, self.early_stop)
            return ok[0], paths
        if self._shares_closed(plans, closed_loop) and not keep:
            return self._evaluate_closed_shared(physics, base_state, plans, goal_order, [noise], batch)[0], None
        total = k_plans * b
        out = np.empty(total, dtype=bool)
        kept: dict[int, np.ndarray] = {}
        # simulation i is rollout i % B of plan i // B
        for lo in range(0, total, self.max_sims):
            sims = np.arange(lo, min(lo + self.max_sims, total))
            ctl = controller_for(physics, plans, sims // b, sims % b, noise, batch, closed_loop)
            record = np.flatnonzero(sims % b < keep) if keep else None
            out[sims], xy = self._run(physics, base_state, ctl, goal_order, self.early_stop, record=record)
            if keep:
                kept.update(zip(sims[record].tolist(), xy))
        if not keep:
            return out.reshape(k_plans, b), None
        width = max(len(p) for p in kept.values())
        paths = np.full((k_plans, keep, width, 2), np.nan)
        for i, xy in kept.items():
            paths[i // b, i % b, : len(xy)] = xy
        return out.reshape(k_plans, b), paths

    def evaluate_many(self, physics, base_state, plans, goal_order, runs, closed_loop=False):
        """:meth:`evaluate` for each ``(noise, batch)`` of ``runs``: one simulation for rollouts with equal physics.

        Runs on the same batch object (the same draws) under different noise regimes
        are simulated together (see :meth:`_run_shared` and :meth:`_run_closed_shared`):
        a draw's regimes share the physics until their start cells or their slips
        differ. Results are exactly those of one :meth:`evaluate` per run (tested). With
        ``share_prefixes`` off it runs one evaluation per run.
        """
        if self._closed:
            raise RuntimeError("the rollout engine was closed")
        for _, batch in runs:
            self._check_horizon(plans, batch, closed_loop)
        shared_closed = self._shares_closed(plans, closed_loop)
        if not (shared_closed or self._shares(plans, closed_loop)):
            return super().evaluate_many(physics, base_state, plans, goal_order, runs, closed_loop)
        out: list[np.ndarray | None] = [None] * len(runs)
        same_draws: dict[int, list[int]] = {}
        for i, (_, batch) in enumerate(runs):
            same_draws.setdefault(id(batch), []).append(i)
        for group in same_draws.values():
            noises, batch = [runs[i][0] for i in group], runs[group[0]][1]
            if shared_closed:
                ok = self._evaluate_closed_shared(physics, base_state, plans, goal_order, noises, batch)
            else:
                ok, _ = self._evaluate_shared(physics, base_state, plans, goal_order, noises, batch, 0, self.early_stop)
            for rho, i in enumerate(group):
                out[i] = ok[rho]
        return out

    def trajectories(
        self, physics: Physics, base_state: np.ndarray, plan: Plan, noise: NoiseConfig, batch: NoiseBatch, closed_loop: bool = False
    ) -> np.ndarray:
        """Agent (x, y) at the start and after every step of each rollout of one plan, no early stop.

        Returns:
            Shape (B, T, 2); rows of rollouts that ended early are padded with NaN.
        """
        return self.rollouts_with_paths(physics, base_state, [plan], noise, batch, closed_loop)[1][0]

    def rollouts_with_paths(
        self,
        physics: Physics,
        base_state: np.ndarray,
        plans: Sequence[Plan],
        noise: NoiseConfig,
        batch: NoiseBatch,
        closed_loop: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Run every plan on every draw to its end, keeping the paths (for recordings).

        Returns:
            Success against the true task, shape (K, B), and agent (x, y) paths, shape
            (K, B, T, 2), padded with NaN after a rollout's policy ended.
        """
        self._check_horizon(plans, batch, closed_loop)
        k, b = len(plans), batch.size
        if self._shares(plans, closed_loop):
            ok, paths = self._evaluate_shared(physics, base_state, plans, physics.task.true_order, [noise], batch, b, False)
            ok = ok[0]
            if paths is None:  # no draws
                paths = np.empty((k, 0, max(p.length for p in plans) * physics.arena.steps_per_action + 1, 2))
            return ok, paths
        sims = np.arange(k * b)
        ctl = controller_for(physics, plans, sims // b, sims % b, noise, batch, closed_loop)
        ok, xy = self._run(physics, base_state, ctl, physics.task.true_order, early_stop=False, record=sims)
        return ok.reshape(k, b), xy.reshape(k, b, *xy.shape[1:])

    def _act(self, sim: mujoco.batch.Batch, ctrl: np.ndarray, ids: np.ndarray, goal_xy: np.ndarray, steps: int) -> np.ndarray:
        """Set the targets of simulations ``ids`` and run one action; agent (x, y) after each step, (n, steps, 2)."""
        ctrl[ids, :2] = goal_xy
        t0, c0 = time.perf_counter(), time.thread_time()
        rec = sim.rollout(steps, record=("qpos",), ids=ids)["qpos"][:, :, :2]
        self.physics_seconds += time.perf_counter() - t0
        self.physics_thread_seconds += time.thread_time() - c0
        self.steps_simulated += ids.size * steps
        return rec

    def _check_horizon(self, plans: Sequence[Plan], batch: NoiseBatch, closed_loop: bool) -> None:
        """Open-loop plans must fit the draws: a rollout needs noise for every action it may take."""
        longest = max((p.length for p in plans), default=0)
        if not closed_loop and longest > batch.horizon:
            raise ValueError(f"the noise draws cover {batch.horizon} actions, fewer than the longest plan's {longest}")

    def _shares_closed(self, plans: Sequence[Plan], closed_loop: bool) -> bool:
        """Whether these rollouts run in :meth:`_run_closed_shared`: closed loop, some plan."""
        return self.share_prefixes and closed_loop and len(plans) > 0

    def _shares(self, plans: Sequence[Plan], closed_loop: bool) -> bool:
        """Whether these rollouts run in :meth:`_run_shared`: open loop, some plan not empty."""
        return self.share_prefixes and not closed_loop and len(plans) > 0 and max(p.length for p in plans) > 0

    def _evaluate_shared(self, physics, base_state, plans, goal_order, noises, batch, keep, early_stop):
        """Open-loop success (R, K, B) under each of the R ``noises`` on the draws of ``batch``.

        Also returns the paths of draws < ``keep`` (K, keep, T, 2), or None; paths are
        kept for a single regime only. Runs in chunks of whole draws.
        """
        r, k_plans, b = len(noises), len(plans), batch.size
        if keep and r != 1:
            raise ValueError("paths are kept for one noise regime at a time")
        out = np.empty((r, k_plans, b), dtype=bool)
        width = max(p.length for p in plans) * physics.arena.steps_per_action + 1
        paths = np.full((k_plans, keep, width, 2), np.nan) if keep else None
        per_chunk = max(1, self.max_sims // (k_plans * r))  # every member of a draw in the same chunk
        for lo in range(0, b, per_chunk):
            hi = min(lo + per_chunk, b)
            draws = slice(lo, hi)  # views, not copies
            ok, xy = self._run_shared(
                physics, base_state, plans, goal_order, noises, batch.subset(draws), early_stop, max(0, min(keep - lo, hi - lo))
            )
            out[:, :, draws] = ok
            if xy is not None:
                paths[:, lo : lo + xy.shape[1]] = xy
        return out, paths

    def _evaluate_closed_shared(self, physics, base_state, plans, goal_order, noises, batch):
        """Closed-loop success (R, K, B) of every plan under each of the R ``noises`` on the draws of ``batch``, in chunks."""
        r, k_plans, b = len(noises), len(plans), batch.size
        out = np.empty((r, k_plans, b), dtype=bool)
        per_chunk = max(1, self.max_sims // max(r * k_plans, 1))
        for lo in range(0, b, per_chunk):
            draws = slice(lo, min(lo + per_chunk, b))
            out[:, :, draws] = self._run_closed_shared(physics, base_state, plans, goal_order, noises, batch.subset(draws))
        return out

    def _first_simulations(self, physics, base_state, k_plans, goal_order, noises, draws):
        """The members of ``k_plans`` plans under ``noises`` on ``draws``, and their first simulations.

        Every member that starts in a cell starts in one simulation (plans, regimes and
        draws alike). The batch has room for one simulation per member (``cap``): a
        simulation is only made for a group of members that leaves another one.

        Returns:
            The members, each member's simulation, the simulations in use ``n``, ``cap``,
            the batch, its qpos and ctrl, the true goal's progress per simulation (its
            first cells seen), and each simulation's cell index.
        """
        g = physics.arena.grid_size
        members = _Members.of(k_plans, noises, draws, physics.task.start, g)
        keys, sim_of = np.unique(members.start, return_inverse=True)
        n, cap = keys.size, members.plan.size
        sim = self._batch_for(physics.model, cap)
        qpos, ctrl = self._bound(sim)
        sim.state[:n] = physics.shifted_state(base_state, np.stack(np.divmod(keys, g), axis=1))
        truth = VisitProgress.shared(physics.goal_cell_indices(goal_order), cap, g)
        here = np.zeros(cap, dtype=np.int64)
        here[:n] = physics.cell_indices(qpos[:n, :2])
        truth.observe(np.arange(n), here[:n, None])
        return members, sim_of, n, cap, sim, qpos, ctrl, truth, here

    def _run_closed_shared(self, physics, base_state, plans, goal_order, noises, draws):
        """Closed-loop rollouts of every plan under every regime on the noise ``draws``, sharing equal physics.

        A rollout is a member (plan, regime, draw); members whose physics is the same so
        far share one simulation. Every member that starts in a cell starts in one
        simulation. Before each action each member's command comes from the physical
        state, as :class:`~crux_mj.policies.ClosedLoopController` gives it (the first
        BFS move from the agent's cell to its plan's next unreached subgoal, so plans
        chasing the same subgoal command alike), its executed move from its own draw
        and regime, and the simulation is split by executed move, the new simulations
        starting from copies of its MuJoCo state (``mjSTATE_INTEGRATION``, exact). Each
        member keeps its own subgoal progress and stops on its own (its subgoals done or
        the horizon reached); a simulation stops once the true goal is met or cannot be
        met in time, or all its members stopped. Outcomes are those of simulating every
        rollout on its own (tested).

        With the compiled kernel in use (:attr:`uses_kernel`), all of it runs in one
        compiled call (:meth:`_run_compiled`).

        Returns:
            Success (R, K, len(draws)).
        """
        if self.uses_kernel:
            return self._run_compiled(physics, base_state, plans, goal_order, noises, draws, self.early_stop, True)
        arena = physics.arena
        g, steps, tol = arena.grid_size, arena.steps_per_action, arena.settle_tolerance_m
        k_plans, r, d, horizon = len(plans), len(noises), draws.size, draws.horizon
        members, sim_of, n, cap, sim, _, ctrl, truth, here = self._first_simulations(
            physics, base_state, k_plans, goal_order, noises, draws
        )
        m_plan, m_rho, m_draw = members.plan, members.regime, members.draw
        progress = VisitProgress([[sg.cell.row * g + sg.cell.col for sg in p.subgoals] for p in plans], m_plan, g)  # per member
        everyone = np.arange(cap)
        progress.observe(everyone, here[sim_of][:, None])
        table, moves, centres = first_move_table(g), move_table(g), physics.centres_xy
        out = np.zeros((r, k_plans, d), dtype=bool)

        def finish(running: np.ndarray, stop: np.ndarray) -> np.ndarray:
            """Record the outcome of the ``stop`` members of ``running``; returns the others."""
            done = running[stop]
            out[m_rho[done], m_plan[done], m_draw[done]] = truth.complete(sim_of[done])
            return running[~stop]

        stop = progress.complete(everyone) | (horizon <= 0)
        if self.early_stop:
            stop |= truth.complete(sim_of)
        running = finish(everyone, stop)
        for t in range(horizon):
            if running.size == 0:
                break
            mine = sim_of[running]
            c = table[here[mine], progress.next_goal(running)]
            command = np.where(c < 0, 0, c)  # as the controller: never reached by a running rollout
            j = m_draw[running]
            executed = slipped(members.p_slip[running], command, draws.slip_u[j, t], draws.choice_u[j, t])
            ids, move, n = _split(sim, sim_of, running, executed, n, (truth,), (here,))
            assert n <= cap, "each simulation keeps at least one member"
            goal_xy = centres[moves[here[ids], move]]
            rec = self._act(sim, ctrl, ids, goal_xy, steps)
            step_cells = physics.cell_indices(rec)
            truth.observe(ids, step_cells)
            here[ids] = step_cells[:, -1]
            rows = np.searchsorted(ids, sim_of[running])  # each running member's row in this action (ids are sorted)
            progress.observe(running, step_cells[rows])
            stop = progress.complete(running) | (t + 1 >= horizon)
            if self.early_stop:
                settled = np.square(rec[:, -1] - goal_xy).sum(axis=1) <= tol * tol
                hopeless = settled & (truth.min_moves(ids, step_cells[:, -1]) > horizon - (t + 1))
                stop |= (truth.complete(ids) | hopeless)[rows]
            running = finish(running, stop)
        return out

    def _run_shared(self, physics, base_state, plans, goal_order, noises, draws, early_stop, keep):
        """Open-loop rollouts of every plan under every regime on the noise ``draws``, sharing equal physics.

        A rollout is a member (plan, regime, draw). Two members have bit-identical physics
        for as long as they start in the same cell and execute the same moves: under
        common random numbers that covers plans that begin with the same actions,
        regimes in which the same actions slip (a slip happens where the draw's uniform
        is below p_slip), and draws that start alike and have not slipped differently.
        So every member that starts in a cell starts in one simulation, and before each
        action a simulation is split by its members' executed moves, the new simulations
        starting from copies of its MuJoCo state (``mjSTATE_INTEGRATION``, exact). A
        member is decided as in :meth:`_run` (goal met, plan ended, or settled with
        fewer actions left than moves needed); a simulation stops costing physics once
        all its members are decided. Outcomes and paths are those of simulating every
        rollout on its own (tested).

        Without paths and with the compiled kernel in use (:attr:`uses_kernel`), all of it
        runs in one compiled call (:meth:`_run_compiled`).

        Returns:
            Success (R, K, len(draws)), and the paths (K, keep, T, 2) of the first
            ``keep`` draws (one regime only) or None.
        """
        if not keep and self.uses_kernel:
            return self._run_compiled(physics, base_state, plans, goal_order, noises, draws, early_stop, False), None
        arena = physics.arena
        steps, tol = arena.steps_per_action, arena.settle_tolerance_m
        k_plans, r, d = len(plans), len(noises), draws.size
        lengths = np.array([p.length for p in plans], dtype=np.int64)
        width = int(lengths.max())
        actions = np.zeros((k_plans, width), dtype=np.int64)
        for k, plan in enumerate(plans):
            actions[k, : plan.length] = plan.actions
        members, sim_of, n, cap, sim, qpos, ctrl, truth, here = self._first_simulations(
            physics, base_state, k_plans, goal_order, noises, draws
        )
        m_plan, m_rho, m_draw = members.plan, members.regime, members.draw
        m_len = lengths[m_plan]
        target = np.empty(cap, dtype=np.int64)  # each simulation's target cell: its start cell to begin with
        target[sim_of] = members.start
        settled = np.zeros(cap, dtype=bool)
        moves, centres = move_table(arena.grid_size), physics.centres_xy
        out = np.zeros((r, k_plans, d), dtype=bool)
        paths = None
        if keep:  # one regime
            shown = np.flatnonzero(m_draw < keep)
            paths = np.full((k_plans, keep, width * steps + 1, 2), np.nan)
            paths[m_plan[shown], m_draw[shown], 0] = qpos[sim_of[shown], :2]

        def decide(running, t):
            """Decide members after ``t`` actions; returns those still running."""
            s = sim_of[running]
            done = truth.complete(s)
            decided = m_len[running] <= t
            if early_stop:
                decided |= done
                look = np.flatnonzero(settled[s] & ~decided)
                if look.size:
                    need = truth.min_moves(s[look], here[s[look]])
                    decided[look] |= m_len[running[look]] - t < need
            won = running[decided & done]
            out[m_rho[won], m_plan[won], m_draw[won]] = True
            return running[~decided]

        running = decide(np.arange(cap), 0)
        for t in range(width):
            if running.size == 0:
                break
            j = m_draw[running]
            cmd = actions[m_plan[running], t]
            executed = slipped(members.p_slip[running], cmd, draws.slip_u[j, t], draws.choice_u[j, t])
            ids, move, n = _split(sim, sim_of, running, executed, n, (truth,), (here, target))
            assert n <= cap, "each simulation keeps at least one member"
            target[ids] = moves[target[ids], move]
            goal_xy = centres[target[ids]]
            rec = self._act(sim, ctrl, ids, goal_xy, steps)
            step_cells = physics.cell_indices(rec)
            truth.observe(ids, step_cells)
            here[ids] = step_cells[:, -1]
            if keep:
                mine = running[m_draw[running] < keep]
                rows = np.searchsorted(ids, sim_of[mine])  # ids are sorted
                paths[m_plan[mine], m_draw[mine], 1 + t * steps : 1 + (t + 1) * steps] = rec[rows]
            settled[ids] = np.square(rec[:, -1] - goal_xy).sum(axis=1) <= tol * tol
            running = decide(running, t + 1)
        return out, paths

    def _run_compiled(self, physics, base_state, plans, goal_order, noises, draws, early_stop, closed_loop):
        """:meth:`_run_shared` without paths, or :meth:`_run_closed_shared`, as one call of :func:`crux_mj.kernels.run_shared`.

        The same members, simulations, splits, physics and decisions; the kernel's
        workers carry simulations from action to action on their own MjData.

        Returns:
            Success (R, K, len(draws)).
        """
        numba, kernels = _compiled_modules()
        arena = physics.arena
        g = arena.grid_size
        k_plans, r, d = len(plans), len(noises), draws.size
        lengths = np.array([p.length for p in plans], dtype=np.int64)
        actions = np.zeros((k_plans, max(1, int(lengths.max()))), dtype=np.int64)
        for k, plan in enumerate(plans):
            actions[k, : plan.length] = plan.actions
        if closed_loop:
            plan_goals, plan_len = _plan_goal_tables(tuple(tuple(sg.cell.row * g + sg.cell.col for sg in p.subgoals) for p in plans), g)
        else:
            plan_goals, plan_len = _NO_PLAN_GOALS
        offsets, n_offsets = _start_offsets(tuple(nz.start_radius for nz in noises))
        goal_cells, tail = _truth_tables(tuple(physics.goal_cell_indices(goal_order)), g)
        base_state = np.ascontiguousarray(base_state, dtype=np.float64)
        if base_state.shape != (physics.state_size(),):  # the kernel writes whole rows of this width
            raise ValueError(f"base_state must have shape ({physics.state_size()},), got {base_state.shape}")
        fns, dps, qpos, ctrl = self._worker_datas(physics.model)
        out = np.zeros((r, k_plans, d), dtype=np.bool_)
        caller_threads = numba.get_num_threads()  # thread-local in numba: restored below
        threads = min(self.nthread, numba.config.NUMBA_NUM_THREADS)  # the work splits by nthread anyway
        if threads != caller_threads:
            numba.set_num_threads(threads)
        start = physics.task.start
        args = (
            fns, physics.model._address, dps, qpos, ctrl, base_state, int(STATE_SPEC), start.row * g + start.col,
            offsets, n_offsets, np.ascontiguousarray(draws.start_u, dtype=np.float64),
            np.array([nz.p_slip for nz in noises], dtype=np.float64), bool(closed_loop), lengths, actions, plan_goals,
            plan_len, first_move_table(g), np.ascontiguousarray(draws.slip_u), np.ascontiguousarray(draws.choice_u),
            OTHER_ACTIONS, move_table(g), physics.centres_xy, goal_cells, tail, manhattan_table(g), arena.steps_per_action,
            g, float(arena.cell_size_m), float(arena.settle_tolerance_m), bool(early_stop), out,
        )
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            with kernels.launch_lock():
                steps = kernels.run_shared(*args)
        finally:
            if threads != caller_threads:
                numba.set_num_threads(caller_threads)
        self.steps_simulated += steps
        self.physics_seconds += time.perf_counter() - t0
        self.physics_thread_seconds += time.thread_time() - c0
        return out

    def _run(self, physics, base_state, ctl, goal_order, early_stop, record=None):
        """Simulate the controller's rollouts; ``record`` lists the simulations whose paths to return."""
        arena = physics.arena
        g = arena.grid_size
        steps = arena.steps_per_action
        start = ctl.start_cells()
        n = len(start)
        sim = self._batch_for(physics.model, n)
        sim.state[:n] = physics.shifted_state(base_state, start)
        qpos, ctrl = self._bound(sim)
        everyone = np.arange(n)
        truth = VisitProgress.shared(physics.goal_cell_indices(goal_order), n, g)
        first = physics.cell_indices(qpos[:n, :2])
        truth.observe(everyone, first[:, None])
        ctl.observe(everyone, first[:, None])
        here = np.stack([first // g, first % g], axis=1)
        positions = None
        if record is not None:
            row_of = np.full(n, -1, dtype=np.int64)
            row_of[record] = np.arange(len(record))
            positions = np.full((len(record), ctl.max_actions * steps + 1, 2), np.nan)
            positions[:, 0] = qpos[record, :2]
        active = ctl.running(0, everyone)
        if early_stop:
            active &= ~truth.complete()
        tol = arena.settle_tolerance_m
        for t in range(ctl.max_actions):
            ids = np.flatnonzero(active)
            if ids.size == 0:
                break
            goal_xy = physics.cells_xy(ctl.targets(t, ids, here[ids]))
            rec = self._act(sim, ctrl, ids, goal_xy, steps)
            cells = physics.cell_indices(rec)
            truth.observe(ids, cells)
            ctl.observe(ids, cells)
            here[ids, 0], here[ids, 1] = cells[:, -1] // g, cells[:, -1] % g
            if record is not None:
                rows = row_of[ids]
                mine = rows >= 0
                positions[rows[mine], 1 + t * steps : 1 + (t + 1) * steps] = rec[mine]
            still = ctl.running(t + 1, ids)
            if early_stop:
                settled = np.square(rec[:, -1] - goal_xy).sum(axis=1) <= tol * tol
                hopeless = settled & (truth.min_moves(ids, cells[:, -1]) > ctl.actions_left(t, ids))
                still &= ~truth.complete(ids) & ~hopeless
            active[ids] = still
        return truth.complete(), positions

    def close(self) -> None:
        """Release the batch and its threads."""
        self._cache = self._views = self._datas = None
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

"""World models for counterfactual rollouts, behind one small interface.

A world model answers: starting from ``base_state`` (a copy of the live MuJoCo state),
if each of the ``plans`` is executed (open loop, as in the paper, or closed loop; see
:mod:`crux_mj.policies`) under the noise of each rollout in ``batch``, does the trace
satisfy the ordered visit of ``goal_order``? All plans are scored on the same draws
(common random numbers).

* ``mujoco`` - :class:`MujocoBatchEngine`: real physics for every rollout, many
  simulations stepped together by ``mujoco.batch.Batch`` on C++ threads without the
  GIL, targets set between actions with numpy, visits judged at every physics step.
  Rollouts stop once their outcome is decided, and open-loop plans that begin with
  the same actions share one simulation until they differ (same noise draw, so the
  same physics; split from exact state copies).
* ``mujoco-reference`` - :class:`ReferenceWorldModel`: the straightforward version, one
  Python ``mj_step`` at a time on a ``copy.copy`` of the live ``MjData``, judged by the
  generic LTLf evaluator. Slow; it is the oracle the fast engine is tested against.
* ``grid`` - :class:`GridWorldModel`: the paper's abstract gridworld, no physics. Only
  used when asked for by name; tests use it as a second oracle.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np

from .config import NoiseConfig
from .errors import ConfigError
from .formal import compress_trace, holds, ordered_visit
from .grid import OTHER_ACTIONS, cell_xy_to_rowcol, move_table
from .noise import NoiseBatch, start_cells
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
class _RegimeStarts:
    """How R noise regimes on the same draws begin, and in which of them a draw slips.

    Attributes:
        p_sorted: The regimes' p_slip, ascending.
        slipping: ``[i]``: the member bits of the regimes whose p_slip exceeds the i smallest.
        start_rc: (n, 2) start cell of each first simulation: one per draw and distinct start cell.
        start_idx: (n,) the same as cell indices.
        draw: (n,) the draw of each first simulation.
        members: (n,) the member bits it starts with: those of every regime that starts there.
    """

    p_sorted: np.ndarray
    slipping: np.ndarray
    start_rc: np.ndarray
    start_idx: np.ndarray
    draw: np.ndarray
    members: np.ndarray

    @classmethod
    def of(cls, noises: Sequence[NoiseConfig], draws: NoiseBatch, start, g: int, regime_bits: np.ndarray) -> _RegimeStarts:
        """Group the regimes ``noises``, whose members are ``regime_bits``, on ``draws`` from the nominal ``start``."""
        r, d = len(noises), draws.size
        p_slip = np.array([nz.p_slip for nz in noises])
        by_p = np.argsort(p_slip, kind="stable")
        slipping = np.zeros(r + 1, dtype=np.uint64)
        for i in range(r - 1, -1, -1):
            slipping[i] = slipping[i + 1] | regime_bits[by_p[i]]
        starts = np.stack([start_cells(nz, draws, start, g) for nz in noises])  # (R, d, 2)
        start_idx = starts[..., 0] * g + starts[..., 1]
        leader = np.repeat(np.arange(r)[:, None], d, axis=1)  # (R, d): the first regime with this start
        for rho in range(1, r):
            for q in range(rho):
                leader[rho, (leader[rho] == rho) & (start_idx[q] == start_idx[rho])] = q
        is_leader = leader == np.arange(r)[:, None]
        lead_rho, lead_j = np.nonzero(is_leader)  # regime-major: with one regime, simulation j is draw j
        sim_of = np.full((r, d), -1, dtype=np.int64)
        sim_of[is_leader] = np.arange(lead_j.size)
        members = np.zeros(lead_j.size, dtype=np.uint64)
        np.bitwise_or.at(members, sim_of[leader, np.arange(d)[None, :]].ravel(), np.repeat(regime_bits, d))
        return cls(p_slip[by_p], slipping, starts[lead_rho, lead_j], start_idx[lead_rho, lead_j], lead_j, members)

    def slipping_at(self, u: np.ndarray) -> np.ndarray:
        """The member bits of the regimes in which uniforms ``u`` slip: p_slip > u, as :func:`noise.slipped`."""
        return self.slipping[np.searchsorted(self.p_sorted, u, side="right")]


class MujocoBatchEngine:
    """Counterfactual rollouts in real MuJoCo physics at close to MuJoCo's own speed.

    All K x B rollouts of a decision are simulations of one ``mujoco.batch.Batch``.
    Each starts from a copy of ``base_state`` with the start perturbation applied to
    qpos; before each action the controller gives the position targets of the
    still-running simulations, written with numpy, then the batch runs one action's
    physics steps on its threads and records qpos at every step, from which visits
    are judged.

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
            Open-loop chunks hold whole noise draws (all K plans of all regimes of a
            draw), so a chunk has at least K x R simulations even when ``max_sims`` is
            smaller. Each chunk ends with a tail of few simulations, which steps less
            efficiently, so fewer chunks are faster: the default holds a reproduction
            task's 7 regimes x 8 candidates x 200 draws (11 200 simulations, about 2 MB of state).
        early_stop: Stop simulating decided rollouts (default True).
        share_prefixes: Simulate the common action prefix of open-loop plans once per
            noise draw, and in :meth:`evaluate_many` the regimes of a draw together while
            their physics agrees, open and closed loop (default True; see
            :meth:`_run_shared` and :meth:`_run_closed_shared`). Off, every rollout is
            its own simulation.
    """

    name = "mujoco"

    def __init__(
        self, nthread: int | None = None, max_sims: int = 16384, early_stop: bool = True, share_prefixes: bool = True
    ) -> None:
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread must be at least 1, got {nthread}")
        if max_sims < 1:
            raise ConfigError(f"max_sims must be at least 1, got {max_sims}")
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self.max_sims = max_sims
        self.early_stop = early_stop
        self.share_prefixes = share_prefixes
        self._cache: tuple[mujoco.MjModel, int, mujoco.batch.Batch] | None = None
        self.steps_simulated = 0  #: physics steps run so far, for benchmarks
        self.physics_seconds = 0.0  #: wall time spent inside ``Batch.rollout``, for benchmarks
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
        if closed_loop and self.share_prefixes and plans and not keep:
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
        """:meth:`evaluate` for each ``(noise, batch)`` of ``runs``: one simulation for members with equal physics.

        Runs on the same batch object (the same draws) under different noise regimes
        are simulated together (see :meth:`_run_shared`): a draw's regimes share the
        physics until their start cells or their slips differ. Results are exactly
        those of one :meth:`evaluate` per run (tested). Closed loop shares the regimes
        of one plan at a time. With ``share_prefixes`` off, or open loop with more than
        64 plans, it runs one evaluation per run.
        """
        if self._closed:
            raise RuntimeError("the rollout engine was closed")
        for _, batch in runs:
            self._check_horizon(plans, batch, closed_loop)
        if closed_loop and self.share_prefixes and runs and plans:
            return self._closed_loop_many(physics, base_state, plans, goal_order, runs)
        if not self._shares(plans, closed_loop):
            return OneRunAtATime.evaluate_many(self, physics, base_state, plans, goal_order, runs, closed_loop)
        out: list[np.ndarray | None] = [None] * len(runs)
        same_draws: dict[int, list[int]] = {}
        for i, (_, batch) in enumerate(runs):
            same_draws.setdefault(id(batch), []).append(i)
        per_sim = 64 // len(plans)  # regimes whose members fit the 64 bits of a simulation
        for group in same_draws.values():
            for lo in range(0, len(group), per_sim):
                part = group[lo : lo + per_sim]
                noises = [runs[i][0] for i in part]
                ok, _ = self._evaluate_shared(physics, base_state, plans, goal_order, noises, runs[part[0]][1], 0, self.early_stop)
                for rho, i in enumerate(part):
                    out[i] = ok[rho]
        return out

    def _closed_loop_many(self, physics, base_state, plans, goal_order, runs):
        """Closed-loop :meth:`evaluate_many`: all plans and regimes of each batch of draws together."""
        out: list[np.ndarray | None] = [None] * len(runs)
        same_draws: dict[int, list[int]] = {}
        for i, (_, batch) in enumerate(runs):
            same_draws.setdefault(id(batch), []).append(i)
        for group in same_draws.values():
            ok = self._evaluate_closed_shared(physics, base_state, plans, goal_order, [runs[i][0] for i in group], runs[group[0]][1])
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
        t0 = time.perf_counter()
        rec = sim.rollout(steps, record=("qpos",), ids=ids)["qpos"][:, :, :2]
        self.physics_seconds += time.perf_counter() - t0
        self.steps_simulated += ids.size * steps
        return rec

    def _check_horizon(self, plans: Sequence[Plan], batch: NoiseBatch, closed_loop: bool) -> None:
        """Open-loop plans must fit the draws: a rollout needs noise for every action it may take."""
        longest = max((p.length for p in plans), default=0)
        if not closed_loop and longest > batch.horizon:
            raise ValueError(f"the noise draws cover {batch.horizon} actions, fewer than the longest plan's {longest}")

    def _shares(self, plans: Sequence[Plan], closed_loop: bool) -> bool:
        """Whether these rollouts run with shared prefixes: open loop, 1..64 non-empty plans (one bit each)."""
        return self.share_prefixes and not closed_loop and 0 < len(plans) <= 64 and max(p.length for p in plans) > 0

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
            draws = np.arange(lo, min(lo + per_chunk, b))
            ok, xy = self._run_shared(
                physics, base_state, plans, goal_order, noises, batch.subset(draws), early_stop, max(0, min(keep - lo, len(draws)))
            )
            out[:, :, draws] = ok
            if xy is not None:
                paths[:, lo : lo + xy.shape[1]] = xy
        return out, paths

    def _run_shared(self, physics, base_state, plans, goal_order, noises, draws, early_stop, keep):
        """Open-loop rollouts of every plan under every regime on the noise ``draws``, sharing equal physics.

        Under common random numbers, rollout j of every plan and every regime uses the
        same uniforms. Two of them therefore have bit-identical physics for as long as
        their start cells and their executed moves agree: plans that begin with the same
        actions, and regimes that draw the same start and in which the same actions slip
        (a slip happens where the uniform is below p_slip, so regimes differ only on
        draws between their p_slips). Each simulation carries a set of members, pairs
        (regime, plan) of one draw, as the bits ``regime * K + plan`` of a uint64: it
        starts with every member that starts in its cell, and before an action whose
        executed move differs among its members it is split, the new simulations
        starting from copies of its MuJoCo state (``mjSTATE_INTEGRATION``, exact). A
        member's outcome is decided as in :meth:`_run` (goal met, plan ended, or settled
        with fewer actions left than moves needed); a simulation stops once all its
        members are decided. Outcomes and paths are those of simulating every member on
        its own (tested), at about half the physics for the paper's candidate sets.

        Returns:
            Success (R, K, len(draws)), and the paths (K, keep, T, 2) of the first ``keep`` draws or None.
        """
        arena = physics.arena
        g, steps, tol = arena.grid_size, arena.steps_per_action, arena.settle_tolerance_m
        k_plans, d, r = len(plans), draws.size, len(noises)
        if r * k_plans > 64:
            raise ValueError(f"{r} regimes x {k_plans} plans do not fit the 64 member bits of a simulation")
        lengths = np.array([p.length for p in plans], dtype=np.int64)
        width = int(lengths.max())
        bit = np.left_shift(np.uint64(1), np.arange(k_plans, dtype=np.uint64))  # plan k's bit (regime 0)
        # by_action[t, a]: the plans whose action t is a; slips[t, c, a]: those whose
        # action t becomes a when it slips with choice c; ended[t]: the plans of t
        # actions or fewer. Built for regime 0, then repeated for every regime.
        by_action = np.zeros((width, 4), dtype=np.uint64)
        slips = np.zeros((width, 3, 4), dtype=np.uint64)
        for k, plan in enumerate(plans):
            for t, a in enumerate(plan.actions):
                by_action[t, a] |= bit[k]
                for c in range(3):
                    slips[t, c, OTHER_ACTIONS[a, c]] |= bit[k]
        order = np.argsort(lengths, kind="stable")
        by_length = lengths[order]
        shorter_than = np.zeros(k_plans + 1, dtype=np.uint64)  # [i]: the i shortest plans
        shorter_than[1:] = np.bitwise_or.accumulate(bit[order])
        ended = shorter_than[np.searchsorted(by_length, np.arange(width + 1), side="right")]  # [t]: lengths <= t
        # a mask of plans times `every` is that mask in every regime (the copies do not overlap)
        every = np.uint64(sum(1 << (rho * k_plans) for rho in range(r)))
        by_action, slips, shorter_than, ended = (m * every for m in (by_action, slips, shorter_than, ended))
        all_plans = int(np.bitwise_or.reduce(bit))
        regime_bits = np.array([all_plans << (rho * k_plans) for rho in range(r)], dtype=np.uint64)
        regimes = _RegimeStarts.of(noises, draws, physics.task.start, g, regime_bits)
        n = regimes.draw.size  # simulations in use
        moves = move_table(g)
        centres = physics.cells_xy(np.stack(np.divmod(np.arange(g * g), g), axis=1))
        cap = r * k_plans * d  # every simulation holds at least one member, each member in one simulation
        sim = self._batch_for(physics.model, cap)
        qpos, ctrl = sim.bind("qpos"), sim.bind("ctrl")
        sim.state[:n] = physics.shifted_state(base_state, regimes.start_rc)
        target = np.empty(cap, dtype=np.int64)  # each simulation's current target cell index
        target[:n] = regimes.start_idx
        draw_of = np.empty(cap, dtype=np.int64)  # local draw index of each simulation
        draw_of[:n] = regimes.draw
        members = np.zeros(cap, dtype=np.uint64)
        members[:n] = regimes.members
        truth = VisitProgress.shared(physics.goal_cell_indices(goal_order), cap, g)
        first = physics.cell_indices(qpos[:n, :2])
        truth.observe(np.arange(n), first[:, None])
        here = np.zeros(cap, dtype=np.int64)  # each simulation's physical cell index
        here[:n] = first
        out = np.zeros((r, k_plans, d), dtype=bool)
        paths = None
        if keep:  # one regime: simulation j is draw j
            paths = np.full((k_plans, keep, width * steps + 1, 2), np.nan)
            paths[:, :, 0] = qpos[:keep, :2]

        def members_of(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """(row, member bit) of every member bit set in ``masks``."""
            bits = np.unpackbits(masks.astype("<u8").view(np.uint8).reshape(-1, 8), axis=1, bitorder="little")
            return np.nonzero(bits[:, : r * k_plans])

        def decide(ids, t, settled=None):
            """Decide the members of simulations ``ids`` after ``t`` actions; returns the simulations still running."""
            mine = members[ids]
            done = truth.complete(ids)
            decided = np.full(len(ids), ended[t], dtype=np.uint64)
            if early_stop:
                decided[done] = ~np.uint64(0)  # the goal is met: every member succeeds
                if settled is not None:
                    # settled with fewer actions left than moves needed: those members fail
                    look = np.flatnonzero(settled & ~done)
                    need = truth.min_moves(ids[look], here[ids[look]])  # here: cell indices
                    # the plans with lengths - t < need are the first of them by length
                    decided[look] |= shorter_than[np.searchsorted(by_length, need + t)]
            decided &= mine
            won = np.flatnonzero(done & (decided != 0))
            if won.size:
                rows, bits = members_of(decided[won])
                out[bits // k_plans, bits % k_plans, draw_of[ids[won[rows]]]] = True
            mine &= ~decided
            members[ids] = mine
            return ids[mine != 0]

        alive = decide(np.arange(n), 0)
        for t in range(width):
            if alive.size == 0:
                break
            # Split before action t where members execute different moves: the group of
            # the smallest move stays, the others move to fresh simulations.
            j = draw_of[alive]
            slip = regimes.slipping_at(draws.slip_u[j, t])
            choice = np.minimum((draws.choice_u[j, t] * 3).astype(np.int64), 2)
            groups = (by_action[t][:, None] & ~slip) | (slips[t][choice].T & slip)
            groups &= members[alive]  # (4, m): the members of each simulation by executed move
            present = groups != 0
            stay = np.argmax(present, axis=0)
            members[alive] = groups[stay, np.arange(alive.size)]
            present[stay, np.arange(alive.size)] = False
            act, src = np.nonzero(present)
            executed = stay
            if src.size:
                new = np.arange(n, n + src.size)
                n += src.size
                origin = alive[src]
                members[new] = groups[act, src]
                draw_of[new] = draw_of[origin]
                truth.done[new] = truth.done[origin]
                here[new] = here[origin]
                target[new] = target[origin]
                sim.state[new] = sim.state[origin]
                ids = np.concatenate([alive, new])
                executed = np.concatenate([stay, act])
            else:
                ids = alive
            target[ids] = moves[target[ids], executed]
            goal_xy = centres[target[ids]]
            rec = self._act(sim, ctrl, ids, goal_xy, steps)
            step_cells = physics.cell_indices(rec)
            truth.observe(ids, step_cells)
            here[ids] = step_cells[:, -1]
            if keep:
                shown = np.flatnonzero(draw_of[ids] < keep)
                rows, ks = members_of(members[ids[shown]])
                paths[ks, draw_of[ids[shown[rows]]], 1 + t * steps : 1 + (t + 1) * steps] = rec[shown[rows]]
            settled = np.square(rec[:, -1] - goal_xy).sum(axis=1) <= tol * tol
            alive = decide(ids, t + 1, settled if early_stop else None)
        return out, paths

    def _evaluate_closed_shared(self, physics, base_state, plans, goal_order, noises, batch):
        """Closed-loop success (R, K, B) of every plan under each of the R ``noises`` on the draws of ``batch``, in chunks."""
        r, k_plans, b = len(noises), len(plans), batch.size
        out = np.empty((r, k_plans, b), dtype=bool)
        per_chunk = max(1, self.max_sims // max(r * k_plans, 1))
        for lo in range(0, b, per_chunk):
            draws = np.arange(lo, min(lo + per_chunk, b))
            out[:, :, draws] = self._run_closed_shared(physics, base_state, plans, goal_order, noises, batch.subset(draws))
        return out

    def _run_closed_shared(self, physics, base_state, plans, goal_order, noises, draws):
        """Closed-loop rollouts of every plan under every regime on the noise ``draws``, sharing equal physics.

        A rollout is a member (plan, regime, draw); members whose physics is the same so
        far share one simulation. Under common random numbers that is every member of a
        plan that starts in the same cell, until their moves differ: the command comes
        from the physical state, as :class:`~crux_mj.policies.ClosedLoopController` gives
        it (the first BFS move from the agent's cell to the plan's next unreached
        subgoal), so it is the same for every member of a simulation, and the executed
        move differs only where one member's draw slips and another's does not, or slips
        another way. Before each action a simulation is split by executed move, the new
        simulations starting from copies of its MuJoCo state (``mjSTATE_INTEGRATION``,
        exact). Members of one simulation share progress, stopping and outcome. Outcomes
        are those of simulating every rollout on its own (tested).

        Returns:
            Success (R, K, len(draws)).
        """
        arena = physics.arena
        g, steps, tol = arena.grid_size, arena.steps_per_action, arena.settle_tolerance_m
        k_plans, r, d, horizon = len(plans), len(noises), draws.size, draws.horizon
        cells = g * g
        p_slip = np.array([nz.p_slip for nz in noises])
        starts = np.stack([start_cells(nz, draws, physics.task.start, g) for nz in noises])  # (R, d, 2)
        # members, plan-major: member m is plan m_plan[m] under regime m_rho[m] on draw m_draw[m]
        m_plan = np.repeat(np.arange(k_plans), r * d)
        m_rho = np.tile(np.repeat(np.arange(r), d), k_plans)
        m_draw = np.tile(np.arange(d), k_plans * r)
        m_start = (starts[..., 0] * g + starts[..., 1])[m_rho, m_draw]
        # the first simulations: one per plan and start cell
        keys, sim_of = np.unique(m_plan * cells + m_start, return_inverse=True)
        n = keys.size  # simulations in use
        cap = m_plan.size  # every simulation holds at least one member, each member in one simulation
        sim = self._batch_for(physics.model, cap)
        qpos, ctrl = sim.bind("qpos"), sim.bind("ctrl")
        sim.state[:n] = physics.shifted_state(base_state, np.stack(np.divmod(keys % cells, g), axis=1))
        truth = VisitProgress.shared(physics.goal_cell_indices(goal_order), cap, g)
        plan_of = np.zeros(cap, dtype=np.int64)
        plan_of[:n] = keys // cells
        progress = VisitProgress([[sg.cell.row * g + sg.cell.col for sg in p.subgoals] for p in plans], plan_of, g)
        first = physics.cell_indices(qpos[:n, :2])
        everyone = np.arange(n)
        truth.observe(everyone, first[:, None])
        progress.observe(everyone, first[:, None])
        here = np.zeros(cap, dtype=np.int64)  # each simulation's physical cell index
        here[:n] = first
        command = np.zeros(cap, dtype=np.int64)
        stopped = np.zeros(cap, dtype=bool)
        table, moves = first_move_table(g), move_table(g)
        centres = physics.cells_xy(np.stack(np.divmod(np.arange(cells), g), axis=1))
        out = np.zeros((r, k_plans, d), dtype=bool)

        def finish(running: np.ndarray) -> np.ndarray:
            """Record the outcome of the members of stopped simulations; returns the members still running."""
            over = stopped[sim_of[running]]
            done = running[over]
            out[m_rho[done], m_plan[done], m_draw[done]] = truth.complete(sim_of[done])
            return running[~over]

        stop = progress.complete(everyone) | (horizon <= 0)
        if self.early_stop:
            stop |= truth.complete(everyone)
        stopped[everyone[stop]] = True
        running = finish(np.arange(cap))
        for t in range(horizon):
            if running.size == 0:
                break
            mine = sim_of[running]
            alive = np.unique(mine)
            c = table[here[alive], progress.next_goal(alive)]
            command[alive] = np.where(c < 0, 0, c)  # as the controller: never reached by a running rollout
            j = m_draw[running]
            choice = np.minimum((draws.choice_u[j, t] * 3).astype(np.int64), 2)
            cmd = command[mine]
            executed = np.where(draws.slip_u[j, t] < p_slip[m_rho[running]], OTHER_ACTIONS[cmd, choice], cmd)
            # split by executed move: a simulation's first group stays, the others move to fresh ones
            groups, group_of = np.unique(mine * 4 + executed, return_inverse=True)
            g_sim, g_move = groups // 4, groups % 4
            stays = np.ones(groups.size, dtype=bool)
            stays[1:] = g_sim[1:] != g_sim[:-1]
            extra = np.flatnonzero(~stays)
            target_sim = g_sim.copy()
            ids, move = g_sim[stays], g_move[stays]
            if extra.size:
                new = np.arange(n, n + extra.size)
                n += extra.size
                origin = g_sim[extra]
                target_sim[extra] = new
                truth.done[new] = truth.done[origin]
                progress.done[new] = progress.done[origin]
                progress.goal_of[new] = progress.goal_of[origin]
                here[new] = here[origin]
                sim.state[new] = sim.state[origin]
                ids, move = np.concatenate([ids, new]), np.concatenate([move, g_move[extra]])
            sim_of[running] = target_sim[group_of]
            goal_xy = centres[moves[here[ids], move]]
            rec = self._act(sim, ctrl, ids, goal_xy, steps)
            step_cells = physics.cell_indices(rec)
            truth.observe(ids, step_cells)
            progress.observe(ids, step_cells)
            here[ids] = step_cells[:, -1]
            stop = progress.complete(ids) | (t + 1 >= horizon)
            if self.early_stop:
                settled = np.square(rec[:, -1] - goal_xy).sum(axis=1) <= tol * tol
                hopeless = settled & (truth.min_moves(ids, step_cells[:, -1]) > horizon - (t + 1))
                stop |= truth.complete(ids) | hopeless
            stopped[ids[stop]] = True
            running = finish(running)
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
        qpos, ctrl = sim.bind("qpos"), sim.bind("ctrl")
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

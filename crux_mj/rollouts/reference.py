"""Rollouts one ``mj_step`` at a time in Python: the live episode's execution, and the test oracle.

:func:`simulate` runs one rollout of a request on a given ``MjData`` of the full scene,
by the rules of :mod:`crux_mj.rollouts.rules`, to the end of its policy (no early stop),
keeping every physics step. The live episode executes its plan with it on the live data;
``mujoco-reference`` (:class:`ReferenceWorldModel`) runs every rollout of a request with it
on a copy of the live data. Slow; it is what the compiled kernel is tested against.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from ..config import DYNAMICS_FIELDS
from ..world.grid import cells_of
from ..world.noise import l1_offsets
from ..world.physics import STATE_SPEC, check_stable, clear_instabilities, with_dynamics
from .request import OpenLoop, RolloutRequest, RolloutResult
from .rules import (
    command,
    dynamics_factor,
    executed_move,
    next_target,
    policy_over,
    push_force,
    push_start,
    start_cell,
    start_state,
    table_row,
)


@dataclass(frozen=True)
class Trajectory:
    """One rollout.

    Attributes:
        positions: Agent (x, y) at the start and after every physics step, (samples, 2).
        targets: Cell index of the perturbed start, then of each action's target, (actions + 1,).
        accepted: Each judge's verdict, bool (judges,).
        commanded: The move the policy commanded before each action, (actions,).
        executed: The move executed (another one where the action slipped), (actions,).
    """

    positions: np.ndarray
    targets: np.ndarray
    accepted: np.ndarray
    commanded: np.ndarray
    executed: np.ndarray


def simulate(request: RolloutRequest, k: int, rho: int, d: int, data: mujoco.MjData) -> Trajectory:
    """Rollout (policy ``k``, regime ``rho``, draw ``d``) of ``request``, stepped on ``data`` (of the full scene).

    Raises:
        SimulationUnstableError: If MuJoCo blew up during it.

    A regime that varies the dynamics steps a copy of the scene's model with the draw's (:func:`dynamics_factor`).
    """
    physics, policy, regime = request.physics, request.policies[k], request.regimes[rho]
    arena = physics.arena
    g, size = arena.grid_size, arena.cell_size_m
    draws = request.draws
    model = physics.model
    if regime.varies_dynamics:
        spreads = [getattr(regime, name) for name in DYNAMICS_FIELDS]
        factors = tuple(dynamics_factor(u, s) for u, s in zip(draws.dynamics_u[d], spreads))
        model = with_dynamics(model, physics.agent_body, factors)
    offsets = l1_offsets(regime.start_radius)
    start = start_cell(physics.start_index, draws.start_u[d], offsets, len(offsets), g)
    state = start_state(
        np.asarray(request.base_state, dtype=np.float64), physics.centres_xy, physics.start_index, start
    )
    clear_instabilities(data)
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    mujoco.mj_forward(model, data)
    closed = not isinstance(policy, OpenLoop)
    here = int(cells_of(data.qpos[None, :2], g, size)[0])
    judges = [a.start(here) for a in request.judges]
    own = policy.automaton.start(here) if closed else 0
    positions, targets, moves = [data.qpos[:2].copy()], [start], []
    limit, t = int(request.limits[k]), 0
    while not policy_over(t, limit, closed, closed and bool(policy.automaton.accepting[own])):
        first = int(policy.moves[table_row(t, len(policy.moves)), own, here]) if closed else -1
        commanded = command(closed, 0 if closed else policy.actions[t], first)
        move = executed_move(commanded, draws.slip_u[d, t], draws.choice_u[d, t], regime.p_slip)
        moves.append((commanded, move))
        targets.append(next_target(closed, targets[-1], here, move, g))
        data.ctrl[:2] = physics.centres_xy[targets[-1]]
        push = push_force(draws.push_u[d, t], draws.angle_u[d, t], regime.push_rate, regime.push_newtons)
        on = push_start(draws.push_u[d, t], regime.push_rate, arena.steps_per_action)
        segment = np.empty((arena.steps_per_action, 2))
        for s in range(arena.steps_per_action):
            data.xfrc_applied[physics.agent_body, :2] = push if on <= s < on + arena.push_steps else (0.0, 0.0)
            mujoco.mj_step(model, data)
            segment[s] = data.qpos[:2]
        data.xfrc_applied[physics.agent_body, :2] = 0.0
        positions.extend(segment)
        cells = cells_of(segment, g, size).tolist()  # run() reads each cell change once
        judges = [a.run(cells, q, last=here) for a, q in zip(request.judges, judges)]
        own = policy.automaton.run(cells, own, last=here) if closed else 0
        here = cells[-1]
        t += 1
    check_stable(data, "a rollout stepped one mj_step at a time")
    accepted = np.array([a.accepting[q] for a, q in zip(request.judges, judges)], dtype=bool)
    commanded, executed = np.array(moves, dtype=np.int64).reshape(-1, 2).T
    return Trajectory(np.array(positions), np.array(targets, dtype=np.int64), accepted, commanded, executed)


class ReferenceWorldModel:
    """Every rollout on its own, one Python ``mj_step`` at a time, on a copy of the live data."""

    name = "mujoco-reference"

    def evaluate(self, request: RolloutRequest) -> RolloutResult:
        """Run every rollout of ``request`` to its policy's end (early stopping changes no outcome)."""
        k, j, r, d = request.shape
        keep = min(request.keep, d)
        success = np.zeros((k, j, r, d), dtype=bool)
        paths = np.full((k, r, keep, request.path_length, 2), np.nan)
        steps = 0
        for kk in range(k):
            for rho in range(r):
                for dd in range(d):
                    traj = simulate(request, kk, rho, dd, copy.copy(request.physics.data))
                    success[kk, :, rho, dd] = traj.accepted
                    steps += len(traj.positions) - 1
                    if dd < keep:
                        paths[kk, rho, dd, : len(traj.positions)] = traj.positions
        return RolloutResult(success, steps, paths if keep else None)

    def close(self) -> None:
        """Nothing to release."""

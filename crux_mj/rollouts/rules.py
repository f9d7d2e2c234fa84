"""The rules of a rollout, written once: start cell, slip, command, target, judge, and when to stop.

Every world model applies these, and only these: the compiled kernel
(:mod:`crux_mj.rollouts.kernel`) inlines them, the one-step MuJoCo reference and the live
episode (:mod:`crux_mj.rollouts.reference`) call them from Python. What is task-specific
comes from the task automata's tables
(:mod:`crux_mj.logic.automata`), looked up by the caller. Two more rules live with the grid
they belong to: a clamped move (:func:`~crux_mj.world.grid.step_index`) and the cell under
a position (:func:`~crux_mj.world.grid.cell_of`).

They are compiled, and those the workers' loop calls take and return scalars, so it calls
them without the reference counting numba does for array arguments (:func:`start_cell` and
:func:`start_state` run before the loop).

A rollout, per draw of the noise (:class:`~crux_mj.world.noise.NoiseBatch`) and regime:

1. it starts in the nominal start cell moved by the draw's offset (:func:`start_cell`),
   its MuJoCo state the live one with the agent moved by whole cells (:func:`start_state`);
2. before action t the policy commands a move (:func:`command`): open loop, the plan's
   action t; closed loop, the move its table gives for its own task automaton's state and
   the agent's cell, in the table's row for action t (:func:`table_row`): the automaton's
   first move towards acceptance (:class:`~crux_mj.rollouts.request.ClosedLoop`, a table of
   one row), or a time-indexed table (:class:`~crux_mj.rollouts.request.MoveTable`);
3. with probability p_slip the executed move is another one (:func:`executed_move`), and
   with probability push_rate a push acts on the agent for ``push_steps`` physics steps from
   a uniformly drawn step of the action, cut at its end (:func:`push_force`, :func:`push_start`);
   the servos' gain, the agent's mass and its joints' damping are the nominal ones scaled
   by factors the draw fixes for the whole rollout (:func:`dynamics_factor`);
4. the position target becomes one cell from the last target (open loop) or from the
   agent's cell (closed loop) by that move (:func:`next_target`), held for the action;
5. the judges read the cell under the agent after every physics step, once per change
   (the tasks are stutter-invariant, see :mod:`crux_mj.logic.automata`);
6. the policy is over when its plan is (open loop) or its own automaton accepts or the
   horizon is reached (closed loop) (:func:`policy_over`); a judge's verdict is whether it
   accepts then. With early stopping, a rollout stops before that once no judge can
   change its verdict (:func:`verdicts_final`).
"""

from __future__ import annotations

import numba
import numpy as np

from ..world.grid import step_index
from ..world.physics import STATE_X, STATE_Y

#: An upper bound on ``TaskAutomaton.dist``, meaning "no judge left to wait for".
NO_NEED = np.iinfo(np.int64).max


@numba.njit(cache=True, inline="always")
def start_cell(nominal: int, start_u: float, offsets: np.ndarray, n_offsets: int, grid_size: int) -> int:
    """The perturbed start: ``nominal`` moved by the offset ``start_u`` picks among the first ``n_offsets``, clamped."""
    i = np.int64(start_u * n_offsets)
    if i > n_offsets - 1:
        i = n_offsets - 1
    row = min(max(nominal // grid_size + offsets[i, 0], 0), grid_size - 1)
    col = min(max(nominal % grid_size + offsets[i, 1], 0), grid_size - 1)
    return row * grid_size + col


@numba.njit(cache=True)
def start_state(base_state: np.ndarray, centres: np.ndarray, nominal: int, cell: int) -> np.ndarray:
    """``base_state`` with the agent moved from cell ``nominal`` to ``cell``: its position shifted by the difference of
    the two centres, velocities and any offset from the centre kept."""
    state = base_state.copy()
    state[STATE_X] += centres[cell, 0] - centres[nominal, 0]
    state[STATE_Y] += centres[cell, 1] - centres[nominal, 1]
    return state


@numba.njit(cache=True, inline="always")
def table_row(t: int, rows: int) -> int:
    """The row of a closed-loop policy's move table of ``rows`` rows read before action ``t``: row ``t``, and the
    last row from there on (so a table of one row, a closed-loop automaton's ``first_move``, holds throughout)."""
    return t if t < rows else rows - 1


@numba.njit(cache=True, inline="always")
def command(closed: bool, plan_action: int, first_move: int) -> int:
    """The commanded move: the plan's action open loop; closed loop the move table's entry (``first_move``), UP
    where it has none (an automaton that accepts ends the policy first, so only a task that cannot be met gets it)."""
    if not closed:
        return plan_action
    return first_move if first_move >= 0 else 0


@numba.njit(cache=True, inline="always")
def executed_move(commanded: int, slip_u: float, choice_u: float, p_slip: float) -> int:
    """The move executed: where ``slip_u < p_slip``, one of the three other moves (in increasing order) picked by ``choice_u``."""
    if slip_u < p_slip:
        choice = np.int64(choice_u * 3.0)
        if choice > 2:
            choice = 2
        return choice + 1 if choice >= commanded else choice
    return commanded


@numba.njit(cache=True, inline="always")
def push_force(push_u: float, angle_u: float, push_rate: float, push_newtons: float) -> tuple[float, float]:
    """The external force (x, y) in newtons of an action's push: where ``push_u < push_rate``, ``push_newtons``
    in the direction ``angle_u`` of a turn; else none."""
    if push_u < push_rate and push_newtons > 0.0:
        angle = 2.0 * np.pi * angle_u
        return push_newtons * np.cos(angle), push_newtons * np.sin(angle)
    return 0.0, 0.0


@numba.njit(cache=True, inline="always")
def push_start(push_u: float, push_rate: float, steps: int) -> int:
    """The physics step of its action at which a push begins: given that it happens (``push_u < push_rate``),
    ``push_u / push_rate`` is uniform in [0, 1), and picks one of the action's ``steps`` steps."""
    s = np.int64(push_u / push_rate * steps) if push_rate > 0.0 else 0
    return min(s, steps - 1)


@numba.njit(cache=True, inline="always")
def dynamics_factor(u: float, spread: float) -> float:
    """A model parameter's factor for a whole rollout: ``1 + spread * (2u - 1)``, uniform in [1 - spread, 1 + spread),
    exactly 1 where ``spread`` is 0."""
    return 1.0 + spread * (2.0 * u - 1.0)


@numba.njit(cache=True, inline="always")
def next_target(closed: bool, target: int, here: int, move: int, grid_size: int) -> int:
    """The cell targeted for the next action: one move from the last target (open loop) or from the agent's cell."""
    return step_index(here if closed else target, move, grid_size)


@numba.njit(cache=True, inline="always")
def settled(dx: float, dy: float, tolerance_m: float) -> bool:
    """Whether the agent, (dx, dy) from its target at the end of an action, has settled there."""
    return dx * dx + dy * dy <= tolerance_m * tolerance_m


@numba.njit(cache=True, inline="always")
def policy_over(t: int, limit: int, closed: bool, own_accepting: bool) -> bool:
    """Whether the policy has ended after ``t`` actions: its ``limit`` (plan length, or the horizon closed loop)
    is reached, or, closed loop, its own task automaton accepts."""
    return t >= limit or (closed and own_accepting)


@numba.njit(cache=True, inline="always")
def verdicts_final(all_sink: bool, is_settled: bool, actions_left: int, min_need: int, may_push: bool) -> bool:
    """Whether no judge can change its verdict any more, so the rollout may stop early.

    Every judge either sits in an accepting sink, or needs more moves to accept (``min_need``,
    the least ``dist`` among the others) than the actions left. The second reading is only
    taken when the agent has settled in its cell and its regime never pushes (``may_push``
    false): each remaining action then moves the target one cell, and the agent follows
    without overshooting into a further cell (critically damped, or within
    :data:`~crux_mj.config.MAX_SPREAD` of it), so it cannot reach a cell more moves away than
    there are actions. A push can carry it several cells.
    """
    return all_sink or (is_settled and not may_push and actions_left < min_need)

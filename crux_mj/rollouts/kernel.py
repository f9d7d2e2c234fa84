"""The compiled rollout kernel: every rollout of a request in one call, sharing equal physics.

A rollout is a *member*: (policy k, noise regime rho, draw d). Two members have
bit-identical physics for as long as they start in the same cell and execute the same
moves: under common random numbers that covers policies that begin alike, regimes in
which the same actions slip, and draws that start alike and have not slipped apart. So
every member that starts in a cell starts in one *simulation*, and before each action a
simulation's running members are split by executed move, the new simulations starting
from exact copies of its MuJoCo state (``mjSTATE_INTEGRATION``).

A simulation's members, physics and splits depend on that simulation alone, so the
simulations form a tree and the order they run in changes nothing: each worker carries a
simulation from action to action on its own ``MjData``, and when its members split, one
group stays and the others go, with a copy of the state (``mj_getState``), onto a shared
stack that idle workers take from (``mj_setState``). There is no barrier and no serial
work between actions, and no Python: the kernel calls MuJoCo's ``mj_step`` itself
(:mod:`crux_mj.rollouts.native`).

Every decision follows :mod:`crux_mj.rollouts.rules` and the task automata's tables. With
``abstract`` set there is no physics: the agent jumps to its target cell at each action
(the paper's gridworld), everything else the same.

Nothing in the workers' loop calls a function with an array argument: numba counts
references to an array atomically at such calls, and two workers doing so on the same
arrays stall each other on that counter's cache line.

numba's on-disk cache of this module is keyed on this file alone: after editing a rule
it inlines (``rules.py``, ``world/grid.py``), delete the ``*.nbi`` / ``*.nbc`` files under
``__pycache__`` (the tests comparing the kernel with the reference would catch a stale one).
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from ..world.grid import cell_of
from ..world.physics import STATE_X, STATE_Y
from .native import add_at, call_md, call_mdsi, cas, f64ptr, load_at, spin_pause, store_at
from .rules import (
    NO_NEED,
    command,
    dynamics_factor,
    executed_move,
    next_target,
    policy_over,
    push_force,
    push_start,
    settled,
    start_cell,
    start_state,
    table_row,
    verdicts_final,
)

#: The kernel's inputs and outputs, one record (shapes: K policies, J judges, R regimes, D draws,
#: H actions of noise, Q automaton states, C cells, W workers, S state entries, T move-table rows).
KernelInputs = namedtuple(
    "KernelInputs",
    [
        "fns",  # int64 (3,): addresses of mj_step, mj_setState, mj_getState
        "models",  # int64 (W,): each worker's copy of the rollout mjModel (its dynamics are set per simulation)
        "datas",
        "qpos",
        "ctrl",  # int64 (W,): each worker's mjData and the addresses of its qpos and ctrl
        "xfrc",  # int64 (W,): the address of the force applied to the agent's body in each mjData
        "dyn_at",  # int64 (W, P): the addresses, in each worker's model, of the P parameters the dynamics scale
        "dyn_nominal",
        "dyn_which",  # their nominal values (P,) and which factor scales each (P,): 0 gain, 1 mass, 2 damping
        "spec",  # the mjtState spec of the copied states
        "base_state",  # float64 (S,): the live state rollouts start from
        "abstract",  # no physics: the agent jumps to its target cell
        "nominal",  # the nominal start cell
        "offsets",
        "n_offsets",
        "p_slip",  # per regime: start offsets (R, n, 2) and their count (R,), p_slip (R,)
        "push_rate",
        "push_newtons",  # per regime (R,): the pushes' probability per action and magnitude
        "spreads",  # per regime (R, 3): the gain, mass and damping spreads
        "varies",  # per regime (R,): whether it draws dynamics (a spread above 0)
        "start_u",
        "slip_u",
        "choice_u",  # the draws' uniforms (D,), (D, H), (D, H)
        "push_u",
        "angle_u",  # the draws' push uniforms (D, H), (D, H)
        "dynamics_u",  # the draws' dynamics uniforms (D, 3)
        "closed",  # closed-loop policies (else open loop)
        "limits",  # int64 (K,): plan length, or the horizon closed loop
        "actions",  # int64 (K, L): open-loop plans
        "own_initial",
        "own_delta",
        "own_accepting",
        "own_first",  # closed loop: each policy's own automaton, its move table (K, T, Q, C)
        "own_rows",  # int64 (K,): the rows of each policy's move table (1 for ClosedLoop's first_move)
        "judge_initial",
        "judge_delta",
        "judge_accepting",
        "judge_sink",
        "judge_dist",  # the J judged automata
        "centres",  # float64 (C, 2): cell centres
        "grid_size",
        "cell_size",
        "steps",
        "tolerance",
        "push_steps",  # the arena
        "early_stop",  # stop members whose verdicts are final
        "keep",  # keep the paths of draws < keep
        "success",  # out: bool (K, J, R, D)
        "paths",  # out: float64 (K, R, keep, T, 2), NaN after a member stopped
    ],
)

# control words of the shared stack: its lock, its height, the nodes not yet finished
# (waiting or running), the state rows taken
_LOCK, _TOP, _OPEN, _ROWS = 0, 1, 2, 3
# columns of the members' table: policy, regime, draw, limit, own automaton state
_M_POLICY, _M_RHO, _M_DRAW, _M_LIMIT, _M_OWN = 0, 1, 2, 3, 4
# columns of a node (a simulation waiting on the stack): members perm[lo:hi], actions done,
# its state row, target cell, agent's cell, executed move at action t or -1 (still to be
# decided and split), the member whose push action t begins with or -1, then the judges' states
_N_LO, _N_HI, _N_T, _N_ROW, _N_TARGET, _N_HERE, _N_MOVE, _N_PUSH, _N_JUDGES = 0, 1, 2, 3, 4, 5, 6, 7, 8
# the bucket of the members that are pushed at an action: each is a simulation of its own
_PUSHED = 4


@numba.njit(cache=True, nogil=True)
def _worker(w, inp, ctl, nodes, perm, cmd, tmp, tmp_cmd, mem, m_pslip, states, actions_run):
    """One worker: takes nodes from the shared stack until no work is left anywhere."""
    fns, mp, dp, spec = inp.fns, inp.models[w], inp.datas[w], inp.spec
    qpos = numba.carray(f64ptr(inp.qpos[w]), 2)
    ctrl = numba.carray(f64ptr(inp.ctrl[w]), 2)
    xfrc = numba.carray(f64ptr(inp.xfrc[w]), 2)
    push_u, angle_u, push_rate, push_newtons, push_steps = (
        inp.push_u,
        inp.angle_u,
        inp.push_rate,
        inp.push_newtons,
        inp.push_steps,
    )
    abstract, closed, early_stop, keep = inp.abstract, inp.closed, inp.early_stop, inp.keep
    g, cell_size, steps, tol = inp.grid_size, inp.cell_size, inp.steps, inp.tolerance
    actions, own_delta, own_accepting, own_first = inp.actions, inp.own_delta, inp.own_accepting, inp.own_first
    own_rows = inp.own_rows
    jdelta, jaccepting, jsink, jdist = inp.judge_delta, inp.judge_accepting, inp.judge_sink, inp.judge_dist
    slip_u, choice_u, centres, success, paths = inp.slip_u, inp.choice_u, inp.centres, inp.success, inp.paths
    n_judges = jdelta.shape[0]
    dyn_at, dyn_nominal, dyn_which, spreads, dynamics_u = (
        inp.dyn_at,
        inp.dyn_nominal,
        inp.dyn_which,
        inp.spreads,
        inp.dynamics_u,
    )
    n_dyn, varies = dyn_nominal.shape[0], inp.varies
    rec = 1 if abstract else steps  # samples one action adds to a kept path
    rows_at, row_bytes = states.ctypes.data, states.shape[1] * 8  # row addresses, without array views
    qs = np.empty(n_judges, dtype=np.int64)  # the judges' states of the simulation in hand
    counts = np.zeros(5, dtype=np.int64)  # running members per executed move, then the pushed ones
    at = np.empty(5, dtype=np.int64)
    path = np.empty(steps + 1, dtype=np.int64)  # the cells an action passed through, each once in a row
    seg = np.empty((rec, 2), dtype=np.float64)  # the positions of the last action, for kept paths
    n_run = 0
    dyn_member = -1  # whose dynamics this worker's model holds; -1 the nominal ones
    while True:
        if load_at(ctl, _TOP) == 0:  # no node waiting: wait for one, or for the end of all work
            while load_at(ctl, _TOP) == 0 and load_at(ctl, _OPEN) != 0:
                spin_pause()
            if load_at(ctl, _OPEN) == 0:
                break
            continue
        while cas(ctl, _LOCK, 0, 1) != 0:
            spin_pause()
        top = load_at(ctl, _TOP)
        if top == 0:
            store_at(ctl, _LOCK, 0)
            continue
        top -= 1
        lo, hi, t, row = nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_T], nodes[top, _N_ROW]
        target, here, move = nodes[top, _N_TARGET], nodes[top, _N_HERE], nodes[top, _N_MOVE]
        push_m = nodes[top, _N_PUSH]
        for j in range(n_judges):
            qs[j] = nodes[top, _N_JUDGES + j]
        store_at(ctl, _TOP, top)
        store_at(ctl, _LOCK, 0)
        if not abstract:
            # a simulation whose regime draws dynamics has one member: its model parameters, then its state
            m0 = perm[lo]
            own_dyn = m0 if varies[mem[m0, _M_RHO]] else -1
            if own_dyn != dyn_member:
                d0, rho0 = mem[m0, _M_DRAW], mem[m0, _M_RHO]
                for p in range(n_dyn):
                    f = 1.0
                    if own_dyn >= 0:
                        f = dynamics_factor(dynamics_u[d0, dyn_which[p]], spreads[rho0, dyn_which[p]])
                    numba.carray(f64ptr(dyn_at[w, p]), 1)[0] = dyn_nominal[p] * f
                dyn_member = own_dyn
            call_mdsi(fns[1], mp, dp, rows_at + row * row_bytes, spec)
        is_settled = False  # nothing has settled before the first action
        path[0] = here
        n_path = 1
        while True:
            if move < 0:
                # the members after t actions: their kept paths, their own automata (closed
                # loop) through the cells of the last action, whether they stop, and the
                # executed move at action t of those that do not
                all_sink, min_need = True, NO_NEED
                for j in range(n_judges):
                    if not jsink[j, qs[j]]:
                        all_sink = False
                        min_need = min(min_need, jdist[j, qs[j], here])
                kept = lo
                for mv in range(5):
                    counts[mv] = 0
                for i in range(lo, hi):
                    m = perm[i]
                    k, rho, d, limit = mem[m, _M_POLICY], mem[m, _M_RHO], mem[m, _M_DRAW], mem[m, _M_LIMIT]
                    if d < keep:
                        if t == 0:
                            paths[k, rho, d, 0, 0] = centres[here, 0] if abstract else qpos[0]
                            paths[k, rho, d, 0, 1] = centres[here, 1] if abstract else qpos[1]
                        else:
                            for s in range(rec):
                                paths[k, rho, d, 1 + (t - 1) * rec + s, 0] = seg[s, 0]
                                paths[k, rho, d, 1 + (t - 1) * rec + s, 1] = seg[s, 1]
                    own_accepts = False
                    if closed:
                        q = mem[m, _M_OWN]
                        for p in range(n_path):
                            q = own_delta[k, q, path[p]]
                        mem[m, _M_OWN] = q
                        own_accepts = own_accepting[k, q]
                    if policy_over(t, limit, closed, own_accepts) or (
                        early_stop
                        and verdicts_final(
                            all_sink, is_settled, limit - t, min_need, push_rate[rho] > 0.0 and push_newtons[rho] > 0.0
                        )
                    ):
                        for j in range(n_judges):
                            success[k, j, rho, d] = jaccepting[j, qs[j]]
                        continue
                    # still running: its executed move at action t
                    if closed:
                        c = command(True, 0, own_first[k, table_row(t, own_rows[k]), mem[m, _M_OWN], here])
                    else:
                        c = command(False, actions[k, t], -1)
                    c = executed_move(c, slip_u[d, t], choice_u[d, t], m_pslip[m])
                    perm[kept] = m
                    cmd[kept] = c
                    rho_m = mem[m, _M_RHO]
                    if push_u[d, t] < push_rate[rho_m] and push_newtons[rho_m] > 0.0:
                        cmd[kept] = _PUSHED + c  # its own simulation: no other member is pushed alike
                        counts[_PUSHED] += 1
                    else:
                        counts[c] += 1
                    kept += 1
                hi = kept
                if hi == lo:
                    break
                groups = counts[_PUSHED]
                for mv in range(4):
                    if counts[mv] > 0:
                        groups += 1
                if groups > 1:
                    # split by move, and each pushed member alone: the first group stays on this
                    # worker's MjData, the others go onto the stack with a copy of its state
                    pos = lo
                    for b in range(5):
                        at[b] = pos
                        pos += counts[b]
                    for i in range(lo, hi):
                        b = min(cmd[i], _PUSHED)
                        tmp[at[b]] = perm[i]
                        tmp_cmd[at[b]] = cmd[i]
                        at[b] += 1
                    for i in range(lo, hi):
                        perm[i] = tmp[i]
                        cmd[i] = tmp_cmd[i]
                    new_row = add_at(ctl, _ROWS, 1)
                    if not abstract:
                        call_mdsi(fns[2], mp, dp, rows_at + new_row * row_bytes, spec)
                    add_at(ctl, _OPEN, groups - 1)
                    while cas(ctl, _LOCK, 0, 1) != 0:
                        spin_pause()
                    top = load_at(ctl, _TOP)
                    first_hi, pos = -1, lo
                    for b in range(5):
                        size = counts[b]
                        while size > 0:
                            n_g = size if b < _PUSHED else 1
                            g_mv = b if b < _PUSHED else cmd[pos] - _PUSHED
                            g_push = -1 if b < _PUSHED else perm[pos]
                            if first_hi < 0:  # the group this worker keeps
                                first_hi, move, push_m = pos + n_g, g_mv, g_push
                            else:
                                nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_T] = pos, pos + n_g, t
                                nodes[top, _N_ROW], nodes[top, _N_TARGET], nodes[top, _N_HERE] = new_row, target, here
                                nodes[top, _N_MOVE], nodes[top, _N_PUSH] = g_mv, g_push
                                for j in range(n_judges):
                                    nodes[top, _N_JUDGES + j] = qs[j]
                                top += 1
                            pos += n_g
                            size -= n_g
                    store_at(ctl, _TOP, top)
                    store_at(ctl, _LOCK, 0)
                    hi = first_hi
                else:
                    move = cmd[lo] if cmd[lo] < _PUSHED else cmd[lo] - _PUSHED
                    push_m = perm[lo] if cmd[lo] >= _PUSHED else -1
            # action t, its cells judged as the agent enters them
            keeping = False
            if keep > 0:
                for i in range(lo, hi):
                    if mem[perm[i], _M_DRAW] < keep:
                        keeping = True
                        break
            target = next_target(closed, target, here, move, g)
            move = -1
            n_path = 0
            if abstract:
                if target != here:
                    for j in range(n_judges):
                        qs[j] = jdelta[j, qs[j], target]
                    path[0] = target
                    n_path = 1
                here = target
                is_settled = True
                seg[0, 0], seg[0, 1] = centres[target, 0], centres[target, 1]
            else:
                ctrl[0] = centres[target, 0]
                ctrl[1] = centres[target, 1]
                pushing = push_m >= 0
                fx, fy, p_on, p_off = 0.0, 0.0, steps, steps
                if pushing:
                    d, rho_m = mem[push_m, _M_DRAW], mem[push_m, _M_RHO]
                    fx, fy = push_force(push_u[d, t], angle_u[d, t], push_rate[rho_m], push_newtons[rho_m])
                    p_on = push_start(push_u[d, t], push_rate[rho_m], steps)
                    p_off = p_on + push_steps
                c = here
                for s in range(steps):
                    if s == p_on:
                        xfrc[0], xfrc[1] = fx, fy
                    elif s == p_off:
                        xfrc[0], xfrc[1] = 0.0, 0.0
                    call_md(fns[0], mp, dp)
                    if keeping:
                        seg[s, 0] = qpos[0]
                        seg[s, 1] = qpos[1]
                    cell = cell_of(qpos[0], qpos[1], g, cell_size)
                    if cell != c:
                        for j in range(n_judges):
                            qs[j] = jdelta[j, qs[j], cell]
                        path[n_path] = cell
                        n_path += 1
                        c = cell
                if pushing:
                    xfrc[0], xfrc[1] = 0.0, 0.0
                here = c
                is_settled = settled(qpos[0] - ctrl[0], qpos[1] - ctrl[1], tol)
            push_m = -1
            n_run += 1
            t += 1
        add_at(ctl, _OPEN, -1)
    if dyn_member >= 0:  # the model back to its nominal dynamics for the next call
        for p in range(n_dyn):
            numba.carray(f64ptr(dyn_at[w, p]), 1)[0] = dyn_nominal[p]
    actions_run[w] = n_run


@numba.njit(cache=True, nogil=True, parallel=True)
def _workers(inp, ctl, nodes, perm, cmd, tmp, tmp_cmd, mem, m_pslip, states, actions_run):
    """The kernel's one parallel region: one :func:`_worker` per ``inp.datas`` entry.

    With fewer threads than workers a thread runs workers one after another; that still
    finishes, since a worker only stops when no work is left anywhere."""
    for w in numba.prange(inp.datas.shape[0]):
        _worker(w, inp, ctl, nodes, perm, cmd, tmp, tmp_cmd, mem, m_pslip, states, actions_run)


@numba.njit(cache=True, nogil=True)
def run(inp):
    """Run every member of ``inp`` (a :class:`KernelInputs`); fills ``inp.success`` and ``inp.paths``.

    Members are policy-major, then regime, then draw: member m is policy ``m // (R * D)``
    under regime ``(m // D) % R`` on draw ``m % D``. Members that start in a cell start in
    one simulation, a root of the tree, in ascending cell order; a member whose regime
    draws its dynamics is a simulation of its own from the start (after those).

    Returns:
        Actions simulated (each ``inp.steps`` physics steps unless ``abstract``).
    """
    r, d, k_pol, g = inp.n_offsets.shape[0], inp.start_u.shape[0], inp.limits.shape[0], inp.grid_size
    n_judges = inp.judge_delta.shape[0]
    cap = k_pol * r * d
    mem = np.zeros((cap, 5), dtype=np.int64)
    m_pslip = np.empty(cap, dtype=np.float64)
    m_start = np.empty(cap, dtype=np.int64)
    n_cells = g * g
    m_root = np.empty(cap, dtype=np.int64)  # the root a member starts in: its start cell, or its own
    n_roots = n_cells
    for m in range(cap):
        k, rho, j = m // (r * d), (m // d) % r, m % d
        m_start[m] = start_cell(inp.nominal, inp.start_u[j], inp.offsets[rho], inp.n_offsets[rho], g)
        mem[m, _M_POLICY], mem[m, _M_RHO], mem[m, _M_DRAW] = k, rho, j
        mem[m, _M_LIMIT], mem[m, _M_OWN] = inp.limits[k], inp.own_initial[k]
        m_pslip[m] = inp.p_slip[rho]
        if inp.varies[rho]:
            m_root[m] = n_roots
            n_roots += 1
        else:
            m_root[m] = m_start[m]
    per_root = np.zeros(n_roots + 1, dtype=np.int64)
    for m in range(cap):
        per_root[m_root[m] + 1] += 1
    for c in range(n_roots):  # members grouped by root, in member order
        per_root[c + 1] += per_root[c]
    perm = np.empty(cap, dtype=np.int64)
    at = per_root[:n_roots].copy()
    for m in range(cap):
        perm[at[m_root[m]]] = m
        at[m_root[m]] += 1
    # a state row per start cell and per split (a split makes at least one more simulation,
    # and there are at most as many simulations as members); a node per simulation
    states = np.empty((cap, inp.base_state.shape[0]), dtype=np.float64)
    nodes = np.zeros((cap, _N_JUDGES + n_judges), dtype=np.int64)
    top = 0
    for root in range(n_roots):
        if per_root[root] == per_root[root + 1]:
            continue
        c = m_start[perm[per_root[root]]]
        states[top, :] = start_state(inp.base_state, inp.centres, inp.nominal, c)
        here = c if inp.abstract else cell_of(states[top, STATE_X], states[top, STATE_Y], g, inp.cell_size)
        nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_T], nodes[top, _N_ROW] = (
            per_root[root],
            per_root[root + 1],
            0,
            top,
        )
        nodes[top, _N_TARGET], nodes[top, _N_HERE], nodes[top, _N_MOVE], nodes[top, _N_PUSH] = c, here, -1, -1
        for j in range(n_judges):
            nodes[top, _N_JUDGES + j] = inp.judge_delta[j, inp.judge_initial[j], here]
        top += 1
    ctl = np.zeros(4, dtype=np.int64)
    ctl[_TOP], ctl[_OPEN], ctl[_ROWS] = top, top, top
    actions_run = np.zeros(inp.datas.shape[0], dtype=np.int64)
    _workers(
        inp,
        ctl,
        nodes,
        perm,
        np.empty(cap, dtype=np.int64),
        np.empty(cap, dtype=np.int64),
        np.empty(cap, dtype=np.int64),
        mem,
        m_pslip,
        states,
        actions_run,
    )
    return actions_run.sum()

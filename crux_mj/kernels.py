"""Compiled kernels (numba): the noise streams and the open-loop shared rollout engine.

Each kernel computes, bit for bit, what the numpy code beside it computes (tested in
``tests/test_kernels.py``):

* :func:`noise_uniforms` and :func:`child_seed_words` - the uniforms of
  :func:`crux_mj.noise.draw_noise_batch`: ``Generator(PCG64(child)).random(width)`` for
  the child SeedSequences ``parent.spawn`` gives (:mod:`crux_mj.seeding`), with NumPy's
  seed hashing, PCG64 seeding, 128-bit LCG step (on pairs of uint64), XSL-RR output
  and ``next_double``.
* :func:`run_open_shared` - the whole of ``MujocoBatchEngine._run_shared`` without
  paths in one call: the executed moves, the split of simulations by move, MuJoCo's own
  ``mj_step`` on one ``MjData`` per worker thread (from and back into each
  simulation's ``mjSTATE_INTEGRATION`` row, with ``mj_setState`` / ``mj_getState``),
  the true goal judged at every step, and the early-stop decisions. It calls the C
  functions of the ``libmujoco`` the Python bindings loaded, at their addresses, so
  no Python runs between physics steps or actions.

Compiled code is cached on disk (numba's ``cache=True``, next to this file or in the
user's cache when that is not writable): the first use on a machine compiles for a few
seconds, later processes load it.
"""

from __future__ import annotations

import ctypes
import functools
import os

# GNU OpenMP's workers spin for about 300 000 iterations after each parallel region
# before they sleep: 7-8 ms of a core after every kernel call here, taken from whatever runs
# next (the mujoco.batch threads of closed-loop rollouts, say). 10 000 still bridges the
# gaps between one action's parallel region and the next inside a kernel (tens of us)
# and burns about 0.5 ms after a call. Read by libgomp when numba first loads it, so it
# must be set before any parallel kernel runs; a value the user set is kept.
os.environ.setdefault("GOMP_SPINCOUNT", "10000")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

# ---- PCG64 (NumPy's), 128-bit values as (high, low) uint64 pairs --------------------
_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_MUL_HI = np.uint64(0x2360ED051FC65DA4)
_MUL_LO = np.uint64(0x4385DF649FCCF645)
_ONE = np.uint64(1)
_S63 = np.uint64(63)
_S58 = np.uint64(58)
_S11 = np.uint64(11)
_MASK6 = np.uint64(63)
_SIXTY4 = np.uint64(64)
_TWO_M53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _mul_64_128(a, b):
    """The full 128-bit product of two uint64, as (high, low)."""
    a0, a1 = a & _M32, a >> _S32
    b0, b1 = b & _M32, b >> _S32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    lo = (mid << _S32) | (p00 & _M32)
    hi = p11 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)
    return hi, lo


@numba.njit(cache=True, inline="always")
def _step(s_hi, s_lo, i_hi, i_lo):
    """state * MULT + inc, mod 2**128."""
    hi, lo = _mul_64_128(s_lo, _MUL_LO)
    hi = hi + s_lo * _MUL_HI + s_hi * _MUL_LO
    lo2 = lo + i_lo
    carry = _ONE if lo2 < lo else np.uint64(0)
    return hi + i_hi + carry, lo2


@numba.njit(cache=True)
def noise_uniforms(words, width):
    """``Generator(PCG64(seed words)).random(width)`` for every row of ``words`` (count, 4) uint64.

    Returns:
        Shape (count, width) float64, bit-identical to NumPy.
    """
    count = words.shape[0]
    u = np.empty((count, width), dtype=np.float64)
    for j in range(count):
        # pcg64_set_seed: initstate = (w0, w1), initseq = (w2, w3); pcg_setseq_128_srandom_r
        i_hi = (words[j, 2] << _ONE) | (words[j, 3] >> _S63)
        i_lo = (words[j, 3] << _ONE) | _ONE
        s_hi, s_lo = _step(np.uint64(0), np.uint64(0), i_hi, i_lo)
        lo = s_lo + words[j, 1]
        carry = _ONE if lo < s_lo else np.uint64(0)
        s_hi, s_lo = s_hi + words[j, 0] + carry, lo
        s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
        for i in range(width):
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            x = s_hi ^ s_lo  # XSL-RR
            r = s_hi >> _S58
            out = (x >> r) | (x << ((_SIXTY4 - r) & _MASK6))
            u[j, i] = np.float64(out >> _S11) * _TWO_M53
    return u


# ---- SeedSequence children in bulk (seeding.child_seed_words) -----------------------
_U32 = np.uint64(0xFFFFFFFF)
_X16 = np.uint64(16)


@numba.njit(cache=True, inline="always")
def _hashmix(value, h):
    """seed_seq's ``hashmix`` of ``value`` with the running multiplier ``h``; returns (hashed, next h)."""
    value = value ^ h
    h = (h * np.uint64(0x931E8875)) & _U32
    value = (value * h) & _U32
    return value ^ (value >> _X16), h


@numba.njit(cache=True, inline="always")
def _mix(x, y):
    """seed_seq's ``mix`` of two 32-bit words (held in uint64)."""
    r = (np.uint64(0xCA01F9DD) * x - np.uint64(0x4973F715) * y) & _U32
    return r ^ (r >> _X16)


@numba.njit(cache=True)
def _child_words_kernel(prefix, keys, pool_size, n_words):
    """``seeding.child_seed_words`` for entropy rows ``prefix + [key]``; 32-bit arithmetic on uint64, masked."""
    count = keys.shape[0]
    n_ent = prefix.shape[0] + 1
    out = np.empty((count, n_words), dtype=np.uint64)
    mult_b = np.uint64(0x58F38DED)
    for j in range(count):
        entropy = np.empty(n_ent, dtype=np.uint64)
        entropy[: n_ent - 1] = prefix
        entropy[n_ent - 1] = keys[j] & _U32
        pool = np.empty(pool_size, dtype=np.uint64)
        h = np.uint64(0x43B0D7E5)
        for i in range(pool_size):
            pool[i], h = _hashmix(entropy[i] if i < n_ent else np.uint64(0), h)
        for src in range(pool_size):
            for dst in range(pool_size):
                if src != dst:
                    v, h = _hashmix(pool[src], h)
                    pool[dst] = _mix(pool[dst], v)
        for src in range(pool_size, n_ent):
            for dst in range(pool_size):
                v, h = _hashmix(entropy[src], h)
                pool[dst] = _mix(pool[dst], v)
        hb = np.uint64(0x8B51F9DD)
        for w in range(n_words):  # two 32-bit words of output make one uint64, low first
            word = np.uint64(0)
            for half in range(2):
                v = pool[(2 * w + half) % pool_size] ^ hb
                hb = (hb * mult_b) & _U32
                v = (v * hb) & _U32
                word |= (v ^ (v >> _X16)) << (_S32 * np.uint64(half))
            out[j, w] = word
    return out


def child_seed_words(parent: np.random.SeedSequence, first: int, count: int) -> np.ndarray:
    """:func:`crux_mj.seeding.child_seed_words` (4 words), compiled; the unusual parents go to it."""
    from . import seeding

    prefix = seeding.entropy_prefix(parent, first, count)
    if not count or prefix is None:
        return np.ascontiguousarray(seeding.child_seed_words(parent, first, count), dtype=np.uint64)
    keys = np.arange(first, first + count, dtype=np.int64)
    return _child_words_kernel(np.array(prefix, dtype=np.uint64), keys, int(parent.pool_size), 4)


# ---- the open-loop shared engine ---------------------------------------------------
@numba.njit(cache=True)
def split_targets(
    t, n, n_running, running, sim_of, m_plan, m_draw, m_pslip, actions, slip_u, choice_u, other, moves, centres,
    target, here, done, seen, key_target, keys, sim_seen,
):
    """Executed moves, the split into (simulation, move) groups, the target update; as ``_run_shared``.

    ``seen`` (4 * cap bool) and ``sim_seen`` (cap bool), all False and left so, and
    ``key_target``, ``keys`` are scratch. New simulations get ids from ``n`` on in (simulation, move) order; the
    group of the smallest move of each simulation keeps it (``engine._split``). The
    rows of ``target``, ``here`` and ``done`` are copied to the new
    simulations, ``sim_of`` is updated for the running members and ``target`` moved.

    Returns:
        The simulations to run (sorted: those that stay, then the new ones), their
        targets' (x, y), the origin of each new simulation, and the new ``n``.
    """
    active = np.empty(n_running, dtype=np.int64)  # the distinct simulations of the running members
    n_active = 0
    for i in range(n_running):
        m = running[i]
        cmd = actions[m_plan[m], t]
        j = m_draw[m]
        if slip_u[j, t] < m_pslip[m]:
            choice = np.int64(choice_u[j, t] * 3.0)
            if choice > 2:
                choice = 2
            cmd = other[cmd, choice]
        s = sim_of[m]
        key = s * 4 + cmd
        keys[i] = key
        seen[key] = True
        if not sim_seen[s]:
            sim_seen[s] = True
            active[n_active] = s
            n_active += 1
    active = np.sort(active[:n_active])
    stay_sim = np.empty(n_active, dtype=np.int64)
    stay_move = np.empty(n_active, dtype=np.int64)
    new_origin = np.empty(3 * n_active, dtype=np.int64)
    new_move = np.empty(3 * n_active, dtype=np.int64)
    n_stay = 0
    n_new = 0
    for a in range(n_active):  # the sorted unique (simulation, move) keys
        s = active[a]
        sim_seen[s] = False
        first = True
        for mv in range(4):
            key = s * 4 + mv
            if not seen[key]:
                continue
            if first:
                stay_sim[n_stay] = s
                stay_move[n_stay] = mv
                key_target[key] = s
                n_stay += 1
                first = False
            else:
                new_origin[n_new] = s
                new_move[n_new] = mv
                key_target[key] = n + n_new
                n_new += 1
    for i in range(n_running):
        key = keys[i]
        sim_of[running[i]] = key_target[key]
        seen[key] = False
    total = n_stay + n_new
    ids = np.empty(total, dtype=np.int64)
    goal_xy = np.empty((total, 2), dtype=np.float64)
    for q in range(n_new):
        s = new_origin[q]
        new = n + q
        target[new] = target[s]
        here[new] = here[s]
        done[new] = done[s]
    for i in range(total):
        if i < n_stay:
            sid, mv = stay_sim[i], stay_move[i]
        else:
            sid, mv = n + i - n_stay, new_move[i - n_stay]
        ids[i] = sid
        c = moves[target[sid], mv]
        target[sid] = c
        goal_xy[i, 0] = centres[c, 0]
        goal_xy[i, 1] = centres[c, 1]
    return ids, goal_xy, new_origin[:n_new], n + n_new


@numba.njit(cache=True, inline="always")
def _cell(v, g):
    """One coordinate's row or column as ``xy_to_cell_index_array`` computes it (x86 casts)."""
    if -9.223372036854775808e18 <= v < 9.223372036854775808e18:
        c = np.int64(v)
    else:  # NaN or out of range: NumPy's cast gives INT64_MIN on x86
        c = np.int64(-9223372036854775807 - 1)
    if c < 0:
        c = 0
    if c > g - 1:
        c = g - 1
    return c


@numba.njit(cache=True)
def _decide(t, n_running, running, sim_of, m_len, m_rho, m_plan, m_draw, done, m_goal, goal_cells, tail, dist, here, settled,
            early_stop, out):
    """``decide`` of ``_run_shared`` after ``t`` actions: compacts ``running`` in place, returns its new length."""
    kept = 0
    for i in range(n_running):
        m = running[i]
        s = sim_of[m]
        d = done[s]
        complete = d >= m_goal
        decided = m_len[m] <= t
        if early_stop:
            decided = decided or complete
            if settled[s] and not decided:
                if complete:
                    need = 0
                else:
                    last = d if d < m_goal - 1 else m_goal - 1
                    need = dist[goal_cells[last], here[s]] + tail[last]
                decided = m_len[m] - t < need
        if decided:
            if complete:
                out[m_rho[m], m_plan[m], m_draw[m]] = True
        else:
            running[kept] = m
            kept += 1
    return kept


# ---- the thread pool -----------------------------------------------------------------
@numba.njit(cache=True, parallel=True)
def _probe_threads(a):
    """A trivial parallel loop: running it makes numba load its threading layer."""
    for i in numba.prange(a.shape[0]):
        a[i] += 1.0
    return a


@functools.lru_cache(maxsize=1)
def threading_layer() -> str:
    """The threading layer numba runs parallel kernels on in this process: ``omp``, ``tbb`` or ``workqueue``.

    numba takes TBB when its library is installed and compatible, then OpenMP (the
    system's ``libgomp``), then its own ``workqueue``; ``NUMBA_THREADING_LAYER`` can force
    one. On the workqueue the kernel's many short parallel regions (one per action) cost
    more than the physics they share out (see :data:`FAST_LAYERS`).
    """
    _probe_threads(np.zeros(2))
    return numba.threading_layer()


#: Threading layers whose parallel regions start in microseconds. On numba's workqueue the
#: open-loop kernel was slower than the ``mujoco.batch`` path (session 5, bench workload:
#: ratio to the C loop 0.51 against 0.71, thread scaling 1.22), so the engine does not use it there.
FAST_LAYERS = ("omp", "tbb")


# ---- MuJoCo's C functions, called from compiled code -------------------------------
_I8P = ir.IntType(8).as_pointer()
_CHUNK = 2  # simulations a worker takes at a time: about 0.05 ms of physics


@intrinsic
def _fetch_add(typingctx, counter, value):
    """Atomically add ``value`` to ``counter[0]`` (an int64 array); returns the value before."""
    sig = types.int64(types.Array(types.int64, 1, "C"), types.int64)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.atomic_rmw("add", ary.data, args[1], "seq_cst")

    return sig, codegen


@intrinsic
def _f64ptr(typingctx, addr):
    """The address ``addr`` (an integer) as a float64 pointer, for ``numba.carray``."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@intrinsic
def _call_md(typingctx, fn, m, d):
    """``fn(m, d)`` for a C function ``void fn(const mjModel*, mjData*)`` at address ``fn``."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_mdsi(typingctx, fn, m, d, s, spec):
    """``fn(m, d, state, spec)`` for ``mj_getState`` / ``mj_setState`` at address ``fn``."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P, _I8P, ir.IntType(32)])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        spec32 = builder.trunc(args[4], ir.IntType(32))
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P), builder.inttoptr(args[3], _I8P), spec32])
        return context.get_dummy_value()

    return sig, codegen


def mujoco_functions_found() -> bool:
    """Whether :func:`mujoco_functions` finds the library (a Linux ``libmujoco.so`` next to the bindings)."""
    try:
        mujoco_functions()
    except (RuntimeError, OSError, AttributeError):
        return False
    return True


@functools.lru_cache(maxsize=1)
def mujoco_functions() -> np.ndarray:
    """Addresses of ``mj_step``, ``mj_setState`` and ``mj_getState`` in the ``libmujoco`` the bindings loaded."""
    import glob

    import mujoco

    found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not found:
        raise RuntimeError(f"no libmujoco.so next to the mujoco bindings in {os.path.dirname(mujoco.__file__)}")
    lib = ctypes.CDLL(found[-1])  # already loaded by the bindings: the same library, not a second copy
    return np.array([ctypes.cast(getattr(lib, f), ctypes.c_void_p).value for f in ("mj_step", "mj_setState", "mj_getState")], dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def _physics_part(fns, mp, dp, qaddr, caddr, state_in, state_out, src, ids, goal_xy, lo, hi, spec, steps, g, cell_size, tol2,
                  done, m_goal, goal_cells, here, settled):
    """One worker's share of an action: simulations ``ids[lo:hi]`` on the worker's own MjData, judged at every step.

    Simulation ``ids[i]`` starts from row ``src[i]`` of ``state_in`` (its own row, or its
    origin's when it was split off at this action) and ends in its row of ``state_out``.

    ``qaddr`` and ``caddr`` are the addresses of that MjData's qpos and ctrl; the agent's
    (x, y) is qpos[0:2], its servo targets ctrl[0:2] (``arena.build_model``).
    """
    qpos = numba.carray(_f64ptr(qaddr), 2)
    ctrl = numba.carray(_f64ptr(caddr), 2)
    half = g / 2.0
    for i in range(lo, hi):
        s = ids[i]
        _call_mdsi(fns[1], mp, dp, state_in[src[i]].ctypes.data, spec)
        ctrl[0] = goal_xy[i, 0]
        ctrl[1] = goal_xy[i, 1]
        d = done[s]
        c = 0
        for k in range(steps):
            _call_md(fns[0], mp, dp)
            x = qpos[0] / cell_size
            x += half
            y = qpos[1] / cell_size
            y = half - y
            c = _cell(y, g) * g + _cell(x, g)
            if d < m_goal and c == goal_cells[d]:
                d += 1
        done[s] = d
        here[s] = c
        dx = qpos[0] - goal_xy[i, 0]
        dy = qpos[1] - goal_xy[i, 1]
        settled[s] = dx * dx + dy * dy <= tol2
        _call_mdsi(fns[2], mp, dp, state_out[s].ctypes.data, spec)


@numba.njit(cache=True, nogil=True, parallel=True)
def _physics_action(fns, mp, dps, qaddrs, caddrs, states, after, src, ids, goal_xy, k, spec, steps, g, cell_size, tol2, done,
                    m_goal, goal_cells, here, settled, chunk):
    """One action's physics of simulations ``ids[:k]``, shared out over ``len(dps)`` workers.

    Workers take chunks of ``_CHUNK`` simulations in turn (an atomic counter), so a worker
    whose core is slowed by other load takes fewer; each simulation's physics is the same
    whichever worker runs it. This is the engine's only parallel region: everything around
    it runs serially in :func:`run_open_shared`, which is not compiled ``parallel`` because
    numba would turn its array set-up into parallel regions of their own, each waking the
    workers.
    """
    nw = dps.shape[0]
    n_chunks = (k + _CHUNK - 1) // _CHUNK
    chunk[0] = 0
    for w in numba.prange(nw):
        while True:
            c = _fetch_add(chunk, 1)
            if c >= n_chunks:
                break
            _physics_part(fns, mp, dps[w], qaddrs[w], caddrs[w], states, after, src, ids, goal_xy, c * _CHUNK,
                          min(k, (c + 1) * _CHUNK), spec, steps, g, cell_size, tol2, done, m_goal, goal_cells, here, settled)


@numba.njit(cache=True, nogil=True)
def run_open_shared(
    fns, mp, dps, qaddrs, caddrs, base_state, spec, start_cell, offsets, n_offsets, start_u, p_slip, lengths, actions, slip_u,
    choice_u, other, moves, centres, goal_cells, tail, dist, steps, g, cell_size, tol, early_stop, out,
):
    """The whole of ``MujocoBatchEngine._run_shared`` (no paths) in one call.

    Members are plan-major, then regime, then draw (``engine._Members``): member m runs
    plan ``m // (R * D)`` under regime ``(m // D) % R`` on draw ``m % D``, from the
    perturbed start of that draw under that regime (``noise.start_cells``: regime rho's
    ``n_offsets[rho]`` offsets are ``offsets[rho, :n]``, picked by ``start_u``, and the
    cell is clamped to the grid). Members that start in a cell start in one simulation
    (simulations in ascending start cell, as ``np.unique``); before each action the
    simulations are split by executed move (:func:`split_targets`), then each worker
    ``w`` steps its share of them on its own MjData (``dps[w]``) with MuJoCo's
    ``mj_step``, from and back into the simulations' ``mjSTATE_INTEGRATION`` rows,
    judging the true goal at every step; then members are decided (:func:`_decide`).
    ``out`` (R, K, D) gets the successes.

    Returns:
        Physics steps simulated.
    """
    r, d = n_offsets.shape[0], start_u.shape[0]
    starts = np.empty((r, d), dtype=np.int64)
    row0, col0 = start_cell // g, start_cell % g
    for rho in range(r):
        for j in range(d):
            i = np.int64(start_u[j] * n_offsets[rho])
            if i > n_offsets[rho] - 1:
                i = n_offsets[rho] - 1
            row = min(max(row0 + offsets[rho, i, 0], 0), g - 1)
            col = min(max(col0 + offsets[rho, i, 1], 0), g - 1)
            starts[rho, j] = row * g + col
    k_plans = lengths.shape[0]
    cap = k_plans * r * d
    m_goal = goal_cells.shape[0]
    m_plan = np.empty(cap, dtype=np.int64)
    m_rho = np.empty(cap, dtype=np.int64)
    m_draw = np.empty(cap, dtype=np.int64)
    m_pslip = np.empty(cap, dtype=np.float64)
    m_len = np.empty(cap, dtype=np.int64)
    m_start = np.empty(cap, dtype=np.int64)
    for m in range(cap):
        k, rho, j = m // (r * d), (m // d) % r, m % d
        m_plan[m], m_rho[m], m_draw[m] = k, rho, j
        m_pslip[m] = p_slip[rho]
        m_len[m] = lengths[k]
        m_start[m] = starts[rho, j]
    # one simulation per start cell, in ascending cell order
    n_cells = g * g
    sim_of_cell = np.full(n_cells, -1, dtype=np.int64)
    for m in range(cap):
        sim_of_cell[m_start[m]] = 0
    n = 0
    for c in range(n_cells):
        if sim_of_cell[c] == 0:
            sim_of_cell[c] = n
            n += 1
    nstate = base_state.shape[0]
    # Two buffers of states, read and written by turns: an action reads every state from
    # ``states`` and writes to ``after``, so a simulation split off reads its origin's
    # state before the action while the origin's new state goes elsewhere (no copies, no
    # races between workers). A simulation that did not run at an action never runs again
    # (its members are decided), so its stale row is never read.
    states = np.empty((cap, nstate), dtype=np.float64)
    after = np.empty((cap, nstate), dtype=np.float64)
    target = np.empty(cap, dtype=np.int64)
    here = np.zeros(cap, dtype=np.int64)
    done = np.zeros(cap, dtype=np.int64)
    half = g / 2.0
    for c in range(n_cells):
        s = sim_of_cell[c]
        if s < 0:
            continue
        target[s] = c
        for q in range(nstate):
            states[s, q] = base_state[q]
        # the agent moved by whole cells, as Physics.shifted_state does (its qpos is state[1:3]:
        # Physics.qpos_slice); centres holds cells_xy of every cell, so the shift is bit-identical
        states[s, 1] += centres[c, 0] - centres[start_cell, 0]
        states[s, 2] += centres[c, 1] - centres[start_cell, 1]
        x = states[s, 1] / cell_size
        x += half
        y = states[s, 2] / cell_size
        y = half - y
        here[s] = _cell(y, g) * g + _cell(x, g)
        if m_goal > 0 and here[s] == goal_cells[0]:
            done[s] = 1
    sim_of = np.empty(cap, dtype=np.int64)
    for m in range(cap):
        sim_of[m] = sim_of_cell[m_start[m]]
    width = actions.shape[1]
    settled = np.zeros(cap, dtype=np.bool_)
    seen = np.zeros(4 * cap, dtype=np.bool_)
    key_target = np.empty(4 * cap, dtype=np.int64)
    keys = np.empty(cap, dtype=np.int64)
    sim_seen = np.zeros(cap, dtype=np.bool_)
    running = np.arange(cap)
    tol2 = tol * tol
    chunk = np.zeros(1, dtype=np.int64)  # the next chunk of simulations a worker takes
    n_run = _decide(0, cap, running, sim_of, m_len, m_rho, m_plan, m_draw, done, m_goal, goal_cells, tail, dist, here,
                    settled, early_stop, out)
    total_steps = 0
    for t in range(width):
        if n_run == 0:
            break
        ids, goal_xy, origin, n = split_targets(
            t, n, n_run, running, sim_of, m_plan, m_draw, m_pslip, actions, slip_u, choice_u, other, moves, centres,
            target, here, done, seen, key_target, keys, sim_seen,
        )
        k = ids.shape[0]
        n_new = origin.shape[0]
        src = np.empty(k, dtype=np.int64)  # where each simulation's state comes from: its own row, or its origin's
        for i in range(k):
            src[i] = ids[i] if i < k - n_new else origin[i - (k - n_new)]
        _physics_action(fns, mp, dps, qaddrs, caddrs, states, after, src, ids, goal_xy, k, spec, steps, g, cell_size, tol2,
                        done, m_goal, goal_cells, here, settled, chunk)
        states, after = after, states  # each active simulation's state is now in its row of states
        total_steps += k * steps
        n_run = _decide(t + 1, n_run, running, sim_of, m_len, m_rho, m_plan, m_draw, done, m_goal, goal_cells, tail, dist,
                        here, settled, early_stop, out)
    return total_steps

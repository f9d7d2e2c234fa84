"""Compiled kernels (numba): the noise streams and the shared rollout engine.

Each kernel computes, bit for bit, what the numpy code beside it computes (tested in
``tests/test_kernels.py``):

* :func:`noise_uniforms` and :func:`child_seed_words` - the uniforms of
  :func:`crux_mj.noise.draw_noise_batch`: ``Generator(PCG64(child)).random(width)`` for
  the child SeedSequences ``parent.spawn`` gives (:mod:`crux_mj.seeding`), with NumPy's
  seed hashing, PCG64 seeding, 128-bit LCG step (on pairs of uint64), XSL-RR output
  and ``next_double``.
* :func:`run_shared` - what ``MujocoBatchEngine._run_shared`` (open loop, without
  paths) or ``_run_closed_shared`` computes, in one call: the commands and executed
  moves, the split of simulations by move, MuJoCo's own ``mj_step`` on one ``MjData``
  per worker thread, the true goal (and closed loop each rollout's subgoals) judged at
  every step, and the early-stop decisions. Each worker carries a simulation from action to
  action and takes the groups split off from a shared stack, so the workers never wait
  for each other between actions. It calls the C functions of the ``libmujoco`` the
  Python bindings loaded, at their addresses, so no Python runs between physics steps
  or actions.

Compiled code is cached on disk (numba's ``cache=True``, next to this file or in the
user's cache when that is not writable): the first use on a machine compiles for a few
seconds, later processes load it.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import threading

# GNU OpenMP's workers spin for about 300 000 iterations after each parallel region
# before they sleep: 7-8 ms of a core after every kernel call here, taken from whatever runs
# next (the mujoco.batch threads of rollouts whose paths are kept, say). With 10 000 they
# spin for well under a millisecond after a call. The engine's kernel has one parallel region
# per call, so this only decides whether a worker is still awake when the next call comes:
# 100 000 kept it awake between the bench's evaluations and took the start-up lag of the
# second worker away (about 1 % of a call), yet gave the same ratio to the C loop and slowed
# the Batch path after it (session 6). Read by libgomp when numba first loads it, so it
# must be set before any parallel kernel runs; a value the user set is kept.
os.environ.setdefault("GOMP_SPINCOUNT", "10000")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import types  # noqa: E402
from numba.core import cgutils  # noqa: E402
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
    entropy = np.empty(n_ent, dtype=np.uint64)
    entropy[: n_ent - 1] = prefix
    pool = np.empty(pool_size, dtype=np.uint64)
    for j in range(count):
        entropy[n_ent - 1] = keys[j] & _U32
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


def _bulk_prefix(parent: np.random.SeedSequence, first: int, count: int) -> np.ndarray | None:
    """``seeding.entropy_prefix`` as the kernels take it, or None where NumPy computes the seeds instead."""
    from . import seeding

    prefix = seeding.entropy_prefix(parent, first, count)
    return None if not count or prefix is None else np.array(prefix, dtype=np.uint64)


def _numpy_seed_words(parent: np.random.SeedSequence, first: int, count: int) -> np.ndarray:
    from . import seeding

    return np.ascontiguousarray(seeding.child_seed_words(parent, first, count), dtype=np.uint64)


def child_seed_words(parent: np.random.SeedSequence, first: int, count: int) -> np.ndarray:
    """:func:`crux_mj.seeding.child_seed_words` (4 words), compiled; the unusual parents go to it."""
    prefix = _bulk_prefix(parent, first, count)
    if prefix is None:
        return _numpy_seed_words(parent, first, count)
    return _child_words_kernel(prefix, np.arange(first, first + count, dtype=np.int64), int(parent.pool_size), 4)


@numba.njit(cache=True)
def _seeded_uniforms_kernel(prefix, first, count, pool_size, width):
    return noise_uniforms(_child_words_kernel(prefix, np.arange(first, first + count), pool_size, 4), width)


def seeded_uniforms(parent: np.random.SeedSequence, first: int, count: int, width: int) -> np.ndarray:
    """``noise_uniforms(child_seed_words(parent, first, count), width)``, in one compiled call where it can be.

    One call instead of two and no keys made in Python: the Python around the kernels
    costs more than their arithmetic when its code is cold, as it is after a rollout call.
    """
    prefix = _bulk_prefix(parent, first, count)
    if prefix is None:
        return noise_uniforms(_numpy_seed_words(parent, first, count), width)
    return _seeded_uniforms_kernel(prefix, first, count, int(parent.pool_size), width)


# ---- a position's cell --------------------------------------------------------------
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


# ---- the thread pool -----------------------------------------------------------------
@numba.njit(cache=True, parallel=True)
def _probe_threads(a):
    """A trivial parallel loop: running it makes numba load its threading layer."""
    for i in numba.prange(a.shape[0]):
        a[i] += 1.0
    return a


_WORKQUEUE_LOCK = threading.Lock()


@functools.lru_cache(maxsize=1)
def threading_layer() -> str:
    """The threading layer numba runs parallel kernels on in this process: ``omp``, ``tbb`` or ``workqueue``.

    numba takes TBB when its library is installed and compatible, then OpenMP (the
    system's ``libgomp``), then its own ``workqueue``; ``NUMBA_THREADING_LAYER`` can force
    one. The engine's kernel has one parallel region per call, so it runs well on any of
    them (session 6, bench workload on the workqueue: ratio to the C loop 0.79 open loop and
    0.94 closed loop, against 0.68 and 0.80 for the ``mujoco.batch`` path; session 5's kernel,
    with a region per action, was slower than the ``Batch`` path there).
    """
    with _WORKQUEUE_LOCK:  # the probe is a parallel launch too, and this may run in two threads at once
        _probe_threads(np.zeros(2))
    return numba.threading_layer()


def launch_lock():
    """What a caller holds while a parallel kernel runs: numba's workqueue takes one launch at a
    time (a second one from another thread aborts the process), the other layers any number."""
    return _WORKQUEUE_LOCK if threading_layer() == "workqueue" else contextlib.nullcontext()


# ---- MuJoCo's C functions, called from compiled code -------------------------------
_I8P = ir.IntType(8).as_pointer()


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


# ---- the shared rollout engine: a tree of simulations, no barrier between actions -----
_INT64_ARRAY = types.Array(types.int64, 1, "C")


def _slot(context, builder, signature, args):
    """The address of ``ary[i]``, for an intrinsic whose first two arguments are an int64 array and an index."""
    return builder.gep(context.make_array(signature.args[0])(context, builder, args[0]).data, [args[1]])


@intrinsic
def _cas(typingctx, ary, i, expected, new):
    """Atomic compare-and-swap of ``ary[i]`` (int64): sets ``new`` if it holds ``expected``; returns the old value."""

    def codegen(context, builder, signature, args):
        pair = builder.cmpxchg(_slot(context, builder, signature, args), args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 0)

    return types.int64(_INT64_ARRAY, types.intp, types.int64, types.int64), codegen


@intrinsic
def _add_at(typingctx, ary, i, value):
    """Atomically add ``value`` to ``ary[i]`` (int64); returns the value before."""

    def codegen(context, builder, signature, args):
        return builder.atomic_rmw("add", _slot(context, builder, signature, args), args[2], "seq_cst")

    return types.int64(_INT64_ARRAY, types.intp, types.int64), codegen


@intrinsic
def _load_at(typingctx, ary, i):
    """Atomic (sequentially consistent) load of ``ary[i]`` (int64)."""

    def codegen(context, builder, signature, args):
        return builder.load_atomic(_slot(context, builder, signature, args), "seq_cst", 8)

    return types.int64(_INT64_ARRAY, types.intp), codegen


@intrinsic
def _store_at(typingctx, ary, i, value):
    """Atomic (sequentially consistent) store of ``value`` into ``ary[i]`` (int64)."""

    def codegen(context, builder, signature, args):
        builder.store_atomic(args[2], _slot(context, builder, signature, args), "seq_cst", 8)
        return context.get_dummy_value()

    return types.void(_INT64_ARRAY, types.intp, types.int64), codegen


# x86's spin-wait hint, through LLVM's intrinsic (numba's LLVM has no inline assembler); on
# other CPUs, where it has not been tried, a waiting worker spins without one
_PAUSE = os.uname().machine == "x86_64"


@intrinsic
def _spin_pause(typingctx):
    """The CPU's spin-wait hint (``pause`` on x86), so a waiting worker spares its core's sibling."""

    def codegen(context, builder, signature, args):
        if _PAUSE:
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause")
            builder.call(fn, [])
        return context.get_dummy_value()

    return types.void(), codegen


# indices into the engine's shared control words (one int64 array): the stack's lock, its
# height, the nodes not yet finished (waiting or running), the state rows taken
_LOCK, _TOP, _OPEN, _ROWS = 0, 1, 2, 3


# columns of the members' table: plan, regime, draw, the actions after which a member is
# decided at the latest (its plan's length, or the horizon in closed loop), and its own
# subgoal progress (closed loop)
_M_PLAN, _M_RHO, _M_DRAW, _M_LIMIT, _M_DONE = 0, 1, 2, 3, 4
# columns of the stack's nodes: members perm[lo:hi], actions done, the state's row, the target
# cell (open loop), the true goal's progress, the cell, the executed move or -1
_N_LO, _N_HI, _N_T, _N_ROW, _N_TARGET, _N_DONE, _N_HERE, _N_MOVE = 0, 1, 2, 3, 4, 5, 6, 7


@numba.njit(cache=True, nogil=True)
def _tree_worker(w, fns, mp, dp, qaddr, caddr, states, spec, ctl, nodes, perm, cmd, tmp, mem, m_pslip, closed, actions,
                 plan_goals, plan_len, first_move, slip_u, choice_u, other, moves, centres, goal_cells, tail, dist, width,
                 steps, g, cell_size, tol2, early_stop, out, actions_run):
    """One worker of :func:`run_shared`: takes nodes from the shared stack until no work is left anywhere.

    Nothing in the loop calls a function with an array: numba counts references to an
    array atomically at such calls, and two workers doing so on the same arrays stall
    each other on that counter's cache line (about a tenth of the physics' time, measured).
    """
    qpos = numba.carray(_f64ptr(qaddr), 2)
    ctrl = numba.carray(_f64ptr(caddr), 2)
    rows_at, row_bytes = states.ctypes.data, states.shape[1] * 8  # row addresses, without array views
    half = g / 2.0
    m_goal = goal_cells.shape[0]
    counts = np.zeros(4, dtype=np.int64)
    at = np.empty(4, dtype=np.int64)
    path = np.empty(steps + 1, dtype=np.int64)  # the cells an action passed through, each once in a row
    n_run = 0
    while True:
        if _load_at(ctl, _TOP) == 0:  # no node waiting: wait for one, or for the end of all work
            while _load_at(ctl, _TOP) == 0 and _load_at(ctl, _OPEN) != 0:
                _spin_pause()
            if _load_at(ctl, _OPEN) == 0:
                break
            continue
        while _cas(ctl, _LOCK, 0, 1) != 0:
            _spin_pause()
        top = _load_at(ctl, _TOP)
        if top == 0:
            _store_at(ctl, _LOCK, 0)
            continue
        top -= 1
        lo, hi, t, row = nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_T], nodes[top, _N_ROW]
        target, d, here, move = nodes[top, _N_TARGET], nodes[top, _N_DONE], nodes[top, _N_HERE], nodes[top, _N_MOVE]
        _store_at(ctl, _TOP, top)
        _store_at(ctl, _LOCK, 0)
        # The node: members perm[lo:hi] of a simulation in the state of ``row`` after t actions,
        # in cell ``here``, its open-loop target at cell ``target``; ``move`` is their executed
        # move at action t when they were split off, or -1 when they are still to be decided
        # and split (a root, at t = 0, whose members have seen only their start cell).
        _call_mdsi(fns[1], mp, dp, rows_at + row * row_bytes, spec)
        settled = False  # nothing has settled before the first action
        path[0] = here
        n_path = 1
        while True:
            if move < 0:
                # decided after t actions (as _run_shared's and _run_closed_shared's decisions),
                # the members still running kept in order
                kept = lo
                complete = d >= m_goal
                need = 0
                if early_stop and settled and not complete:
                    last = d if d < m_goal - 1 else m_goal - 1
                    need = dist[goal_cells[last], here] + tail[last]
                for i in range(lo, hi):
                    m = perm[i]
                    limit = mem[m, _M_LIMIT]
                    decided = limit <= t
                    if closed:  # the member's own subgoals, through the cells of the last action
                        k = mem[m, _M_PLAN]
                        pd = mem[m, _M_DONE]
                        for q in range(n_path):
                            if pd < plan_len[k] and path[q] == plan_goals[k, pd]:
                                pd += 1
                        mem[m, _M_DONE] = pd
                        decided = decided or pd >= plan_len[k]
                    if early_stop:
                        decided = decided or complete
                        if settled and not decided:
                            decided = limit - t < need
                    if decided:
                        if complete:
                            out[mem[m, _M_RHO], mem[m, _M_PLAN], mem[m, _M_DRAW]] = True
                    else:
                        perm[kept] = m
                        kept += 1
                hi = kept
                if hi == lo or t >= width:
                    break
                # each member's executed move at action t: its command (its plan's action, or the
                # first move towards its next subgoal), slipped as noise.slipped does
                for mv in range(4):
                    counts[mv] = 0
                for i in range(lo, hi):
                    m = perm[i]
                    if closed:
                        c = first_move[here, plan_goals[mem[m, _M_PLAN], mem[m, _M_DONE]]]
                        if c < 0:  # as the controller: never reached by a running rollout
                            c = 0
                    else:
                        c = actions[mem[m, _M_PLAN], t]
                    j = mem[m, _M_DRAW]
                    if slip_u[j, t] < m_pslip[m]:
                        ch = np.int64(choice_u[j, t] * 3.0)
                        if ch > 2:
                            ch = 2
                        c = other[c, ch]
                    cmd[i] = c
                    counts[c] += 1
                move = -1
                groups = 0
                for mv in range(4):
                    if counts[mv] > 0:
                        groups += 1
                        if move < 0:
                            move = mv
                if groups > 1:
                    # split by move: the first move's group stays on this worker's MjData, the
                    # others go onto the stack with a copy of its state
                    pos = lo
                    for mv in range(4):
                        at[mv] = pos
                        pos += counts[mv]
                    for i in range(lo, hi):
                        mv = cmd[i]
                        tmp[at[mv]] = perm[i]
                        at[mv] += 1
                    for i in range(lo, hi):
                        perm[i] = tmp[i]
                    new_row = _add_at(ctl, _ROWS, 1)
                    _call_mdsi(fns[2], mp, dp, rows_at + new_row * row_bytes, spec)
                    _add_at(ctl, _OPEN, groups - 1)
                    while _cas(ctl, _LOCK, 0, 1) != 0:
                        _spin_pause()
                    top = _load_at(ctl, _TOP)
                    pos = lo + counts[move]
                    for mv in range(move + 1, 4):
                        if counts[mv] == 0:
                            continue
                        nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_T], nodes[top, _N_ROW] = pos, pos + counts[mv], t, new_row
                        nodes[top, _N_TARGET], nodes[top, _N_DONE], nodes[top, _N_HERE], nodes[top, _N_MOVE] = target, d, here, mv
                        top += 1
                        pos += counts[mv]
                    _store_at(ctl, _TOP, top)
                    _store_at(ctl, _LOCK, 0)
                    hi = lo + counts[move]
            # action t: one cell by the move (from the last target open loop, from the agent's
            # cell closed loop), judged at every step
            target = moves[here if closed else target, move]
            move = -1
            ctrl[0] = centres[target, 0]
            ctrl[1] = centres[target, 1]
            c = here
            n_path = 0
            for k in range(steps):
                _call_md(fns[0], mp, dp)
                x = qpos[0] / cell_size
                x += half
                y = qpos[1] / cell_size
                y = half - y
                step_cell = _cell(y, g) * g + _cell(x, g)
                if d < m_goal and step_cell == goal_cells[d]:
                    d += 1
                if step_cell != c:
                    path[n_path] = step_cell
                    n_path += 1
                c = step_cell
            here = c
            dx = qpos[0] - ctrl[0]
            dy = qpos[1] - ctrl[1]
            settled = dx * dx + dy * dy <= tol2
            n_run += 1
            t += 1
        _add_at(ctl, _OPEN, -1)
    actions_run[w] = n_run


@numba.njit(cache=True, nogil=True, parallel=True)
def _tree_workers(fns, mp, dps, qaddrs, caddrs, states, spec, ctl, nodes, perm, cmd, tmp, mem, m_pslip, closed, actions,
                  plan_goals, plan_len, first_move, slip_u, choice_u, other, moves, centres, goal_cells, tail, dist, width,
                  steps, g, cell_size, tol2, early_stop, out, actions_run):
    """The engine's one parallel region: ``len(dps)`` workers (:func:`_tree_worker`).

    With fewer threads than workers a thread runs workers one after another; that still
    finishes, since a worker only stops when no work is left anywhere."""
    for w in numba.prange(dps.shape[0]):
        _tree_worker(w, fns, mp, dps[w], qaddrs[w], caddrs[w], states, spec, ctl, nodes, perm, cmd, tmp, mem, m_pslip, closed,
                     actions, plan_goals, plan_len, first_move, slip_u, choice_u, other, moves, centres, goal_cells, tail,
                     dist, width, steps, g, cell_size, tol2, early_stop, out, actions_run)


@numba.njit(cache=True, nogil=True)
def run_shared(
    fns, mp, dps, qaddrs, caddrs, base_state, spec, start_cell, offsets, n_offsets, start_u, p_slip, closed, lengths, actions,
    plan_goals, plan_len, first_move, slip_u, choice_u, other, moves, centres, goal_cells, tail, dist, steps, g, cell_size,
    tol, early_stop, out,
):
    """What ``MujocoBatchEngine._run_shared`` (without paths) or ``_run_closed_shared`` computes, in one call.

    ``out`` (R, K, D) gets the successes. Members are plan-major, then regime, then draw
    (``engine._Members``): member m runs plan ``m // (R * D)`` under regime ``(m // D) % R``
    on draw ``m % D``, from the perturbed start of that draw under that regime
    (``noise.start_cells``: regime rho's ``n_offsets[rho]`` offsets are ``offsets[rho, :n]``,
    picked by ``start_u``, and the cell is clamped to the grid). Members that start in a
    cell start in one simulation. Before each action a simulation's running members are
    split by executed move; the physics is MuJoCo's ``mj_step``, judged against the true
    goal at every step; after it the members are decided.

    Open loop, a member commands its plan's actions (``actions``, ``lengths``) and is
    decided once its plan has ended, the goal is met, or the agent settled with fewer
    actions left than moves needed. ``closed``, it commands the first move from the
    agent's cell towards its plan's next subgoal (``first_move[cell, subgoal cell]``;
    subgoals ``plan_goals[k, :plan_len[k]]``, progress judged at every step) and is
    decided once its subgoals are done, the horizon (``slip_u``'s width) is reached, the
    goal is met, or the agent settled with fewer actions left in the horizon than moves
    needed.

    A simulation's members, its physics and its splits depend on that simulation alone,
    so the simulations form a tree and the order they run in changes nothing: each
    worker (:func:`_tree_worker`) carries a simulation from action to action on its own
    MjData, and when its members split, one group stays and the others go, with a copy
    of the state (``mj_getState``, ``mjSTATE_INTEGRATION``), onto a shared stack that
    idle workers take from (``mj_setState``). There is no barrier between actions and
    no serial work between them. The same members, physics, decisions and steps as the
    engine's ``Batch`` path.

    Returns:
        Physics steps simulated.
    """
    r, d = n_offsets.shape[0], start_u.shape[0]
    row0, col0 = start_cell // g, start_cell % g
    k_plans = lengths.shape[0]
    cap = k_plans * r * d
    m_goal = goal_cells.shape[0]
    horizon = slip_u.shape[1]
    width = horizon if closed else actions.shape[1]
    mem = np.zeros((cap, 5), dtype=np.int64)
    m_pslip = np.empty(cap, dtype=np.float64)
    m_start = np.empty(cap, dtype=np.int64)
    n_cells = g * g
    per_cell = np.zeros(n_cells + 1, dtype=np.int64)
    for m in range(cap):
        k, rho, j = m // (r * d), (m // d) % r, m % d
        i = np.int64(start_u[j] * n_offsets[rho])
        if i > n_offsets[rho] - 1:
            i = n_offsets[rho] - 1
        row = min(max(row0 + offsets[rho, i, 0], 0), g - 1)
        col = min(max(col0 + offsets[rho, i, 1], 0), g - 1)
        mem[m, _M_PLAN], mem[m, _M_RHO], mem[m, _M_DRAW] = k, rho, j
        mem[m, _M_LIMIT] = horizon if closed else lengths[k]
        m_pslip[m] = p_slip[rho]
        m_start[m] = row * g + col
        per_cell[m_start[m] + 1] += 1
    for c in range(n_cells):  # members grouped by start cell, in member order
        per_cell[c + 1] += per_cell[c]
    perm = np.empty(cap, dtype=np.int64)
    at = per_cell[:n_cells].copy()
    for m in range(cap):
        perm[at[m_start[m]]] = m
        at[m_start[m]] += 1
    # one row of state per start cell and per split (a split makes at least one more
    # simulation, and there are at most as many simulations as members); a node per simulation
    nstate = base_state.shape[0]
    states = np.empty((cap, nstate), dtype=np.float64)
    nodes = np.zeros((cap, 8), dtype=np.int64)
    half = g / 2.0
    top = 0
    for c in range(n_cells):  # one simulation per start cell (in ascending cell order), a root
        if per_cell[c] == per_cell[c + 1]:
            continue
        for q in range(nstate):
            states[top, q] = base_state[q]
        # the agent moved by whole cells, as Physics.shifted_state does (its qpos is state[1:3]:
        # Physics.qpos_slice); centres holds cells_xy of every cell, so the shift is bit-identical
        states[top, 1] += centres[c, 0] - centres[start_cell, 0]
        states[top, 2] += centres[c, 1] - centres[start_cell, 1]
        x = states[top, 1] / cell_size
        x += half
        y = states[top, 2] / cell_size
        y = half - y
        here = _cell(y, g) * g + _cell(x, g)
        nodes[top, _N_LO], nodes[top, _N_HI], nodes[top, _N_ROW] = per_cell[c], per_cell[c + 1], top
        nodes[top, _N_TARGET], nodes[top, _N_HERE], nodes[top, _N_MOVE] = c, here, -1
        nodes[top, _N_DONE] = 1 if m_goal > 0 and here == goal_cells[0] else 0
        top += 1
    nw = dps.shape[0]
    ctl = np.zeros(4, dtype=np.int64)
    ctl[_TOP], ctl[_OPEN], ctl[_ROWS] = top, top, top
    actions_run = np.zeros(nw, dtype=np.int64)
    _tree_workers(fns, mp, dps, qaddrs, caddrs, states, spec, ctl, nodes, perm, np.empty(cap, dtype=np.int64),
                  np.empty(cap, dtype=np.int64), mem, m_pslip, closed, actions, plan_goals, plan_len, first_move, slip_u,
                  choice_u, other, moves, centres, goal_cells, tail, dist, width, steps, g, cell_size, tol * tol, early_stop,
                  out, actions_run)
    return actions_run.sum() * steps

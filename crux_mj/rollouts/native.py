"""What the compiled rollout kernel needs below Python: MuJoCo's C functions, atomics, the thread pool.

* :func:`mujoco_functions` finds ``mj_step``, ``mj_setState`` and ``mj_getState`` in the
  ``libmujoco`` the Python bindings loaded, and checks them before anything relies on
  them: the library must report the bindings' version, and one step through the
  addresses must give the bindings' own state bit for bit. Otherwise it raises
  :class:`~crux_mj.errors.EngineError`, so a mismatch is an error, never a crash.
* Intrinsics call those functions at their addresses from compiled code, and give the
  kernel's shared stack its atomic operations (numba's LLVM has no inline assembler).
* :func:`threading_layer` and :func:`launch_lock`: numba's thread pool, on any of its layers.
* :func:`disable_mujoco_timers`: MuJoCo's profiling timers off, for the whole process.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import platform
import sys
import threading

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ..errors import EngineError

_I8P = ir.IntType(8).as_pointer()
_INT64_ARRAY = types.Array(types.int64, 1, "C")


# ---- MuJoCo's C functions, called from compiled code -------------------------------
@intrinsic
def f64ptr(typingctx, addr):
    """The address ``addr`` (an integer) as a float64 pointer, for ``numba.carray``."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@intrinsic
def call_md(typingctx, fn, m, d):
    """``fn(m, d)`` for a C function ``void fn(const mjModel*, mjData*)`` at address ``fn``."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_mdsi(typingctx, fn, m, d, s, spec):
    """``fn(m, d, state, spec)`` for ``mj_getState`` / ``mj_setState`` at address ``fn``."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P, _I8P, ir.IntType(32)])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        spec32 = builder.trunc(args[4], ir.IntType(32))
        builder.call(
            f,
            [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P), builder.inttoptr(args[3], _I8P), spec32],
        )
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True)
def _step_through(fns, m, d, state_in, state_out, spec):
    """mj_setState, mj_step and mj_getState at the addresses ``fns``, as the kernel calls them."""
    call_mdsi(fns[1], m, d, state_in.ctypes.data, spec)
    call_md(fns[0], m, d)
    call_mdsi(fns[2], m, d, state_out.ctypes.data, spec)


_CHECK_XML = """<mujoco><worldbody><body><joint name="x" type="slide" axis="1 0 0" damping="3"/>
<geom type="sphere" size="0.1" mass="1"/></body></worldbody>
<actuator><position joint="x" kp="50"/></actuator></mujoco>"""


class _DlInfo(ctypes.Structure):
    """``Dl_info`` of ``dladdr``: the file and base address of the object holding an address."""

    _fields_ = [
        ("dli_fname", ctypes.c_char_p),
        ("dli_fbase", ctypes.c_void_p),
        ("dli_sname", ctypes.c_char_p),
        ("dli_saddr", ctypes.c_void_p),
    ]


def bindings_module_path() -> str:
    """The file of the bindings' extension module that defines ``mujoco.mj_step``.

    Raises:
        EngineError: If that module has no file.
    """
    module = sys.modules.get(getattr(mujoco.mj_step, "__module__", ""))
    path = getattr(module, "__file__", None)
    if path is None:
        raise EngineError(f"{_NO_LIBRARY}: the module defining mujoco.mj_step has no file; {_FIX}")
    return path


@functools.lru_cache(maxsize=1)
def bindings_library() -> ctypes.CDLL:
    """MuJoCo's C library exactly as the Python bindings loaded it.

    The handle is the one of the bindings' own extension module (:func:`bindings_module_path`),
    already loaded, so no second copy is opened. A symbol looked up through it resolves in
    that module's own dependencies, which is the ``libmujoco`` the bindings call. No folder is
    searched, so whatever other ``libmujoco*`` files a release puts beside it (a renderer, a
    plugin) are never chosen.

    Raises:
        EngineError: If the module cannot be opened, or MuJoCo's functions cannot be found through it.
    """
    path = bindings_module_path()
    try:
        lib = ctypes.CDLL(path)
        for name in ("mj_step", "mj_setState", "mj_getState", "mj_versionString"):
            getattr(lib, name)
    except (OSError, AttributeError) as e:
        raise EngineError(f"{_NO_LIBRARY} through the bindings' module {path} ({e}); {_FIX}") from None
    return lib


def library_path() -> str:
    """The file of the MuJoCo C library the bindings loaded (see :func:`bindings_library`).

    Found by ``dladdr`` on the address of ``mj_step``; where the platform has no ``dladdr``,
    the bindings' module through which the library is reached.
    """
    address = ctypes.cast(bindings_library().mj_step, ctypes.c_void_p)
    info = _DlInfo()
    try:
        found = ctypes.CDLL(None).dladdr(address, ctypes.byref(info))
    except (OSError, AttributeError, TypeError):
        found = 0
    return os.path.realpath(info.dli_fname.decode() if found and info.dli_fname else bindings_module_path())


_NO_LIBRARY = "the rollout engine calls MuJoCo's C library, and it cannot be reached"
_FIX = "reinstall mujoco, or use --world-model mujoco-reference (the same physics one step at a time, slow)"


def load_mujoco_functions() -> np.ndarray:
    """Addresses of ``mj_step``, ``mj_setState`` and ``mj_getState``, checked against the bindings (module docstring).

    Raises:
        EngineError: If the library is missing, is another version, or steps differently.
    """
    lib, path = bindings_library(), library_path()
    lib.mj_versionString.restype = ctypes.c_char_p
    version = lib.mj_versionString().decode()
    if version != mujoco.mj_versionString():
        raise EngineError(
            f"MuJoCo's C library {path} is version {version}, the bindings {mujoco.mj_versionString()}; reinstall mujoco"
        )
    fns = np.array(
        [ctypes.cast(getattr(lib, f), ctypes.c_void_p).value for f in ("mj_step", "mj_setState", "mj_getState")],
        dtype=np.int64,
    )
    check_functions(fns, path)
    return fns


def check_functions(fns: np.ndarray, path: str) -> None:
    """Step a small model once through ``fns`` as the kernel does, and once through the bindings.

    Raises:
        EngineError: If the two states differ in any bit (or the step left the state as it was).
    """
    model = mujoco.MjModel.from_xml_string(_CHECK_XML)
    data, expected = mujoco.MjData(model), mujoco.MjData(model)
    state = np.array([0.25, 0.1, -0.3, 0.7], dtype=np.float64)  # time, qpos, qvel, ctrl
    spec = int(
        mujoco.mjtState.mjSTATE_TIME
        | mujoco.mjtState.mjSTATE_QPOS
        | mujoco.mjtState.mjSTATE_QVEL
        | mujoco.mjtState.mjSTATE_CTRL
    )
    got, want = np.empty_like(state), np.empty_like(state)
    _step_through(fns, model._address, data._address, state.copy(), got, spec)
    mujoco.mj_setState(model, expected, state, spec)
    mujoco.mj_step(model, expected)
    mujoco.mj_getState(model, expected, want, spec)
    if not np.array_equal(got.view(np.uint64), want.view(np.uint64)) or np.array_equal(got, state):
        raise EngineError(f"a step through MuJoCo's C library {path} differs from the bindings' own; reinstall mujoco")


#: :func:`load_mujoco_functions`, once per process.
mujoco_functions = functools.lru_cache(maxsize=1)(load_mujoco_functions)


def disable_mujoco_timers() -> bool:
    """Stop MuJoCo timing the parts of every step (``mjData.timer``), in this whole process.

    MuJoCo times each stage of a step through its global ``mjcb_time`` callback, which the
    Python bindings install when imported. For a model as small as the rollout model that
    costs about two thirds of each step; crux-mj never reads the timers, and the physics is
    bit-identical without them (tested). ``mjData.timer`` then stays zero, also for any other
    code in the process, which is why only the command line calls this, and a library user
    chooses to. Idempotent.

    Returns:
        Whether the timers were on.
    """
    was_on = mujoco_timers_on()
    _timer_slot().value = None
    return was_on


def mujoco_timers_on() -> bool:
    """Whether MuJoCo times the stages of each step (see :func:`disable_mujoco_timers`)."""
    return _timer_slot().value is not None


def _timer_slot() -> ctypes.c_void_p:
    return ctypes.c_void_p.in_dll(bindings_library(), "mjcb_time")


# ---- atomics for the kernel's shared stack ----------------------------------------
def _slot(context, builder, signature, args):
    """The address of ``ary[i]``, for an intrinsic whose first two arguments are an int64 array and an index."""
    return builder.gep(context.make_array(signature.args[0])(context, builder, args[0]).data, [args[1]])


@intrinsic
def cas(typingctx, ary, i, expected, new):
    """Atomic compare-and-swap of ``ary[i]`` (int64): sets ``new`` if it holds ``expected``; returns the old value."""

    def codegen(context, builder, signature, args):
        pair = builder.cmpxchg(_slot(context, builder, signature, args), args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 0)

    return types.int64(_INT64_ARRAY, types.intp, types.int64, types.int64), codegen


@intrinsic
def add_at(typingctx, ary, i, value):
    """Atomically add ``value`` to ``ary[i]`` (int64); returns the value before."""

    def codegen(context, builder, signature, args):
        return builder.atomic_rmw("add", _slot(context, builder, signature, args), args[2], "seq_cst")

    return types.int64(_INT64_ARRAY, types.intp, types.int64), codegen


@intrinsic
def load_at(typingctx, ary, i):
    """Atomic (sequentially consistent) load of ``ary[i]`` (int64)."""

    def codegen(context, builder, signature, args):
        return builder.load_atomic(_slot(context, builder, signature, args), "seq_cst", 8)

    return types.int64(_INT64_ARRAY, types.intp), codegen


@intrinsic
def store_at(typingctx, ary, i, value):
    """Atomic (sequentially consistent) store of ``value`` into ``ary[i]`` (int64)."""

    def codegen(context, builder, signature, args):
        builder.store_atomic(args[2], _slot(context, builder, signature, args), "seq_cst", 8)
        return context.get_dummy_value()

    return types.void(_INT64_ARRAY, types.intp, types.int64), codegen


# x86's spin-wait hint, through LLVM's intrinsic; on other CPUs a waiting worker spins without one
_PAUSE = platform.machine().lower() in ("x86_64", "amd64")


@intrinsic
def spin_pause(typingctx):
    """The CPU's spin-wait hint (``pause`` on x86), so a waiting worker spares its core's sibling."""

    def codegen(context, builder, signature, args):
        if _PAUSE:
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause"
            )
            builder.call(fn, [])
        return context.get_dummy_value()

    return types.void(), codegen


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
    one. The kernel has one parallel region per call, so it runs well on any of them.
    """
    with _WORKQUEUE_LOCK:  # the probe is a parallel launch too, and this may run in two threads at once
        _probe_threads(np.zeros(2))
    return numba.threading_layer()


def launch_lock():
    """What a caller holds while a parallel kernel runs: numba's workqueue takes one launch at a
    time (a second one from another thread aborts the process), the other layers any number."""
    return _WORKQUEUE_LOCK if threading_layer() == "workqueue" else contextlib.nullcontext()

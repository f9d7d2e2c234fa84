"""What the kernel stands on: MuJoCo's C functions (checked when loaded) and numba's thread pools."""

import ctypes
import json
import os
import shutil
import subprocess
import sys

import mujoco
import numba
import numpy as np
import pytest
from conftest import MILD, candidates, draws, request

from crux_mj.errors import EngineError
from crux_mj.rollouts import native
from crux_mj.rollouts.engine import MujocoEngine


def test_the_kernel_calls_the_library_the_bindings_loaded():
    native.mujoco_functions()
    with open(f"/proc/{os.getpid()}/maps") as maps:
        mapped = {line.split()[-1] for line in maps if "libmujoco" in line}
    assert len(mapped) == 1, mapped  # one copy of libmujoco, shared with the bindings
    assert os.path.dirname(next(iter(mapped))) == os.path.dirname(os.path.realpath(mujoco.__file__))


_DECOY_RUN = """
import json, os, sys
import mujoco
from crux_mj.rollouts import native
native.mujoco_functions()
with open(f"/proc/{os.getpid()}/maps") as maps:
    mapped = sorted({line.split()[-1] for line in maps if "libmujoco" in line})
print(json.dumps({"bindings": mujoco.__file__, "library": native.library_path(), "mapped": mapped}))
"""


def test_decoy_libraries_beside_the_real_one_are_never_chosen(tmp_path):
    """A copy of the bindings with other ``libmujoco*`` names that sort before and after the real one."""
    real = native.library_path()
    folder = os.path.dirname(os.path.realpath(mujoco.__file__))
    copy = tmp_path / "mujoco"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("*_test.py", "testdata", "doc"))
    decoys = ["libmujoco.so", "libmujoco.so.0", "libmujoco.so.99.0.0", "libmujoco_aaa.so", "libmujoco_zzz.so"]
    for name in decoys:  # not libraries at all: loading any one of them fails
        (copy / name).write_bytes(b"not a shared library")
    r = subprocess.run(
        [sys.executable, "-c", _DECOY_RUN],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"},
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["bindings"].startswith(str(tmp_path))  # the copy's bindings were the ones imported
    assert got["library"] == str(copy / os.path.basename(real))
    assert got["mapped"] == [got["library"]]


@pytest.fixture
def fresh_library_lookup():
    native.bindings_library.cache_clear()
    yield
    native.bindings_library.cache_clear()


def test_bindings_without_a_loadable_module_name_the_file_and_the_fix(monkeypatch, fresh_library_lookup):
    def fake_step(m, d):  # defined in this test file, which is no shared library
        pass

    monkeypatch.setattr(mujoco, "mj_step", fake_step)
    with pytest.raises(EngineError, match=r"test_native\.py.*reinstall mujoco.*mujoco-reference"):
        native.bindings_library()


def test_wrong_function_addresses_are_an_error_not_a_crash():
    fns = native.load_mujoco_functions()
    native.check_functions(fns, "libmujoco")  # the real ones pass
    # mj_forward has mj_step's signature but integrates nothing; mj_getState in place of mj_setState
    forward = ctypes.cast(ctypes.CDLL(native.library_path()).mj_forward, ctypes.c_void_p).value
    for bad in (np.array([forward, fns[1], fns[2]]), np.array([fns[0], fns[2], fns[2]])):
        with pytest.raises(EngineError, match="differs from the bindings"):
            native.check_functions(bad.astype(np.int64), "libmujoco")


def test_another_mujoco_version_is_refused(monkeypatch):
    monkeypatch.setattr(mujoco, "mj_versionString", lambda: "0.0.0")
    with pytest.raises(EngineError, match="reinstall mujoco"):
        native.load_mujoco_functions()


_SUBPROCESS_RUN = """
import json, sys, threading
import numpy as np
sys.path.insert(0, sys.argv[1])
from conftest import MILD, candidates, draws, request
from crux_mj.config import ArenaConfig
from crux_mj.rollouts import native
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel
physics, scores = candidates(ArenaConfig(), 3, k=4)
got = {}
for closed in (False, True):
    req = request(physics, scores, (MILD,), draws(3, 30), closed)
    ref = ReferenceWorldModel().evaluate(req)
    for nthread in (2, 3):
        with MujocoEngine(nthread=nthread) as eng:
            got[f"{closed}_{nthread}"] = bool(np.array_equal(eng.evaluate(req).success, ref.success))
# engines on three threads at once, from their first call: on the workqueue the launches
# take turns (native.launch_lock), or the process aborts
req = request(physics, scores, (MILD,), draws(3, 30))
many = [[], [], []]
def run(i):
    with MujocoEngine(nthread=2) as eng:
        for _ in range(8):
            many[i].append(eng.evaluate(req).success.tolist())
threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
[t.start() for t in threads]
[t.join() for t in threads]
got["concurrent_identical"] = all(m == many[0][:1] * 8 for m in many)
got["layer"] = native.threading_layer()
print(json.dumps(got))
"""


@pytest.mark.parametrize(
    "env", [pytest.param({"NUMBA_THREADING_LAYER": "workqueue"}, marks=pytest.mark.slow), {"NUMBA_NUM_THREADS": "1"}]
)
def test_the_kernel_runs_on_every_thread_pool_and_with_fewer_threads_than_workers(env):
    """numba's own workqueue (no OpenMP installed), and one thread running the kernel's 2 or 3 workers in turn."""
    tests = os.path.dirname(__file__)
    r = subprocess.run(
        [sys.executable, "-c", _SUBPROCESS_RUN, tests],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    if "NUMBA_THREADING_LAYER" in env:
        assert got.pop("layer") == "workqueue"
    got.pop("layer", None)
    assert all(got.values()), got


def test_the_kernel_leaves_the_callers_numba_thread_count_alone(arena):
    physics, scores = candidates(arena, 2, k=2)
    before = numba.get_num_threads()
    with MujocoEngine(nthread=1) as eng:
        eng.evaluate(request(physics, scores, (MILD,), draws(2, 5)))
    assert numba.get_num_threads() == before


def test_mujoco_timers_off_change_no_physics(arena, engine):
    physics, scores = candidates(arena, 8, k=3)
    req = request(physics, scores, (MILD,), draws(8, 20), keep=20, early_stop=False)
    subprocess_code = """
import sys; sys.path.insert(0, sys.argv[1])
import numpy as np
from conftest import MILD, candidates, draws, request
from crux_mj.config import ArenaConfig
from crux_mj.rollouts import native
from crux_mj.rollouts.engine import MujocoEngine
physics, scores = candidates(ArenaConfig(), 8, k=3)
req = request(physics, scores, (MILD,), draws(8, 20), keep=20, early_stop=False)
assert native.mujoco_timers_on() and native.disable_mujoco_timers() and not native.mujoco_timers_on()
with MujocoEngine(nthread=2) as eng:
    got = eng.evaluate(req)
np.save(sys.argv[2], got.paths)
"""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "paths.npy")
        r = subprocess.run(
            [sys.executable, "-c", subprocess_code, os.path.dirname(__file__), out],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr
        without = np.load(out)
    assert native.mujoco_timers_on()  # this process keeps them
    assert without.tobytes() == engine.evaluate(req).paths.tobytes()

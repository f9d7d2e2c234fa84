"""The compiled kernels (``crux_mj.kernels``) against the numpy and ``mujoco.batch`` code they stand for: bit for bit."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from crux_mj import kernels, seeding
from crux_mj.config import NoiseConfig, TaskConfig
from crux_mj.engine import MujocoBatchEngine, ReferenceWorldModel
from crux_mj.interpret import generate_candidates
from crux_mj.noise import draw_noise_batch, draw_noise_batch_generators
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.tasks import sample_task


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


def _setup(arena, seed, k=6, n_objects=3):
    task = sample_task(arena, TaskConfig(n_objects=n_objects), np.random.default_rng(seed))
    ph = Physics(arena, task)
    cands = generate_candidates(task.true_order, k, np.random.default_rng(seed))
    return task, ph, [plan_for(c.goal, task.start, task.object_cells, arena.grid_size) for c in cands]


def test_pcg64_uniforms_are_numpys_for_any_seed_words():
    rng = np.random.default_rng(0)
    words = rng.integers(0, 2**63, (500, 4), dtype=np.uint64) * np.uint64(2) + rng.integers(0, 2, (500, 4), dtype=np.uint64)
    words[:3] = 0
    words[3:6] = np.uint64(2**64 - 1)
    ours = kernels.noise_uniforms(words, 23)
    ref = np.array([np.random.Generator(np.random.PCG64(seeding._FixedSeedWords(w))).random(23) for w in words])
    assert np.array_equal(_bits(ours), _bits(ref))


@pytest.mark.parametrize("entropy,spawn_key,pool_size", [(0, (), 4), (7, (3,), 4), (2**70 + 5, (1, 2), 4), (123, (), 8), (9, (2**33,), 4)])
def test_noise_batches_are_those_of_numpys_generators(entropy, spawn_key, pool_size):
    parent = np.random.SeedSequence(entropy, spawn_key=spawn_key, pool_size=pool_size)
    for first, count in ((0, 0), (0, 1), (5, 37), (2**32 - 3, 6)):
        words = kernels.child_seed_words(parent, first, count)
        ref = np.array([seeding.child(parent, first + j).generate_state(4, np.uint64) for j in range(count)], dtype=np.uint64)
        assert np.array_equal(words, ref.reshape(count, 4))
        a, b = draw_noise_batch(parent, count, 9, first), draw_noise_batch_generators(parent, count, 9, first)
        for f in ("start_u", "slip_u", "choice_u"):
            assert np.array_equal(_bits(getattr(a, f)), _bits(getattr(b, f)))
        if count:  # and each rollout is what a Generator of its own child stream draws
            own = seeding.generator(parent, first + count - 1).random(1 + 2 * 9)
            assert np.array_equal(_bits(own), _bits(np.concatenate([a.start_u[-1:], a.slip_u[-1], a.choice_u[-1]])))


# p_slip only, radius too, a duplicate regime, the clean regime, and a regime whose
# starts run off the grid (clamped)
_REGIMES = ((0.0, 0), (0.15, 1), (0.3, 2), (0.3, 2), (0.0, 2), (0.45, 3))


@pytest.mark.parametrize(
    "seed,early_stop,k,chunk,closed",
    [
        (0, True, 6, 4096, False), (1, True, 8, 64, False), (2, False, 6, 4096, False), (3, True, 1, 5, False),
        (4, True, 6, 4096, True), (5, False, 8, 64, True), (6, True, 3, 5, True),
    ],
)
def test_compiled_engine_gives_the_batch_engines_outcomes_and_steps(arena, seed, early_stop, k, chunk, closed):
    task, ph, plans = _setup(arena, seed, k)
    sel = draw_noise_batch(np.random.SeedSequence(seed), 40, 30)
    fresh = draw_noise_batch(np.random.SeedSequence(seed + 100), 25, 30)
    runs = [(NoiseConfig(p, r), b) for b in (sel, fresh) for p, r in _REGIMES]
    state = ph.get_state()
    got = {}
    for compiled, nthread in ((False, 2), (True, 1), (True, 2), (True, 3)):
        with MujocoBatchEngine(nthread=nthread, max_sims=chunk, early_stop=early_stop, compiled=compiled) as eng:
            many = eng.evaluate_many(ph, state, plans, task.true_order, runs, closed_loop=closed)
            one = eng.evaluate(ph, state, plans, task.true_order, *runs[2], closed_loop=closed)
            got[compiled, nthread] = (many, one, eng.steps_simulated)
            if compiled:
                assert eng._cache is None  # no mujoco.batch.Batch was made: the kernel ran it all
    ref_many, ref_one, ref_steps = got[False, 2]
    assert 0 < sum(int(a.sum()) for a in ref_many) < sum(a.size for a in ref_many)  # outcomes of both kinds
    for key, (many, one, steps) in got.items():
        assert steps == ref_steps, key
        assert np.array_equal(one, ref_one), key
        for a, b in zip(many, ref_many):
            assert np.array_equal(a, b), key


@pytest.mark.parametrize("closed", [False, True])
def test_compiled_engine_agrees_with_the_reference(arena, closed):
    task, ph, plans = _setup(arena, 5, k=4)
    ph.data.qpos[:2] += [0.01, -0.02]  # a live state off the cell centre, moving
    ph.data.qvel[:2] = [0.05, 0.0]
    state = ph.get_state()
    noise = NoiseConfig(0.2, 1)
    batch = draw_noise_batch(np.random.SeedSequence(9), 12, 30)
    ref = ReferenceWorldModel().evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed)
    assert 0 < ref.sum() < ref.size  # outcomes of both kinds
    with MujocoBatchEngine(nthread=2, compiled=True) as eng:
        assert np.array_equal(eng.evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed), ref)


def test_worker_data_is_reused_for_models_of_one_layout(arena):
    noise = NoiseConfig(0.3, 2)
    with MujocoBatchEngine(nthread=2, compiled=True) as eng:
        datas = []
        for seed, n_objects in ((10, 3), (11, 3), (12, 4), (13, 3)):
            task, ph, plans = _setup(arena, seed, k=3, n_objects=n_objects)
            batch = draw_noise_batch(np.random.SeedSequence(seed), 30, 40)
            got = eng.evaluate(ph, ph.get_state(), plans, task.true_order, noise, batch)
            with MujocoBatchEngine(nthread=2, compiled=False) as batch_engine:
                assert np.array_equal(got, batch_engine.evaluate(ph, ph.get_state(), plans, task.true_order, noise, batch))
            datas.append(eng._datas[1])
        assert datas[1] is datas[0]  # another task of the same layout: the same MjData
        assert datas[2] is not datas[1] and datas[3] is not datas[2]  # four objects, then three again: new ones


def test_the_kernel_calls_the_library_the_bindings_loaded():
    import mujoco

    kernels.mujoco_functions()
    with open(f"/proc/{os.getpid()}/maps") as maps:
        mapped = {line.split()[-1] for line in maps if "libmujoco" in line}
    assert len(mapped) == 1, mapped  # one copy of libmujoco, shared with the bindings
    assert os.path.dirname(next(iter(mapped))) == os.path.dirname(os.path.realpath(mujoco.__file__))


_SUBPROCESS_RUN = """
import json, sys, threading, numpy as np
from crux_mj import kernels
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.engine import MujocoBatchEngine
from crux_mj.interpret import generate_candidates
from crux_mj.noise import draw_noise_batch
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.tasks import sample_task
arena = ArenaConfig()
task = sample_task(arena, TaskConfig(), np.random.default_rng(3))
ph = Physics(arena, task)
plans = [plan_for(c.goal, task.start, task.object_cells, 6) for c in generate_candidates(task.true_order, 4, np.random.default_rng(3))]
batch = draw_noise_batch(np.random.SeedSequence(3), 30, 30)
noise = NoiseConfig(0.2, 1)
got = {}
for name, compiled, nthread in (("auto", None, 2), ("three", None, 3), ("batch", False, 2)):
    with MujocoBatchEngine(nthread=nthread, compiled=compiled) as eng:
        got[name] = [eng.evaluate(ph, ph.get_state(), plans, task.true_order, noise, batch, closed_loop=cl).tolist() for cl in (False, True)]
        got[name + "_steps"] = eng.steps_simulated
        got[name + "_batch_made"] = eng._cache is not None
        got[name + "_uses_kernel"] = eng.uses_kernel
# engines on three threads at once, from their first call: on the workqueue the launches
# take turns (kernels.launch_lock), or the process aborts
many = [[], [], []]
def run(i):
    with MujocoBatchEngine(nthread=2) as eng:
        for _ in range(8):
            many[i].append(eng.evaluate(ph, ph.get_state(), plans, task.true_order, noise, batch).tolist())
threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
[t.start() for t in threads]
[t.join() for t in threads]
got["concurrent"] = many
got["layer"] = kernels.threading_layer()
print(json.dumps(got))
"""


@pytest.mark.parametrize("env", [{"NUMBA_THREADING_LAYER": "workqueue"}, {"NUMBA_NUM_THREADS": "1"}])
def test_the_kernel_runs_on_every_thread_pool_and_with_fewer_threads_than_workers(env):
    """numba's own workqueue (no OpenMP installed), and one thread running the kernel's 2 or 3 workers in turn."""
    assert MujocoBatchEngine(nthread=2, compiled=False).uses_kernel is False
    assert MujocoBatchEngine(nthread=2, compiled=True).uses_kernel is True
    r = subprocess.run([sys.executable, "-c", _SUBPROCESS_RUN], capture_output=True, text=True, env={**os.environ, **env}, timeout=600)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    if "NUMBA_THREADING_LAYER" in env:
        assert got["layer"] == "workqueue"
    for name in ("auto", "three"):
        assert got[name + "_uses_kernel"] is True and got[name + "_batch_made"] is False
        assert got[name] == got["batch"] and got[name + "_steps"] == got["batch_steps"]
    assert got["batch_batch_made"] is True
    assert got["concurrent"] == [[got["batch"][0]] * 8] * 3


@pytest.mark.parametrize("compiled", [True, False])
def test_a_state_of_the_wrong_length_is_refused_on_both_paths(arena, compiled):
    task, ph, plans = _setup(arena, 2, k=2)
    batch = draw_noise_batch(np.random.SeedSequence(2), 5, 30)
    state = ph.get_state()
    with MujocoBatchEngine(nthread=2, compiled=compiled) as eng:
        for bad in (state[:5], np.concatenate([state, np.zeros(7)])):
            with pytest.raises(ValueError):
                eng.evaluate(ph, bad, plans, task.true_order, NoiseConfig(0.1, 1), batch)


def test_the_kernel_leaves_the_callers_numba_thread_count_alone(arena):
    import numba

    task, ph, plans = _setup(arena, 2, k=2)
    batch = draw_noise_batch(np.random.SeedSequence(2), 5, 30)
    before = numba.get_num_threads()
    with MujocoBatchEngine(nthread=1, compiled=True) as eng:
        eng.evaluate(ph, ph.get_state(), plans, task.true_order, NoiseConfig(0.1, 1), batch)
    assert numba.get_num_threads() == before

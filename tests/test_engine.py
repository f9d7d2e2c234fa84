"""The fast engine against the one-rollout-at-a-time reference and the abstract grid."""

import copy

import numpy as np
import pytest

from crux_mj.config import NoiseConfig, TaskConfig
from crux_mj.engine import GridWorldModel, MujocoBatchEngine, ReferenceWorldModel, simulate_single
from crux_mj.errors import ConfigError
from crux_mj.interpret import generate_candidates
from crux_mj.noise import draw_noise_batch
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.policies import make_controller
from crux_mj.tasks import sample_task


def _setup(arena, seed, k=3):
    task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
    ph = Physics(arena, task)
    cands = generate_candidates(task.true_order, k, np.random.default_rng(seed))
    plans = [plan_for(c.goal, task.start, task.object_cells, arena.grid_size) for c in cands]
    return task, ph, plans


@pytest.mark.parametrize("seed,closed_loop", [(0, False), (1, False), (2, True), (3, True)])
def test_engine_agrees_with_reference_on_the_same_draws(arena, engine, seed, closed_loop):
    task, ph, plans = _setup(arena, seed)
    noise = NoiseConfig(0.15, 1)
    batch = draw_noise_batch(np.random.SeedSequence(seed), 30, 30)
    state = ph.get_state()
    fast = engine.evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed_loop)
    ref = ReferenceWorldModel().evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed_loop)
    assert fast.shape == (len(plans), 30)
    assert np.array_equal(fast, ref)


@pytest.mark.parametrize("closed_loop", [False, True])
def test_trajectories_are_bit_identical_to_single_stepping(arena, engine, closed_loop):
    task, ph, plans = _setup(arena, 5)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(3), 20, 30)
    state = ph.get_state()
    xy = engine.trajectories(ph, state, plans[0], noise, batch, closed_loop=closed_loop)
    for b in (0, 7, 19):
        ctl = make_controller([plans[0]], np.zeros(1, int), np.array([b]), task.start, noise, batch, arena.grid_size, closed_loop, 30)
        single, _ = simulate_single(ph, state, ctl, data=copy.copy(ph.data))
        assert np.array_equal(xy[b, : len(single)], single)
        assert np.isnan(xy[b, len(single) :]).all()


def test_rollouts_start_from_the_live_state(arena, engine):
    task, ph, plans = _setup(arena, 3)
    ph.data.qpos[:2] += [0.01, -0.02]  # a live state off the cell centre
    ph.data.qvel[:2] = [0.05, 0.0]
    state = ph.get_state()
    batch = draw_noise_batch(np.random.SeedSequence(0), 2, 30)
    xy = engine.trajectories(ph, state, plans[0], NoiseConfig(), batch)
    np.testing.assert_array_equal(xy[:, 0], np.tile(ph.data.qpos[:2], (2, 1)))
    ctl = make_controller([plans[0]], np.zeros(1, int), np.zeros(1, int), task.start, NoiseConfig(), batch, arena.grid_size, False, 30)
    single, _ = simulate_single(ph, state, ctl, data=copy.copy(ph.data))
    assert np.array_equal(xy[0, : len(single)], single)


@pytest.mark.parametrize("closed_loop", [False, True])
def test_identical_across_threads_chunk_sizes_and_early_stopping(arena, closed_loop):
    task, ph, plans = _setup(arena, 4, k=8)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(8), 150, 30)
    state = ph.get_state()
    results, steps = [], []
    for nthread, chunk, early in ((1, 4096, True), (2, 4096, True), (2, 37, True), (1, 4096, False)):
        with MujocoBatchEngine(nthread=nthread, max_sims=chunk, early_stop=early) as eng:
            results.append(eng.evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed_loop))
            steps.append(eng.steps_simulated)
    for r in results[1:]:
        assert np.array_equal(results[0], r)
    assert 0 < results[0].sum() < results[0].size
    # early stopping saves physics without changing a single outcome
    # draws that start alike share physics within a chunk: smaller chunks share less
    assert steps[0] == steps[1] < steps[2] and steps[0] < steps[3]


@pytest.mark.parametrize("closed_loop", [False, True])
def test_physics_and_grid_agree_when_the_agent_settles(arena, engine, closed_loop):
    for seed in range(4):
        task, ph, plans = _setup(arena, 10 + seed, k=8)
        noise = NoiseConfig(0.25, 1)
        batch = draw_noise_batch(np.random.SeedSequence(seed), 150, 30)
        state = ph.get_state()
        physics_ok = engine.evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed_loop)
        grid_ok = GridWorldModel().evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=closed_loop)
        assert np.array_equal(physics_ok, grid_ok)


def test_closed_loop_recovers_from_slips(arena, engine):
    # the base plan re-planned from the physical state beats the same plan open loop
    task, ph, plans = _setup(arena, 21)
    noise = NoiseConfig(0.2, 2)
    batch = draw_noise_batch(np.random.SeedSequence(4), 200, 30)
    state = ph.get_state()
    open_ok = engine.evaluate(ph, state, plans[:1], task.true_order, noise, batch)[0]
    closed_ok = engine.evaluate(ph, state, plans[:1], task.true_order, noise, batch, closed_loop=True)[0]
    assert closed_ok.mean() > open_ok.mean() + 0.3
    # and, on clean draws, both always succeed
    clean = NoiseConfig()
    assert engine.evaluate(ph, state, plans[:1], task.true_order, clean, batch, closed_loop=True).all()


def test_bad_engine_settings_are_rejected():
    with pytest.raises(ConfigError):
        MujocoBatchEngine(nthread=0)
    with pytest.raises(ConfigError):
        MujocoBatchEngine(max_sims=0)


def test_kept_paths_are_the_physics_that_ran(arena, engine):
    task, ph, plans = _setup(arena, 6, k=4)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(2), 40, 30)
    state = ph.get_state()
    ok, paths = engine.evaluate_keeping_paths(ph, state, plans, task.true_order, noise, batch, keep=5)
    assert np.array_equal(ok, engine.evaluate(ph, state, plans, task.true_order, noise, batch))
    assert paths.shape[:2] == (len(plans), 5)
    for k, plan in enumerate(plans):
        full = engine.trajectories(ph, state, plan, noise, batch.subset(slice(0, 5)))
        for j in range(5):
            n = int((~np.isnan(paths[k, j, :, 0])).sum())
            assert n >= 1 and np.array_equal(paths[k, j, :n], full[j, :n])


def test_one_batch_serves_tasks_of_any_layout_and_size(arena):
    """Switching a reused batch to another task's model changes no result, whatever came before.

    (The ``mujoco.batch`` path: ``compiled=False``, or closed loop; see test_kernels.py for the compiled path.)"""
    noise = NoiseConfig(0.3, 2)
    jobs = []
    for seed, n_objects, k, b in ((10, 3, 8, 50), (11, 3, 3, 20), (12, 4, 4, 30), (13, 3, 8, 60)):
        task = sample_task(arena, TaskConfig(n_objects=n_objects), np.random.default_rng(seed))
        ph = Physics(arena, task)
        cands = generate_candidates(task.true_order, k, np.random.default_rng(seed))
        plans = [plan_for(c.goal, task.start, task.object_cells, arena.grid_size) for c in cands]
        jobs.append((ph, plans, draw_noise_batch(np.random.SeedSequence(seed), b, 40)))
    batches = []
    with MujocoBatchEngine(nthread=2, compiled=False) as shared:
        for ph, plans, batch in jobs:
            got = shared.evaluate(ph, ph.get_state(), plans, ph.task.true_order, noise, batch)
            with MujocoBatchEngine(nthread=2, compiled=False) as fresh:
                assert np.array_equal(got, fresh.evaluate(ph, ph.get_state(), plans, ph.task.true_order, noise, batch))
            batches.append(shared._cache[2])
    assert batches[1] is batches[0]  # same layout, fewer simulations: the batch is reused
    assert batches[2] is not batches[1]  # four objects: another layout, a new batch


@pytest.mark.parametrize("early_stop", [True, False])
def test_sharing_plan_prefixes_changes_no_outcome_and_no_path(arena, early_stop):
    """Simulating equal physics once gives bit-identical outcomes and paths, with less physics."""
    task, ph, plans = _setup(arena, 6, k=8)
    assert any(a.actions[:1] == b.actions[:1] for i, a in enumerate(plans) for b in plans[i + 1 :])  # something to share
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(11), 60, 30)
    state = ph.get_state()
    runs = []
    for share, chunk in ((False, 4096), (True, 4096), (True, 3)):  # 3 < K: one draw per chunk
        with MujocoBatchEngine(nthread=2, max_sims=chunk, early_stop=early_stop, share_prefixes=share) as eng:
            ok, paths = eng.evaluate_keeping_paths(ph, state, plans, task.true_order, noise, batch, keep=7)
            runs.append((ok, paths, eng.steps_simulated))
    (ok0, paths0, steps0), *shared = runs
    for ok, paths, steps in shared:
        assert np.array_equal(ok, ok0)
        assert np.array_equal(paths, paths0, equal_nan=True)
        assert steps < steps0
    assert shared[0][2] < shared[1][2]  # one draw per chunk: no sharing across draws


def test_min_moves_is_the_manhattan_length_of_the_remaining_legs():
    from crux_mj.policies import VisitProgress

    g = 6
    goals = [[3, 22, 35], [14, 0]]
    rng = np.random.default_rng(2)
    goal_of = rng.integers(0, 2, 50)
    progress = VisitProgress(goals, goal_of, g)
    progress.done[:] = [rng.integers(0, len(goals[k]) + 1) for k in goal_of]
    here = rng.integers(0, g * g, 50)
    got = progress.min_moves(np.arange(50), here)
    for i in range(50):
        path = [here[i]] + goals[goal_of[i]][progress.done[i] :]
        want = sum(abs(a // g - b // g) + abs(a % g - b % g) for a, b in zip(path, path[1:]))
        assert got[i] == want


def test_visit_progress_refuses_a_goal_repeated_in_a_row():
    from crux_mj.policies import VisitProgress

    with pytest.raises(ValueError, match="repeats a cell"):
        VisitProgress([[3, 3, 10]], np.zeros(2, dtype=np.int64), 6)


# ---- several noise regimes at once (evaluate_many) ----------------------------------

# p_slip only (sharing until the slips differ), radius too (other starts), a duplicate
# regime, the clean regime, and two batches of draws
_REGIMES = (NoiseConfig(0.0, 2), NoiseConfig(0.1, 2), NoiseConfig(0.3, 2), NoiseConfig(0.3, 2), NoiseConfig(0.2, 3), NoiseConfig(0.4, 1))


def _runs():
    sel = draw_noise_batch(np.random.SeedSequence(21), 90, 30)
    fresh = draw_noise_batch(np.random.SeedSequence(22), 60, 30)
    return [(nz, sel) for nz in _REGIMES] + [(nz, fresh) for nz in _REGIMES]


@pytest.mark.parametrize("closed_loop,k,chunk", [(False, 8, 4096), (False, 12, 50), (True, 2, 4096), (True, 1, 70)])
def test_many_regimes_at_once_give_each_regimes_own_results(arena, closed_loop, k, chunk):
    # chunk 50 < K x R: one draw per chunk; chunk 70 with K = 1: eleven draws per chunk
    task, ph, plans = _setup(arena, 6, k=k)
    state, runs = ph.get_state(), _runs()
    for early in (True, False):
        with MujocoBatchEngine(nthread=2, max_sims=chunk, early_stop=early) as eng:
            each = [eng.evaluate(ph, state, plans, task.true_order, nz, b, closed_loop=closed_loop) for nz, b in runs]
            separate = eng.steps_simulated
            together = eng.evaluate_many(ph, state, plans, task.true_order, runs, closed_loop=closed_loop)
            shared = eng.steps_simulated - separate
        with MujocoBatchEngine(nthread=1, max_sims=chunk, early_stop=early, share_prefixes=False) as eng:
            alone = [eng.evaluate(ph, state, plans, task.true_order, nz, b, closed_loop=closed_loop) for nz, b in runs]
            unshared = eng.steps_simulated
        assert len(together) == len(runs)
        for a, b, c in zip(each, together, alone):
            assert b.shape == (len(plans), a.shape[1])
            assert np.array_equal(a, b) and np.array_equal(a, c)
        assert shared < 0.8 * separate <= 0.8 * unshared  # regimes that agree share their physics
    assert not np.array_equal(each[0], each[5])
    # a duplicate regime shares every step with its twin: adding one costs no physics
    # (in one chunk, since another regime changes how many draws a chunk holds)
    with MujocoBatchEngine(nthread=2, max_sims=1 << 20) as eng:
        eng.evaluate_many(ph, state, plans, task.true_order, runs, closed_loop=closed_loop)
        base = eng.steps_simulated
        twice = eng.evaluate_many(ph, state, plans, task.true_order, runs + runs[:1], closed_loop=closed_loop)
        assert eng.steps_simulated - base == base
    assert np.array_equal(twice[-1], twice[0])


def test_many_regimes_agree_with_the_reference(arena, engine):
    task, ph, plans = _setup(arena, 7)
    state = ph.get_state()
    batch = draw_noise_batch(np.random.SeedSequence(4), 12, 30)
    runs = [(nz, batch) for nz in _REGIMES[:3]]
    for closed_loop in (False, True):
        fast = engine.evaluate_many(ph, state, plans, task.true_order, runs, closed_loop=closed_loop)
        ref = ReferenceWorldModel().evaluate_many(ph, state, plans, task.true_order, runs, closed_loop=closed_loop)
        for a, b in zip(fast, ref):
            assert np.array_equal(a, b)


def test_many_regimes_of_the_grid_world_are_its_single_evaluations(arena):
    task, ph, plans = _setup(arena, 8)
    runs = _runs()
    grid = GridWorldModel()
    many = grid.evaluate_many(ph, ph.get_state(), plans, task.true_order, runs)
    assert len(many) == len(runs)
    # the runs give different outcomes, so results in the wrong order would not match
    assert len({ok.tobytes() for ok in many}) > 1
    for (nz, b), ok in zip(runs, many):
        assert np.array_equal(ok, grid.evaluate(ph, ph.get_state(), plans, task.true_order, nz, b))


def test_plans_longer_than_the_draws_are_refused_whatever_the_path(arena):
    task, ph, plans = _setup(arena, 9)
    short = draw_noise_batch(np.random.SeedSequence(0), 5, max(p.length for p in plans) - 1)
    for share in (True, False):
        with MujocoBatchEngine(nthread=1, share_prefixes=share) as eng:
            with pytest.raises(ValueError, match="noise draws cover"):
                eng.evaluate(ph, ph.get_state(), plans, task.true_order, NoiseConfig(), short)
            with pytest.raises(ValueError, match="noise draws cover"):
                eng.evaluate_many(ph, ph.get_state(), plans, task.true_order, [(NoiseConfig(), short)])


def test_no_draws_give_empty_paths_without_sharing_too(arena):
    _, ph, plans = _setup(arena, 10)
    none = draw_noise_batch(np.random.SeedSequence(0), 0, 30)
    with MujocoBatchEngine(nthread=1, share_prefixes=False) as eng:
        ok, paths = eng.rollouts_with_paths(ph, ph.get_state(), plans, NoiseConfig(), none)
    assert ok.shape == (len(plans), 0) and paths.shape[:2] == (len(plans), 0)


def test_evaluate_many_falls_back_to_evaluate_for_world_models_without_it(arena):
    from crux_mj.engine import evaluate_many

    class OnlyEvaluate:
        def __init__(self):
            self.calls = 0

        def evaluate(self, physics, base_state, plans, goal_order, noise, batch, closed_loop=False):
            self.calls += 1
            return GridWorldModel().evaluate(physics, base_state, plans, goal_order, noise, batch, closed_loop)

    task, ph, plans = _setup(arena, 11)
    runs = _runs()
    model = OnlyEvaluate()
    got = evaluate_many(model, ph, ph.get_state(), plans, task.true_order, runs)
    assert model.calls == len(runs)
    for (nz, b), ok in zip(runs, got):
        assert np.array_equal(ok, GridWorldModel().evaluate(ph, ph.get_state(), plans, task.true_order, nz, b))


def test_closed_loop_plans_chasing_the_same_subgoal_share_physics(arena):
    task, ph, plans = _setup(arena, 12, k=8)
    firsts = [p.subgoals[0].cell for p in plans]
    assert len(set(firsts)) < len(firsts)  # something to share: plans with the same first subgoal
    state, noise = ph.get_state(), NoiseConfig(0.2, 2)
    batch = draw_noise_batch(np.random.SeedSequence(13), 80, 30)
    with MujocoBatchEngine(nthread=2, max_sims=1 << 20) as eng:
        alone = [eng.evaluate(ph, state, [p], task.true_order, noise, batch, closed_loop=True)[0] for p in plans]
        separate = eng.steps_simulated
        together = eng.evaluate(ph, state, plans, task.true_order, noise, batch, closed_loop=True)
        shared = eng.steps_simulated - separate
    assert np.array_equal(together, np.stack(alone))
    assert shared < 0.9 * separate

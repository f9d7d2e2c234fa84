"""The fast engine against the one-rollout-at-a-time reference and the abstract grid."""

import copy

import numpy as np
import pytest

from crux_mj.config import NoiseConfig, TaskConfig
from crux_mj.engine import GridWorldModel, MujocoBatchEngine, ReferenceWorldModel
from crux_mj.errors import ConfigError
from crux_mj.interpret import generate_candidates
from crux_mj.noise import draw_noise_batch, target_cells
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.tasks import sample_task


def _setup(arena, seed, k=3):
    task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
    ph = Physics(arena, task)
    cands = generate_candidates(task.true_order, k, np.random.default_rng(seed))
    plans = [np.array(plan_for(c.goal, task.start, task.object_cells, arena.grid_size).actions) for c in cands]
    return task, ph, plans


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_engine_agrees_with_reference_on_the_same_draws(arena, engine, seed):
    task, ph, plans = _setup(arena, seed)
    noise = NoiseConfig(0.15, 1)
    batch = draw_noise_batch(np.random.SeedSequence(seed), 40, 30)
    state = ph.get_state()
    fast = engine.evaluate(ph, state, plans, task.true_order, noise, batch)
    ref = ReferenceWorldModel().evaluate(ph, state, plans, task.true_order, noise, batch)
    assert fast.shape == (len(plans), 40)
    assert np.array_equal(fast, ref)


def test_trajectories_are_bit_identical_to_single_stepping(arena, engine):
    task, ph, plans = _setup(arena, 5)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(3), 20, 30)
    state = ph.get_state()
    xy = engine.trajectories(ph, state, plans[0], noise, batch)
    targets = target_cells(noise, batch, task.start, plans[0], arena.grid_size)
    for b in (0, 7, 19):
        assert np.array_equal(xy[b], ph.run_targets(state, targets[b], data=copy.copy(ph.data)))


def test_rollouts_start_from_the_live_state(arena, engine):
    task, ph, plans = _setup(arena, 3)
    ph.data.qpos[:2] += [0.01, -0.02]  # a live state off the cell centre
    ph.data.qvel[:2] = [0.05, 0.0]
    state = ph.get_state()
    batch = draw_noise_batch(np.random.SeedSequence(0), 2, 30)
    xy = engine.trajectories(ph, state, plans[0], NoiseConfig(), batch)
    np.testing.assert_array_equal(xy[:, 0], np.tile(ph.data.qpos[:2], (2, 1)))
    targets = target_cells(NoiseConfig(), batch, task.start, plans[0], arena.grid_size)
    assert np.array_equal(xy[0], ph.run_targets(state, targets[0], data=copy.copy(ph.data)))


def test_identical_across_threads_chunk_sizes_and_early_stopping(arena):
    task, ph, plans = _setup(arena, 4, k=8)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(8), 150, 30)
    state = ph.get_state()
    results, steps = [], []
    for nthread, chunk, early in ((1, 4096, True), (2, 4096, True), (2, 37, True), (1, 500, False)):
        with MujocoBatchEngine(nthread=nthread, max_sims=chunk, early_stop=early) as eng:
            results.append(eng.evaluate(ph, state, plans, task.true_order, noise, batch))
            steps.append(eng.steps_simulated)
    for r in results[1:]:
        assert np.array_equal(results[0], r)
    assert 0 < results[0].sum() < results[0].size
    # early stopping saves physics without changing a single outcome
    assert steps[0] == steps[1] == steps[2] < steps[3]


def test_physics_and_grid_agree_when_the_agent_settles(arena, engine):
    for seed in range(5):
        task, ph, plans = _setup(arena, 10 + seed, k=8)
        noise = NoiseConfig(0.25, 1)
        batch = draw_noise_batch(np.random.SeedSequence(seed), 200, 30)
        state = ph.get_state()
        physics_ok = engine.evaluate(ph, state, plans, task.true_order, noise, batch)
        grid_ok = GridWorldModel().evaluate(ph, state, plans, task.true_order, noise, batch)
        assert np.array_equal(physics_ok, grid_ok)


def test_bad_engine_settings_are_rejected():
    with pytest.raises(ConfigError):
        MujocoBatchEngine(nthread=0)
    with pytest.raises(ConfigError):
        MujocoBatchEngine(max_sims=0)

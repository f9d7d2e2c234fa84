"""The fast engine against the one-rollout-at-a-time reference and the abstract grid."""

import numpy as np
import pytest

from crux_mj.config import NoiseConfig, TaskConfig
from crux_mj.engine import GridWorldModel, MujocoRolloutEngine, ReferenceWorldModel
from crux_mj.noise import draw_noise_batch, target_cells
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.tasks import sample_task


def _setup(arena, seed):
    task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
    ph = Physics(arena, task)
    plan = plan_for(task.true_goal, task.start, task.object_cells, arena.grid_size)
    return task, ph, np.array(plan.actions)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_engine_agrees_with_reference_on_the_same_draws(arena, engine, seed):
    task, ph, actions = _setup(arena, seed)
    noise = NoiseConfig(0.2, 1)
    batch = draw_noise_batch(np.random.SeedSequence(seed), 60, 30)
    state = ph.get_state()
    fast = engine.success(ph, state, actions, task.true_order, noise, batch)
    ref = ReferenceWorldModel().success(ph, state, actions, task.true_order, noise, batch)
    assert np.array_equal(fast, ref)
    # trajectories are bit-identical, not just the verdicts
    targets = target_cells(noise, batch, task.start, actions, arena.grid_size)
    xy = engine.positions(ph, state, targets)
    import copy

    for b in (0, 17, 59):
        assert np.array_equal(xy[b], ph.run_targets(state, targets[b], data=copy.copy(ph.data)))


def test_noise_free_start_state_is_the_live_state(arena, engine):
    task, ph, actions = _setup(arena, 3)
    ph.data.qpos[:2] += [0.01, -0.02]  # a live state off the cell centre
    state = ph.get_state()
    batch = draw_noise_batch(np.random.SeedSequence(0), 2, 30)
    xy = engine.positions(ph, state, target_cells(NoiseConfig(), batch, task.start, actions, arena.grid_size))
    np.testing.assert_array_equal(xy[:, 0], np.tile(state[1:3], (2, 1)))


def test_identical_across_threads_and_chunk_sizes(arena):
    task, ph, actions = _setup(arena, 4)
    noise = NoiseConfig(0.3, 2)
    batch = draw_noise_batch(np.random.SeedSequence(8), 150, 30)
    state = ph.get_state()
    results = []
    for nthread, chunk in ((1, 1024), (2, 1024), (2, 7), (1, 64)):
        with MujocoRolloutEngine(nthread=nthread, chunk_rollouts=chunk) as eng:
            results.append(eng.success(ph, state, actions, task.true_order, noise, batch))
    for r in results[1:]:
        assert np.array_equal(results[0], r)
    assert 0 < results[0].sum() < len(results[0])


def test_physics_and_grid_agree_when_the_agent_settles(arena, engine):
    for seed in range(5):
        task, ph, actions = _setup(arena, 10 + seed)
        noise = NoiseConfig(0.25, 1)
        batch = draw_noise_batch(np.random.SeedSequence(seed), 200, 30)
        state = ph.get_state()
        physics_ok = engine.success(ph, state, actions, task.true_order, noise, batch)
        grid_ok = GridWorldModel().success(ph, state, actions, task.true_order, noise, batch)
        assert np.array_equal(physics_ok, grid_ok)


def test_bad_engine_settings_are_rejected():
    from crux_mj.errors import ConfigError

    with pytest.raises(ConfigError):
        MujocoRolloutEngine(nthread=0)
    with pytest.raises(ConfigError):
        MujocoRolloutEngine(chunk_rollouts=0)

"""The servo settles within each action, at the default timestep and at a fine reference one."""

import numpy as np

from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.engine import simulate_single
from crux_mj.noise import draw_noise_batch
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.policies import make_controller
from crux_mj.tasks import sample_task

ONE = np.zeros(1, dtype=np.int64)


def _run(arena, task, plan, noise, batch, closed_loop=False):
    ph = Physics(arena, task)
    ctl = make_controller([plan], ONE, ONE, task.start, noise, batch, arena.grid_size, closed_loop, batch.horizon)
    pos, targets = simulate_single(ph, ph.get_state(), ctl)
    steps = arena.steps_per_action
    err = np.linalg.norm(pos[steps::steps] - ph.cells_xy(targets[1:]), axis=1)
    return ph, pos, targets, err


def test_clean_plans_settle_within_tolerance_at_every_action_end(arena):
    rng = np.random.default_rng(0)
    batch = draw_noise_batch(np.random.SeedSequence(0), 1, 30)
    for _ in range(10):
        task = sample_task(arena, TaskConfig(), rng)
        plan = plan_for(task.true_goal, task.start, task.object_cells, arena.grid_size)
        ph, pos, targets, err = _run(arena, task, plan, NoiseConfig(), batch)
        assert np.array_equal(targets, np.array(plan.cells))
        assert err.max() <= arena.settle_tolerance_m
        # the cell under the agent at each action end is the planned cell
        ends = ph.cell_indices(pos[arena.steps_per_action :: arena.steps_per_action])
        assert np.array_equal(ends, targets[1:, 0] * arena.grid_size + targets[1:, 1])


def test_default_timestep_matches_a_fine_reference():
    coarse = ArenaConfig()
    fine = ArenaConfig(timestep_s=0.001)
    assert fine.steps_per_action == 240 and coarse.steps_per_action == 12
    rng = np.random.default_rng(4)
    for closed_loop in (False, True):
        for _ in range(3):
            task = sample_task(coarse, TaskConfig(), rng)
            plan = plan_for(task.true_goal, task.start, task.object_cells, coarse.grid_size)
            batch = draw_noise_batch(np.random.SeedSequence(int(rng.integers(1 << 30))), 1, 30)
            noise = NoiseConfig(0.3, 1)
            ph_c, pos_c, tg_c, err_c = _run(coarse, task, plan, noise, batch, closed_loop)
            ph_f, pos_f, tg_f, err_f = _run(fine, task, plan, noise, batch, closed_loop)
            assert np.array_equal(tg_c, tg_f)
            assert err_c.max() <= coarse.settle_tolerance_m
            assert err_f.max() <= fine.settle_tolerance_m
            ends_c = pos_c[coarse.steps_per_action :: coarse.steps_per_action]
            ends_f = pos_f[fine.steps_per_action :: fine.steps_per_action]
            assert np.abs(ends_c - ends_f).max() <= coarse.settle_tolerance_m

            def cells_seq(ph, pos):
                c = ph.cell_indices(pos)
                return c[np.r_[True, c[1:] != c[:-1]]].tolist()

            # the sequence of cells passed through is the same
            assert cells_seq(ph_c, pos_c) == cells_seq(ph_f, pos_f)


def test_state_round_trip_checks_shape(physics):
    s = physics.get_state()
    physics.set_state(s)
    assert np.array_equal(physics.get_state(), s)
    try:
        physics.set_state(s[:-1])
    except ValueError:
        pass
    else:
        raise AssertionError("a short state was accepted")

"""The servo settles within each action, at the default timestep and at a fine reference one."""

import numpy as np

from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.noise import draw_noise_batch, target_cells
from crux_mj.physics import Physics
from crux_mj.planner import plan_for
from crux_mj.tasks import sample_task


def _run(arena, task, targets):
    ph = Physics(arena, task)
    pos = ph.run_targets(ph.get_state(), targets)
    steps = arena.steps_per_action
    ends = pos[steps::steps]
    err = np.linalg.norm(ends - ph.cells_xy(targets[1:]), axis=1)
    return ph, pos, err


def test_clean_plans_settle_within_tolerance_at_every_action_end(arena):
    rng = np.random.default_rng(0)
    for _ in range(10):
        task = sample_task(arena, TaskConfig(), rng)
        plan = plan_for(task.true_goal, task.start, task.object_cells, arena.grid_size)
        targets = np.array(plan.cells)
        ph, pos, err = _run(arena, task, targets)
        assert err.max() <= arena.settle_tolerance_m
        # the cell under the agent at each action end is the planned cell
        ends = ph.cell_indices(pos[arena.steps_per_action :: arena.steps_per_action])
        assert np.array_equal(ends, targets[1:, 0] * arena.grid_size + targets[1:, 1])


def test_default_timestep_matches_a_fine_reference():
    coarse = ArenaConfig()
    fine = ArenaConfig(timestep_s=0.001)
    assert fine.steps_per_action == 240 and coarse.steps_per_action == 12
    rng = np.random.default_rng(4)
    for _ in range(5):
        task = sample_task(coarse, TaskConfig(), rng)
        plan = plan_for(task.true_goal, task.start, task.object_cells, coarse.grid_size)
        batch = draw_noise_batch(np.random.SeedSequence(int(rng.integers(1 << 30))), 1, 30)
        targets = target_cells(NoiseConfig(0.3, 1), batch, task.start, np.array(plan.actions), coarse.grid_size)[0]
        ph_c, pos_c, err_c = _run(coarse, task, targets)
        ph_f, pos_f, err_f = _run(fine, task, targets)
        assert err_c.max() <= coarse.settle_tolerance_m
        assert err_f.max() <= fine.settle_tolerance_m
        # positions at action ends agree to within the tolerance
        ends_c = pos_c[coarse.steps_per_action :: coarse.steps_per_action]
        ends_f = pos_f[fine.steps_per_action :: fine.steps_per_action]
        assert np.abs(ends_c - ends_f).max() <= coarse.settle_tolerance_m
        # and the sequence of cells passed through is the same
        def cells_seq(ph, pos):
            c = ph.cell_indices(pos)
            return c[np.r_[True, c[1:] != c[:-1]]].tolist()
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

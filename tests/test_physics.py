"""The servo settles within each action, at the default timestep and at a fine reference one."""

import numpy as np
from conftest import draws

from crux_mj.agents.decision import candidate_scores, true_automaton
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.language.interpret import Candidate
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.reference import simulate
from crux_mj.rollouts.request import RolloutRequest
from crux_mj.world.grid import cell_index, cells_of
from crux_mj.world.physics import Physics


def _run(arena, task, noise, batch, closed_loop=False):
    ph = Physics(arena, task)
    (score,) = candidate_scores(task, [Candidate(task.true_goal, "base")], 30)
    req = RolloutRequest(ph, ph.get_state(), (score.policy(closed_loop),), (true_automaton(task),), (noise,), batch, 30)
    traj = simulate(req, 0, 0, 0, ph.data)
    steps = arena.steps_per_action
    err = np.linalg.norm(traj.positions[steps::steps] - ph.centres_xy[traj.targets[1:]], axis=1)
    return score.plan, traj, err


def test_clean_plans_settle_within_tolerance_at_every_action_end(arena):
    rng = np.random.default_rng(0)
    for _ in range(10):
        task = sample_task(arena, TaskConfig(), rng)
        plan, traj, err = _run(arena, task, NoiseConfig(), draws(0, 1))
        assert traj.targets.tolist() == [cell_index(c, arena.grid_size) for c in plan.cells]
        assert err.max() <= arena.settle_tolerance_m and traj.accepted[0]
        # the cell under the agent at each action end is the planned cell
        ends = cells_of(
            traj.positions[arena.steps_per_action :: arena.steps_per_action], arena.grid_size, arena.cell_size_m
        )
        assert np.array_equal(ends, traj.targets[1:])


def test_default_timestep_matches_a_fine_reference():
    coarse, fine = ArenaConfig(), ArenaConfig(timestep_s=0.001)
    assert fine.steps_per_action == 240 and coarse.steps_per_action == 12
    rng = np.random.default_rng(4)
    for closed_loop in (False, True):
        for _ in range(3):
            task = sample_task(coarse, TaskConfig(), rng)
            batch = draws(int(rng.integers(1 << 30)), 1)
            noise = NoiseConfig(0.3, 1)
            _, tc, err_c = _run(coarse, task, noise, batch, closed_loop)
            _, tf, err_f = _run(fine, task, noise, batch, closed_loop)
            assert np.array_equal(tc.targets, tf.targets)
            assert err_c.max() <= coarse.settle_tolerance_m and err_f.max() <= fine.settle_tolerance_m
            ends_c = tc.positions[coarse.steps_per_action :: coarse.steps_per_action]
            ends_f = tf.positions[fine.steps_per_action :: fine.steps_per_action]
            assert np.abs(ends_c - ends_f).max() <= coarse.settle_tolerance_m

            def cells_seq(pos, arena):
                c = cells_of(pos, arena.grid_size, arena.cell_size_m)
                return c[np.r_[True, c[1:] != c[:-1]]].tolist()

            assert cells_seq(tc.positions, coarse) == cells_seq(tf.positions, fine)  # the same cells passed through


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

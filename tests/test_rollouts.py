"""The compiled kernel against the one-step reference and the abstract grid, through the one rollout interface."""

import copy
import dataclasses

import numpy as np
import pytest
from conftest import MILD, candidates, draws, request, visit_automaton

from crux_mj.agents.decision import true_automaton
from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.logic.formulas import visit_order
from crux_mj.rollouts.engine import GridWorldModel, MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel, simulate
from crux_mj.rollouts.request import ClosedLoop, OpenLoop, RolloutRequest

# p_slip only, radius too, a duplicate regime, the clean regime, starts clamped at the borders
REGIMES = (
    NoiseConfig(0.0, 0),
    NoiseConfig(0.15, 1),
    NoiseConfig(0.3, 2),
    NoiseConfig(0.3, 2),
    NoiseConfig(0.0, 2),
    NoiseConfig(0.45, 3),
)


def _two_judges(physics):
    """The true task, and another order of the same objects: two verdicts per rollout."""
    task = physics.task
    other = visit_automaton(tuple(reversed(visit_order(task.true_goal))), task.objects, task.grid_size)
    return (true_automaton(task), other)


@pytest.mark.parametrize("seed,closed_loop", [(0, False), (1, False), (2, True), (3, True)])
def test_kernel_agrees_with_the_reference_on_the_same_draws(arena, engine, seed, closed_loop):
    physics, scores = candidates(arena, seed, k=4)
    req = request(physics, scores, REGIMES[1:4], draws(seed, 12), closed_loop, judges=_two_judges(physics))
    fast, ref = engine.evaluate(req), ReferenceWorldModel().evaluate(req)
    assert fast.success.shape == (4, 2, 3, 12)
    assert np.array_equal(fast.success, ref.success)
    assert 0 < ref.success.sum() < ref.success.size  # outcomes of both kinds
    assert fast.steps < ref.steps  # shared and stopped early, with the same verdicts


@pytest.mark.parametrize("closed_loop", [False, True])
def test_kept_paths_are_the_reference_trajectories(arena, engine, closed_loop):
    physics, scores = candidates(arena, 5, k=3)
    req = request(physics, scores, (NoiseConfig(0.3, 2),), draws(3, 20), closed_loop, keep=6, early_stop=False)
    fast = engine.evaluate(req)
    assert fast.paths.shape == (3, 1, 6, req.path_length, 2)
    for k in range(3):
        for d in (0, 5):
            single = simulate(req, k, 0, d, copy.copy(physics.data))
            assert np.array_equal(fast.paths[k, 0, d, : len(single.positions)], single.positions)
            assert np.isnan(fast.paths[k, 0, d, len(single.positions) :]).all()


def test_paths_kept_with_early_stop_are_prefixes_up_to_each_verdict(arena, engine):
    physics, scores = candidates(arena, 6, k=4)
    full = engine.evaluate(request(physics, scores, (NoiseConfig(0.3, 2),), draws(2, 40), keep=5, early_stop=False))
    short = engine.evaluate(request(physics, scores, (NoiseConfig(0.3, 2),), draws(2, 40), keep=5))
    assert np.array_equal(full.success, short.success)
    n = (~np.isnan(short.paths[..., 0])).sum(axis=-1)
    assert (n >= 1).all() and (n < (~np.isnan(full.paths[..., 0])).sum(axis=-1)).any()  # some stopped early
    for idx in np.ndindex(n.shape):
        assert np.array_equal(short.paths[idx][: n[idx]], full.paths[idx][: n[idx]])


def test_rollouts_start_from_the_live_state(arena, engine):
    physics, scores = candidates(arena, 3)
    physics.data.qpos[:2] += [0.01, -0.02]  # a live state off the cell centre, moving
    physics.data.qvel[:2] = [0.05, 0.0]
    req = request(physics, scores[:1], (NoiseConfig(),), draws(0, 2), keep=2, early_stop=False)
    got = engine.evaluate(req)
    np.testing.assert_array_equal(got.paths[0, 0, :, 0], np.tile(physics.data.qpos[:2], (2, 1)))
    assert np.array_equal(got.success, ReferenceWorldModel().evaluate(req).success)


@pytest.mark.parametrize("closed_loop", [False, True])
def test_identical_across_threads_chunk_sizes_and_early_stopping(arena, closed_loop):
    physics, scores = candidates(arena, 4, k=8)
    req = request(physics, scores, REGIMES, draws(8, 150), closed_loop)
    results, steps = [], []
    for nthread, chunk, early in (
        (1, 1 << 20, True),
        (2, 1 << 20, True),
        (3, 1 << 20, True),
        (2, 37, True),
        (1, 1 << 20, False),
    ):
        with MujocoEngine(nthread=nthread, max_members=chunk) as eng:
            got = eng.evaluate(dataclasses.replace(req, early_stop=early))
        results.append(got.success)
        steps.append(got.steps)
    for r in results[1:]:
        assert np.array_equal(results[0], r)
    assert 0 < results[0].sum() < results[0].size
    # the physics is the same whatever the threads; draws in other chunks share nothing;
    # early stopping saves physics without changing a single outcome
    assert steps[0] == steps[1] == steps[2] < steps[3] and steps[0] < steps[4]


@pytest.mark.parametrize("closed_loop", [False, True])
def test_physics_and_grid_agree_when_the_agent_settles(arena, engine, closed_loop):
    grid = GridWorldModel()
    for seed in range(3):
        physics, scores = candidates(arena, 10 + seed, k=8)
        req = request(
            physics,
            scores,
            (NoiseConfig(0.25, 1), NoiseConfig(0.1, 3)),
            draws(seed, 100),
            closed_loop,
            judges=_two_judges(physics),
        )
        physics_ok, grid_ok = engine.evaluate(req), grid.evaluate(req)
        assert np.array_equal(physics_ok.success, grid_ok.success)
        assert grid_ok.steps == 0 and physics_ok.steps > 0


def test_a_duplicate_regime_costs_no_physics_and_gives_the_same_outcomes(arena, engine):
    physics, scores = candidates(arena, 6, k=8)
    regimes = (
        NoiseConfig(0.1, 2),
        NoiseConfig(0.2, 2),
        NoiseConfig(0.3, 2),
    )  # the same starts, slips that agree at first
    once = engine.evaluate(request(physics, scores, regimes, draws(21, 60)))
    twice = engine.evaluate(request(physics, scores, regimes + regimes[2:], draws(21, 60)))
    assert twice.steps == once.steps
    assert np.array_equal(twice.success[:, :, 3], once.success[:, :, 2]) and np.array_equal(
        twice.success[:, :, :3], once.success
    )
    alone = [engine.evaluate(request(physics, scores, (nz,), draws(21, 60))) for nz in regimes]
    assert all(np.array_equal(a.success[:, :, 0], once.success[:, :, i]) for i, a in enumerate(alone))
    assert once.steps < 0.8 * sum(a.steps for a in alone)  # regimes that agree share their physics


def test_closed_loop_plans_chasing_the_same_subgoal_share_physics(arena, engine):
    physics, scores = candidates(arena, 12, k=8)
    firsts = [s.plan.cells[1] if s.plan.length else s.plan.cells[0] for s in scores]
    assert len(set(firsts)) < len(firsts)  # something to share
    noise, batch = (NoiseConfig(0.2, 2),), draws(13, 80)
    alone = [engine.evaluate(request(physics, [s], noise, batch, True)) for s in scores]
    together = engine.evaluate(request(physics, scores, noise, batch, True))
    assert np.array_equal(together.success, np.concatenate([a.success for a in alone]))
    assert together.steps < 0.9 * sum(a.steps for a in alone)


def test_closed_loop_recovers_from_slips(arena, engine):
    physics, scores = candidates(arena, 21)
    batch = draws(4, 200)
    open_ok = engine.evaluate(request(physics, scores[:1], (NoiseConfig(0.2, 2),), batch)).success.mean()
    closed_ok = engine.evaluate(request(physics, scores[:1], (NoiseConfig(0.2, 2),), batch, True)).success.mean()
    assert closed_ok > open_ok + 0.3
    assert engine.evaluate(request(physics, scores[:1], (NoiseConfig(),), batch, True)).success.all()


def test_bad_requests_are_refused(arena):
    physics, scores = candidates(arena, 9)
    batch = draws(0, 5)
    longest = max(s.plan.length for s in scores)
    with pytest.raises(ConfigError, match="does not fit the horizon"):
        request(physics, scores, (MILD,), batch, horizon=longest - 1)
    with pytest.raises(ConfigError, match="noise draws cover"):
        request(physics, scores, (MILD,), draws(0, 5, horizon=5), horizon=30)
    mixed = (OpenLoop(scores[0].plan.actions), ClosedLoop(scores[0].automaton))
    state = physics.get_state()
    judge = (true_automaton(physics.task),)
    with pytest.raises(ConfigError, match="all OpenLoop or all ClosedLoop"):
        RolloutRequest(physics, state, mixed, judge, (MILD,), batch, 30)
    with pytest.raises(ConfigError, match="base_state"):
        RolloutRequest(physics, state[:5], (mixed[0],), judge, (MILD,), batch, 30)
    with pytest.raises(ConfigError, match="non-empty"):
        RolloutRequest(physics, state, (mixed[0],), (), (MILD,), batch, 30)
    small = visit_automaton(("A",), (("A", physics.task.objects[0][1]),), 7)
    with pytest.raises(ConfigError, match="6x6 grid"):
        RolloutRequest(physics, state, (mixed[0],), (small,), (MILD,), batch, 30)
    for bad in ({"nthread": 0}, {"max_members": 0}):
        with pytest.raises(ConfigError):
            MujocoEngine(**bad)


def test_no_draws_give_empty_results(arena, engine):
    physics, scores = candidates(arena, 10)
    got = engine.evaluate(request(physics, scores, (MILD,), draws(0, 0), keep=4))
    assert got.success.shape == (len(scores), 1, 1, 0) and got.steps == 0

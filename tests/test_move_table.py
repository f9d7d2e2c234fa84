"""Move tables, the time-indexed closed-loop policy kind: the kernel against the reference, and ClosedLoop as one."""

import copy

import numpy as np
import pytest
from conftest import candidates, draws

from crux_mj.agents.decision import true_automaton
from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.logic.automata import compile_task
from crux_mj.logic.formulas import ordered_visit
from crux_mj.rollouts.abstract_model import AbstractModel, optimal_policy
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel, simulate
from crux_mj.rollouts.request import ClosedLoop, MoveTable, OpenLoop, RolloutRequest
from crux_mj.world.grid import Action, Cell, cell_index, step_index

REGIMES = (NoiseConfig(0.2, 3), NoiseConfig(0.4, 1), NoiseConfig(0.0, 0))


def _tables(physics, rng, horizon=30):
    truth = true_automaton(physics.task)
    opt = optimal_policy(AbstractModel.of(6, physics.task.start, REGIMES[0]), truth, horizon).table
    moves = rng.integers(-1, 4, (7, truth.n_states, 36))
    return truth, (opt, MoveTable(truth, moves), ClosedLoop(truth))


def test_the_kernel_runs_move_tables_as_the_reference_does(arena, engine):
    physics, _ = candidates(arena, 31)
    truth, policies = _tables(physics, np.random.default_rng(0))
    request = RolloutRequest(
        physics, physics.get_state(), policies, (truth,), REGIMES, draws(8, 10), 30, keep=4, early_stop=False
    )
    fast, ref = engine.evaluate(request), ReferenceWorldModel().evaluate(request)
    assert np.array_equal(fast.success, ref.success)
    assert np.array_equal(fast.paths, ref.paths, equal_nan=True)
    assert 0 < ref.success.sum() < ref.success.size


def test_closed_loop_is_its_first_move_as_a_table_of_one_row_or_of_many(arena):
    physics, scores = candidates(arena, 32, k=3)
    automata = [s.automaton for s in scores]
    policies = tuple(ClosedLoop(a) for a in automata)
    as_tables = tuple(MoveTable(a, a.first_move[None]) for a in automata)
    as_rows = tuple(MoveTable(a, np.repeat(a.first_move[None], 30, axis=0)) for a in automata)
    judges = (true_automaton(physics.task),)
    batch = draws(9, 60)
    with MujocoEngine(nthread=2) as engine:
        results = [
            engine.evaluate(RolloutRequest(physics, physics.get_state(), p, judges, REGIMES, batch, 30))
            for p in (policies, as_tables, as_rows, policies[:1] + as_rows[1:])
        ]
    for r in results[1:]:
        assert np.array_equal(r.success, results[0].success) and r.steps == results[0].steps


def test_row_t_is_read_before_action_t_and_the_last_row_holds_after(arena):
    # without noise: RIGHT first, then DOWN to the wall and on against it
    physics, _ = candidates(arena, 33)
    truth = true_automaton(physics.task)
    moves = np.full((2, truth.n_states, 36), int(Action.DOWN))
    moves[0] = int(Action.RIGHT)
    horizon = 8
    request = RolloutRequest(
        physics, physics.get_state(), (MoveTable(truth, moves),), (truth,), (NoiseConfig(),), draws(1, 1, 8), horizon
    )
    traj = simulate(request, 0, 0, 0, copy.copy(physics.data))
    start = cell_index(physics.task.start, 6)
    want = [start, step_index(start, int(Action.RIGHT), 6)]
    while len(want) < len(traj.targets):
        want.append(step_index(want[-1], int(Action.DOWN), 6))
    assert traj.targets.tolist() == want
    assert len(traj.targets) == horizon + 1 or truth.accepting[truth.run(want)]


def test_requests_mix_closed_loop_kinds_but_not_open_loop(arena):
    physics, scores = candidates(arena, 34)
    truth = true_automaton(physics.task)
    table = MoveTable(truth, truth.first_move[None])
    state, batch = physics.get_state(), draws(0, 2)
    RolloutRequest(physics, state, (ClosedLoop(truth), table), (truth,), REGIMES, batch, 30)  # accepted
    with pytest.raises(ConfigError, match="all OpenLoop or all ClosedLoop"):
        RolloutRequest(physics, state, (OpenLoop(scores[0].plan.actions), table), (truth,), REGIMES, batch, 30)
    five = compile_task(ordered_visit(("A",)), (("A", Cell(4, 4)),), 5)
    small = optimal_policy(AbstractModel(5, 0, 0.1, 0), five, 3).table
    with pytest.raises(ConfigError, match="6x6 grid"):
        RolloutRequest(physics, state, (small,), (truth,), REGIMES, batch, 30)

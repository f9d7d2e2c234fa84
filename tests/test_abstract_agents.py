"""The abstract model in the agents: the optimal agent, searched candidates, and closed-loop CRUX with move tables."""

import numpy as np
import pytest

from crux_mj.agents.decision import (
    abstract_model,
    crux_candidates,
    decide_baseline,
    decide_optimal,
    searched_candidates,
    true_automaton,
)
from crux_mj.agents.episode import run_episode
from crux_mj.agents.receding import closed_loop_candidates, optimal_candidates, run_receding
from crux_mj.config import AgentConfig, ArenaConfig, NoiseConfig, RunConfig, TaskConfig, noise_preset
from crux_mj.errors import ConfigError
from crux_mj.io.episode_recording import decision_markdown
from crux_mj.language.interpret import Candidate
from crux_mj.language.tasks import sample_task
from crux_mj.logic.decompose import decompositions
from crux_mj.logic.planner import plan
from crux_mj.rollouts.abstract_model import exact_success, optimal_policy, table_cells, table_plan
from crux_mj.rollouts.request import ClosedLoop, MoveTable, OpenLoop, RolloutRequest
from crux_mj.world.grid import cell_index, step_cell
from crux_mj.world.noise import draw_noise, draw_noise_batch
from crux_mj.world.physics import Physics
from crux_mj.world.seeding import STREAM_EXECUTION, generator, root

ARENA, H = ArenaConfig(), 30
MODERATE = noise_preset("moderate")


def task_of(seed):
    return sample_task(ARENA, TaskConfig(), np.random.default_rng(seed))


def test_a_table_of_first_moves_follows_the_shortest_plan_and_the_optimal_table_its_own_moves():
    for seed in range(4):
        task = task_of(seed)
        truth = true_automaton(task)
        # the closed-loop automaton as a table of one row: its noise-free path is the planner's shortest plan
        assert table_plan(MoveTable(truth, truth.first_move[None]), task.start, H) == plan(truth, task.start)
        best = optimal_policy(abstract_model(task, MODERATE), truth, H)
        path = table_plan(best.table, task.start, H)
        # each action is the table's entry for its row, the automaton's state and the cell, and moves as commanded
        here, q = cell_index(task.start, 6), truth.start(cell_index(task.start, 6))
        for t, (a, nxt) in enumerate(zip(path.actions, path.cells[1:])):
            assert a == best.table.moves[t, q, here] and nxt == step_cell(path.cells[t], a, 6)
            q = truth.run([cell_index(nxt, 6)], q, last=here)
            here = cell_index(nxt, 6)
        assert truth.accepts([cell_index(c, 6) for c in path.cells]) and len(path.actions) <= H
        assert table_cells(best.table, 0, truth.start(cell_index(task.start, 6)), cell_index(task.start, 6), 3) == [
            cell_index(c, 6) for c in path.cells[1:4]
        ]


def test_the_optimal_agent_executes_the_optimal_table_and_reports_v_star(engine):
    cfg = RunConfig(noise=MODERATE)
    for seed in (3, 5):
        result = run_episode(cfg, "optimal", seed, engine)
        task, chosen = result.task, result.decision.chosen
        best = optimal_policy(abstract_model(task, MODERATE), true_automaton(task), H)
        assert result.decision.agent == "optimal" and chosen.value == best.value
        assert np.array_equal(chosen.table.moves, best.table.moves)
        # the same draw through the engine gives the same verdict and the same path
        draw = draw_noise(generator(root(seed), STREAM_EXECUTION), H)
        physics = Physics(ARENA, task)
        req = RolloutRequest(
            physics, physics.get_state(), (best.table,), (true_automaton(task),), (MODERATE,), draw, H, 1, False
        )
        out = engine.evaluate(req)
        assert bool(out.success[0, 0, 0, 0]) == result.execution.success
        path = out.paths[0, 0, 0]
        path = path[~np.isnan(path[:, 0])]
        assert np.allclose(path, result.execution.positions, atol=1e-9)
        summary = result.summary()
        assert summary["closed_loop"] and summary["candidates"][0]["abstract_value"] == best.value
        assert f"V* = {best.value:.4f}" in decision_markdown(result, None)


def test_the_optimal_agent_refuses_a_regime_the_abstract_model_does_not_know(cli):
    task = task_of(0)
    for noise in (noise_preset("push"), NoiseConfig(0.2, 1, gain_spread=0.1)):
        with pytest.raises(ConfigError, match="slip and start noise only"):
            decide_optimal(task, noise, H)
    r = cli("episode", "--agent", "optimal", "--noise", "push")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    ok = cli("episode", "--agent", "optimal", "--noise", "more", "--json")
    assert ok.returncode == 0 and '"agent": "optimal"' in ok.stdout


def test_searched_candidates_are_the_searchs_plans_at_least_as_good_as_their_seeds():
    for seed in range(3):
        task = task_of(seed)
        base = decide_baseline(task, H).chosen
        model = abstract_model(task, MODERATE)
        found = searched_candidates(task, [base], MODERATE, H, 16, 3)
        assert 1 <= len(found) <= 3 and all(s.candidate.origin == "base+searched" for s in found)
        seeds = [base.plan.actions] + [d.plan.actions for d in decompositions(base.automaton, task.start, 3, H)]
        best_seed = max(exact_success(model, OpenLoop(p), base.automaton, H) for p in seeds)
        for s in found:
            assert s.value == exact_success(model, OpenLoop(s.plan.actions), base.automaton, H)
            assert s.plan.cells[0] == task.start and len(s.plan.cells) == len(s.plan.actions) + 1
            assert all(step_cell(c, a, 6) == n for c, a, n in zip(s.plan.cells, s.plan.actions, s.plan.cells[1:]))
        assert found[0].value >= best_seed - 1e-12
        assert found[0].value <= optimal_policy(model, base.automaton, H).value + 1e-12
        # known plans are left out; a push regime is searched by its slip and start noise alone
        again = searched_candidates(task, [base], MODERATE, H, 16, 3, known={found[0].plan.actions})
        assert found[0].plan.actions not in {s.plan.actions for s in again}
        pushed = searched_candidates(task, [base], NoiseConfig(0.2, 3, push_rate=0.25, push_newtons=500.0), H, 16, 3)
        assert [s.plan.actions for s in pushed] == [s.plan.actions for s in found]


def test_crux_candidates_with_search_put_them_after_the_interpretations_within_k():
    task = task_of(2)
    rng = lambda: np.random.default_rng(0)  # noqa: E731
    cfg = AgentConfig(max_candidates=64, decompose=True, search=True, search_width=16, search_best=3, scoring="oracle")
    scores = crux_candidates(task, cfg, rng(), H, (), 3, 8, noise=MODERATE)
    origins = [s.candidate.origin for s in scores]
    first = origins.index("base+searched")
    assert all("+" not in o for o in origins[:first])
    assert all(o.endswith("+searched") for o in origins[first : first + 3])
    assert all("searched" not in o for o in origins[first + 3 :]) and any("localise" in o for o in origins)
    assert len({s.plan.actions for s in scores}) == len(scores)
    small = crux_candidates(
        task, AgentConfig(max_candidates=first + 1, search=True, scoring="oracle"), rng(), H, noise=MODERATE
    )
    assert len(small) == first + 1 and small[-1].candidate.origin == "base+searched"
    with pytest.raises(ConfigError, match="noise regime"):
        crux_candidates(task, AgentConfig(search=True), rng(), H)
    with pytest.raises(ConfigError):
        AgentConfig(search=True, closed_loop=True)
    with pytest.raises(ConfigError):
        AgentConfig(search_width=0)


def test_closed_loop_crux_with_the_optimal_table_alone_is_the_table_bit_for_bit(engine):
    noise = NoiseConfig(0.3, 2)
    for seed in range(3):
        task = task_of(seed)
        physics, truth = Physics(ARENA, task), true_automaton(task)
        table = optimal_candidates(task, [(Candidate(task.true_goal, "base"), truth)], noise, H)[0][1]
        assert table.moves.shape[0] == H and not (table.moves == table.moves[:1]).all()  # rows differ: t matters
        base = physics.get_state()
        draws = draw_noise_batch(np.random.SeedSequence(seed), 6, H)
        ref = engine.evaluate(
            RolloutRequest(physics, base, (table,), (truth,), (noise,), draws, H, keep=6, early_stop=False)
        )
        for d in range(draws.size):
            physics.set_state(base)
            r = run_receding(
                physics,
                [table],
                (truth,),
                (1.0,),
                truth,
                engine,
                noise,
                draws.subset([d]),
                np.random.SeedSequence(9),
                H,
            )
            assert r.success == bool(ref.success[0, 0, 0, d]) and r.decisions == 0
            path = ref.paths[0, 0, d]
            assert np.array_equal(physics.data.qpos[:2], path[~np.isnan(path[:, 0])][-1])


def test_closed_loop_crux_chooses_between_the_table_and_the_tie_breaks(engine):
    noise = NoiseConfig(0.3, 2)
    task = task_of(1)
    physics, truth = Physics(ARENA, task), true_automaton(task)
    meaning = [(Candidate(task.true_goal, "base"), truth)]
    named = closed_loop_candidates(meaning) + optimal_candidates(task, meaning, noise, H)
    assert [c.origin for c, _ in named][-1] == "base+optimal"
    policies = [p for _, p in named]
    base = physics.get_state()
    draws = draw_noise_batch(np.random.SeedSequence(4), 3, H)
    runs = []
    for _ in range(2):
        physics.set_state(base)
        runs.append(
            run_receding(
                physics,
                policies,
                (truth,),
                (1.0,),
                truth,
                engine,
                noise,
                draws.subset([0]),
                np.random.SeedSequence(2),
                H,
                10,
            )
        )
    assert runs[0] == runs[1] and runs[0].decisions > 0  # reproducible, and the table disagrees with the ties somewhere
    assert set(runs[0].chosen) <= set(range(len(policies)))
    # a ClosedLoop policy and an automaton candidate are the same candidate
    assert isinstance(ClosedLoop(truth).moves, np.ndarray)

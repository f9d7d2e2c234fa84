"""Both agents end to end in MuJoCo, and CRUX's selection rule."""

from dataclasses import replace

import numpy as np

from crux_mj.agents import decide_crux, select_index
from crux_mj.config import AgentConfig, NoiseConfig, RunConfig
from crux_mj.episode import run_episode
from crux_mj.noise import draw_noise_batch
from crux_mj.physics import Physics
from crux_mj.stats import hoeffding_gap
from crux_mj.tasks import sample_task


def test_clean_regime_both_agents_solve_every_task(engine):
    cfg = RunConfig(noise=NoiseConfig(0.0, 0), agent=AgentConfig(rollouts=2))
    for seed in range(50):
        for agent in ("baseline", "crux"):
            result = run_episode(cfg, agent, seed, engine)
            assert result.execution.success, (agent, seed, result.task)
            assert result.execution.settle_error_m <= cfg.arena.settle_tolerance_m
            if agent == "crux":
                # in the clean regime the rollouts are exact: the base parse scores 1
                assert result.decision.scores[0].estimate == 1.0


class KnownRobustness:
    """A stand-in world model whose success probability per visit order is known."""

    name = "known"

    def __init__(self, p_by_order):
        self.p_by_order = p_by_order
        self.calls = 0

    def evaluate(self, physics, base_state, plans, goal_order, noise, batch, closed_loop=False):
        self.calls += 1
        # a candidate is identified by its plan; each gets its own column of the batch's
        # uniforms, so the estimates are independent and noisy, as real rollouts are
        return np.stack([batch.slip_u[:, k] < self.p_by_order[p.actions] for k, p in enumerate(plans)])

    def close(self):
        pass


def test_crux_picks_the_candidate_known_to_be_more_robust(arena):
    task = sample_task(arena, RunConfig().task, np.random.default_rng(2))
    ph = Physics(arena, task)
    from crux_mj.interpret import generate_candidates, parse_instruction
    from crux_mj.planner import plan_for

    cfg = AgentConfig(max_candidates=8, rollouts=400)
    cands = generate_candidates(parse_instruction(task.instruction, task.labels), 8, np.random.default_rng(0))
    plans = [plan_for(c.goal, task.start, task.object_cells, arena.grid_size).actions for c in cands]
    assert len(set(plans)) == len(plans)
    best = 5
    p = {plan: (0.7 if k == best else 0.3) for k, plan in enumerate(plans)}
    wm = KnownRobustness(p)
    batch = draw_noise_batch(np.random.SeedSequence(1), cfg.rollouts, 30)
    d = decide_crux(ph, wm, NoiseConfig(0.3, 1), cfg, np.random.default_rng(0), batch, 30)
    assert d.chosen_index == best and wm.calls == 1
    assert abs(d.chosen.estimate - 0.7) < hoeffding_gap(len(cands), cfg.rollouts, 0.05)


def test_ties_go_to_the_base_interpretation():
    assert select_index(np.array([3, 5, 5, 1])) == 1
    assert select_index(np.array([4, 4, 4])) == 0


def test_same_seed_same_episode_whatever_the_threads():
    from crux_mj.engine import MujocoBatchEngine

    cfg = replace(RunConfig(), noise=NoiseConfig(0.3, 1), agent=AgentConfig(rollouts=50))
    with MujocoBatchEngine(nthread=1) as one, MujocoBatchEngine(nthread=2, max_sims=13) as two:
        a = run_episode(cfg, "crux", 7, one)
        b = run_episode(cfg, "crux", 7, two)
        c = run_episode(cfg, "crux", 8, two)
    assert a.summary() == b.summary()
    assert np.array_equal(a.execution.positions, b.execution.positions)
    assert a.summary() != c.summary()

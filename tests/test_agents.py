"""Both agents end to end in MuJoCo, and CRUX's selection rule."""

from dataclasses import replace

import numpy as np
from conftest import draws

from crux_mj.agents.decision import crux_candidates, decide_crux, hoeffding_gap, select_index
from crux_mj.agents.episode import run_episode
from crux_mj.config import AgentConfig, NoiseConfig, RunConfig
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.request import RolloutResult
from crux_mj.world.physics import Physics


def test_clean_regime_both_agents_solve_every_task(engine):
    cfg = RunConfig(noise=NoiseConfig(0.0, 0), agent=AgentConfig(rollouts=2))
    for seed in range(50):
        for agent in ("baseline", "crux"):
            result = run_episode(cfg, agent, seed, engine)
            assert result.execution.success, (agent, seed, result.task)
            assert result.execution.settle_error_m <= cfg.arena.settle_tolerance_m
            if agent == "crux":  # in the clean regime the rollouts are exact: the base parse scores 1
                assert result.decision.scores[0].estimate == 1.0


class KnownRobustness:
    """A stand-in world model whose success probability per plan is known."""

    name = "known"

    def __init__(self, p_by_plan):
        self.p_by_plan = p_by_plan
        self.calls = 0

    def evaluate(self, request):
        self.calls += 1
        # each candidate gets its own column of the draws' uniforms, so the estimates are
        # independent and noisy, as real rollouts are
        u = request.draws.slip_u
        ok = np.stack([u[:, k] < self.p_by_plan[p.actions] for k, p in enumerate(request.policies)])
        return RolloutResult(ok[:, None, None, :], 0)

    def close(self):
        pass


def test_crux_picks_the_candidate_known_to_be_more_robust(arena):
    task = sample_task(arena, RunConfig().task, np.random.default_rng(2))
    cfg = AgentConfig(max_candidates=8, rollouts=400)
    plans = [s.plan.actions for s in crux_candidates(task, cfg, np.random.default_rng(0), 30)]
    assert len(set(plans)) == len(plans)
    best = 5
    wm = KnownRobustness({plan: (0.7 if k == best else 0.3) for k, plan in enumerate(plans)})
    d = decide_crux(
        Physics(arena, task), wm, NoiseConfig(0.3, 1), cfg, np.random.default_rng(0), draws(1, cfg.rollouts), 30
    )
    assert d.chosen_index == best and wm.calls == 1
    assert abs(d.chosen.estimate - 0.7) < hoeffding_gap(len(plans), cfg.rollouts, 0.05)


def test_ties_go_to_the_base_interpretation():
    assert select_index(np.array([3, 5, 5, 1])) == 1
    assert select_index(np.array([4, 4, 4])) == 0


def test_same_seed_same_episode_whatever_the_threads():
    cfg = replace(RunConfig(), noise=NoiseConfig(0.3, 1), agent=AgentConfig(rollouts=50))
    with MujocoEngine(nthread=1) as one, MujocoEngine(nthread=2, max_members=13) as two:
        a = run_episode(cfg, "crux", 7, one)
        b = run_episode(cfg, "crux", 7, two)
        c = run_episode(cfg, "crux", 8, two)
    assert a.summary() == b.summary()
    assert np.array_equal(a.execution.positions, b.execution.positions)
    assert a.summary() != c.summary()


def test_kept_rollout_paths_belong_to_the_decision(engine):
    cfg = RunConfig(noise=NoiseConfig(0.15, 1), agent=AgentConfig(rollouts=30))
    d = run_episode(cfg, "crux", 4, engine, keep_paths=30).decision
    assert d.rollout_paths.shape[:2] == (len(d.scores), 30)
    (reading,) = d.readings  # a templated instruction: one reading, the true task
    assert d.scoring == "belief" and reading.goal == run_episode(cfg, "crux", 4, engine).task.true_goal
    assert d.rollout_ok.sum(axis=1).tolist() == [s.successes[0] for s in d.scores]  # all draws kept: the same counts

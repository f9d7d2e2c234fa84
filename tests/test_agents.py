"""Both agents end to end in MuJoCo, and CRUX's selection rule."""

from dataclasses import replace

import numpy as np
from conftest import draws

from crux_mj.agents.decision import (
    crux_candidates,
    decide_crux,
    hoeffding_gap,
    meets_noise_free,
    select_index,
    true_automaton,
)
from crux_mj.agents.episode import run_episode, with_instruction
from crux_mj.config import AgentConfig, NoiseConfig, RunConfig
from crux_mj.language.reading import read_instruction
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import equivalent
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
        u = np.random.default_rng(7).random((len(request.policies), request.draws.size))
        ok = np.stack([u[k] < self.p_by_plan[p.actions] for k, p in enumerate(request.policies)])
        return RolloutResult(ok[:, None, None, :], 0)

    def close(self):
        pass


def test_crux_picks_the_candidate_known_to_be_more_robust(arena):
    task = sample_task(arena, RunConfig().task, np.random.default_rng(2))
    cfg = AgentConfig(max_candidates=64, rollouts=400, decompose=True)
    scores = crux_candidates(task, cfg, np.random.default_rng(0), 30, radius=1)
    plans = [s.plan.actions for s in scores]
    assert len(set(plans)) == len(plans)
    meets = meets_noise_free(scores, (true_automaton(task),))[:, 0]
    best = int(np.flatnonzero(meets)[-1])  # a decomposition far down the list, not the base parse
    assert best > 0
    wm = KnownRobustness({plan: (0.7 if k == best else 0.3) for k, plan in enumerate(plans)})
    d = decide_crux(
        Physics(arena, task), wm, NoiseConfig(0.3, 1), cfg, np.random.default_rng(0), draws(1, cfg.rollouts), 30
    )
    assert d.chosen_index == best and wm.calls == 1
    assert abs(d.chosen.estimate - 0.7) < hoeffding_gap(len(plans), cfg.rollouts, 0.05)


def _avoiding_task(arena):
    task = sample_task(arena, RunConfig().task, np.random.default_rng(2))
    return with_instruction(task, "Touch A before B, and never go near C.")[0]


def test_crux_never_executes_a_plan_that_breaks_every_scored_task_without_noise(arena):
    """However well it scores: the base parse (A, B, C) and the reorderings visit C."""
    task = _avoiding_task(arena)
    cfg = AgentConfig(rollouts=300)
    for scoring in ("belief", "oracle"):
        readings = tuple(read_instruction(task.instruction, task.labels)) if scoring == "belief" else ()
        scores = crux_candidates(task, cfg, np.random.default_rng(0), 30, readings)
        meets = meets_noise_free(scores, (true_automaton(task),))[:, 0]
        assert meets.any() and not meets.all() and not meets[0]  # the base parse visits C
        wm = KnownRobustness({s.plan.actions: (0.1 if ok else 0.9) for s, ok in zip(scores, meets)})
        d = decide_crux(
            Physics(arena, task), wm, NoiseConfig(0.2, 1), cfg, np.random.default_rng(0), draws(1, 300), 30, scoring=scoring
        )
        assert meets[d.chosen_index] and d.noise_free == tuple(bool(v) for v in meets), scoring
        assert max(s.estimate for s in d.scores) > 0.8 > d.chosen.estimate  # it passed over the higher scores


def test_where_no_plan_meets_the_task_within_the_horizon_the_rule_is_void(arena):
    task = _avoiding_task(arena)
    cfg = AgentConfig(rollouts=50)
    wm = KnownRobustness({})
    wm.p_by_plan = _Default(0.5)
    d = decide_crux(Physics(arena, task), wm, NoiseConfig(0.2, 1), cfg, np.random.default_rng(0), draws(1, 50, 2), 2)
    assert not any(d.noise_free) and d.chosen_index == int(np.argmax([s.estimate for s in d.scores]))


class _Default(dict):
    def __init__(self, p):
        super().__init__()
        self.p = p

    def __getitem__(self, key):
        return self.p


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


def test_candidates_are_told_apart_by_meaning_not_by_text(arena):
    """"A and B, then C.": the hedge of its two readings says what the base parse says, so it takes no slot."""
    task = sample_task(arena, RunConfig().task, np.random.default_rng(3))
    task = with_instruction(task, "A and B, then C.")[0]
    readings = tuple(read_instruction(task.instruction, task.labels))
    assert len(readings) == 2
    scores = crux_candidates(task, AgentConfig(), np.random.default_rng(0), 30, readings)
    for i, a in enumerate(scores):
        for b in scores[:i]:
            assert not equivalent(a.automaton, b.automaton), (a.candidate, b.candidate)
    assert "hedge" not in [s.candidate.origin for s in scores]
    assert scores[0].candidate.origin == "base" and len(scores) == AgentConfig().max_candidates

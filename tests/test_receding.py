"""Closed-loop CRUX: with one candidate it is the closed-loop baseline; it recovers from a slip; it is reproducible."""

import numpy as np

from crux_mj.agents.decision import true_automaton
from crux_mj.agents.episode import with_instruction
from crux_mj.agents.receding import closed_loop_candidates, run_receding
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.language.interpret import Candidate
from crux_mj.language.reading import read_instruction
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import compile_task
from crux_mj.logic.formulas import ordered_visit
from crux_mj.logic.planner import TIE_BREAKS, plan
from crux_mj.rollouts.request import ClosedLoop, OpenLoop, RolloutRequest, RolloutResult
from crux_mj.world.noise import NoiseBatch, draw_noise_batch
from crux_mj.world.physics import Physics

ARENA, H = ArenaConfig(), 30


def setup(seed):
    task = sample_task(ARENA, TaskConfig(), np.random.default_rng(seed))
    return Physics(ARENA, task), true_automaton(task)


def test_with_one_candidate_it_is_the_closed_loop_baseline_bit_for_bit(engine):
    noise = NoiseConfig(0.3, 2)
    for seed in range(3):
        physics, truth = setup(seed)
        base = physics.get_state()
        draws = draw_noise_batch(np.random.SeedSequence(seed), 6, H)
        request = RolloutRequest(
            physics, base, (ClosedLoop(truth),), (truth,), (noise,), draws, H, keep=6, early_stop=False
        )
        ref = engine.evaluate(request)
        for d in range(draws.size):
            physics.set_state(base)
            result = run_receding(
                physics, [truth], (truth,), (1.0,), truth, engine, noise, draws.subset([d]),
                np.random.SeedSequence(99), H,
            )  # fmt: skip
            assert result.success == bool(ref.success[0, 0, 0, d]) and result.decisions == 0
            path = ref.paths[0, 0, d]
            last = path[~np.isnan(path[:, 0])][-1]
            assert np.array_equal(physics.data.qpos[:2], last)


def test_it_recovers_from_an_injected_slip_and_meets_the_task(engine):
    physics, truth = setup(4)
    slip = np.ones((1, H))
    slip[0, :3] = 0.0  # the first three actions slip
    draw = NoiseBatch(np.zeros(1), slip, np.full((1, H), 0.5))
    cands = [a for _, a in closed_loop_candidates([(Candidate(physics.task.true_goal, "base"), truth)])]
    assert len(cands) == 4
    result = run_receding(
        physics, cands, (truth,), (1.0,), truth, engine, NoiseConfig(0.2, 0), draw, np.random.SeedSequence(1), H, 20
    )
    assert result.success and result.actions > 3
    # the same slips break the open-loop plan: what recovered is the re-choice from the physical cell
    plan_actions = plan(truth, physics.task.start).actions
    request = RolloutRequest(
        Physics(ARENA, physics.task), Physics(ARENA, physics.task).get_state(), (OpenLoop(plan_actions),), (truth,),
        (NoiseConfig(0.2, 0),), draw, H,
    )  # fmt: skip
    assert not engine.evaluate(request).success[0, 0, 0, 0]


def test_same_seed_same_episode_and_adaptive_rollouts_are_counted(engine):
    physics, truth = setup(6)
    cands = [a for _, a in closed_loop_candidates([(Candidate(physics.task.true_goal, "base"), truth)])]
    base = physics.get_state()
    draw = draw_noise_batch(np.random.SeedSequence(3), 1, H)
    noise = NoiseConfig(0.3, 2)
    runs = []
    for adaptive in (None, None, (0.2, 0.1)):
        physics.set_state(base)
        runs.append(
            run_receding(
                physics, cands, (truth,), (1.0,), truth, engine, noise, draw, np.random.SeedSequence(5), H, 20, adaptive
            )
        )
    assert runs[0] == runs[1]
    assert runs[0].rollouts == runs[0].decisions * 20 * len(cands)
    assert runs[2].decisions == 0 or runs[2].rollouts > 0
    assert len(runs[0].chosen) == runs[0].actions


class _AllSucceed:
    """A stand-in world model under which every rollout meets every judge: the scores cannot tell candidates apart."""

    name = "all-succeed"

    def evaluate(self, request):
        return RolloutResult(np.ones(request.shape, dtype=bool), 0)

    def close(self):
        pass


def test_it_never_steers_by_a_candidate_that_breaks_every_judged_task_without_noise():
    """The base parse of "Touch A before B, and never go near C." visits C; the reading avoids it."""
    physics, _ = setup(2)
    task = with_instruction(physics.task, "Touch A before B, and never go near C.")[0]
    physics = Physics(ARENA, task)
    (reading,) = read_instruction(task.instruction, task.labels)
    meant = compile_task(reading.goal, task.objects, ARENA.grid_size)
    base = compile_task(ordered_visit(("A", "B", "C")), task.objects, ARENA.grid_size)
    meanings = [(Candidate(base.name, "base"), base), (Candidate(meant.name, "reading"), meant)]
    policies = [a for _, a in closed_loop_candidates(meanings)]  # the base parse's tie-breaks first: ties go to them
    result = run_receding(
        physics, policies, (meant,), (1.0,), meant, _AllSucceed(), NoiseConfig(), draw_noise_batch(np.random.SeedSequence(0), 1, H),
        np.random.SeedSequence(1), H,
    )  # fmt: skip
    assert result.success and min(result.chosen) >= len(TIE_BREAKS)  # only the reading's policies were executed

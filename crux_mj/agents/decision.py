"""The two agents of Section 4.2. They share planner, world model and noise, and differ only in goal interpretation.

Scoring follows the paper: a counterfactual rollout counts as a success when the *true*
task phi* would have been satisfied. With the paper's templated instructions phi* is
the base parse, so this is the oracle scoring the paper describes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import AgentConfig, NoiseConfig
from ..errors import ConfigError
from ..language.interpret import Candidate, generate_candidates, parse_instruction
from ..language.tasks import Task
from ..logic.automata import TaskAutomaton, compile_task
from ..logic.formulas import ordered_visit
from ..logic.planner import Plan, plan
from ..rollouts.request import ClosedLoop, OpenLoop, Policy, RolloutRequest, RolloutResult, WorldModel
from ..world.noise import NoiseBatch
from ..world.physics import Physics


def hoeffding_gap(n_candidates: int, rollouts: int, delta: float) -> float:
    """Theorem 3: with probability at least 1 - delta, p_best - p_chosen <= ``2 * sqrt(log(2K / delta) / (2N))``.

    Raises:
        ConfigError: If K or N is below 1 or delta is not in (0, 1).
    """
    if n_candidates < 1 or rollouts < 1:
        raise ConfigError("K and N must be at least 1")
    if not 0.0 < delta < 1.0:
        raise ConfigError(f"delta must lie strictly between 0 and 1, got {delta}")
    return 2.0 * math.sqrt(math.log(2.0 * n_candidates / delta) / (2.0 * rollouts))


def select_index(successes: np.ndarray) -> int:
    """Argmax of the success counts; ties go to the earliest candidate (the base parse is first)."""
    return int(np.argmax(successes))  # numpy's argmax returns the first maximum


@dataclass(frozen=True)
class CandidateScore:
    """A candidate, its plan and its counterfactual score.

    Attributes:
        candidate: The interpretation.
        plan: Its BFS plan from the nominal start, cut to the horizon.
        automaton: Its task compiled over the arena's cells.
        successes: Rollouts in which phi* held (0 when no rollouts ran).
        rollouts: Rollouts run for it (0 for the baseline, which runs none).
    """

    candidate: Candidate
    plan: Plan
    automaton: TaskAutomaton
    successes: int = 0
    rollouts: int = 0

    @property
    def estimate(self) -> float | None:
        """The empirical robust success p-hat, or None if no rollouts ran."""
        return self.successes / self.rollouts if self.rollouts else None

    def policy(self, closed_loop: bool) -> Policy:
        """How the candidate is executed: its plan open loop, or its automaton closed loop."""
        return ClosedLoop(self.automaton) if closed_loop else OpenLoop(self.plan.actions)


@dataclass(frozen=True)
class Decision:
    """What an agent decided for one task.

    Attributes:
        agent: ``baseline`` or ``crux``.
        scores: Every candidate considered, the base parse first.
        chosen_index: The one executed.
        hoeffding_gap: Theorem 3's gap for the candidates and rollouts (None for the baseline).
        delta: Theorem 3's delta (None for the baseline).
        rollout_paths: Physics paths (K, n, T, 2) of the first n counterfactual rollouts of
            every candidate, as the engine ran them (NaN after a rollout stopped), or None.
        rollout_ok: Their outcomes against the true task, (K, n), or None.
    """

    agent: str
    scores: tuple[CandidateScore, ...]
    chosen_index: int
    hoeffding_gap: float | None = None
    delta: float | None = None
    rollout_paths: np.ndarray | None = None
    rollout_ok: np.ndarray | None = None

    @property
    def chosen(self) -> CandidateScore:
        """The score record of the executed candidate."""
        return self.scores[self.chosen_index]


def true_automaton(task: Task) -> TaskAutomaton:
    """The true task phi* compiled over the task's arena."""
    return compile_task(task.true_goal, task.objects, task.grid_size)


def candidate_scores(task: Task, candidates: list[Candidate], horizon: int) -> list[CandidateScore]:
    """Each candidate with its automaton and its plan from the nominal start, cut to ``horizon``, not yet scored."""
    out = []
    for c in candidates:
        automaton = compile_task(c.goal, task.objects, task.grid_size)
        out.append(CandidateScore(c, plan(automaton, task.start).truncated(horizon), automaton))
    return out


def decide_baseline(task: Task, horizon: int) -> Decision:
    """The baseline: parse once, plan with BFS, no robustness reasoning."""
    base = Candidate(ordered_visit(parse_instruction(task.instruction, task.labels)), "base")
    return Decision("baseline", tuple(candidate_scores(task, [base], horizon)), 0)


def crux_candidates(
    task: Task, agent_cfg: AgentConfig, candidate_rng: np.random.Generator, horizon: int
) -> list[CandidateScore]:
    """CRUX's candidates (base parse first), each with its automaton and plan."""
    base = parse_instruction(task.instruction, task.labels)
    return candidate_scores(task, generate_candidates(base, agent_cfg.max_candidates, candidate_rng), horizon)


def crux_request(
    physics: Physics,
    scores: list[CandidateScore],
    closed_loop: bool,
    noises: tuple[NoiseConfig, ...],
    draws: NoiseBatch,
    horizon: int,
    keep: int = 0,
) -> RolloutRequest:
    """CRUX's counterfactual rollouts from the live state: every candidate on the same draws, judged by the true task."""
    return RolloutRequest(
        physics,
        physics.get_state(),
        tuple(s.policy(closed_loop) for s in scores),
        (true_automaton(physics.task),),
        noises,
        draws,
        horizon,
        keep,
    )


def crux_decision(scores: list[CandidateScore], result: RolloutResult, regime: int, agent_cfg: AgentConfig) -> Decision:
    """CRUX's choice under regime ``regime`` of ``result``: the argmax of the successes against the true task."""
    ok = result.success[:, 0, regime]
    n = ok.shape[1]
    scored = tuple(CandidateScore(s.candidate, s.plan, s.automaton, int(row.sum()), n) for s, row in zip(scores, ok))
    chosen = select_index(np.array([s.successes for s in scored]))
    gap = hoeffding_gap(len(scored), n, agent_cfg.delta)
    paths = None if result.paths is None else result.paths[:, regime]
    kept = None if paths is None else ok[:, : paths.shape[1]].copy()
    return Decision("crux", scored, chosen, gap, agent_cfg.delta, paths, kept)


def decide_crux(
    physics: Physics,
    world_model: WorldModel,
    noise: NoiseConfig,
    agent_cfg: AgentConfig,
    candidate_rng: np.random.Generator,
    rollouts: NoiseBatch,
    horizon: int,
    keep_paths: int = 0,
) -> Decision:
    """CRUX: K candidates, a BFS plan each, N counterfactual rollouts each, execute the argmax.

    Args:
        physics: The live simulation (its current state is what rollouts start from).
        world_model: Where rollouts run.
        noise: The execution-noise model the rollouts use.
        agent_cfg: K, N, delta, and whether policies run closed loop.
        candidate_rng: Source of the shuffled candidates.
        rollouts: N noise draws, one per rollout.
        horizon: Episode horizon in actions; plans are cut to it.
        keep_paths: Keep the physics paths of this many rollouts per candidate (for a recording).
    """
    scores = crux_candidates(physics.task, agent_cfg, candidate_rng, horizon)
    request = crux_request(physics, scores, agent_cfg.closed_loop, (noise,), rollouts, horizon, keep_paths)
    return crux_decision(scores, world_model.evaluate(request), 0, agent_cfg)

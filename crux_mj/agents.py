"""The two agents of Section 4.2. They share planner, world model and noise, and differ
only in goal interpretation.

Scoring follows the paper: a counterfactual rollout counts as a success when the
*true* task phi* would have been satisfied. With the paper's templated instructions
phi* equals the base parse, so this is the oracle scoring the paper describes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import AgentConfig, NoiseConfig
from .engine import WorldModel
from .interpret import Candidate, generate_candidates, parse_instruction
from .noise import NoiseBatch
from .physics import Physics
from .planner import Plan, plan_for
from .stats import hoeffding_gap

AGENTS = ("baseline", "crux")


@dataclass(frozen=True)
class CandidateScore:
    """A candidate, its plan and its counterfactual score.

    Attributes:
        candidate: The interpretation.
        plan: Its BFS plan from the nominal start.
        successes: Rollouts in which phi* held (0 when no rollouts ran).
        rollouts: Rollouts run for it (0 for the baseline, which runs none).
    """

    candidate: Candidate
    plan: Plan
    successes: int
    rollouts: int

    @property
    def estimate(self) -> float | None:
        """The empirical robust success p-hat, or None if no rollouts ran."""
        return self.successes / self.rollouts if self.rollouts else None


@dataclass(frozen=True)
class Decision:
    """What an agent decided for one task."""

    agent: str
    scores: tuple[CandidateScore, ...]
    chosen_index: int
    hoeffding_gap: float | None
    delta: float | None
    #: Physics paths (K, n, T, 2) of the first n counterfactual rollouts of every
    #: candidate, kept for recordings (NaN after a rollout's outcome was decided).
    rollout_paths: np.ndarray | None = None
    #: Their outcomes against the true task, shape (K, n).
    rollout_ok: np.ndarray | None = None

    @property
    def chosen(self) -> CandidateScore:
        """The score record of the executed candidate."""
        return self.scores[self.chosen_index]


def select_index(successes: np.ndarray) -> int:
    """Argmax of the success counts; ties go to the earliest candidate (the base parse is first)."""
    return int(np.argmax(successes))  # numpy's argmax returns the first maximum


def decide_baseline(physics: Physics, horizon: int) -> Decision:
    """The baseline: parse once, plan with BFS, no robustness reasoning."""
    task = physics.task
    order = parse_instruction(task.instruction, task.labels)
    cand = Candidate(order, "base")
    plan = _truncate(plan_for(cand.goal, task.start, task.object_cells, task.grid_size), horizon)
    return Decision("baseline", (CandidateScore(cand, plan, 0, 0),), 0, None, None)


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

    All candidates are scored on the same N noise draws (common random numbers), each
    rollout starting from a copy of the live MuJoCo state.

    Args:
        physics: The live simulation (its current state is what rollouts start from).
        world_model: Where rollouts run.
        noise: The execution-noise model the rollouts use.
        agent_cfg: K, N and delta.
        candidate_rng: Source of the shuffled candidates.
        rollouts: N noise draws, one per rollout.
        horizon: Episode horizon in actions; plans are cut to it.
        keep_paths: Keep the physics paths of this many rollouts per candidate (for a
            recording), where the world model can.
    """
    candidates, plans = crux_plans(physics, agent_cfg, candidate_rng, horizon)
    base_state = physics.get_state()
    task = physics.task
    paths = None
    if keep_paths and hasattr(world_model, "evaluate_keeping_paths"):
        ok, paths = world_model.evaluate_keeping_paths(
            physics, base_state, plans, task.true_order, noise, rollouts, keep_paths, closed_loop=agent_cfg.closed_loop
        )
    else:
        ok = world_model.evaluate(physics, base_state, plans, task.true_order, noise, rollouts, closed_loop=agent_cfg.closed_loop)
    return crux_decision(candidates, plans, ok, agent_cfg, paths)


def crux_plans(
    physics: Physics, agent_cfg: AgentConfig, candidate_rng: np.random.Generator, horizon: int
) -> tuple[list[Candidate], list[Plan]]:
    """CRUX's candidates (base parse first) and their BFS plans from the nominal start, cut to ``horizon``."""
    task = physics.task
    base = parse_instruction(task.instruction, task.labels)
    candidates = generate_candidates(base, agent_cfg.max_candidates, candidate_rng)
    plans = [_truncate(plan_for(c.goal, task.start, task.object_cells, task.grid_size), horizon) for c in candidates]
    return candidates, plans


def crux_decision(
    candidates: list[Candidate], plans: list[Plan], ok: np.ndarray, agent_cfg: AgentConfig, paths: np.ndarray | None = None
) -> Decision:
    """CRUX's choice from the rollout outcomes ``ok`` (K, N) of its candidates: the argmax of the successes."""
    n = ok.shape[1]
    scores = [CandidateScore(c, p, int(row.sum()), n) for c, p, row in zip(candidates, plans, ok)]
    chosen = select_index(np.array([s.successes for s in scores]))
    gap = hoeffding_gap(len(scores), n, agent_cfg.delta)
    kept_ok = None if paths is None else ok[:, : paths.shape[1]].copy()
    return Decision("crux", tuple(scores), chosen, gap, agent_cfg.delta, paths, kept_ok)


def _truncate(plan: Plan, horizon: int) -> Plan:
    if plan.length <= horizon:
        return plan
    return Plan(plan.subgoals, plan.actions[:horizon], plan.cells[: horizon + 1])

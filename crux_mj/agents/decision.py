"""The two agents of Section 4.2: the single-interpretation baseline and CRUX, which chooses by counterfactual rollouts.

CRUX's candidates are the paper's (the base parse first, then its reorderings), the readings
of the instruction (:func:`~crux_mj.language.reading.read_instruction`, each with its prior
weight) and *hedges*, conjunctions of two readings whose plans satisfy both (``B -> A -> B``
satisfies both "A then B" and "B then A"). With ``decompose`` on, each meaning of the
instruction (the base parse and each reading) also brings its *decompositions*
(:mod:`crux_mj.logic.decompose`): other plans for the same task, localising in a corner
first, with other tie-breaks or re-entering the goals, which differ in robustness, not in
meaning. With ``search`` on, each meaning also brings its *searched* plans
(:func:`searched_candidates`): the few open-loop plans of highest exact success in the
abstract model of the regime (:mod:`crux_mj.rollouts.plan_search`), which knows slip and
start noise only; the model proposes, the rollouts still choose. It scores them all on the
same rollouts in one of two ways:

* ``belief`` (default): a plan's expected satisfaction under the belief over readings,
  ``sum_j w_j p-hat(rollout satisfies reading j)``; every reading is judged on the same
  rollouts. The agent never sees the true task.
* ``oracle``: the paper's rule, the share of rollouts in which the *true* task phi* holds.

Either score is an average of N bounded, i.i.d. per-rollout values, so Theorem 3's gap holds
for both. Ties go to the earliest candidate, the base parse.

Two rules keep the choice honest. Candidates are told apart by meaning: one whose task is
equivalent on the layout to an earlier one's (each implies the other) is left out, so it
takes no slot of K and widens no gap. And CRUX never executes a candidate whose plan,
executed without noise from the nominal start, meets none of the tasks it is scored against
(the readings under ``belief``, the true task under ``oracle``): a noisy score close to a
compliant plan's cannot buy a plan that breaks a hard constraint such as ``G !C``. Only
where no candidate meets any of them (every plan cut short by the horizon) is the rule void,
and the decision says so (``Decision.noise_free``).

A third agent is the yardstick: ``optimal`` (:func:`decide_optimal`) executes the paper's
M*_plan, the closed-loop policy of highest success within the horizon in the abstract model
of the regime, for the true task. It needs a regime the abstract model knows (slip and start
noise), runs no rollouts, and is the ceiling that every other agent's success is read against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..config import AgentConfig, NoiseConfig
from ..errors import ConfigError, UnsatisfiableTaskError, UnsupportedTaskError
from ..language.interpret import Candidate, generate_candidates, parse_instruction
from ..language.reading import Reading, read_instruction
from ..language.tasks import Task
from ..logic.automata import TaskAutomaton, compile_task, equivalent
from ..logic.decompose import decompositions
from ..logic.formulas import And, Formula, ordered_visit
from ..logic.planner import Plan, plan
from ..rollouts.abstract_model import AbstractModel, optimal_policy, table_plan
from ..rollouts.plan_search import search_plans
from ..rollouts.request import ClosedLoop, MoveTable, OpenLoop, Policy, RolloutRequest, RolloutResult, WorldModel
from ..world.grid import Cell, cell_index, step_cell
from ..world.noise import NoiseBatch
from ..world.physics import Physics

SCORINGS = ("belief", "oracle")
#: Most hedges: conjunctions of the heaviest pairs of readings.
MAX_HEDGES = 3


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


def select_index(scores: np.ndarray) -> int:
    """Argmax of the scores; ties go to the earliest candidate (the base parse is first)."""
    return int(np.argmax(scores))  # numpy's argmax returns the first maximum


@dataclass(frozen=True)
class CandidateScore:
    """A candidate, its plan and its counterfactual score.

    Attributes:
        candidate: The interpretation.
        plan: Its plan from the nominal start, cut to the horizon.
        automaton: Its task compiled over the arena's cells.
        successes: Rollouts satisfying each scored task: each reading (belief), or the true task (oracle).
        rollouts: Rollouts run for it (0 for the baseline, which runs none).
        weights: The scored tasks' weights (the readings' priors; 1 for the true task).
        table: A time-indexed closed-loop policy the candidate is executed by instead (the optimal policy),
            or None; ``plan`` is then its path without noise.
        value: The candidate's exact success in the abstract model where it comes from it (searched plans,
            the optimal policy), or None.
    """

    candidate: Candidate
    plan: Plan
    automaton: TaskAutomaton
    successes: tuple[int, ...] = ()
    rollouts: int = 0
    weights: tuple[float, ...] = ()
    table: MoveTable | None = None
    value: float | None = None

    @property
    def estimate(self) -> float | None:
        """The score: ``sum_j w_j successes_j / N`` (p-hat under oracle scoring), or None if no rollouts ran."""
        return sum(w * s for w, s in zip(self.weights, self.successes)) / self.rollouts if self.rollouts else None

    def policy(self, closed_loop: bool) -> Policy:
        """How the candidate is executed: its move table if it has one (always closed loop), else its plan open loop
        or its automaton closed loop."""
        if self.table is not None:
            return self.table
        return ClosedLoop(self.automaton) if closed_loop else OpenLoop(self.plan.actions)


@dataclass(frozen=True)
class Decision:
    """What an agent decided for one task.

    Attributes:
        agent: ``baseline``, ``crux`` or ``optimal``.
        scores: Every candidate considered, the base parse first.
        chosen_index: The one executed.
        scoring: ``belief`` or ``oracle`` (None for the baseline).
        readings: The instruction's readings CRUX weighed (belief), or none.
        hoeffding_gap: Theorem 3's gap for the candidates and rollouts (None for the baseline).
        delta: Theorem 3's delta (None for the baseline).
        rollout_paths: Physics paths (K, n, T, 2) of the first n counterfactual rollouts of
            every candidate, as the engine ran them (NaN after a rollout stopped), or None.
        rollout_ok: Their outcomes against the true task, (K, n), or None.
        noise_free: Per candidate, whether its plan without noise meets a task it is scored
            against (:func:`meets_noise_free`); only those may be chosen, unless none does.
    """

    agent: str
    scores: tuple[CandidateScore, ...]
    chosen_index: int
    scoring: str | None = None
    readings: tuple[Reading, ...] = ()
    hoeffding_gap: float | None = None
    delta: float | None = None
    rollout_paths: np.ndarray | None = None
    rollout_ok: np.ndarray | None = None
    noise_free: tuple[bool, ...] = ()

    @property
    def chosen(self) -> CandidateScore:
        """The score record of the executed candidate."""
        return self.scores[self.chosen_index]


def true_automaton(task: Task) -> TaskAutomaton:
    """The true task phi* compiled over the task's arena."""
    return compile_task(task.true_goal, task.objects, task.grid_size)


def candidate_scores(task: Task, candidates: list[Candidate], horizon: int) -> list[CandidateScore]:
    """Each candidate with its automaton and its plan from the nominal start, cut to ``horizon``, not yet scored.

    Candidates that no plan on this layout satisfies are left out, and so are hedges too
    large to compile (more temporal operators than a task may have).
    """
    out = []
    for c in candidates:
        try:
            automaton = compile_task(c.goal, task.objects, task.grid_size)
            out.append(CandidateScore(c, plan(automaton, task.start).truncated(horizon), automaton))
        except UnsatisfiableTaskError:
            continue
        except UnsupportedTaskError:
            if c.origin != "hedge":
                raise
    return out


def distinct_meanings(scores: list[CandidateScore]) -> list[CandidateScore]:
    """The candidates whose task no earlier one's is equivalent to (on this layout), in order."""
    kept: list[CandidateScore] = []
    for s in scores:
        if not any(equivalent(s.automaton, k.automaton) for k in kept):
            kept.append(s)
    return kept


def meets_noise_free(scores: list[CandidateScore] | tuple[CandidateScore, ...], automata) -> np.ndarray:
    """Bool (K, J): whether candidate k's plan, executed without noise from the nominal start, satisfies
    task automaton j. (Without noise a closed-loop policy follows its plan's path too.)"""
    out = np.zeros((len(scores), len(automata)), dtype=bool)
    for k, s in enumerate(scores):
        for j, a in enumerate(automata):
            out[k, j] = a.accepts([cell_index(c, a.grid_size) for c in s.plan.cells])
    return out


def decide_baseline(task: Task, horizon: int) -> Decision:
    """The baseline: parse once (labels by first mention), plan with BFS, no robustness reasoning."""
    base = Candidate(ordered_visit(parse_instruction(task.instruction, task.labels)), "base")
    return Decision("baseline", tuple(candidate_scores(task, [base], horizon)), 0)


def abstract_model(task: Task, noise: NoiseConfig, physics_ignored: bool = False) -> AbstractModel:
    """The abstract model of ``noise`` on the task's arena, from its nominal start (its slip and start noise).

    Raises:
        ConfigError: If the regime pushes the agent or varies its dynamics and ``physics_ignored`` is not set.
    """
    return AbstractModel.of(task.grid_size, task.start, noise, physics_ignored)


def optimal_candidate(
    task: Task, candidate: Candidate, automaton: TaskAutomaton, noise: NoiseConfig, horizon: int,
    physics_ignored: bool = False,
) -> CandidateScore:  # fmt: skip
    """``candidate``'s optimal policy (M*_plan for its task ``automaton``) in the abstract model of ``noise``, as a
    candidate executed by its move table; its plan is the table's path without noise, its value V*.

    Raises:
        ConfigError: As :func:`abstract_model`.
    """
    best = optimal_policy(abstract_model(task, noise, physics_ignored), automaton, horizon)
    return CandidateScore(
        candidate, table_plan(best.table, task.start, horizon), automaton, table=best.table, value=best.value
    )


def decide_optimal(task: Task, noise: NoiseConfig, horizon: int) -> Decision:
    """The yardstick: the optimal policy for the true task in the abstract model of ``noise`` (module docstring).

    Raises:
        ConfigError: If the regime pushes the agent or varies its dynamics, which the abstract model knows nothing
            of: its policy would not be optimal there.
    """
    if noise.needs_physics:
        raise ConfigError(
            "the optimal agent is optimal in the abstract model, which knows slip and start noise only; this regime "
            "also pushes the agent or spreads its gain, mass or damping: choose a regime without them "
            "(a preset such as moderate, or --push-rate 0 and no spreads)"
        )
    chosen = optimal_candidate(task, Candidate(task.true_goal, "optimal"), true_automaton(task), noise, horizon)
    return Decision("optimal", (chosen,), 0)


def searched_candidates(
    task: Task,
    meanings: list[CandidateScore],
    noise: NoiseConfig,
    horizon: int,
    width: int,
    best: int,
    known: set[tuple[int, ...]] | frozenset = frozenset(),
) -> list[CandidateScore]:
    """Each meaning's ``best`` searched plans (:func:`~crux_mj.rollouts.plan_search.search_plans`, a beam of
    ``width``) in the abstract model of ``noise``, seeded with the meaning's plan and its decompositions; origin
    ``<meaning>+searched``, their exact values kept. A plan in ``known`` or found already is left out.

    A regime that pushes the agent or varies its dynamics is searched by its slip and start noise alone (the
    abstract model knows nothing else): the plans are then the best for that part of the noise, which the
    rollouts judge under all of it.
    """
    model = abstract_model(task, noise, physics_ignored=True)
    seen, out = set(known), []
    for s in meanings:
        seeds = [s.plan.actions] + [
            d.plan.actions for d in decompositions(s.automaton, task.start, noise.start_radius, horizon)
        ]
        for found in search_plans(model, s.automaton, horizon, width, best, seeds):
            if found.actions in seen:
                continue
            seen.add(found.actions)
            path = Plan(found.actions, _cells(found.actions, task.start, task.grid_size))
            origin = f"{s.candidate.origin}+searched"
            out.append(CandidateScore(Candidate(s.candidate.goal, origin), path, s.automaton, value=found.value))
    return out


def _cells(actions: tuple[int, ...], start, grid_size: int) -> tuple:
    """The cells an open-loop plan passes through without noise, the start first (a move into a wall stays)."""
    cells = [Cell(*start)]
    for a in actions:
        cells.append(step_cell(cells[-1], a, grid_size))
    return tuple(cells)


def crux_candidates(
    task: Task,
    agent_cfg: AgentConfig,
    candidate_rng: np.random.Generator,
    horizon: int,
    readings: tuple[Reading, ...] = (),
    radius: int = 0,
    interpretations: int | None = None,
    noise: NoiseConfig | None = None,
) -> list[CandidateScore]:
    """CRUX's candidates, at most K (``agent_cfg.max_candidates``) in all: the interpretations (the base parse,
    the readings and their hedges, then the paper's reorderings), then, with ``agent_cfg.search``, the searched
    plans of the base parse and of each reading (:func:`searched_candidates`, in the abstract model of ``noise``),
    then, with ``agent_cfg.decompose``, their decompositions.

    An interpretation whose task is equivalent to an earlier one's on this layout is left out
    (:func:`distinct_meanings`), as is one that cannot be met on the layout, and a
    decomposition whose plan another candidate has. The paper's reorderings are drawn from
    ``candidate_rng`` as the paper draws them, so with one reading (a templated instruction)
    and no decompositions the candidates are the paper's.

    Args:
        radius: The start perturbation's radius that localising decompositions absorb.
        interpretations: At most this many interpretations (K unless given), within the cap of K in all.
        noise: The regime the plan search models (needed with ``agent_cfg.search``).

    Raises:
        ConfigError: If ``agent_cfg.search`` is set and ``noise`` is not given.
    """
    k_all = agent_cfg.max_candidates
    k_meanings = min(k_all, k_all if interpretations is None else interpretations)
    base = parse_instruction(task.instruction, task.labels)
    paper = generate_candidates(base, k_meanings, candidate_rng)
    heaviest = sorted(readings, key=lambda r: -r.weight)
    pairs = [(a, b) for i, a in enumerate(heaviest) for b in heaviest[i + 1 :]][:MAX_HEDGES]
    wanted = [paper[0]] + [Candidate(r.goal, "reading") for r in heaviest]
    wanted += [Candidate(And(a.goal, b.goal), "hedge") for a, b in pairs] + paper[1:]
    first: dict[Formula, Candidate] = {}
    for c in wanted:
        first.setdefault(c.goal, c)  # the first of equal formulas, before compiling
    scores = distinct_meanings(candidate_scores(task, list(first.values()), horizon))[:k_meanings]
    meanings = [s for s in scores if s.candidate.origin in ("base", "reading")]
    if agent_cfg.search:
        if noise is None:
            raise ConfigError("a plan search needs the noise regime it models")
        known = {s.plan.actions for s in scores}
        scores += searched_candidates(
            task, meanings, noise, horizon, agent_cfg.search_width, agent_cfg.search_best, known
        )
    if not agent_cfg.decompose:
        return scores[:k_all]
    seen = {s.plan.actions for s in scores}
    for s in meanings:
        for d in decompositions(s.automaton, task.start, radius, horizon):
            if d.plan.actions not in seen:
                seen.add(d.plan.actions)
                scores.append(
                    CandidateScore(Candidate(s.candidate.goal, f"{s.candidate.origin}+{d.name}"), d.plan, s.automaton)
                )
    return scores[:k_all]


def judges(task: Task, readings: tuple[Reading, ...], scoring: str) -> tuple[TaskAutomaton, ...]:
    """The tasks CRUX's rollouts are judged against: the readings, then the true task last (for the record)."""
    if scoring not in SCORINGS:
        raise ConfigError(f"unknown scoring {scoring!r}; choose one of: {', '.join(SCORINGS)}")
    truth = (true_automaton(task),)
    return (
        truth
        if scoring == "oracle"
        else tuple(compile_task(r.goal, task.objects, task.grid_size) for r in readings) + truth
    )


def crux_request(
    physics: Physics,
    scores: list[CandidateScore],
    closed_loop: bool,
    noises: tuple[NoiseConfig, ...],
    draws: NoiseBatch,
    horizon: int,
    keep: int = 0,
    judged: tuple[TaskAutomaton, ...] | None = None,
) -> RolloutRequest:
    """CRUX's counterfactual rollouts from the live state: every candidate on the same draws, judged by ``judged``
    (the true task unless given)."""
    judged = (true_automaton(physics.task),) if judged is None else judged
    return RolloutRequest(
        physics, physics.get_state(), tuple(s.policy(closed_loop) for s in scores), judged, noises, draws, horizon, keep
    )


def crux_decision(
    scores: list[CandidateScore],
    result: RolloutResult,
    regime: int,
    agent_cfg: AgentConfig,
    judged: tuple[TaskAutomaton, ...],
    scoring: str = "oracle",
    readings: tuple[Reading, ...] = (),
    allowed: np.ndarray | None = None,
) -> Decision:
    """CRUX's choice under regime ``regime`` of ``result``, whose judges are ``judged`` (:func:`judges`
    ``(task, readings, scoring)``: the readings, if any, then the true task).

    Args:
        allowed: Candidates it may choose (all by default); the others are scored, not chosen. Within
            them, only those that meet a scored task without noise (module docstring), where any does.
    """
    ok = result.success[:, :, regime]  # (K, J, N): the readings' verdicts, then the true task's
    scored_judges, weights = (
        ((-1,), (1.0,)) if scoring == "oracle" else (tuple(range(len(readings))), tuple(r.weight for r in readings))
    )
    counts = ok[:, list(scored_judges)].sum(axis=2)
    n = ok.shape[2]
    scored = tuple(
        replace(s, successes=tuple(int(c) for c in row), rollouts=n, weights=weights) for s, row in zip(scores, counts)
    )
    estimates = np.array([s.estimate for s in scored])
    may = np.ones(len(scored), bool) if allowed is None else np.asarray(allowed, bool)
    safe = meets_noise_free(scores, [judged[j] for j in scored_judges]).any(axis=1)
    chosen = select_index(np.where(may & safe if (may & safe).any() else may, estimates, -np.inf))
    gap = hoeffding_gap(len(scored), n, agent_cfg.delta)
    paths = None if result.paths is None else result.paths[:, regime]
    kept = None if paths is None else ok[:, -1, : paths.shape[1]].copy()
    return Decision(
        "crux", scored, chosen, scoring, readings, gap, agent_cfg.delta, paths, kept, tuple(bool(v) for v in safe)
    )


def decide_crux(
    physics: Physics,
    world_model: WorldModel,
    noise: NoiseConfig,
    agent_cfg: AgentConfig,
    candidate_rng: np.random.Generator,
    rollouts: NoiseBatch,
    horizon: int,
    keep_paths: int = 0,
    scoring: str | None = None,
) -> Decision:
    """CRUX: K candidates, a plan each, N counterfactual rollouts each, execute the best by ``scoring``.

    Args:
        physics: The live simulation (its current state is what rollouts start from).
        world_model: Where rollouts run.
        noise: The execution-noise model the rollouts use.
        agent_cfg: K, N, delta, and whether policies run closed loop.
        candidate_rng: Source of the paper's shuffled candidates.
        rollouts: N noise draws, one per rollout.
        horizon: Episode horizon in actions; plans are cut to it.
        keep_paths: Keep the physics paths of this many rollouts per candidate (for a recording).
        scoring: ``belief`` (the readings' weights) or ``oracle`` (the true task, as the paper);
            ``agent_cfg.scoring`` unless given.
    """
    task, scoring = physics.task, scoring or agent_cfg.scoring
    readings = tuple(read_instruction(task.instruction, task.labels)) if scoring == "belief" else ()
    scores = crux_candidates(task, agent_cfg, candidate_rng, horizon, readings, noise.start_radius, noise=noise)
    judged = judges(task, readings, scoring)
    request = crux_request(physics, scores, agent_cfg.closed_loop, (noise,), rollouts, horizon, keep_paths, judged)
    return crux_decision(scores, world_model.evaluate(request), 0, agent_cfg, judged, scoring, readings)

"""The reproduction's protocol: its configuration, what one task gives, and how a task is run.

For every task i (its streams are child i of the run's root seed) and every noise
regime, both agents decide, their policies are executed once in the clean live
simulation (clean success), and *all* K candidates are scored on M fresh evaluation
rollouts under the regime's noise, which are not the ones CRUX chose with. From those
the per-task robust success of the baseline (the base candidate, which is the
baseline's plan) and of CRUX (its chosen candidate) follow on the same noise draws
(common random numbers), and so does the regret of Theorem 3. Each regime the abstract
model knows (slip and start noise) also gets its V*, the ceiling of every policy; the
closed-loop extension runs the baseline's plan closed loop and the optimal policy (M*_plan)
in MuJoCo on the same fresh draws. The paper's agents and their figures do not depend on
either.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..agents.decision import (
    CandidateScore,
    crux_candidates,
    crux_decision,
    crux_request,
    decide_baseline,
    decide_optimal,
    true_automaton,
)
from ..agents.episode import EpisodeResult, execute
from ..config import (
    MAX_CANDIDATES,
    MAX_ROLLOUTS,
    ROLLOUT_SAMPLE,
    WORLD_MODELS,
    AgentConfig,
    ArenaConfig,
    NoiseConfig,
    RunConfig,
    TaskConfig,
    check_int,
    noise_preset,
)
from ..errors import ConfigError
from ..language.tasks import sample_task
from ..logic.automata import TaskAutomaton
from ..logic.formulas import visit_order
from ..rollouts.request import MoveTable, RolloutRequest, WorldModel
from ..world.noise import NoiseBatch, draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import (
    STREAM_CANDIDATES,
    STREAM_EVALUATION,
    STREAM_EXECUTION,
    STREAM_SELECTION,
    STREAM_TASK,
    child,
    generator,
    root,
)

SWEEP_P_SLIPS = (0.0, 0.1, 0.2, 0.3, 0.4)
#: Largest task count of one run (a safeguard against typos; the default is 500).
MAX_TASKS = 1_000_000
#: The regimes whose episodes are recorded.
RECORDED_REGIMES = ("moderate", "more")


class TaskRun(NamedTuple):
    """What running one task gave: its line of ``tasks.jsonl`` (a record with ``to_json``), its episodes by regime
    name (recorded before the line is written), the physics steps and the rollouts it simulated."""

    outcome: Any
    episodes: list[tuple[str, EpisodeResult]]
    steps: int
    rollouts: int


@dataclass(frozen=True)
class StudyConfig:
    """What every study of many tasks depends on (the reproduction, the ambiguity benchmark).

    Attributes:
        tasks: Independently sampled tasks (shared by all regimes: common random numbers).
        selection_rollouts: N, CRUX's counterfactual rollouts per candidate.
        eval_rollouts: M, fresh rollouts per task that estimate robust success.
        candidates: K, CRUX's candidate cap.
        delta: Theorem 3's delta.
        seed: The root seed.
        n_objects: Objects per task.
        grid_size: Cells per side.
        moderate: The "moderate" regime of Table 1.
        sweep_start_radius: Start radius held fixed in the Table 2 sweep.
        sweep_p_slips: The p_slip values of Table 2.
        world_model: Where all rollouts run (``mujoco`` unless asked otherwise).
        episodes_recorded: Tasks whose episodes are written as ``.rrd``.
    """

    tasks: int = 500
    selection_rollouts: int = 200
    eval_rollouts: int = 200
    candidates: int = 8
    delta: float = 0.05
    seed: int = 0
    n_objects: int = 3
    grid_size: int = 6
    moderate: NoiseConfig = field(default_factory=lambda: noise_preset("moderate"))
    sweep_start_radius: int = 2
    sweep_p_slips: tuple[float, ...] = SWEEP_P_SLIPS
    world_model: str = "mujoco"
    episodes_recorded: int = 2

    #: How CRUX scores when it decides in this study.
    scoring = "oracle"
    #: The fields that are noise regimes (a config file gives them as objects).
    noise_fields: ClassVar[tuple[str, ...]] = ("moderate",)

    def __post_init__(self) -> None:
        check_int("tasks", self.tasks, 1, MAX_TASKS)
        check_int("selection_rollouts", self.selection_rollouts, 1, MAX_ROLLOUTS)
        check_int("eval_rollouts", self.eval_rollouts, 1, MAX_ROLLOUTS)
        check_int("candidates", self.candidates, 1, MAX_CANDIDATES)
        check_int("episodes_recorded", self.episodes_recorded, 0)
        check_int("seed", self.seed, 0)
        if self.world_model not in WORLD_MODELS:
            raise ConfigError(f"unknown world model {self.world_model!r}; choose one of: {', '.join(WORLD_MODELS)}")
        for name in self.noise_fields:
            if not isinstance(getattr(self, name), NoiseConfig):
                raise ConfigError(f"{name} must be a noise regime with p_slip and start_radius")
        if not isinstance(self.sweep_p_slips, tuple) or not self.sweep_p_slips:
            raise ConfigError("sweep_p_slips must be a non-empty list of probabilities")
        for p in self.sweep_p_slips:
            NoiseConfig(p, self.sweep_start_radius)  # validates the probability and the radius
            if abs(p * 100 - round(p * 100)) > 1e-9:
                raise ConfigError(f"sweep_p_slips must be whole percentages (0.05, 0.1, ...), got {p}")
        if len({round(p * 100) for p in self.sweep_p_slips}) != len(self.sweep_p_slips):
            raise ConfigError(f"sweep_p_slips must be distinct, got {list(self.sweep_p_slips)}")
        if self.world_model == "grid" and any(nz.needs_physics for nz in self.regimes().values()):
            raise ConfigError("the grid world model has no physics to push or to vary; use mujoco for these regimes")
        self.agent_config()  # validates K, N, delta
        self.task_config().check_fits(self.arena_config())

    @classmethod
    def quick(cls, **overrides):
        """A small budget for smoke tests (well under a minute)."""
        base = dict(tasks=16, selection_rollouts=40, eval_rollouts=40, episodes_recorded=1)
        base.update(overrides)
        return cls(**base)

    def arena_config(self) -> ArenaConfig:
        """The arena."""
        return ArenaConfig(grid_size=self.grid_size)

    def task_config(self) -> TaskConfig:
        """How tasks are sampled."""
        return TaskConfig(n_objects=self.n_objects)

    def agent_config(self) -> AgentConfig:
        """CRUX's budget."""
        return AgentConfig(
            max_candidates=self.candidates, rollouts=self.selection_rollouts, delta=self.delta, scoring=self.scoring
        )

    def sweep(self) -> dict[str, NoiseConfig]:
        """The sweep's regimes by name, ``sweep_<p>``."""
        return {f"sweep_{p:.2f}": NoiseConfig(p, self.sweep_start_radius) for p in self.sweep_p_slips}

    def regimes(self) -> dict[str, NoiseConfig]:
        """Every regime by name."""
        raise NotImplementedError

    def run_config(self, noise: NoiseConfig) -> RunConfig:
        """The episode configuration of this run under ``noise``."""
        return RunConfig(arena=self.arena_config(), task=self.task_config(), noise=noise, agent=self.agent_config())

    def to_json(self) -> dict:
        """All parameters as plain data."""
        d = asdict(self)
        for name in self.noise_fields:
            d[name] = getattr(self, name).to_json()
        d["sweep_p_slips"] = list(self.sweep_p_slips)
        return d

    def fingerprint(self) -> str:
        """A hash of the parameters; a resumed run must match it."""
        blob = json.dumps(self.to_json(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass(frozen=True)
class ReproduceConfig(StudyConfig):
    """Everything a reproduction run depends on: the paper's protocol (:class:`StudyConfig`), and

    Attributes:
        more: The "more noise" regime of Table 1.
        closed_loop_extension: Also score the baseline's plan executed closed loop
            (re-planned from the physical cell before every action) on the same fresh draws, and
            the optimal policy for the true task in the abstract model (M*_plan, its move table).
    """

    more: NoiseConfig = field(default_factory=lambda: noise_preset("more"))
    closed_loop_extension: bool = True

    noise_fields: ClassVar[tuple[str, ...]] = ("moderate", "more")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.closed_loop_extension, bool):
            raise ConfigError(f"closed_loop_extension must be true or false, got {self.closed_loop_extension!r}")

    def regimes(self) -> dict[str, NoiseConfig]:
        """Every regime by name: Table 1's two, then the sweep points ``sweep_<p>``."""
        return {"moderate": self.moderate, "more": self.more, **self.sweep()}


@dataclass(frozen=True)
class RegimeOutcome:
    """One task under one regime.

    Attributes:
        baseline_clean: The baseline's plan succeeded in the clean live simulation.
        crux_clean: CRUX's choice under this regime succeeded in the clean live simulation.
        chosen: The candidate CRUX chose.
        chosen_origin: How that candidate was generated.
        selection_successes: Each candidate's successes in CRUX's N selection rollouts.
        fresh_successes: Each candidate's successes in M fresh evaluation rollouts.
        closed_loop_successes: The baseline's plan executed closed loop, on the fresh draws (or None).
        v_star: V*, the optimal value for the true task within the horizon in the abstract model of the regime
            (exact, unrounded), or None where the regime pushes the agent or varies its dynamics.
        optimal_successes: The optimal policy (its move table) in MuJoCo, on the fresh draws (or None: no
            extension, or no V*).
    """

    baseline_clean: bool
    crux_clean: bool
    chosen: int
    chosen_origin: str
    selection_successes: tuple[int, ...]
    fresh_successes: tuple[int, ...]
    closed_loop_successes: int | None
    v_star: float | None = None
    optimal_successes: int | None = None

    def to_json(self) -> dict:
        """Plain data, in the order ``tasks.jsonl`` holds it."""
        return {
            "v_star": self.v_star,
            "optimal_successes": self.optimal_successes,
            "closed_loop_successes": self.closed_loop_successes,
            "baseline_clean": self.baseline_clean,
            "crux_clean": self.crux_clean,
            "chosen": self.chosen,
            "chosen_origin": self.chosen_origin,
            "selection_successes": list(self.selection_successes),
            "fresh_successes": list(self.fresh_successes),
        }

    @classmethod
    def from_json(cls, data: dict) -> RegimeOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(
            baseline_clean=bool(data["baseline_clean"]),
            crux_clean=bool(data["crux_clean"]),
            chosen=int(data["chosen"]),
            chosen_origin=data["chosen_origin"],
            selection_successes=tuple(data["selection_successes"]),
            fresh_successes=tuple(data["fresh_successes"]),
            closed_loop_successes=data.get("closed_loop_successes"),
            v_star=data.get("v_star"),
            optimal_successes=data.get("optimal_successes"),
        )


@dataclass(frozen=True)
class TaskOutcome:
    """One task under every regime: a line of ``tasks.jsonl``."""

    task: int
    instruction: str
    true_goal: tuple[str, ...]
    n_candidates: int
    regimes: dict[str, RegimeOutcome]

    def to_json(self) -> dict:
        """Plain data, in the order ``tasks.jsonl`` holds it."""
        return {
            "task": self.task,
            "instruction": self.instruction,
            "true_goal": list(self.true_goal),
            "n_candidates": self.n_candidates,
            "regimes": {name: r.to_json() for name, r in self.regimes.items()},
        }

    @classmethod
    def from_json(cls, data: dict) -> TaskOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(
            int(data["task"]),
            data["instruction"],
            tuple(data["true_goal"]),
            int(data["n_candidates"]),
            {name: RegimeOutcome.from_json(r) for name, r in data["regimes"].items()},
        )


def task_setting(
    cfg: StudyConfig, index: int
) -> tuple[ArenaConfig, TaskConfig, AgentConfig, int, np.random.SeedSequence]:
    """What task ``index`` of a study runs in: the arena, the task sampling, CRUX's budget, the horizon, and the
    root of the task's streams (child ``index`` of the run's root seed, so a task is the same whatever else runs)."""
    arena, task_cfg = cfg.arena_config(), cfg.task_config()
    return arena, task_cfg, cfg.agent_config(), task_cfg.horizon(arena), child(root(cfg.seed), index)


def tables_in_mujoco(
    world_model: WorldModel,
    physics: Physics,
    base_state: np.ndarray,
    truth: TaskAutomaton,
    tables: dict[str, tuple[MoveTable, NoiseConfig]],
    draws: NoiseBatch,
    horizon: int,
) -> tuple[dict[str, np.ndarray], int]:
    """Each regime's move table (the optimal policy of its slip and start noise) rolled out under that regime on
    ``draws``, judged by ``truth``: per regime name, the verdict of every draw, and the physics steps simulated.

    Regimes whose tables are equal share one request (the optimal table depends on the slip probability, not on
    the start distribution, which weighs only V*), so the engine shares their physics while it agrees.
    """
    groups: dict[bytes, list[str]] = {}
    for name, (table, _) in tables.items():
        groups.setdefault(table.moves.tobytes(), []).append(name)
    out, steps = {}, 0
    for names in groups.values():
        table, regimes = tables[names[0]][0], tuple(tables[n][1] for n in names)
        run = world_model.evaluate(RolloutRequest(physics, base_state, (table,), (truth,), regimes, draws, horizon))
        out.update({n: run.success[0, 0, i] for i, n in enumerate(names)})
        steps += run.steps
    return out, steps


def run_task(
    cfg: ReproduceConfig, index: int, world_model: WorldModel
) -> tuple[TaskOutcome, list[tuple[str, EpisodeResult]], int]:
    """Run task ``index`` under every regime.

    Returns:
        Its outcome; its episodes by regime name (per recorded regime and agent, executed
        under the regime's noise) when ``index < cfg.episodes_recorded``, else none, their
        decisions the ones made here and their rollout paths those the engine ran; and the
        physics steps and the rollouts simulated.
    """
    arena, task_cfg, agent_cfg, horizon, streams = task_setting(cfg, index)
    task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    base_state = physics.get_state()
    baseline = decide_baseline(task, horizon)
    truth = true_automaton(task)
    scores = crux_candidates(task, agent_cfg, generator(streams, STREAM_CANDIDATES), horizon)
    if scores[0].plan != baseline.chosen.plan:
        raise AssertionError("the base candidate must be the baseline's plan")
    named = cfg.regimes()
    noises = tuple(named.values())
    recorded = index < cfg.episodes_recorded
    selection = draw_noise_batch(child(streams, STREAM_SELECTION), cfg.selection_rollouts, horizon)
    fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), cfg.eval_rollouts, horizon)
    # All regimes at once: the engine simulates a draw's regimes together while their physics agrees.
    chosen_on = world_model.evaluate(
        crux_request(physics, scores, False, noises, selection, horizon, ROLLOUT_SAMPLE * recorded)
    )
    fresh_run = world_model.evaluate(crux_request(physics, scores, False, noises, fresh, horizon))
    scored, closed, steps = fresh_run.successes(), None, chosen_on.steps + fresh_run.steps
    if cfg.closed_loop_extension:
        closed_run = world_model.evaluate(crux_request(physics, scores[:1], True, noises, fresh, horizon))
        closed, steps = closed_run.successes(), steps + closed_run.steps
    optimal = {name: decide_optimal(task, nz, horizon).chosen for name, nz in named.items() if not nz.needs_physics}
    optimal_ok: dict[str, int] = {}
    if cfg.closed_loop_extension:
        tables = {name: (chosen.table, named[name]) for name, chosen in optimal.items()}
        verdicts, ran = tables_in_mujoco(world_model, physics, base_state, truth, tables, fresh, horizon)
        optimal_ok, steps = {name: int(v.sum()) for name, v in verdicts.items()}, steps + ran
    clean_cfg = cfg.run_config(NoiseConfig())
    clean: dict[tuple[int, ...], bool] = {}

    def executed(chosen: CandidateScore, run_cfg: RunConfig):
        physics.set_state(base_state)
        return execute(physics, run_cfg, chosen, generator(streams, STREAM_EXECUTION))

    def clean_success(chosen: CandidateScore) -> bool:
        if chosen.plan.actions not in clean:
            clean[chosen.plan.actions] = executed(chosen, clean_cfg).success
        return clean[chosen.plan.actions]

    regimes, episodes = {}, []
    for i, (name, noise) in enumerate(named.items()):
        crux = crux_decision(scores, chosen_on, i, agent_cfg, (truth,))
        regimes[name] = RegimeOutcome(
            baseline_clean=clean_success(baseline.chosen),
            crux_clean=clean_success(crux.chosen),
            chosen=crux.chosen_index,
            chosen_origin=crux.chosen.candidate.origin,
            selection_successes=tuple(s.successes[0] for s in crux.scores),
            fresh_successes=tuple(int(v) for v in scored[:, 0, i]),
            closed_loop_successes=None if closed is None else int(closed[0, 0, i]),
            v_star=optimal[name].value if name in optimal else None,
            optimal_successes=optimal_ok.get(name),
        )
        if recorded and name in RECORDED_REGIMES:
            run_cfg = cfg.run_config(noise)
            for decision in (baseline, crux):
                execution = executed(decision.chosen, run_cfg)
                episode = EpisodeResult(
                    cfg.seed, run_cfg, world_model.name, task, decision, execution, task_index=index
                )
                episodes.append((name, episode))
    physics.set_state(base_state)
    rollouts = len(noises) * (len(scores) * (selection.size + fresh.size) + (fresh.size if closed is not None else 0))
    rollouts += len(optimal_ok) * fresh.size
    outcome = TaskOutcome(index, task.instruction, visit_order(task.true_goal), len(scores), regimes)
    return TaskRun(outcome, episodes, steps, rollouts)

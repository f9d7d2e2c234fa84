"""One episode end to end: sample a task, decide, execute the choice in the live MuJoCo simulation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..config import EPISODE_AGENTS, RunConfig
from ..errors import ConfigError
from ..language.interpret import parse_instruction
from ..language.reading import read_instruction
from ..language.tasks import Task, pinned, sample_task
from ..logic.formulas import Formula, describe
from ..rollouts.reference import simulate
from ..rollouts.request import RolloutRequest, WorldModel
from ..world.grid import Action, Cell, cells_of, index_cell
from ..world.noise import draw_noise, draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import STREAM_CANDIDATES, STREAM_EXECUTION, STREAM_SELECTION, STREAM_TASK, child, generator, root
from .decision import CandidateScore, Decision, decide_baseline, decide_crux, decide_optimal, true_automaton


@dataclass(frozen=True)
class Execution:
    """What happened when a policy ran in the live simulation.

    Attributes:
        targets: Cell targets, shape (L + 1, 2) as (row, col): the (perturbed) start, then one per action.
        positions: Agent (x, y) at the start and after every physics step.
        success: Whether the trace satisfied the true task phi*.
        settle_error_m: Largest distance from the target at the end of any action.
        commanded: The move commanded before each action.
        executed: The move executed; it differs from the commanded one where the action slipped.
        cells: The cells the agent occupied, each change once, as (row, col), the start first.
    """

    targets: np.ndarray
    positions: np.ndarray
    success: bool
    settle_error_m: float
    commanded: np.ndarray
    executed: np.ndarray
    cells: tuple[Cell, ...]

    @property
    def slips(self) -> tuple[int, ...]:
        """The actions (from 0) that slipped."""
        return tuple(int(t) for t in np.flatnonzero(self.commanded != self.executed))


@dataclass(frozen=True)
class GoalSource:
    """Where an episode's true goal came from: ``sampled`` (the task's own), ``given`` (``--goal``), or
    ``reading`` (the instruction's heaviest reading, with its weight: not certain below 1)."""

    kind: str
    weight: float | None = None

    def to_json(self) -> dict:
        """Plain data."""
        return {"kind": self.kind, "weight": self.weight}


@dataclass(frozen=True)
class EpisodeResult:
    """An episode's inputs, decision and outcome.

    Attributes:
        seed: The root seed.
        config: The run configuration.
        world_model: Where the decision's rollouts ran.
        task: The task.
        decision: The agent's decision.
        execution: What happened in the live simulation.
        task_index: For task i of an experiment, i: its streams are child i of the root seed's.
        goal_source: Where the true goal came from.
    """

    seed: int
    config: RunConfig
    world_model: str
    task: Task
    decision: Decision
    execution: Execution
    task_index: int | None = None
    goal_source: GoalSource = GoalSource("sampled")

    @property
    def title(self) -> str:
        """``crux seed 7``, or ``crux seed 0 task 3`` for a task of an experiment."""
        return f"{self.decision.agent} seed {self.seed}" + (
            "" if self.task_index is None else f" task {self.task_index}"
        )

    def summary(self) -> dict:
        """The episode as plain JSON-ready data (the keys ``crux-mj episode --json`` prints)."""
        d, ex, names = self.decision, self.execution, [a.name for a in Action]
        return {
            "seed": self.seed,
            "task_index": self.task_index,
            "agent": d.agent,
            "world_model": self.world_model,
            "instruction": self.task.instruction,
            "true_goal": str(self.task.true_goal),
            "true_goal_source": self.goal_source.to_json(),
            "objects": {label: list(cell) for label, cell in self.task.objects},
            "start": list(self.task.start),
            "noise": self.config.noise.to_json(),
            "horizon": self.config.task.horizon(self.config.arena),
            "closed_loop": self.config.agent.closed_loop or d.chosen.table is not None,
            "decompose": self.config.agent.decompose,
            "search": self.config.agent.search,
            "scoring": d.scoring,
            "readings": [{"formula": str(r.goal), "weight": r.weight} for r in d.readings],
            "candidates": [
                {
                    "goal": describe(s.candidate.goal),
                    "formula": str(s.candidate.goal),
                    "origin": s.candidate.origin,
                    "plan_length": s.plan.length,
                    "score": s.estimate,
                    "rollouts": s.rollouts,
                    "abstract_value": s.value,
                    "meets_a_scored_task_without_noise": ok,
                }
                for s, ok in zip(d.scores, d.noise_free or [None] * len(d.scores))
            ],
            "chosen": d.chosen_index,
            "chosen_goal": str(d.chosen.candidate.goal),
            "hoeffding_gap": d.hoeffding_gap,
            "delta": d.delta,
            "executed_start": [int(v) for v in ex.targets[0]],
            "executed_actions": len(ex.targets) - 1,
            "commanded": [names[a] for a in ex.commanded],
            "executed": [names[a] for a in ex.executed],
            "slips": list(ex.slips),
            "cell_path": [list(c) for c in ex.cells],
            "settle_error_m": ex.settle_error_m,
            "success": ex.success,
        }


def decide(
    agent: str,
    physics: Physics,
    cfg: RunConfig,
    world_model: WorldModel,
    streams: np.random.SeedSequence,
    keep_paths: int = 0,
) -> Decision:
    """Run one agent's decision on the live simulation (``keep_paths``: see :func:`~crux_mj.agents.decision.decide_crux`).

    Raises:
        ConfigError: If the agent name is unknown, or ``optimal`` is asked for under a regime the abstract model
            does not know.
    """
    horizon = cfg.task.horizon(cfg.arena)
    if agent == "baseline":
        return decide_baseline(physics.task, horizon)
    if agent == "optimal":
        return decide_optimal(physics.task, cfg.noise, horizon)
    if agent == "crux":
        rollouts = draw_noise_batch(child(streams, STREAM_SELECTION), cfg.agent.rollouts, horizon)
        return decide_crux(
            physics,
            world_model,
            cfg.noise,
            cfg.agent,
            generator(streams, STREAM_CANDIDATES),
            rollouts,
            horizon,
            keep_paths,
        )
    raise ConfigError(f"unknown agent {agent!r}; choose one of: {', '.join(EPISODE_AGENTS)}")


def execute(physics: Physics, cfg: RunConfig, chosen: CandidateScore, rng: np.random.Generator) -> Execution:
    """Execute a candidate in the live simulation under one draw of the episode's noise.

    The plan runs open loop, as in the paper, unless ``cfg.agent.closed_loop`` is set; a candidate with a move
    table (the optimal policy) runs by its table.
    """
    horizon = cfg.task.horizon(cfg.arena)
    request = RolloutRequest(
        physics,
        physics.get_state(),
        (chosen.policy(cfg.agent.closed_loop),),
        (true_automaton(physics.task),),
        (cfg.noise,),
        draw_noise(rng, horizon),
        horizon,
    )
    trajectory = simulate(request, 0, 0, 0, physics.data)
    targets = np.array([index_cell(c, cfg.arena.grid_size) for c in trajectory.targets], dtype=np.int64)
    steps = cfg.arena.steps_per_action
    ends = trajectory.positions[steps::steps]
    settle = (
        float(np.max(np.linalg.norm(ends - physics.centres_xy[trajectory.targets[1:]], axis=1))) if len(ends) else 0.0
    )
    path = cells_of(trajectory.positions, cfg.arena.grid_size, cfg.arena.cell_size_m).tolist()
    cells = tuple(index_cell(c, cfg.arena.grid_size) for i, c in enumerate(path) if i == 0 or c != path[i - 1])
    return Execution(
        targets,
        trajectory.positions,
        bool(trajectory.accepted[0]),
        settle,
        trajectory.commanded,
        trajectory.executed,
        cells,
    )


def with_instruction(task: Task, instruction: str, goal: Formula | None = None) -> tuple[Task, GoalSource]:
    """The task with a user's instruction, and where its true goal came from: ``goal`` if given, or else the
    instruction's heaviest reading (which is only as certain as its weight).

    Raises:
        InstructionError: If the instruction cannot be read, or names an object not in the arena.
    """
    source = GoalSource("given")
    if goal is None:
        heaviest = read_instruction(instruction, task.labels)[0]
        goal, source = heaviest.goal, GoalSource("reading", heaviest.weight)
    parse_instruction(instruction, task.labels)  # the baseline must be able to read it too
    return replace(task, instruction=instruction, true_goal=goal), source


def run_episode(
    cfg: RunConfig,
    agent: str,
    seed: int,
    world_model: WorldModel,
    instruction: str | None = None,
    keep_paths: int = 0,
    streams: np.random.SeedSequence | None = None,
    goal: Formula | None = None,
    objects: Sequence[tuple[str, Cell]] | None = None,
    start: Cell | None = None,
) -> EpisodeResult:
    """Sample the task for ``seed``, let ``agent`` decide, and execute its choice in MuJoCo.

    Args:
        cfg: The run configuration.
        agent: ``baseline``, ``crux`` or ``optimal``.
        seed: Fixes the task, the candidates and all noise.
        world_model: Where CRUX's counterfactual rollouts run.
        instruction: Replaces the sampled instruction (and so the true goal) when given.
        goal: The true goal for ``instruction``; its heaviest reading when omitted.
        keep_paths: Keep the physics paths of this many rollouts per candidate, for a recording.
        streams: The root of the episode's streams; ``root(seed)`` unless given (task i of
            an experiment has its own).
        objects: Pin the objects at these cells instead of the sampled ones.
        start: Pin the nominal start.
    """
    streams = root(seed) if streams is None else streams
    task = pinned(sample_task(cfg.arena, cfg.task, generator(streams, STREAM_TASK)), objects, start)
    source = GoalSource("sampled")
    if instruction is not None:
        task, source = with_instruction(task, instruction, goal)
    physics = Physics(cfg.arena, task)
    decision = decide(agent, physics, cfg, world_model, streams, keep_paths)
    execution = execute(physics, cfg, decision.chosen, generator(streams, STREAM_EXECUTION))
    return EpisodeResult(seed, cfg, world_model.name, task, decision, execution, goal_source=source)

"""``crux-mj diagnose``: where agents fail, module by module (the paper's Section 2.2 and Theorems 1 and 2).

Each task is the speaker model's (:func:`~crux_mj.language.tasks.sample_spoken_task`: the
paper's layout, an intent and its phrasing, the ambiguity benchmark's tasks for the same
seed). Per regime (moderate, more and the sweep points), on the same task and the same
MuJoCo draws (common random numbers):

* **hybrid agents**: for each agent family (:func:`families`) all sixteen A^S, each
  module's error events decided exactly (:mod:`crux_mj.modules.events`), its exact success
  on the true model and its successes on M MuJoCo draws, every failure labelled
  (:mod:`crux_mj.study.failures`);
* **the world model from data**: a log D of MuJoCo transitions of the task under the regime
  (:func:`~crux_mj.modules.world_log.collect_log`), and for each |D| the estimates, E_world
  and the success of the agent that is ideal but for its learned world model;
* **Theorem 2** (:mod:`crux_mj.study.diagnose_tree`): tree tasks of L = 2 .. 8 leaves, their
  decomposition mislabelled at rates ε̄.

Each task's line of ``tasks.jsonl`` holds the raw counts and exact values; the report
(:mod:`crux_mj.study.diagnose_report`) is a pure function of them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..config import WORLD_MODELS, ArenaConfig, NoiseConfig, TaskConfig, check_int, noise_preset
from ..errors import ConfigError
from ..language.tasks import sample_spoken_task
from ..modules import (
    IDEAL,
    Agent,
    AssumedWorld,
    BaselineParse,
    BfsOpenLoop,
    ClosedLoopPlanner,
    HeaviestReading,
    LearnedWorld,
    NoiseFreeWorld,
    PlanOrder,
    SearchedOpenLoop,
    Situation,
    collect_log,
    error_events,
    subset_name,
    subsets,
    visit_sequences,
    yardsticks,
)
from ..modules.world import Fit
from ..rollouts.abstract_model import AbstractModel, exact_success
from ..rollouts.engine import GridWorldModel
from ..rollouts.request import OpenLoop, Policy, RolloutRequest, WorldModel
from ..world.grid import cells_of
from ..world.noise import NoiseBatch, draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import STREAM_EVALUATION, STREAM_TASK, child, generator, root
from .diagnose_tree import STREAM_TREE, run_trees
from .failures import LABELS, PHYSICS, Traces, final_states, label_failures
from .protocol import MAX_TASKS, TaskRun

#: The log D of each regime: child (STREAM_LOG, regime index) of the task's streams.
STREAM_LOG = 6
#: The agent families, each the non-ideal parts of an agent (:func:`families`).
FAMILIES = ("open", "closed", "searched")


@dataclass(frozen=True)
class DiagnoseConfig:
    """The diagnosis's parameters.

    Attributes:
        tasks: Tasks of the speaker model (and of Theorem 2's trees: the same index seeds both).
        eval_rollouts: M, MuJoCo draws per task and regime that every agent runs on.
        seed: The root seed.
        n_objects: Objects per task.
        grid_size: Cells per side.
        moderate: Table 1's moderate regime.
        more: Table 1's "more noise" regime.
        sweep_start_radius: The sweep points' start radius.
        sweep_p_slips: The sweep points' p_slip values (whole percentages).
        world_model: Where the episodes run (``mujoco``).
        tolerance: τ, the tolerance on values of the error events.
        family_transitions: |D| of the ``closed`` family's learned world model.
        largest_log: The largest |D| of the world-model curve; the curve is 0 and the powers of ten up to it.
        log_episode_actions: Actions of each exploration episode of the log (one start observed per episode).
        assume_p_slip: The stated prior's p_slip (the ``searched`` family's world model, and |D| = 0).
        assume_start_radius: The stated prior's start radius.
        search_width: The ``searched`` family's beam width.
        tree: Theorem 2's regime.
        tree_max_leaves: Theorem 2's largest L (from 2).
        tree_rates: Theorem 2's mislabelling rates ε̄.
        tree_repeats: Tree tasks per L and task index.
        tree_draws: MuJoCo draws per tree task.
    """

    tasks: int = 80
    eval_rollouts: int = 200
    seed: int = 0
    n_objects: int = 3
    grid_size: int = 6
    moderate: NoiseConfig = field(default_factory=lambda: noise_preset("moderate"))
    more: NoiseConfig = field(default_factory=lambda: noise_preset("more"))
    sweep_start_radius: int = 2
    sweep_p_slips: tuple[float, ...] = (0.1, 0.4)
    world_model: str = "mujoco"
    tolerance: float = 0.01
    family_transitions: int = 100
    largest_log: int = 10000
    log_episode_actions: int = 10
    assume_p_slip: float = 0.05
    assume_start_radius: int = 1
    search_width: int = 16
    tree: NoiseConfig = field(default_factory=lambda: noise_preset("moderate"))
    tree_max_leaves: int = 8
    tree_rates: tuple[float, ...] = (0.05, 0.15)
    tree_repeats: int = 3
    tree_draws: int = 100

    noise_fields: ClassVar[tuple[str, ...]] = ("moderate", "more", "tree")

    def __post_init__(self) -> None:
        check_int("tasks", self.tasks, 1, MAX_TASKS)
        check_int("eval_rollouts", self.eval_rollouts, 1)
        check_int("seed", self.seed, 0)
        check_int("family_transitions", self.family_transitions, 0, self.largest_log)
        check_int("largest_log", self.largest_log, 0)
        check_int("log_episode_actions", self.log_episode_actions, 1)
        check_int("search_width", self.search_width, 1)
        check_int("tree_max_leaves", self.tree_max_leaves, 2, 16)
        check_int("tree_repeats", self.tree_repeats, 1)
        check_int("tree_draws", self.tree_draws, 1)
        if self.world_model not in WORLD_MODELS:
            raise ConfigError(f"unknown world model {self.world_model!r}; choose one of: {', '.join(WORLD_MODELS)}")
        for name in self.noise_fields:
            noise = getattr(self, name)
            if not isinstance(noise, NoiseConfig):
                raise ConfigError(f"{name} must be a noise regime with p_slip and start_radius")
            if noise.needs_physics:
                raise ConfigError(
                    f"{name}: the diagnosis's exact values know slip and start noise only, not pushes or spreads"
                )
        if not (0.0 < self.tolerance < 1.0):
            raise ConfigError(f"tolerance must lie strictly between 0 and 1, got {self.tolerance!r}")
        AssumedWorld(self.assume_p_slip, self.assume_start_radius)  # the prior's checks
        if not isinstance(self.sweep_p_slips, tuple):
            raise ConfigError("sweep_p_slips must be a list of probabilities")
        for p in self.sweep_p_slips:
            NoiseConfig(p, self.sweep_start_radius)
            if abs(p * 100 - round(p * 100)) > 1e-9:
                raise ConfigError(f"sweep_p_slips must be whole percentages (0.05, 0.1, ...), got {p}")
        if len({round(p * 100) for p in self.sweep_p_slips}) != len(self.sweep_p_slips):
            raise ConfigError(f"sweep_p_slips must be distinct, got {list(self.sweep_p_slips)}")
        if not isinstance(self.tree_rates, tuple) or not self.tree_rates:
            raise ConfigError("tree_rates must be a non-empty list of probabilities")
        if any(not (0.0 < r <= 1.0) for r in self.tree_rates):
            raise ConfigError(f"tree_rates must lie in (0, 1], got {list(self.tree_rates)}")
        self.task_config().check_fits(self.arena_config())
        TaskConfig(n_objects=self.tree_max_leaves).check_fits(self.arena_config())
        if self.n_objects < 3:
            raise ConfigError(f"the speaker's intents need three objects, got {self.n_objects}")

    @classmethod
    def quick(cls, **overrides) -> DiagnoseConfig:
        """A small budget for smoke tests (well under a minute once the kernels are compiled)."""
        base = {
            "tasks": 3,
            "eval_rollouts": 40,
            "sweep_p_slips": (0.1,),
            "largest_log": 1000,
            "tree_max_leaves": 4,
            "tree_repeats": 2,
            "tree_draws": 20,
        }
        return cls(**{**base, **overrides})

    def arena_config(self) -> ArenaConfig:
        """The arena."""
        return ArenaConfig(grid_size=self.grid_size)

    def task_config(self) -> TaskConfig:
        """How tasks are sampled."""
        return TaskConfig(n_objects=self.n_objects)

    def regimes(self) -> dict[str, NoiseConfig]:
        """The regimes by name: moderate, more, then the sweep points ``sweep_<p>``."""
        sweep = {f"sweep_{p:.2f}": NoiseConfig(p, self.sweep_start_radius) for p in self.sweep_p_slips}
        return {"moderate": self.moderate, "more": self.more, **sweep}

    def log_sizes(self) -> tuple[int, ...]:
        """The world-model curve's |D|: 0 (the prior), then 10, 100, ... up to ``largest_log``, and it."""
        sizes, n = [0], 10
        while n < self.largest_log:
            sizes.append(n)
            n *= 10
        if self.largest_log > 0:
            sizes.append(self.largest_log)
        return tuple(sizes)

    def prior(self) -> AssumedWorld:
        """The stated prior world model."""
        return AssumedWorld(self.assume_p_slip, self.assume_start_radius)

    def to_json(self) -> dict:
        """All parameters as plain data."""
        d = asdict(self)
        for name in self.noise_fields:
            d[name] = getattr(self, name).to_json()
        d["sweep_p_slips"], d["tree_rates"] = list(self.sweep_p_slips), list(self.tree_rates)
        return d

    def fingerprint(self) -> str:
        """A hash of the parameters; a resumed run must match it."""
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:16]


def families(cfg: DiagnoseConfig) -> dict[str, Agent]:
    """The agent families: each is the agent A^∅, whose hybrids the diagnosis runs.

    * ``open``: the paper's baseline: the first-mention parse, its BFS plan's order, a
      noise-free world (what BFS assumes), the BFS plan open loop;
    * ``closed``: the reader's heaviest reading, its BFS plan's order, a world learned from
      |D| = ``family_transitions`` MuJoCo transitions, the automaton closed loop;
    * ``searched``: the heaviest reading, its BFS plan's order, the stated prior, the best
      open-loop plan a beam search finds in it.
    """
    prior = cfg.prior()
    return {
        "open": Agent(BaselineParse(), PlanOrder(), NoiseFreeWorld(), BfsOpenLoop()),
        "closed": Agent(
            HeaviestReading(), PlanOrder(), LearnedWorld(cfg.family_transitions, prior), ClosedLoopPlanner()
        ),
        "searched": Agent(HeaviestReading(), PlanOrder(), prior, SearchedOpenLoop(cfg.search_width)),
    }


def curve_agent(cfg: DiagnoseConfig, transitions: int) -> Agent:
    """The world-model curve's agent: ideal but for its world model, learned from ``transitions`` (the prior at 0)."""
    return Agent(IDEAL.goal, IDEAL.sub, LearnedWorld(transitions, cfg.prior()), IDEAL.plan)


@dataclass(frozen=True)
class DiagnoseOutcome:
    """One task: its line of ``tasks.jsonl`` (plain data; see :func:`run_diagnose_task` for the keys)."""

    task: int
    data: dict

    def to_json(self) -> dict:
        """Plain data."""
        return {"task": self.task, **self.data}

    @classmethod
    def from_json(cls, d: dict) -> DiagnoseOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(int(d["task"]), {k: v for k, v in d.items() if k != "task"})


def run_diagnose_task(cfg: DiagnoseConfig, index: int, world_model: WorldModel) -> TaskRun:
    """Task ``index``: every regime's hybrids, logs and curve, then its tree tasks (module docstring).

    The line holds ``instruction``, ``true_goal``, ``intent``, ``draws`` and per regime:
    ``yardsticks`` (V*(φ*), ψ*, V*(ψ*)); ``policies`` (each distinct policy's kind, exact success,
    MuJoCo successes, grid disagreements and failure labels); ``agents`` (per family and subset
    the policy's index, the four events and the values behind them); ``curve`` (per |D| the
    estimates, the events and the policy's index); and ``trees`` (Theorem 2).
    """
    arena, task_cfg = cfg.arena_config(), cfg.task_config()
    horizon = task_cfg.horizon(arena)
    streams = child(root(cfg.seed), index)
    task, intent = sample_spoken_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    draws = draw_noise_batch(child(streams, STREAM_EVALUATION), cfg.eval_rollouts, horizon)
    grid = GridWorldModel(nthread=1)
    named = families(cfg)
    regimes, steps, rollouts = {}, 0, 0
    for r, (name, noise) in enumerate(cfg.regimes().items()):
        log = collect_log(
            physics, world_model, noise, child(streams, STREAM_LOG, r), cfg.largest_log, cfg.log_episode_actions
        )
        rollouts += log.episodes
        situation = Situation(task, horizon, AbstractModel.of(arena.grid_size, task.start, noise), log)
        record, s, n = _regime(cfg, situation, physics, noise, draws, named, world_model, grid)
        regimes[name] = record
        steps, rollouts = steps + s, rollouts + n
    trees, s, n = run_trees(cfg, streams, world_model)
    data = {
        "instruction": task.instruction,
        "true_goal": str(task.true_goal),
        "intent": intent.kind,
        "draws": cfg.eval_rollouts,
        "regimes": regimes,
        "trees": trees,
    }
    grid.close()
    return TaskRun(DiagnoseOutcome(index, data), [], steps + s, rollouts + n)


def _regime(cfg, situation, physics, noise, draws, named, world_model, grid) -> tuple[dict, int, int]:
    """One regime of a task: every agent, its events, and the MuJoCo episodes of every distinct policy."""
    y = yardsticks(situation)
    policies: list[Policy] = []
    first_subgoals: list = []
    keys: dict = {}

    def index_of(pipeline) -> int:
        key = _policy_key(pipeline.policy)
        if key not in keys:
            keys[key] = len(policies)
            policies.append(pipeline.policy)
            first_subgoals.append(pipeline.subgoals)
        return keys[key]

    agents: dict[str, dict] = {}
    for family, agent in named.items():
        agents[family] = {}
        for s in subsets():
            pipeline = agent.hybrid(s).act(situation)
            events = error_events(pipeline, situation, cfg.tolerance)
            i = index_of(pipeline)
            agents[family][subset_name(s)] = _agent_row(i, pipeline, events)
    curve = {}
    for size in cfg.log_sizes():
        agent = curve_agent(cfg, size)
        pipeline = agent.act(situation)
        events = error_events(pipeline, situation, cfg.tolerance)
        fit: Fit = situation.memo(("fit", agent.world), lambda a=agent: a.world.fit(situation))
        curve[str(size)] = {**_agent_row(index_of(pipeline), pipeline, events), **_fit_row(fit)}
    mujoco_ok, grid_ok, grid_paths, steps = _episodes(physics, policies, situation, noise, draws, world_model, grid)
    truth = y.truth
    needed = [frozenset(psi.order) for psi in visit_sequences(situation.task.true_goal, situation)]
    clean = AbstractModel(situation.grid_size, situation.start_index, 0.0, 0)
    rows = []
    for k, policy in enumerate(policies):
        traces = _traces(policy, first_subgoals[k], situation, noise, draws, grid_paths[k], clean, truth)
        failed = ~mujoco_ok[k]
        explained = mujoco_ok[k] == grid_ok[k]
        labels = label_failures(traces, failed & explained, truth, needed, situation.task.objects, misread=False)
        counts = {label: int((labels == i).sum()) for i, label in enumerate(LABELS) if (labels == i).any()}
        if (failed & ~explained).any():
            counts[PHYSICS] = int((failed & ~explained).sum())
        rows.append(
            {
                "kind": type(policy).__name__,
                "exact": _r(exact_success(situation.truth, policy, truth, situation.horizon)),
                "successes": int(mujoco_ok[k].sum()),
                "grid_disagrees": int((~explained).sum()),
                "labels": counts,
            }
        )
    record = {
        "yardsticks": {
            "best_for_goal": _r(y.best_for_goal),
            "ideal_subgoals": y.ideal_subgoals.to_json(),
            "best_for_subgoals": _r(y.best_for_subgoals),
        },
        "policies": rows,
        "agents": agents,
        "curve": curve,
    }
    return record, steps, len(policies) * draws.size


def _agent_row(policy: int, pipeline, events) -> dict:
    """One agent on one regime: its policy, its stages and its events with the values behind them."""
    return {
        "policy": policy,
        "goal": str(pipeline.goal),
        "subgoals": pipeline.subgoals.describe(),
        "model": [_r(pipeline.model.p_slip), pipeline.model.start_radius],
        "events": [int(v) for v in events.flags],
        "world_parts": [int(events.world_for_goal), int(events.world_for_agent)],
        "sub_implies": bool(events.sub_implies),
        "values": {
            "sub": _r(events.sub_value),
            "world": _r(events.world_value),
            "world_choice": _r(events.world_choice),
            "predicted": _r(events.predicted),
            "realised": _r(events.realised),
            "plan_best": _r(events.plan_best),
            "success": _r(events.success),
        },
    }


def _fit_row(fit: Fit) -> dict:
    """A learned world model's estimates and their intervals."""
    return {
        "slips": fit.slip.slips,
        "trials": fit.slip.trials,
        "p_hat": None if fit.slip.p_hat is None else _r(fit.slip.p_hat),
        "p_ci95": [_r(v) for v in fit.slip.ci95],
        "starts": fit.radius.starts,
        "r_hat": fit.radius.r_hat,
        "r_ci95": list(fit.radius.ci95),
    }


def _policy_key(policy: Policy) -> tuple:
    """What makes two policies the same: their kind and tables (automata compared by their tables)."""
    if isinstance(policy, OpenLoop):
        return ("open", policy.actions)
    a = policy.automaton
    return (
        type(policy).__name__,
        a.initial,
        a.delta.tobytes(),
        a.accepting.tobytes(),
        np.asarray(policy.moves).tobytes(),
    )


def _episodes(physics, policies, situation, noise, draws: NoiseBatch, world_model, grid):
    """Every policy on every draw, in ``world_model`` (MuJoCo) and in the grid world model with every trace kept.

    Returns:
        MuJoCo's and the grid's verdicts for φ*, bool (policies, draws) each; the grid's cells
        per policy, int (draws, actions + 1), -1 after the policy ended; and the physics steps simulated.
    """
    k, d, h = len(policies), draws.size, situation.horizon
    truth = yardsticks(situation).truth
    mujoco_ok = np.zeros((k, d), dtype=bool)
    grid_ok = np.zeros((k, d), dtype=bool)
    cells = [None] * k
    steps = 0
    base = physics.get_state()
    for closed in (False, True):
        group = [i for i, p in enumerate(policies) if isinstance(p, OpenLoop) != closed]
        if not group:
            continue
        chosen = tuple(policies[i] for i in group)
        ask = RolloutRequest(physics, base, chosen, (truth,), (noise,), draws, h)
        run = world_model.evaluate(ask)
        mujoco_ok[group], steps = run.success[:, 0, 0], steps + run.steps
        kept = RolloutRequest(physics, base, chosen, (truth,), (noise,), draws, h, keep=d, early_stop=False)
        result = grid.evaluate(kept)
        grid_ok[group] = result.success[:, 0, 0]
        g, size = situation.grid_size, physics.arena.cell_size_m
        for j, i in enumerate(group):
            xy = result.paths[j, 0]  # (draws, samples, 2)
            valid = ~np.isnan(xy[..., 0])
            c = cells_of(np.nan_to_num(xy).reshape(-1, 2), g, size).reshape(valid.shape).astype(np.int64)
            cells[i] = np.where(valid, c, -1)
    return mujoco_ok, grid_ok, cells, steps


def _traces(policy, subgoals, situation, noise, draws: NoiseBatch, cells, clean, truth) -> Traces:
    """The failure labeller's view of one policy's episodes: cells, slips, whether it finished, its nominal run."""
    h = situation.horizon
    actions = (cells >= 0).sum(axis=1) - 1
    taken = np.arange(draws.horizon)[None, :] < actions[:, None]
    slipped = ((draws.slip_u < noise.p_slip) & taken).any(axis=1)
    if isinstance(policy, OpenLoop):  # cut by the horizon where its nominal run does not meet its own task
        complete = exact_success(clean, policy, subgoals.automaton(situation), h) > 0.5
        finished = np.full(len(cells), complete)
    else:
        finished = policy.automaton.accepting[final_states(policy.automaton, cells)]
    nominal = exact_success(clean, policy, truth, h) > 0.5
    return Traces(cells, slipped, finished, bool(nominal))


def _r(x: float) -> float:
    return round(float(x), 6)


def run_diagnose(cfg: DiagnoseConfig, out: Path, **options) -> dict:
    """Run (or continue) the diagnosis into ``out`` (options as :func:`~crux_mj.study.runner.run_study`)."""
    from .diagnose_report import write_diagnose_reports
    from .runner import Study, run_study

    study = Study("diagnose", cfg, run_diagnose_task, DiagnoseOutcome.from_json, write_diagnose_reports)
    return run_study(study, out, **options)


__all__ = [
    "FAMILIES",
    "STREAM_LOG",
    "STREAM_TREE",
    "DiagnoseConfig",
    "DiagnoseOutcome",
    "families",
    "run_diagnose",
    "run_diagnose_task",
]

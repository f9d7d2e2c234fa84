"""``crux-mj robustness``: candidates that buy robustness, closed-loop selection, adaptive budgets, and the ceiling.

On the reproduction's tasks and draws (same seed, same streams), per regime:

* ``baseline``: the paper's baseline, open loop;
* ``crux``: the paper's CRUX, K interpretations, N rollouts each, open loop;
* ``crux_decompose``: CRUX with the decompositions too (:mod:`crux_mj.logic.decompose`),
  N rollouts each;
* ``crux_decompose_adaptive``: the same candidates, rollouts by successive elimination at
  ``epsilon`` and ``delta`` (:mod:`crux_mj.agents.allocation`);
* ``crux_searched``: ``crux_decompose``'s candidates and the searched plans of the regime
  (:func:`~crux_mj.agents.decision.searched_candidates`: per meaning, the ``search_best`` plans
  of highest exact success in the abstract model, a beam of ``search_width``), N rollouts each;
* ``abstract_best``: among ``crux_searched``'s candidates (the same noise-free rule), the plan
  the abstract model ranks best, chosen without a rollout;
* ``baseline_closed``: the baseline's task closed loop, within the same horizon;
* ``baseline_closed_slack``: the same with ``slack`` times the base plan's length more actions;
* ``crux_closed`` / ``crux_closed_adaptive``: closed-loop CRUX (:mod:`crux_mj.agents.receding`)
  over the base meaning's tie-breaks and its optimal policy, ``closed_rollouts`` per candidate
  per decision, or successive elimination;
* ``optimal``: the optimal policy for the true task (M*_plan, a move table) run in MuJoCo;
* ``optimal_exact``: its value V* in the abstract model, the ceiling of every agent (no draws).

The abstract model knows slip and start noise only. In a regime that pushes the agent or
varies its dynamics, the search, ``abstract_best``, closed-loop CRUX's optimal candidate and
``optimal`` model the regime's slip and start noise alone (pushes ignored), and there is no
``optimal_exact``: V* of the abstract model is no ceiling there.

Open-loop agents, ``baseline_closed`` and ``optimal`` are scored on M fresh draws per task;
closed-loop CRUX, an episode with decisions per draw, on the first ``closed_draws`` of them,
and is paired with ``baseline_closed`` on those same draws. Clean success is the agent's
success with no noise. ``wall_s`` (and ``search_s``) are the times spent per task on the
agent's decisions and evaluations, the only figures that differ from run to run. The
reports are :mod:`crux_mj.study.robustness_report`'s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..agents.allocation import rollout_scores, successive_elimination, uniform_rollouts
from ..agents.decision import (
    abstract_model,
    crux_candidates,
    crux_decision,
    crux_request,
    decide_baseline,
    searched_candidates,
    select_index,
    true_automaton,
)
from ..agents.receding import closed_loop_candidates, optimal_candidates, run_receding
from ..config import MAX_CANDIDATES, MAX_SEARCH_WIDTH, SEARCH_BEST, SEARCH_WIDTH, NoiseConfig, check_int, noise_preset
from ..errors import ConfigError
from ..language.tasks import sample_task
from ..rollouts.abstract_model import exact_success, optimal_policy
from ..rollouts.request import ClosedLoop, OpenLoop, RolloutRequest, RolloutResult, WorldModel
from ..world.noise import draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import STREAM_CANDIDATES, STREAM_EVALUATION, STREAM_SELECTION, STREAM_TASK, child, generator
from .protocol import StudyConfig, TaskRun, tables_in_mujoco, task_setting
from .runner import Study, run_study

#: Closed-loop CRUX's decision rollouts: one child per action of an evaluation episode.
STREAM_RECEDING = 5
OPEN_AGENTS = ("baseline", "crux", "crux_decompose", "crux_decompose_adaptive", "crux_searched", "abstract_best")
CLOSED_AGENTS = ("baseline_closed", "baseline_closed_slack", "crux_closed", "crux_closed_adaptive", "optimal")
#: Every agent of the table; ``optimal_exact`` only in the regimes the abstract model knows.
STUDY_AGENTS = OPEN_AGENTS + CLOSED_AGENTS + ("optimal_exact",)


@dataclass(frozen=True)
class RobustnessConfig(StudyConfig):
    """The robustness benchmark's parameters (:class:`~crux_mj.study.protocol.StudyConfig`), and

    Attributes:
        more: The "more noise" regime of Table 1.
        push: A force-disturbance regime: slips and start offsets of the sweep's second point, and a
            push in a quarter of the actions that moves the agent about a cell.
        shove: The same with pushes three times as strong (several cells; a late one leaves the
            agent off its target at the end of the action).
        closed_draws: Evaluation episodes of closed-loop CRUX per task and regime.
        adaptive_draws: The first of them that adaptive closed-loop CRUX also runs (it costs more).
        closed_rollouts: Closed-loop CRUX's rollouts per candidate per decision (uniform).
        epsilon: Open-loop adaptive allocation's tolerance (with ``delta``).
        closed_epsilon: Closed-loop CRUX's adaptive tolerance (its candidates are often alike).
        slack: ``baseline_closed_slack`` runs ``slack`` times the base plan's length beyond the horizon.
        search_width: ``crux_searched``'s beam width.
        search_best: ``crux_searched``'s searched plans per meaning and regime.
    """

    tasks: int = 30
    episodes_recorded: int = 0
    more: NoiseConfig = field(default_factory=lambda: noise_preset("more"))
    push: NoiseConfig = field(default_factory=lambda: noise_preset("push"))
    shove: NoiseConfig = field(default_factory=lambda: noise_preset("shove"))
    closed_draws: int = 10
    adaptive_draws: int = 2
    closed_rollouts: int = 30
    epsilon: float = 0.2
    closed_epsilon: float = 0.3
    slack: float = 1.0
    search_width: int = SEARCH_WIDTH
    search_best: int = SEARCH_BEST
    scoring = "oracle"
    noise_fields: ClassVar[tuple[str, ...]] = ("moderate", "more", "push", "shove")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("closed_draws", self.closed_draws, 1, self.eval_rollouts)
        check_int("closed_rollouts", self.closed_rollouts, 1)
        check_int("adaptive_draws", self.adaptive_draws, 1, self.closed_draws)
        check_int("search_width", self.search_width, 1, MAX_SEARCH_WIDTH)
        check_int("search_best", self.search_best, 1, MAX_CANDIDATES)
        for name, value in (("epsilon", self.epsilon), ("closed_epsilon", self.closed_epsilon)):
            if not (0.0 < value <= 1.0):
                raise ConfigError(f"{name} must lie in (0, 1], got {value!r}")
        if not (0.0 <= self.slack <= 10.0):
            raise ConfigError(f"slack must lie in [0, 10], got {self.slack!r}")

    @classmethod
    def quick(cls, **overrides):
        """A small budget for smoke tests."""
        return super().quick(
            **{
                "tasks": 3,
                "closed_draws": 2,
                "adaptive_draws": 1,
                "closed_rollouts": 8,
                "epsilon": 0.3,
                "closed_epsilon": 0.4,
                **overrides,
            }
        )

    def regimes(self) -> dict[str, NoiseConfig]:
        """Every regime by name: clean, Table 1's two, the sweep points ``sweep_<p>``, then the two push regimes."""
        return {
            "clean": NoiseConfig(),
            "moderate": self.moderate,
            "more": self.more,
            **self.sweep(),
            "push": self.push,
            "shove": self.shove,
        }


@dataclass(frozen=True)
class RobustnessOutcome:
    """One task.

    Attributes:
        task: Its index.
        candidates: Per start radius, the origins of the candidates before the searched plans
            (interpretations first, K of them).
        regimes: Per regime, per agent: ``successes`` (of ``draws``), ``clean`` (success with no
            noise), ``rollouts`` and ``decisions`` spent, and ``wall_s``; ``closed_draws`` holds
            the per-draw verdicts that closed-loop agents are paired on. An open-loop agent's
            ``chosen`` is its candidate's index (among the radius's candidates, then the
            searched plans in the order found) and ``exact`` its exact success in the abstract
            model (None in a regime it does not know); ``optimal_exact``'s ``value`` is V*.
        v_star: V* per regime the abstract model knows (slip and start noise only), unrounded.
        searched: Per regime, the exact values of its searched plans in the abstract model of its
            slip and start noise, best first.
    """

    task: int
    candidates: dict[str, list[str]]
    regimes: dict[str, dict[str, dict]]
    v_star: dict[str, float] = field(default_factory=dict)
    searched: dict[str, list[float]] = field(default_factory=dict)

    def to_json(self) -> dict:
        """Plain data, as ``tasks.jsonl`` holds it."""
        return {
            "task": self.task,
            "candidates": self.candidates,
            "v_star": self.v_star,
            "searched": self.searched,
            "regimes": self.regimes,
        }

    @classmethod
    def from_json(cls, d: dict) -> RobustnessOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(int(d["task"]), d["candidates"], d["regimes"], d.get("v_star", {}), d.get("searched", {}))


def run_robustness_task(cfg: RobustnessConfig, index: int, world_model: WorldModel) -> TaskRun:
    """Task ``index`` under every regime, every agent (module docstring)."""
    arena, task_cfg, _, horizon, streams = task_setting(cfg, index)
    task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    base_state = physics.get_state()
    truth = true_automaton(task)
    m = cfg.eval_rollouts
    selection_stream = child(streams, STREAM_SELECTION)
    selection = draw_noise_batch(selection_stream, cfg.selection_rollouts, horizon)
    fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), m, horizon)
    regimes = cfg.regimes()
    out: dict[str, dict[str, dict]] = {name: {} for name in regimes}
    candidates, searched, steps, rollouts = {}, {}, 0, 0
    for radius in sorted({nz.start_radius for nz in regimes.values()}):
        group = {name: nz for name, nz in regimes.items() if nz.start_radius == radius}
        origins, found, ran, simulated = _open_loop(
            cfg, task, physics, truth, streams, group, selection, fresh, horizon, world_model, out
        )
        candidates[str(radius)] = origins
        searched.update(found)
        steps, rollouts = steps + ran, rollouts + simulated
    ran, simulated, v_star = _closed_loop(
        cfg, task, physics, base_state, truth, streams, fresh, horizon, world_model, out
    )
    return TaskRun(RobustnessOutcome(index, candidates, out, v_star, searched), [], steps + ran, rollouts + simulated)


def _open_loop(cfg, task, physics, truth, streams, group, selection, fresh, horizon, world_model, out):
    """The open-loop agents under the regimes of ``group`` (one start radius), into ``out``.

    The candidates are made once for the radius (the K interpretations and all their decompositions) and rolled
    out on the same selection and fresh draws under every regime of the group; the agents of the paper and the
    decompositions choose among them, as they would without the search. Each regime's searched plans (those not
    among the candidates already) are rolled out on the same draws under that regime alone, and ``crux_searched``
    and ``abstract_best`` choose among the candidates and them.

    Returns:
        The origins of the candidates before the searched plans, the searched plans' exact values per regime,
        the physics steps and the rollouts simulated.
    """
    agent_cfg, m, n, k = cfg.agent_config(), cfg.eval_rollouts, cfg.selection_rollouts, cfg.candidates
    radius = next(iter(group.values())).start_radius
    decomposing = replace(
        agent_cfg, decompose=True, max_candidates=MAX_CANDIDATES
    )  # K interpretations, all decompositions
    t0 = time.perf_counter()
    scores = crux_candidates(task, decomposing, generator(streams, STREAM_CANDIDATES), horizon, (), radius, k)
    noises = (*group.values(), NoiseConfig())  # and no noise: each candidate's clean success
    chosen_on = world_model.evaluate(crux_request(physics, scores, False, noises, selection, horizon))
    fresh_run = world_model.evaluate(crux_request(physics, scores, False, noises, fresh, horizon))
    fresh_ok = fresh_run.successes()[:, 0]  # (candidates, regimes)
    clean = fresh_ok[:, -1] == m
    shared = (time.perf_counter() - t0) / len(group)
    steps, simulated = chosen_on.steps + fresh_run.steps, len(scores) * len(noises) * (n + m)
    interpretations = np.array(["+" not in s.candidate.origin for s in scores])
    meanings = [s for s in scores if s.candidate.origin in ("base", "reading")]
    known_plans = {s.plan.actions for s in scores}
    models: dict[tuple[float, int], np.ndarray] = {}
    values = {}
    for i, (name, noise) in enumerate(group.items()):
        paper = crux_decision(scores, chosen_on, i, agent_cfg, (truth,), allowed=interpretations).chosen_index
        decomposed = crux_decision(scores, chosen_on, i, agent_cfg, (truth,)).chosen_index
        t0 = time.perf_counter()
        found = searched_candidates(task, meanings, noise, horizon, cfg.search_width, cfg.search_best)
        search_s = time.perf_counter() - t0
        values[name] = [f.value for f in found]
        extra = [f for f in found if f.plan.actions not in known_plans]
        t0 = time.perf_counter()
        everyone, chosen_with, fresh_with, clean_with, ran = _with_searched(
            physics, scores, extra, chosen_on, fresh_ok, clean, i, noise, selection, fresh, horizon, world_model
        )
        with_search = crux_decision(everyone, chosen_with, 0, agent_cfg, (truth,))
        searching_s = time.perf_counter() - t0
        steps, simulated = steps + ran, simulated + len(extra) * (n + m + 1)
        t0 = time.perf_counter()
        exact = np.concatenate(
            [_exact_values(models, task, scores, truth, noise, horizon), _exact(task, extra, truth, noise, horizon)]
        )
        safe = np.array(with_search.noise_free)
        ranked = select_index(np.where(safe if safe.any() else True, exact, -np.inf))
        ranking_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        adaptive = _adaptive(physics, scores, truth, noise, child(streams, STREAM_SELECTION), horizon, world_model, cfg)
        spent = time.perf_counter() - t0
        known = not noise.needs_physics
        for agent, c, used, wall in (
            ("baseline", 0, 0, 0.0),
            ("crux", paper, int(interpretations.sum()) * n, shared),
            ("crux_decompose", decomposed, len(scores) * n, shared),
            ("crux_decompose_adaptive", adaptive.chosen, adaptive.rollouts, spent),
            ("crux_searched", with_search.chosen_index, len(everyone) * n, shared + search_s + searching_s),
            ("abstract_best", ranked, 0, search_s + ranking_s),
        ):
            out[name][agent] = {
                "successes": int(fresh_with[c]),
                "draws": m,
                "clean": bool(clean_with[c]),
                "rollouts": int(used),
                "decisions": 0 if agent == "baseline" else 1,
                "wall_s": round(wall, 4),
                "chosen": int(c),
                "exact": float(exact[c]) if known else None,
                "best_successes": int(fresh_ok[:, i].max()),
                "uniform_rollouts": uniform_rollouts(len(scores), cfg.epsilon, cfg.delta) * len(scores),
            }
        out[name]["crux_decompose_adaptive"]["best_exact"] = float(exact[: len(scores)].max()) if known else None
        out[name]["crux_searched"]["search_s"] = round(search_s, 4)
    return [s.candidate.origin for s in scores], values, steps, simulated


def _with_searched(
    physics, scores, extra, chosen_on, fresh_ok, clean, i, noise, selection, fresh, horizon, world_model
):
    """The candidates and a regime's searched plans ``extra`` together, under regime ``i`` of ``chosen_on``: the
    searched plans rolled out under that regime on the selection and the fresh draws, and once with no noise (every
    draw is the same then).

    Returns:
        The candidates then ``extra``, their selection result (one regime), fresh successes and clean successes,
        and the physics steps simulated.
    """
    if not extra:
        one = RolloutResult(chosen_on.success[:, :, i : i + 1], 0)
        return scores, one, fresh_ok[:, i], clean, 0
    chosen_extra = world_model.evaluate(crux_request(physics, extra, False, (noise,), selection, horizon))
    fresh_extra = world_model.evaluate(crux_request(physics, extra, False, (noise,), fresh, horizon))
    clean_extra = world_model.evaluate(
        crux_request(physics, extra, False, (NoiseConfig(),), fresh.subset([0]), horizon)
    )
    both = RolloutResult(np.concatenate([chosen_on.success[:, :, i : i + 1], chosen_extra.success]), 0)
    fresh_both = np.concatenate([fresh_ok[:, i], fresh_extra.successes()[:, 0, 0]])
    clean_both = np.concatenate([clean, clean_extra.success[:, 0, 0, 0]])
    return scores + extra, both, fresh_both, clean_both, chosen_extra.steps + fresh_extra.steps + clean_extra.steps


def _exact(task, scores, truth, noise, horizon) -> np.ndarray:
    """Each candidate's exact success for the true task in the abstract model of ``noise``'s slip and start noise."""
    model = abstract_model(task, noise, physics_ignored=True)
    return np.array([exact_success(model, OpenLoop(s.plan.actions), truth, horizon) for s in scores])


def _exact_values(models, task, scores, truth, noise, horizon) -> np.ndarray:
    """:func:`_exact` of the radius's candidates, once per model (``models`` keeps them)."""
    key = (noise.p_slip, noise.start_radius)
    if key not in models:
        models[key] = _exact(task, scores, truth, noise, horizon)
    return models[key]


def _closed_loop(cfg, task, physics, base_state, truth, streams, fresh, horizon, world_model, out):
    """The closed-loop agents under every regime, into ``out``: the baseline's task closed loop (within the horizon
    and with slack), the optimal policy (in MuJoCo on the fresh draws, and V* exactly), and closed-loop CRUX over the
    base meaning's tie-breaks and its optimal policy.

    Returns:
        The physics steps and the rollouts simulated, and V* per regime the abstract model knows.
    """
    m, regimes = cfg.eval_rollouts, cfg.regimes()
    base = decide_baseline(task, horizon).chosen  # the base parse: every radius's first candidate
    slack_horizon = horizon + int(np.ceil(cfg.slack * base.plan.length))
    meaning = [(base.candidate, base.automaton)]
    ties = [c for _, c in closed_loop_candidates(meaning)]
    d_c, noises = cfg.closed_draws, tuple(regimes.values())
    t0 = time.perf_counter()
    slack_draws = draw_noise_batch(child(streams, STREAM_EVALUATION), m, slack_horizon)
    baselines = [
        world_model.evaluate(
            RolloutRequest(physics, base_state, (ClosedLoop(base.automaton),), (truth,), noises, draws, h)
        )
        for draws, h in ((fresh, horizon), (slack_draws, slack_horizon))
    ]
    steps = sum(b.steps for b in baselines)
    rollouts = 2 * m * len(noises)
    wall = (time.perf_counter() - t0) / len(noises) / 2
    for i, name in enumerate(regimes):
        verdicts, slacked = (b.success[0, 0, i] for b in baselines)
        out[name]["baseline_closed"] = _row(int(verdicts.sum()), m, 0, 0, wall)
        out[name]["baseline_closed"]["closed_draws"] = [bool(v) for v in verdicts[:d_c]]
        out[name]["baseline_closed_slack"] = _row(int(slacked.sum()), m, 0, 0, wall)
    v_star, tables = {}, {}
    t0 = time.perf_counter()
    for name, noise in regimes.items():
        best = optimal_policy(abstract_model(task, noise, physics_ignored=True), truth, horizon)
        tables[name] = (best.table, noise)
        if not noise.needs_physics:
            v_star[name] = best.value
            out[name]["optimal_exact"] = {"value": best.value, "rollouts": 0, "decisions": 0}
    exact_s = (time.perf_counter() - t0) / len(regimes)
    t0 = time.perf_counter()
    verdicts, ran = tables_in_mujoco(world_model, physics, base_state, truth, tables, fresh, horizon)
    wall = (time.perf_counter() - t0) / len(regimes) + exact_s
    steps, rollouts = steps + ran, rollouts + m * len(regimes)
    for name in regimes:
        out[name]["optimal"] = _row(int(verdicts[name].sum()), m, 0, 0, wall)
        out[name]["optimal"]["closed_draws"] = [bool(v) for v in verdicts[name][:d_c]]
        if name in v_star:
            out[name]["optimal_exact"]["wall_s"] = round(exact_s, 4)
    for name, noise in regimes.items():
        policies = ties + [t for _, t in optimal_candidates(task, meaning, noise, horizon)]
        for agent, adaptive, draws in (
            ("crux_closed", None, d_c),
            ("crux_closed_adaptive", (cfg.closed_epsilon, cfg.delta), cfg.adaptive_draws),
        ):
            t0 = time.perf_counter()
            wins, used, decided = [], 0, 0
            for d in range(1 if name == "clean" else draws):  # with no noise every draw is the same episode
                physics.set_state(base_state)
                r = run_receding(
                    physics, policies, (truth,), (1.0,), truth, world_model, noise, fresh.subset([d]),
                    child(streams, STREAM_RECEDING, d), horizon, cfg.closed_rollouts, adaptive,
                )  # fmt: skip
                wins.append(r.success)
                used += r.rollouts
                decided += r.decisions
            physics.set_state(base_state)
            rollouts += used
            out[name][agent] = _row(sum(wins), len(wins), used, decided, time.perf_counter() - t0)
            out[name][agent]["closed_draws"] = wins
    for agent in CLOSED_AGENTS:  # clean success: the agent in the clean regime
        clean_row = out["clean"][agent]
        for name in regimes:
            out[name][agent]["clean"] = clean_row["successes"] == clean_row["draws"]
    for name in v_star:
        out[name]["optimal_exact"]["clean"] = out["clean"]["optimal_exact"]["value"] >= 1.0 - 1e-9
    return steps, rollouts, v_star


def _row(successes, draws, rollouts, decisions, wall) -> dict:
    """A closed-loop agent's figures on one task and regime (``clean`` is filled in from the clean regime)."""
    return {
        "successes": successes,
        "draws": draws,
        "rollouts": rollouts,
        "decisions": decisions,
        "wall_s": round(wall, 4),
    }


def _adaptive(physics, scores, truth, noise, stream, horizon, world_model, cfg):
    """Successive elimination over every candidate, on the selection stream's draws, judged by the truth."""
    policies = tuple(OpenLoop(s.plan.actions) for s in scores)
    values = rollout_scores(world_model, physics, policies, (truth,), (1.0,), noise, stream, horizon)
    return successive_elimination(values, len(scores), cfg.epsilon, cfg.delta)


def run_robustness(cfg: RobustnessConfig, out: Path, **options) -> dict:
    """Run (or continue) the benchmark into ``out`` (options as :func:`~crux_mj.study.runner.run_study`)."""
    from .robustness_report import write_robustness_reports

    study = Study("robustness", cfg, run_robustness_task, RobustnessOutcome.from_json, write_robustness_reports)
    return run_study(study, out, **options)

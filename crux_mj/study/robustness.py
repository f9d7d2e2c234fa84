"""``crux-mj robustness``: candidates that buy robustness, closed-loop selection and adaptive budgets.

On the reproduction's tasks and draws (same seed, same streams), per regime:

* ``baseline``: the paper's baseline, open loop;
* ``crux``: the paper's CRUX, K interpretations, N rollouts each, open loop;
* ``crux_decompose``: CRUX with the decompositions too (:mod:`crux_mj.logic.decompose`),
  N rollouts each;
* ``crux_decompose_adaptive``: the same candidates, rollouts by successive elimination at
  ``epsilon`` and ``delta`` (:mod:`crux_mj.agents.allocation`);
* ``baseline_closed``: the baseline's task closed loop, within the same horizon;
* ``baseline_closed_slack``: the same with ``slack`` times the base plan's length more actions;
* ``crux_closed`` / ``crux_closed_adaptive``: closed-loop CRUX (:mod:`crux_mj.agents.receding`),
  ``closed_rollouts`` per candidate per decision, or successive elimination.

Open-loop agents and ``baseline_closed`` are scored on M fresh draws per task; closed-loop
CRUX, an episode with decisions per draw, on the first ``closed_draws`` of them, and is
paired with ``baseline_closed`` on those same draws. Clean success is the agent's success
with no noise. ``wall_s`` is the time spent per task on the agent's decisions and
evaluations, the one figure that differs from run to run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..agents.allocation import rollout_scores, successive_elimination, uniform_rollouts
from ..agents.decision import crux_candidates, crux_decision, crux_request, true_automaton
from ..agents.receding import closed_loop_candidates, run_receding
from ..config import MAX_CANDIDATES, NoiseConfig, check_int, noise_preset
from ..errors import ConfigError
from ..language.tasks import sample_task
from ..rollouts.request import ClosedLoop, OpenLoop, RolloutRequest, WorldModel
from ..world.noise import draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import STREAM_CANDIDATES, STREAM_EVALUATION, STREAM_SELECTION, STREAM_TASK, child, generator
from .figure import save_png, sweep_panel, two_panels
from .protocol import StudyConfig, TaskRun, task_setting
from .report import write_table
from .runner import Study, run_study
from .stats import CI_METHODS, difference_ci, success_ci

#: Closed-loop CRUX's decision rollouts: one child per action of an evaluation episode.
STREAM_RECEDING = 5
OPEN_AGENTS = ("baseline", "crux", "crux_decompose", "crux_decompose_adaptive")
CLOSED_AGENTS = ("baseline_closed", "baseline_closed_slack", "crux_closed", "crux_closed_adaptive")
STUDY_AGENTS = OPEN_AGENTS + CLOSED_AGENTS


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
    scoring = "oracle"
    noise_fields: ClassVar[tuple[str, ...]] = ("moderate", "more", "push", "shove")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("closed_draws", self.closed_draws, 1, self.eval_rollouts)
        check_int("closed_rollouts", self.closed_rollouts, 1)
        check_int("adaptive_draws", self.adaptive_draws, 1, self.closed_draws)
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
        candidates: Per start radius, the candidates' origins (interpretations first, K of them).
        regimes: Per regime, per agent: ``successes`` (of ``draws``), ``clean`` (success with no
            noise), ``rollouts`` and ``decisions`` spent, and ``wall_s``; ``closed_draws`` holds
            the per-draw verdicts that closed-loop agents are paired on.
    """

    task: int
    candidates: dict[str, list[str]]
    regimes: dict[str, dict[str, dict]]

    def to_json(self) -> dict:
        """Plain data, as ``tasks.jsonl`` holds it."""
        return {"task": self.task, "candidates": self.candidates, "regimes": self.regimes}

    @classmethod
    def from_json(cls, d: dict) -> RobustnessOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(int(d["task"]), d["candidates"], d["regimes"])


def run_robustness_task(cfg: RobustnessConfig, index: int, world_model: WorldModel) -> TaskRun:
    """Task ``index`` under every regime, every agent (module docstring)."""
    arena, task_cfg, agent_cfg, horizon, streams = task_setting(cfg, index)
    task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    base_state = physics.get_state()
    truth = true_automaton(task)
    m, n, k = cfg.eval_rollouts, cfg.selection_rollouts, cfg.candidates
    selection_stream = child(streams, STREAM_SELECTION)
    selection = draw_noise_batch(selection_stream, n, horizon)
    fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), m, horizon)
    regimes = cfg.regimes()
    out: dict[str, dict[str, dict]] = {name: {} for name in regimes}
    candidates, steps, rollouts = {}, 0, 0
    decomposing = replace(agent_cfg, decompose=True, max_candidates=MAX_CANDIDATES)  # K interpretations, all decompositions
    for radius in sorted({nz.start_radius for nz in regimes.values()}):
        group = {name: nz for name, nz in regimes.items() if nz.start_radius == radius}
        t0 = time.perf_counter()
        scores = crux_candidates(task, decomposing, generator(streams, STREAM_CANDIDATES), horizon, (), radius, k)
        candidates[str(radius)] = [s.candidate.origin for s in scores]
        noises = (*group.values(), NoiseConfig())  # and no noise: each candidate's clean success
        chosen_on = world_model.evaluate(crux_request(physics, scores, False, noises, selection, horizon))
        fresh_run = world_model.evaluate(crux_request(physics, scores, False, noises, fresh, horizon))
        fresh_ok = fresh_run.successes()[:, 0]  # (candidates, regimes)
        clean = fresh_ok[:, -1] == m
        steps += chosen_on.steps + fresh_run.steps
        rollouts += len(scores) * len(noises) * (n + m)
        shared = (time.perf_counter() - t0) / len(group)
        interpretations = np.array(["+" not in s.candidate.origin for s in scores])
        for i, (name, noise) in enumerate(group.items()):
            paper = crux_decision(scores, chosen_on, i, agent_cfg, (truth,), allowed=interpretations).chosen_index
            decomposed = crux_decision(scores, chosen_on, i, agent_cfg, (truth,)).chosen_index
            t0 = time.perf_counter()
            adaptive = _adaptive(physics, scores, truth, noise, selection_stream, horizon, world_model, cfg)
            spent = time.perf_counter() - t0
            for agent, c, used, wall in (
                ("baseline", 0, 0, 0.0),
                ("crux", paper, int(interpretations.sum()) * n, shared),
                ("crux_decompose", decomposed, len(scores) * n, shared),
                ("crux_decompose_adaptive", adaptive.chosen, adaptive.rollouts, spent),
            ):
                out[name][agent] = {
                    "successes": int(fresh_ok[c, i]),
                    "draws": m,
                    "clean": bool(clean[c]),
                    "rollouts": int(used),
                    "decisions": 0 if agent == "baseline" else 1,
                    "wall_s": round(wall, 4),
                    "best_successes": int(fresh_ok[:, i].max()),
                    "uniform_rollouts": uniform_rollouts(len(scores), cfg.epsilon, cfg.delta) * len(scores),
                }
    # closed loop: the baseline's task, then closed-loop CRUX over its tie-breaks
    base = scores[0]
    slack_horizon = horizon + int(np.ceil(cfg.slack * base.plan.length))
    policies = [c for _, c in closed_loop_candidates([(base.candidate, base.automaton)])]
    d_c, noises = cfg.closed_draws, tuple(regimes.values())
    t0 = time.perf_counter()
    slack_draws = draw_noise_batch(child(streams, STREAM_EVALUATION), m, slack_horizon)
    baselines = [
        world_model.evaluate(
            RolloutRequest(physics, base_state, (ClosedLoop(base.automaton),), (truth,), noises, draws, h)
        )
        for draws, h in ((fresh, horizon), (slack_draws, slack_horizon))
    ]
    steps += sum(b.steps for b in baselines)
    rollouts += 2 * m * len(noises)
    wall = (time.perf_counter() - t0) / len(noises) / 2
    for i, name in enumerate(regimes):
        verdicts, slacked = (b.success[0, 0, i] for b in baselines)
        out[name]["baseline_closed"] = _row(int(verdicts.sum()), m, 0, 0, wall)
        out[name]["baseline_closed"]["closed_draws"] = [bool(v) for v in verdicts[:d_c]]
        out[name]["baseline_closed_slack"] = _row(int(slacked.sum()), m, 0, 0, wall)
    for name, noise in regimes.items():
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
    return TaskRun(RobustnessOutcome(index, candidates, out), [], steps, rollouts)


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


# ---- the report ---------------------------------------------------------------------------
def summary_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per (agent, regime): the figures of the module docstring."""
    out = []
    for name, noise in cfg.regimes().items():
        for agent in STUDY_AGENTS:
            cells = [r.regimes[name][agent] for r in rows]
            closed = agent.startswith("crux_closed")
            against = "baseline_closed" if closed else "baseline"
            if closed:
                mine = [np.mean(c["closed_draws"]) for c in cells]
                theirs = [
                    np.mean(r.regimes[name][against]["closed_draws"][: len(c["closed_draws"])])
                    for r, c in zip(rows, cells)
                ]
            else:
                mine = [c["successes"] / c["draws"] for c in cells]
                theirs = [r.regimes[name][against]["successes"] / r.regimes[name][against]["draws"] for r in rows]
            ci, paired = success_ci(mine), difference_ci(np.subtract(mine, theirs))
            decisions = sum(c["decisions"] for c in cells)
            out.append(
                {
                    "agent": agent,
                    "regime": name,
                    "p_slip": noise.p_slip,
                    "start_radius": noise.start_radius,
                    "push_rate": noise.push_rate,
                    "push_newtons": noise.push_newtons,
                    "clean_success": _r(np.mean([bool(c["clean"]) for c in cells])),
                    "robust_success": _r(ci.mean),
                    "ci95": [_r(ci.lo), _r(ci.hi)],
                    "paired_against": against,
                    "paired_diff_vs_baseline": _r(paired.mean),
                    "paired_ci95": [_r(paired.lo), _r(paired.hi)],
                    "rollouts_per_decision": _r(sum(c["rollouts"] for c in cells) / decisions) if decisions else 0.0,
                    "wall_s": _r(sum(c["wall_s"] for c in cells)),
                    "tasks": len(rows),
                    "draws_per_task": cells[0]["draws"],
                }
            )
    return out


def _r(x: float) -> float:
    return round(float(x), 6)


def allocation_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per regime: adaptive against uniform allocation at the same epsilon and delta, over the same candidates."""
    out = []
    for name in cfg.regimes():
        cells = [r.regimes[name]["crux_decompose_adaptive"] for r in rows]
        used = np.mean([c["rollouts"] for c in cells])
        uniform = np.mean([c["uniform_rollouts"] for c in cells])
        worse = np.mean([(c["best_successes"] - c["successes"]) / c["draws"] > cfg.epsilon for c in cells])
        out.append(
            {
                "regime": name,
                "epsilon": cfg.epsilon,
                "delta": cfg.delta,
                "adaptive_rollouts": _r(used),
                "uniform_rollouts": _r(uniform),
                "ratio": _r(uniform / used),
                "eps_suboptimal_rate": _r(worse),
                "tasks": len(rows),
            }
        )
    return out


def summary_md(cfg: RobustnessConfig, table: list[dict], allocation: list[dict]) -> str:
    """The benchmark's tables."""
    lines = [
        "# Robustness: candidates that buy robustness, closed-loop selection, adaptive budgets",
        "",
        f"{table[0]['tasks']} tasks of the reproduction; K = {cfg.candidates} interpretations, N = {cfg.selection_rollouts} "
        f"selection and M = {cfg.eval_rollouts} fresh rollouts per candidate; closed-loop CRUX on {cfg.closed_draws} "
        f"episodes per task and regime with {cfg.closed_rollouts} rollouts per candidate per decision "
        f"(adaptive: {cfg.adaptive_draws} episodes, epsilon {cfg.closed_epsilon:g}, delta {cfg.delta:g}); {CI_METHODS}. CRUX scores by the "
        "true task (oracle): the paper's instructions have one reading. Closed-loop CRUX is paired with "
        "`baseline_closed` on the same draws, the other agents with `baseline`. `baseline_closed_slack` draws from the "
        "same evaluation streams with its longer horizon: it shares each draw's start offset and whether each of the "
        "first actions slips, not which move a slip takes, the pushes or the dynamics, so its difference from "
        "`baseline_closed` is only partly paired.",
        "",
        "| Regime | Agent | Clean | Robust [95 % CI] | Paired [95 % CI] | Rollouts / decision | Wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in table:
        lines.append(
            f"| {row['regime']} | {row['agent']} | {row['clean_success']:.3f} | {row['robust_success']:.4f} "
            f"[{row['ci95'][0]:.4f}, {row['ci95'][1]:.4f}] | {row['paired_diff_vs_baseline']:+.4f} "
            f"[{row['paired_ci95'][0]:+.4f}, {row['paired_ci95'][1]:+.4f}] vs {row['paired_against']} "
            f"| {row['rollouts_per_decision']:.0f} | {row['wall_s']:.1f} |"
        )
    lines += [
        "",
        f"Adaptive allocation (successive elimination) against uniform allocation at the same epsilon = {cfg.epsilon:g} "
        f"and delta = {cfg.delta:g}, over CRUX's candidates with decompositions; an eps-suboptimal choice is one whose "
        "fresh estimate is more than epsilon below the best candidate's:",
        "",
        "| Regime | Adaptive rollouts | Uniform rollouts | Ratio | eps-suboptimal rate |",
        "|---|---|---|---|---|",
    ]
    for row in allocation:
        lines.append(
            f"| {row['regime']} | {row['adaptive_rollouts']:.0f} | {row['uniform_rollouts']:.0f} | {row['ratio']:.1f} "
            f"| {row['eps_suboptimal_rate']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def figure(path: Path, table: list[dict]) -> None:
    """(a) robust success against p_slip per agent, (b) the moderate regime."""
    plt, fig, (ax_a, ax_b) = two_panels()
    colours = dict(zip(STUDY_AGENTS, plt.get_cmap("tab10").colors))
    sweep_panel(ax_a, table, STUDY_AGENTS, colours, alpha=0.12, legend_size=7)
    mod = [next(r for r in table if r["agent"] == a and r["regime"] == "moderate") for a in STUDY_AGENTS]
    ax_b.bar(range(len(mod)), [r["robust_success"] for r in mod], color=[colours[a] for a in STUDY_AGENTS])
    ax_b.errorbar(
        range(len(mod)),
        [r["robust_success"] for r in mod],
        yerr=[[r["robust_success"] - r["ci95"][0] for r in mod], [r["ci95"][1] - r["robust_success"] for r in mod]],
        fmt="none",
        color="black",
        capsize=3,
    )
    ax_b.set_xticks(range(len(mod)), STUDY_AGENTS, rotation=35, ha="right", fontsize=7)
    ax_b.set(ylim=(0, 1.05), ylabel="robust success", title="(b) moderate regime")
    save_png(plt, fig, path)


def write_robustness_reports(out: Path, cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """``robustness.{json,csv,md}``, ``allocation.{json,csv}`` and ``robustness.png`` in ``out``."""
    table, allocation = summary_rows(cfg, rows), allocation_rows(cfg, rows)
    write_table(out, "robustness", table, summary_md(cfg, table, allocation))
    write_table(out, "allocation", allocation)
    figure(out / "robustness.png", table)
    return table


def run_robustness(cfg: RobustnessConfig, out: Path, **options) -> dict:
    """Run (or continue) the benchmark into ``out`` (options as :func:`~crux_mj.study.runner.run_study`)."""
    study = Study("robustness", cfg, run_robustness_task, RobustnessOutcome.from_json, write_robustness_reports)
    return run_study(study, out, **options)

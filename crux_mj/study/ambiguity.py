"""``crux-mj ambiguity``: instructions that can be misread, and whether CRUX's choice by belief repairs them.

Each task is the paper's layout with an intent and its phrasing drawn from the speaker model
(:mod:`crux_mj.language.speaker`). Four agents decide on the same candidates, draws and tasks:

* ``baseline``: the paper's first-mention parse, planned, no rollouts;
* ``crux_oracle``: CRUX scoring rollouts against the true task (the paper's rule; it sees
  what no deployed agent sees);
* ``crux_belief``: CRUX scoring by its belief over the instruction's readings;
* ``crux_belief_no_hedge``: the same without the hedging candidates.

Per regime (clean, moderate and the Table 2 sweep) it reports each agent's clean success,
robust success on M fresh rollouts (95 % CI over tasks, and paired against the baseline),
``eps_goal`` (how often the executed candidate's task does not imply the true one) and how
often a hedge was chosen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..agents.decision import crux_candidates, crux_decision, crux_request, decide_baseline, judges, true_automaton
from ..agents.episode import EpisodeResult, execute
from ..config import ROLLOUT_SAMPLE, NoiseConfig
from ..language.reading import read_instruction
from ..language.tasks import sample_spoken_task
from ..logic.automata import implies
from ..rollouts.request import WorldModel
from ..world.noise import draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import (
    STREAM_CANDIDATES,
    STREAM_EVALUATION,
    STREAM_EXECUTION,
    STREAM_SELECTION,
    STREAM_TASK,
    child,
    generator,
)
from .figure import save_png, sweep_panel, two_panels
from .protocol import StudyConfig, TaskRun, task_setting
from .report import write_table
from .runner import Study, run_study
from .stats import CI_METHODS, difference_ci, success_ci

#: The agents compared; the baseline is candidate 0 (the base parse) of every task.
STUDY_AGENTS = ("baseline", "crux_oracle", "crux_belief", "crux_belief_no_hedge")


@dataclass(frozen=True)
class AmbiguityConfig(StudyConfig):
    """The ambiguity benchmark's parameters (:class:`~crux_mj.study.protocol.StudyConfig`); 400 tasks by default."""

    tasks: int = 400
    episodes_recorded: int = 1
    scoring = "belief"

    def regimes(self) -> dict[str, NoiseConfig]:
        """Every regime by name: clean, moderate, then the sweep points ``sweep_<p>``."""
        return {"clean": NoiseConfig(), "moderate": self.moderate, **self.sweep()}


@dataclass(frozen=True)
class AmbiguityOutcome:
    """One task: what was said and meant, the candidates, and each agent's choice per regime.

    Attributes:
        task: The task's index.
        instruction: What the speaker said.
        true_goal: What it meant (text syntax).
        intent: The speaker model's intent kind.
        readings: The interpreter's (formula, weight) pairs.
        candidates: Per candidate (formula, origin, whether it implies the true task, whether its plan met
            the true task in the clean live simulation).
        chosen: Per regime, each CRUX agent's chosen candidate.
        fresh: Per regime, each candidate's successes on the true task in M fresh rollouts.
    """

    task: int
    instruction: str
    true_goal: str
    intent: str
    readings: tuple[tuple[str, float], ...]
    candidates: tuple[tuple[str, str, bool, bool], ...]
    chosen: dict[str, dict[str, int]]
    fresh: dict[str, tuple[int, ...]]

    def to_json(self) -> dict:
        """Plain data, as ``tasks.jsonl`` holds it."""
        return {
            "task": self.task,
            "instruction": self.instruction,
            "true_goal": self.true_goal,
            "intent": self.intent,
            "readings": [list(r) for r in self.readings],
            "candidates": [list(c) for c in self.candidates],
            "chosen": self.chosen,
            "fresh": {k: list(v) for k, v in self.fresh.items()},
        }

    @classmethod
    def from_json(cls, d: dict) -> AmbiguityOutcome:
        """The outcome :meth:`to_json` wrote."""
        return cls(
            int(d["task"]),
            d["instruction"],
            d["true_goal"],
            d["intent"],
            tuple((f, float(w)) for f, w in d["readings"]),
            tuple((f, o, bool(c), bool(k)) for f, o, c, k in d["candidates"]),
            d["chosen"],
            {k: tuple(v) for k, v in d["fresh"].items()},
        )


def run_ambiguity_task(cfg: AmbiguityConfig, index: int, world_model: WorldModel) -> TaskRun:
    """Task ``index``: every candidate rolled out under every regime, judged by every reading and the true task."""
    arena, task_cfg, agent_cfg, horizon, streams = task_setting(cfg, index)
    task, intent = sample_spoken_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    base_state = physics.get_state()
    readings = tuple(read_instruction(task.instruction, task.labels))
    scores = crux_candidates(task, agent_cfg, generator(streams, STREAM_CANDIDATES), horizon, readings)
    if scores[0].plan != decide_baseline(task, horizon).chosen.plan:
        raise AssertionError("the base candidate must be the baseline's plan")
    hedge = np.array([s.candidate.origin == "hedge" for s in scores])
    named = cfg.regimes()
    noises = tuple(named.values())
    recorded = index < cfg.episodes_recorded
    selection = draw_noise_batch(child(streams, STREAM_SELECTION), cfg.selection_rollouts, horizon)
    fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), cfg.eval_rollouts, horizon)
    judged = judges(task, readings, "belief")  # the readings, then the true task
    chosen_on = world_model.evaluate(
        crux_request(physics, scores, False, noises, selection, horizon, ROLLOUT_SAMPLE * recorded, judged)
    )
    fresh_run = world_model.evaluate(crux_request(physics, scores, False, noises, fresh, horizon))
    truth, clean_cfg = true_automaton(task), cfg.run_config(NoiseConfig())

    def executed(score, run_cfg):
        physics.set_state(base_state)
        return execute(physics, run_cfg, score, generator(streams, STREAM_EXECUTION))

    candidates = tuple(
        (str(s.candidate.goal), s.candidate.origin, implies(s.automaton, truth), executed(s, clean_cfg).success)
        for s in scores
    )
    chosen, episodes = {}, []
    for i, (name, noise) in enumerate(named.items()):
        decisions = {
            "crux_oracle": crux_decision(scores, chosen_on, i, agent_cfg, judged, "oracle", readings),
            "crux_belief": crux_decision(scores, chosen_on, i, agent_cfg, judged, "belief", readings),
            "crux_belief_no_hedge": crux_decision(
                scores, chosen_on, i, agent_cfg, judged, "belief", readings, allowed=~hedge
            ),
        }
        chosen[name] = {agent: d.chosen_index for agent, d in decisions.items()}
        if recorded and name == "moderate":
            run_cfg = cfg.run_config(noise)
            for decision in (decide_baseline(task, horizon), decisions["crux_belief"]):
                execution = executed(decision.chosen, run_cfg)
                episodes.append(
                    (name, EpisodeResult(cfg.seed, run_cfg, world_model.name, task, decision, execution, index))
                )
    physics.set_state(base_state)
    outcome = AmbiguityOutcome(
        index,
        task.instruction,
        str(task.true_goal),
        intent.kind,
        tuple((str(r.goal), r.weight) for r in readings),
        candidates,
        chosen,
        {name: tuple(int(v) for v in fresh_run.successes()[:, 0, i]) for i, name in enumerate(named)},
    )
    rollouts = len(noises) * len(scores) * (selection.size + fresh.size)
    return TaskRun(outcome, episodes, chosen_on.steps + fresh_run.steps, rollouts)


# ---- the report ---------------------------------------------------------------------------
def summary_rows(cfg: AmbiguityConfig, rows: list[AmbiguityOutcome]) -> list[dict]:
    """Per (regime, agent): clean and robust success, the paired difference against the baseline, eps_goal, hedges."""
    out = []
    m = cfg.eval_rollouts
    for name, noise in cfg.regimes().items():
        base = np.array([r.fresh[name][0] for r in rows]) / m
        for agent in STUDY_AGENTS:
            picks = [0 if agent == "baseline" else r.chosen[name][agent] for r in rows]
            robust = np.array([r.fresh[name][k] for r, k in zip(rows, picks)]) / m
            ci, paired = success_ci(robust), difference_ci(robust - base)
            out.append(
                {
                    "regime": name,
                    "p_slip": noise.p_slip,
                    "start_radius": noise.start_radius,
                    "agent": agent,
                    "clean_success": _r(np.mean([r.candidates[k][3] for r, k in zip(rows, picks)])),
                    "robust_success": _r(ci.mean),
                    "ci95": [_r(ci.lo), _r(ci.hi)],
                    "paired_diff_vs_baseline": _r(paired.mean),
                    "paired_ci95": [_r(paired.lo), _r(paired.hi)],
                    "eps_goal": _r(np.mean([not r.candidates[k][2] for r, k in zip(rows, picks)])),
                    "hedge_rate": _r(np.mean([r.candidates[k][1] == "hedge" for r, k in zip(rows, picks)])),
                    "tasks": len(rows),
                }
            )
    return out


def _r(x: float) -> float:
    return round(float(x), 6)


def summary_md(cfg: AmbiguityConfig, table: list[dict], rows: list[AmbiguityOutcome]) -> str:
    """The benchmark's tables: clean and moderate regimes, the sweep, the moderate regime per intent, and the tasks
    where a hedge was chosen."""
    lines = [
        "# Ambiguous instructions: the baseline against CRUX (oracle and belief scoring)",
        "",
        f"{len(rows)} tasks from the speaker model; N = {cfg.selection_rollouts} selection and M = {cfg.eval_rollouts} fresh "
        f"rollouts per candidate; {CI_METHODS}. `crux_oracle` scores against the true task (the paper's rule, an oracle).",
        "",
        "| Regime | Agent | Clean success | Robust success | Paired vs baseline | eps_goal | Hedges chosen |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in table:
        lines.append(
            f"| {row['regime']} | {row['agent']} | {row['clean_success']:.3f} | {row['robust_success']:.4f} "
            f"[{row['ci95'][0]:.4f}, {row['ci95'][1]:.4f}] | {row['paired_diff_vs_baseline']:+.4f} "
            f"[{row['paired_ci95'][0]:+.4f}, {row['paired_ci95'][1]:+.4f}] | {row['eps_goal']:.3f} | {row['hedge_rate']:.3f} |"
        )
    kinds = sorted({r.intent for r in rows})
    lines += [
        "",
        "Moderate regime, robust success per intent:",
        "",
        "| Intent | tasks | " + " | ".join(STUDY_AGENTS) + " |",
        "|---|---|" + "---|" * len(STUDY_AGENTS),
    ]
    for kind in kinds:
        mine = [r for r in rows if r.intent == kind]
        cells = []
        for agent in STUDY_AGENTS:
            picks = [0 if agent == "baseline" else r.chosen["moderate"][agent] for r in mine]
            cells.append(f"{np.mean([r.fresh['moderate'][k] for r, k in zip(mine, picks)]) / cfg.eval_rollouts:.4f}")
        lines.append(f"| {kind} | {len(mine)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Where `crux_belief` chose a hedge: its robust success against that of `crux_belief_no_hedge`'s choice on the "
        "same tasks (a hedge is longer, so meets more slips; this shows whether it paid):",
        "",
        "| Regime | tasks | hedge | no-hedge choice |",
        "|---|---|---|---|",
    ]
    for name in cfg.regimes():
        hedged = [r for r in rows if r.candidates[r.chosen[name]["crux_belief"]][1] == "hedge"]
        if hedged:
            cells = [
                np.mean([r.fresh[name][r.chosen[name][agent]] for r in hedged]) / cfg.eval_rollouts
                for agent in ("crux_belief", "crux_belief_no_hedge")
            ]
            lines.append(f"| {name} | {len(hedged)} | {cells[0]:.4f} | {cells[1]:.4f} |")
    return "\n".join(lines) + "\n"


def figure(path: Path, table: list[dict]) -> None:
    """(a) robust success against p_slip per agent, (b) clean success and eps_goal in the moderate regime."""
    plt, fig, (ax_a, ax_b) = two_panels()
    colours = dict(zip(STUDY_AGENTS, ("#1f77b4", "#7f7f7f", "#ff7f0e", "#2ca02c")))
    sweep_panel(ax_a, table, STUDY_AGENTS, colours, alpha=0.15, legend_size=8)
    mod = {r["agent"]: r for r in table if r["regime"] == "moderate"}
    xs, width = np.arange(2), 0.2
    for i, agent in enumerate(STUDY_AGENTS):
        vals = [mod[agent]["clean_success"], mod[agent]["eps_goal"]]
        ax_b.bar(xs + (i - 1.5) * width, vals, width, color=colours[agent], label=agent)
    ax_b.set_xticks(xs, ["clean success", "eps_goal (reading not the true one)"])
    ax_b.set(ylim=(0, 1.1), title="(b) moderate regime")
    ax_b.legend(fontsize=8)
    save_png(plt, fig, path)


def write_ambiguity_reports(out: Path, cfg: AmbiguityConfig, rows: list[AmbiguityOutcome]) -> list[dict]:
    """``ambiguity.{json,csv,md}`` and ``ambiguity.png`` in ``out``."""
    table = summary_rows(cfg, rows)
    write_table(out, "ambiguity", table, summary_md(cfg, table, rows))
    figure(out / "ambiguity.png", table)
    return table


def run_ambiguity(cfg: AmbiguityConfig, out: Path, **options) -> dict:
    """Run (or continue) the benchmark into ``out`` (options as :func:`~crux_mj.study.runner.run_study`)."""
    study = Study("ambiguity", cfg, run_ambiguity_task, AmbiguityOutcome.from_json, write_ambiguity_reports)
    return run_study(study, out, **options)

"""The robustness benchmark's reports: pure functions of its task lines (:mod:`crux_mj.study.robustness`).

* ``robustness``: per (regime, agent), clean and robust success with its CI and the paired
  difference from the agent's baseline (``baseline``, or ``baseline_closed`` for the
  closed-loop agents and the optimal policy);
* ``ceiling``: in the regimes the abstract model knows, each agent's success against V*,
  the best any policy can do there, paired per task;
* ``physics``: CRUX's choice by MuJoCo rollouts against the abstract model's ranking among
  the same candidates, paired on the same tasks and draws; the case for physics-backed
  counterfactuals in the regimes the model does not know (pushes);
* ``allocation``: adaptive against uniform allocation, and the epsilon-check of each
  choice: by exact values where the abstract model knows the regime, else by fresh
  estimates, with the shortfall such a check detects (:func:`detectable_shortfall`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .figure import save_png, sweep_panel, two_panels
from .report import write_table
from .robustness import STUDY_AGENTS, RobustnessConfig, RobustnessOutcome
from .stats import CI_METHODS, difference_ci, success_ci

#: The strict tolerance of the exact epsilon-check, beside the configured epsilon.
STRICT_EPSILON = 0.02
#: The one-sided normal quantile of 80 % power.
Z80 = 0.8416212335729143
#: The agents read against V* in the ceiling table.
CEILING_AGENTS = ("crux_searched", "baseline_closed", "crux_closed", "crux_closed_adaptive", "optimal")
#: The closed-loop agents scored on the first ``closed_draws`` draws of a task (episodes with decisions).
EPISODE_AGENTS = ("crux_closed", "crux_closed_adaptive")


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 6)


def _knows(rows: list[RobustnessOutcome], name: str) -> bool:
    """Whether V* exists for regime ``name`` on every task (the abstract model knows it)."""
    return all(name in r.v_star for r in rows)


def per_task(rows: list[RobustnessOutcome], name: str, agent: str) -> np.ndarray:
    """Each task's success of ``agent`` under regime ``name``: its share of draws (of its episodes for closed-loop
    CRUX), or V* for ``optimal_exact``."""
    cells = [r.regimes[name][agent] for r in rows]
    if agent == "optimal_exact":  # a probability summed in floating point may pass 1 in its last bit
        return np.clip([c["value"] for c in cells], 0.0, 1.0)
    if agent in EPISODE_AGENTS:
        return np.array([np.mean(c["closed_draws"]) for c in cells])
    return np.array([c["successes"] / c["draws"] for c in cells])


def _against(rows: list[RobustnessOutcome], name: str, agent: str) -> tuple[str, np.ndarray]:
    """The baseline ``agent`` is paired with, and its per-task success on the same draws."""
    if agent in EPISODE_AGENTS:
        cells = [(r.regimes[name]["baseline_closed"], r.regimes[name][agent]) for r in rows]
        return "baseline_closed", np.array([np.mean(b["closed_draws"][: len(c["closed_draws"])]) for b, c in cells])
    against = "baseline_closed" if agent in ("optimal", "optimal_exact") else "baseline"
    return against, per_task(rows, name, against)


def summary_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per (regime, agent): the figures of the module docstring (``optimal_exact`` only where V* exists)."""
    out = []
    for name, noise in cfg.regimes().items():
        for agent in STUDY_AGENTS:
            if agent == "optimal_exact" and not _knows(rows, name):
                continue
            cells = [r.regimes[name][agent] for r in rows]
            mine = per_task(rows, name, agent)
            against, theirs = _against(rows, name, agent)
            ci, paired = success_ci(mine), difference_ci(mine - theirs)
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
                    "draws_per_task": cells[0].get("draws"),
                }
            )
    return out


def ceiling_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per regime the abstract model knows and per agent of :data:`CEILING_AGENTS`: its success, V*, the paired
    difference agent - V* over tasks (each task's success on its draws, V* exact), and agent - the optimal policy
    in MuJoCo on the same draws (closed-loop CRUX's episodes are on the first draws only, which may be luckier or
    unluckier than V* says: this difference is free of that)."""
    out = []
    for name, noise in cfg.regimes().items():
        if not _knows(rows, name):
            continue
        ceiling = per_task(rows, name, "optimal_exact")
        for agent in CEILING_AGENTS:
            mine = per_task(rows, name, agent)
            gap = difference_ci(mine - ceiling)
            if agent in EPISODE_AGENTS:
                cells = [(r.regimes[name]["optimal"], r.regimes[name][agent]) for r in rows]
                optimal = np.array([np.mean(o["closed_draws"][: len(c["closed_draws"])]) for o, c in cells])
            else:
                optimal = per_task(rows, name, "optimal")
            same = difference_ci(mine - optimal)
            out.append(
                {
                    "regime": name,
                    "p_slip": noise.p_slip,
                    "start_radius": noise.start_radius,
                    "agent": agent,
                    "success": _r(mine.mean()),
                    "v_star": _r(ceiling.mean()),
                    "diff_vs_v_star": _r(gap.mean),
                    "ci95": [_r(gap.lo), _r(gap.hi)],
                    "diff_vs_optimal_same_draws": _r(same.mean),
                    "optimal_ci95": [_r(same.lo), _r(same.hi)],
                    "draws_per_task": len(rows[0].regimes[name][agent].get("closed_draws", []))
                    if agent in EPISODE_AGENTS
                    else rows[0].regimes[name][agent]["draws"],
                    "tasks": len(rows),
                }
            )
    return out


def physics_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per regime: ``crux_searched`` (MuJoCo rollouts choose) against ``abstract_best`` (the abstract model ranks),
    among the same candidates, paired over tasks on the same fresh draws."""
    out = []
    for name, noise in cfg.regimes().items():
        rollouts, ranked = per_task(rows, name, "crux_searched"), per_task(rows, name, "abstract_best")
        paired = difference_ci(rollouts - ranked)
        differ = np.mean(
            [r.regimes[name]["crux_searched"]["chosen"] != r.regimes[name]["abstract_best"]["chosen"] for r in rows]
        )
        out.append(
            {
                "regime": name,
                "p_slip": noise.p_slip,
                "start_radius": noise.start_radius,
                "push_rate": noise.push_rate,
                "push_newtons": noise.push_newtons,
                "abstract_model_knows": not noise.needs_physics,
                "rollouts_choose": _r(rollouts.mean()),
                "abstract_model_ranks": _r(ranked.mean()),
                "difference": _r(paired.mean),
                "ci95": [_r(paired.lo), _r(paired.hi)],
                "chose_differently": _r(differ),
                "tasks": len(rows),
            }
        )
    return out


def detectable_shortfall(epsilon: float, draws: int) -> float:
    """The true shortfall p_best - p_chosen that the fresh-estimate check ``p-hat_best - p-hat_chosen > epsilon``
    detects with probability at least 80 %, on ``draws`` fresh draws per candidate: ``epsilon + z_0.8 sigma``, with
    ``sigma = sqrt(1 / (2 draws))`` the largest standard deviation of a difference of two shares of ``draws``
    (independent, each of variance at most 1/4; common draws only shrink it). It takes the best candidate as
    known; the largest of many noisy estimates lies above the best one's, which raises false alarms, not power.
    """
    return epsilon + Z80 * math.sqrt(0.5 / draws)


def allocation_rows(cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """Per regime: adaptive against uniform allocation at the same epsilon and delta, over the same candidates,
    and the epsilon-check of the adaptive choice and of the uniform one (``crux_decompose``, N each): exact
    (``p*_best - p_chosen > epsilon`` in the abstract model) at the configured epsilon and at
    :data:`STRICT_EPSILON` where the model knows the regime, else none (the fresh check's power is given)."""
    out = []
    m = cfg.eval_rollouts
    for name in cfg.regimes():
        cells = [r.regimes[name]["crux_decompose_adaptive"] for r in rows]
        uniform_cells = [r.regimes[name]["crux_decompose"] for r in rows]
        used = np.mean([c["rollouts"] for c in cells])
        uniform = np.mean([c["uniform_rollouts"] for c in cells])
        worse = np.mean([(c["best_successes"] - c["successes"]) / c["draws"] > cfg.epsilon for c in cells])
        row = {
            "regime": name,
            "epsilon": cfg.epsilon,
            "delta": cfg.delta,
            "adaptive_rollouts": _r(used),
            "uniform_rollouts": _r(uniform),
            "ratio": _r(uniform / used),
            "eps_suboptimal_rate": _r(worse),
            "tasks": len(rows),
            "exact_check": all(c.get("best_exact") is not None for c in cells),
            "strict_epsilon": STRICT_EPSILON,
        }
        for label, chosen in (("adaptive", cells), ("uniform", uniform_cells)):
            if row["exact_check"]:
                short = np.array([a["best_exact"] - c["exact"] for a, c in zip(cells, chosen)])
                row[f"exact_shortfall_{label}"] = _r(short.mean())
                row[f"exact_eps_suboptimal_{label}"] = _r(np.mean(short > cfg.epsilon))
                row[f"exact_strict_suboptimal_{label}"] = _r(np.mean(short > STRICT_EPSILON))
            else:
                row[f"exact_shortfall_{label}"] = None
                row[f"exact_eps_suboptimal_{label}"] = None
                row[f"exact_strict_suboptimal_{label}"] = None
        row["fresh_strict_suboptimal_adaptive"] = _r(
            np.mean([(c["best_successes"] - c["successes"]) / c["draws"] > STRICT_EPSILON for c in cells])
        )
        row["fresh_detects_80_eps"] = _r(detectable_shortfall(cfg.epsilon, m))
        row["fresh_detects_80_strict"] = _r(detectable_shortfall(STRICT_EPSILON, m))
        out.append(row)
    return out


def _opt(x: float | None, fmt: str = ".3f") -> str:
    return "—" if x is None else format(x, fmt)


def summary_md(
    cfg: RobustnessConfig, table: list[dict], allocation: list[dict], ceiling: list[dict], physics: list[dict]
) -> str:
    """The benchmark's tables."""
    lines = [
        "# Robustness: candidates that buy robustness, closed-loop selection, adaptive budgets, and the ceiling",
        "",
        f"{table[0]['tasks']} tasks of the reproduction; K = {cfg.candidates} interpretations, N = {cfg.selection_rollouts} "
        f"selection and M = {cfg.eval_rollouts} fresh rollouts per candidate; searched plans: {cfg.search_best} per "
        f"meaning and regime, beam width {cfg.search_width}; closed-loop CRUX on {cfg.closed_draws} "
        f"episodes per task and regime with {cfg.closed_rollouts} rollouts per candidate per decision "
        f"(adaptive: {cfg.adaptive_draws} episodes, epsilon {cfg.closed_epsilon:g}, delta {cfg.delta:g}); {CI_METHODS}. CRUX scores by the "
        "true task (oracle): the paper's instructions have one reading. Closed-loop CRUX, `optimal` and `optimal_exact` are "
        "paired with `baseline_closed` on the same draws (CRUX on its episodes' draws), the other agents with `baseline`. `baseline_closed_slack` draws from the "
        "same evaluation streams with its longer horizon: it shares each draw's start offset and whether each of the "
        "first actions slips, not which move a slip takes, the pushes or the dynamics, so its difference from "
        "`baseline_closed` is only partly paired. `optimal` is the abstract model's optimal policy (M*_plan) for the "
        "true task run in MuJoCo on the fresh draws; `optimal_exact` is its exact value V*, the ceiling, given only "
        "where the abstract model knows the regime (slip and start noise); it bounds every agent within the "
        "horizon, not `baseline_closed_slack`, which has more actions. Under pushes the plan search, "
        "`abstract_best`, `optimal` and closed-loop CRUX's optimal candidate model the regime's slip and start "
        "noise alone (pushes ignored). Every success but `optimal_exact`'s is MuJoCo's.",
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
        "Against the ceiling: each agent's success minus V* (the optimal closed-loop value within the horizon in the "
        "abstract model, exact), paired over tasks, in the regimes the abstract model knows; closed-loop CRUX on its "
        "episodes, the others on the fresh draws. Beside it, the agent minus the optimal policy run in MuJoCo on "
        "the same draws, which takes out how lucky those draws were (closed-loop CRUX's episodes are few):",
        "",
        "| Regime | Agent | Success | V* | Agent - V* [95 % CI] | Agent - optimal policy, same draws [95 % CI] "
        "| Draws / task |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in ceiling:
        lines.append(
            f"| {row['regime']} | {row['agent']} | {row['success']:.4f} | {row['v_star']:.4f} | "
            f"{row['diff_vs_v_star']:+.4f} [{row['ci95'][0]:+.4f}, {row['ci95'][1]:+.4f}] | "
            f"{row['diff_vs_optimal_same_draws']:+.4f} [{row['optimal_ci95'][0]:+.4f}, {row['optimal_ci95'][1]:+.4f}] "
            f"| {row['draws_per_task']} |"
        )
    lines += [
        "",
        "Where physics matters: among the same candidates (`crux_searched`'s), the plan MuJoCo rollouts select against "
        "the plan the abstract model ranks best (its slip and start noise; pushes ignored), paired over tasks on the "
        "same fresh draws:",
        "",
        "| Regime | Model knows it | Rollouts choose | Abstract model ranks | Rollouts - model [95 % CI] | Chose differently |",
        "|---|---|---|---|---|---|",
    ]
    for row in physics:
        lines.append(
            f"| {row['regime']} | {'yes' if row['abstract_model_knows'] else 'no'} | {row['rollouts_choose']:.4f} | "
            f"{row['abstract_model_ranks']:.4f} | {row['difference']:+.4f} [{row['ci95'][0]:+.4f}, {row['ci95'][1]:+.4f}] "
            f"| {row['chose_differently']:.3f} |"
        )
    a0 = allocation[0]
    lines += [
        "",
        f"Adaptive allocation (successive elimination) against uniform allocation at the same epsilon = {cfg.epsilon:g} "
        f"and delta = {cfg.delta:g}, over CRUX's candidates with decompositions. The epsilon-check: a choice is "
        "eps-suboptimal where the best candidate's success exceeds the chosen one's by more than epsilon. "
        "*Fresh*: by the fresh estimates (M draws each, the best the largest of them); it detects a true shortfall "
        f"of {a0['fresh_detects_80_eps']:.3f} at epsilon {cfg.epsilon:g} (of {a0['fresh_detects_80_strict']:.3f} at "
        f"{STRICT_EPSILON:g}) with 80 % probability, and the largest of many noisy estimates raises false alarms. "
        "*Exact*: by exact values in the abstract model, in the regimes it knows (— where it does not); "
        f"the uniform choice is `crux_decompose`'s (N = {cfg.selection_rollouts} each):",
        "",
        f"| Regime | Adaptive rollouts | Uniform rollouts | Ratio | Fresh eps-suboptimal (eps {cfg.epsilon:g}) | "
        f"Fresh, eps {STRICT_EPSILON:g} | Exact shortfall adaptive / uniform | Exact eps-suboptimal adaptive / uniform | "
        f"Exact, eps {STRICT_EPSILON:g}, adaptive / uniform |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in allocation:
        lines.append(
            f"| {row['regime']} | {row['adaptive_rollouts']:.0f} | {row['uniform_rollouts']:.0f} | {row['ratio']:.1f} "
            f"| {row['eps_suboptimal_rate']:.3f} | {row['fresh_strict_suboptimal_adaptive']:.3f} "
            f"| {_opt(row['exact_shortfall_adaptive'], '.4f')} / {_opt(row['exact_shortfall_uniform'], '.4f')} "
            f"| {_opt(row['exact_eps_suboptimal_adaptive'])} / {_opt(row['exact_eps_suboptimal_uniform'])} "
            f"| {_opt(row['exact_strict_suboptimal_adaptive'])} / {_opt(row['exact_strict_suboptimal_uniform'])} |"
        )
    return "\n".join(lines) + "\n"


def figure(path: Path, table: list[dict]) -> None:
    """(a) robust success against p_slip per agent, V* as a ceiling; (b) the moderate regime, V* as a line."""
    plt, fig, (ax_a, ax_b) = two_panels()
    agents = [a for a in STUDY_AGENTS if a != "optimal_exact"]
    colours = dict(zip(agents, plt.get_cmap("tab20").colors[::2] + plt.get_cmap("tab20").colors[1::2]))
    sweep_panel(ax_a, table, agents, colours, alpha=0.12, legend_size=6)
    ceiling = sorted(
        (r for r in table if r["agent"] == "optimal_exact" and r["regime"].startswith("sweep_")),
        key=lambda r: r["p_slip"],
    )
    if ceiling:
        ax_a.plot(
            [r["p_slip"] for r in ceiling], [r["robust_success"] for r in ceiling], "k--", lw=1.5, label="V* (ceiling)"
        )
        ax_a.legend(fontsize=6)
    mod = [next(r for r in table if r["agent"] == a and r["regime"] == "moderate") for a in agents]
    ax_b.bar(range(len(mod)), [r["robust_success"] for r in mod], color=[colours[a] for a in agents])
    ax_b.errorbar(
        range(len(mod)),
        [r["robust_success"] for r in mod],
        yerr=[[r["robust_success"] - r["ci95"][0] for r in mod], [r["ci95"][1] - r["robust_success"] for r in mod]],
        fmt="none",
        color="black",
        capsize=3,
    )
    v_star = next(
        (r["robust_success"] for r in table if r["agent"] == "optimal_exact" and r["regime"] == "moderate"), None
    )
    if v_star is not None:
        ax_b.axhline(v_star, color="black", ls="--", lw=1.2)
        ax_b.text(len(mod) - 0.5, v_star + 0.015, f"V* {v_star:.3f}", ha="right", fontsize=7)
    ax_b.set_xticks(range(len(mod)), agents, rotation=35, ha="right", fontsize=7)
    ax_b.set(ylim=(0, 1.05), ylabel="robust success", title="(b) moderate regime")
    save_png(plt, fig, path)


def write_robustness_reports(out: Path, cfg: RobustnessConfig, rows: list[RobustnessOutcome]) -> list[dict]:
    """``robustness``, ``ceiling``, ``physics`` and ``allocation`` (``.json``, ``.csv``; ``robustness.md`` holds them
    all) and ``robustness.png`` in ``out``."""
    table, allocation = summary_rows(cfg, rows), allocation_rows(cfg, rows)
    ceiling, physics = ceiling_rows(cfg, rows), physics_rows(cfg, rows)
    write_table(out, "robustness", table, summary_md(cfg, table, allocation, ceiling, physics))
    write_table(out, "allocation", allocation)
    write_table(out, "ceiling", ceiling)
    write_table(out, "physics", physics)
    figure(out / "robustness.png", table)
    return table

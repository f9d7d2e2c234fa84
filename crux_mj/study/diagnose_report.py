"""The diagnosis's report: pure functions of the task lines, written as ``diagnose.{json,csv,md,png}``.

* :func:`hybrid_rows`: per family, regime and subset S, ε_task(S) in MuJoCo and exactly, each
  module's ε with its count, the union of the events, Theorem 1 as the paper states it and as it
  holds (:func:`~crux_mj.modules.events.theorem1_bound`), and the failure labels;
* :func:`monotonicity_rows`: Assumption 1 on the 65 pairs S ⊊ T, paired over tasks;
* :func:`curve_rows`: the world model against |D|;
* :func:`tree_rows`: Theorem 2's attributable failure against L·ε̄;
* :func:`ideal_rows`: the ideal agent in MuJoCo against 1 - V*(ψ*).

Every rate has its count and sample size beside it; ``diagnose.json`` holds every row.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.files import dumps, write_atomic
from ..modules import MODULES, comparable_pairs, subset_name, subsets, theorem1_bound
from .failures import LABELS, PHYSICS
from .report import csv_text
from .stats import CI_METHODS, MeanCI, difference_ci, success_ci, t95

#: Assumption 1's verdicts on a pair: the paired increase's CI above 0 (a violation), or its mean above 0 only.
VIOLATED, POINT = "violated", "mean above 0"


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 6)


def _ci(ci: MeanCI) -> list[float]:
    return [_r(ci.lo), _r(ci.hi)]


def bounded_ci(values, low: float, high: float) -> MeanCI:
    """Mean and 95 % Student t interval over tasks of values in [low, high], cut to it."""
    x = np.asarray(values, dtype=np.float64)
    mean = float(x.mean())
    if x.size < 2:
        return MeanCI(mean, mean, mean, int(x.size))
    half = t95(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return MeanCI(mean, max(low, mean - half), min(high, mean + half), int(x.size))


def _per_task(rows, regime: str, family: str, subset: str) -> dict[str, np.ndarray]:
    """One agent's per-task figures: MuJoCo failure share, exact failure, events, the ideal's failure, label counts."""
    fail, exact, events, ideal, labels, draws, parts = [], [], [], [], [], [], []
    for row in rows:
        r = row.data["regimes"][regime]
        agent = r["agents"][family][subset]
        policy = r["policies"][agent["policy"]]
        m = row.data["draws"]
        fail.append(1.0 - policy["successes"] / m)
        exact.append(1.0 - policy["exact"])
        events.append(agent["events"])
        parts.append(agent["world_parts"])
        ideal.append(1.0 - r["yardsticks"]["best_for_subgoals"])
        failures = m - policy["successes"]
        if agent["events"][0]:  # a misread goal: whatever the trace shows, the agent pursued another task
            counts = {"misread": failures}
        else:
            counts = dict(policy["labels"])
        labels.append(counts)
        draws.append(m)
    return {
        "fail": np.array(fail),
        "exact": np.array(exact),
        "events": np.array(events, dtype=np.int64).reshape(-1, len(MODULES)),
        "ideal": np.array(ideal),
        "labels": labels,
        "draws": np.array(draws),
        "world_parts": np.array(parts, dtype=np.int64).reshape(-1, 2),
    }


def hybrid_rows(cfg, rows) -> list[dict]:
    """Per family, regime and subset S: the figures of the module docstring."""
    out = []
    tau = cfg.tolerance
    for regime in cfg.regimes():
        for family in rows[0].data["regimes"][regime]["agents"]:
            for s in subsets():
                name = subset_name(s)
                t = _per_task(rows, regime, family, name)
                n = len(rows)
                module = {}
                for i, m in enumerate(MODULES):
                    k = int(t["events"][:, i].sum())
                    ci = success_ci(t["events"][:, i].astype(float))
                    module[m] = {"count": k, "tasks": n, "eps": _r(ci.mean), "ci95": _ci(ci)}
                module["world"]["for_goal"] = int(t["world_parts"][:, 0].sum())  # the part of E_world
                module["world"]["for_agent"] = int(t["world_parts"][:, 1].sum())
                total = float(sum(module[m]["eps"] for m in MODULES))
                any_error = t["events"].any(axis=1).astype(float)
                union = success_ci(any_error)
                task_ci, exact_ci = success_ci(t["fail"]), success_ci(t["exact"])
                stated = bounded_ci(t["events"].sum(axis=1) - t["fail"], -1.0, 4.0)
                per_task_bound = theorem1_bound(t["events"].sum(axis=1), t["ideal"], tau)
                corrected = bounded_ci(per_task_bound - t["fail"], -1.0, 5.0)
                exact_slack = float((per_task_bound - t["exact"]).mean())
                counts: dict[str, int] = {}
                for c in t["labels"]:
                    for label, v in c.items():
                        counts[label] = counts.get(label, 0) + int(v)
                failures = round(float((t["fail"] * t["draws"]).sum()))
                out.append(
                    {
                        "family": family,
                        "regime": regime,
                        "subset": name,
                        "ideal_modules": len(s),
                        "tasks": n,
                        "draws_per_task": int(t["draws"][0]),
                        "eps_task": _r(task_ci.mean),
                        "eps_task_ci95": _ci(task_ci),
                        "eps_task_exact": _r(exact_ci.mean),
                        "eps_task_exact_ci95": _ci(exact_ci),
                        "failures": failures,
                        "module_eps": module,
                        "sum_eps": _r(total),
                        "union_eps": _r(union.mean),
                        "union_count": int(any_error.sum()),
                        "vacuous": total >= 1.0,
                        "theorem1_stated_slack": _r(stated.mean),
                        "theorem1_stated_slack_ci95": _ci(stated),
                        "theorem1_stated_violated": stated.hi < 0.0,
                        "ideal_failure": _r(float(t["ideal"].mean())),
                        "theorem1_bound": _r(theorem1_bound(total, float(t["ideal"].mean()), tau)),
                        "theorem1_slack": _r(corrected.mean),
                        "theorem1_slack_ci95": _ci(corrected),
                        "theorem1_slack_exact": _r(exact_slack),
                        "theorem1_violated": corrected.hi < 0.0,
                        "labels": {label: counts.get(label, 0) for label in (*LABELS, PHYSICS) if label in counts},
                    }
                )
    return out


def monotonicity_rows(cfg, rows) -> list[dict]:
    """Assumption 1 on every pair S ⊊ T, per family and regime: ε_task(T) - ε_task(S), paired over tasks."""
    out = []
    for regime in cfg.regimes():
        for family in rows[0].data["regimes"][regime]["agents"]:
            per = {subset_name(s): _per_task(rows, regime, family, subset_name(s)) for s in subsets()}
            for s, t in comparable_pairs():
                a, b = per[subset_name(s)], per[subset_name(t)]
                mc = difference_ci(b["fail"] - a["fail"])
                ex = difference_ci(b["exact"] - a["exact"])
                verdict = VIOLATED if mc.lo > 0.0 else POINT if mc.mean > 0.0 else "holds"
                exact_verdict = VIOLATED if ex.lo > 0.0 else POINT if ex.mean > 1e-9 else "holds"
                out.append(
                    {
                        "family": family,
                        "regime": regime,
                        "S": subset_name(s),
                        "T": subset_name(t),
                        "tasks": len(rows),
                        "increase": _r(mc.mean),
                        "increase_ci95": _ci(mc),
                        "verdict": verdict,
                        "increase_exact": _r(ex.mean),
                        "increase_exact_ci95": _ci(ex),
                        "verdict_exact": exact_verdict,
                        "tasks_worse_exact": int(((b["exact"] - a["exact"]) > 1e-9).sum()),
                    }
                )
    return out


def curve_rows(cfg, rows) -> list[dict]:
    """The world model from data: per regime and |D|, the estimates, ε_world and the success of the agent
    that is ideal but for its learned world model."""
    out = []
    for regime, noise in cfg.regimes().items():
        for size in cfg.log_sizes():
            cells = [row.data["regimes"][regime]["curve"][str(size)] for row in rows]
            policies = [row.data["regimes"][regime]["policies"] for row in rows]
            m = rows[0].data["draws"]
            ok = np.array([p[c["policy"]]["successes"] / m for p, c in zip(policies, cells)])
            exact = np.array([p[c["policy"]]["exact"] for p, c in zip(policies, cells)])
            world = np.array([c["events"][2] for c in cells], dtype=float)
            has_p = [c for c in cells if c["p_hat"] is not None]
            has_r = [c for c in cells if c["r_hat"] is not None]
            ideal = np.array([row.data["regimes"][regime]["yardsticks"]["best_for_subgoals"] for row in rows])
            w, s, e = success_ci(world), success_ci(ok), success_ci(exact)
            out.append(
                {
                    "regime": regime,
                    "p_slip": noise.p_slip,
                    "start_radius": noise.start_radius,
                    "transitions": size,
                    "tasks": len(rows),
                    "p_hat_mean": _r(np.mean([c["p_hat"] for c in has_p])) if has_p else None,
                    "p_ci95_mean": [_r(np.mean([c["p_ci95"][i] for c in has_p])) for i in (0, 1)] if has_p else None,
                    "p_ci_covers": int(sum(c["p_ci95"][0] <= noise.p_slip <= c["p_ci95"][1] for c in has_p)),
                    "trials_mean": _r(np.mean([c["trials"] for c in cells])),
                    "r_hat_right": int(sum(c["r_hat"] == noise.start_radius for c in has_r)),
                    "r_ci_covers": int(sum(c["r_ci95"][0] <= noise.start_radius <= c["r_ci95"][1] for c in has_r)),
                    "starts_mean": _r(np.mean([c["starts"] for c in cells])),
                    "estimated": len(has_p),
                    "eps_world": _r(w.mean),
                    "eps_world_count": int(world.sum()),
                    "eps_world_ci95": _ci(w),
                    "robust_success": _r(s.mean),
                    "robust_success_ci95": _ci(s),
                    "exact_success": _r(e.mean),
                    "exact_success_ci95": _ci(e),
                    "ideal_success": _r(float(ideal.mean())),
                    "draws_per_task": m,
                }
            )
    return out


def tree_rows(cfg, rows) -> list[dict]:
    """Theorem 2 per rate, node set and L: the failure attributable to decomposition against L·ε̄."""
    out = []
    records = [t for row in rows for t in row.data["trees"]]
    for rate in cfg.tree_rates:
        for nodes in ("leaves", "all"):
            for leaves in range(2, cfg.tree_max_leaves + 1):
                mine = [t for t in records if t["leaves"] == leaves]
                pairs = [(t, next(v for v in t["variants"] if v["rate"] == rate and v["nodes"] == nodes)) for t in mine]
                mc = np.array([(t["ideal"]["successes"] - v["successes"]) / t["draws"] for t, v in pairs])
                ex = np.array([t["ideal"]["exact"] - v["exact"] for t, v in pairs])
                wrong = np.array([v["mislabelled"] for _, v in pairs])
                steps = len(mine[0]["steps"])
                places = leaves + (steps if nodes == "all" and steps > 1 else 0)
                a, e = difference_ci(mc), difference_ci(ex)
                fail_ideal = success_ci([1.0 - t["ideal"]["successes"] / t["draws"] for t in mine])
                out.append(
                    {
                        "rate": rate,
                        "nodes": nodes,
                        "leaves": leaves,
                        "places": places,
                        "tree_tasks": len(pairs),
                        "draws_per_tree_task": int(mine[0]["draws"]),
                        "mislabelled_tasks": int((wrong > 0).sum()),
                        "mislabelled_nodes": int(wrong.sum()),
                        "attributable": _r(a.mean),
                        "attributable_ci95": _ci(a),
                        "attributable_exact": _r(e.mean),
                        "attributable_exact_ci95": _ci(e),
                        "bound": _r(leaves * rate),
                        "any_mislabel_probability": _r(1.0 - (1.0 - rate) ** places),
                        "ideal_failure": _r(fail_ideal.mean),
                        "ideal_failure_ci95": _ci(fail_ideal),
                        "bound_violated": a.lo > leaves * rate,
                        "tightness": _r(a.mean / (leaves * rate)),
                    }
                )
    return out


def ideal_rows(cfg, rows) -> list[dict]:
    """The ideal agent per regime: MuJoCo's failure share against 1 - V*(ψ*), paired over tasks."""
    out = []
    for regime in cfg.regimes():
        name = subset_name(MODULES)
        family = next(iter(rows[0].data["regimes"][regime]["agents"]))
        t = _per_task(rows, regime, family, name)
        d = difference_ci(t["fail"] - t["exact"])
        m = t["draws"].astype(float)
        sd = math.sqrt(float((m * t["exact"] * (1.0 - t["exact"])).sum()))
        z = float(((t["fail"] - t["exact"]) * m).sum()) / sd if sd > 0 else 0.0
        out.append(
            {
                "regime": regime,
                "tasks": len(rows),
                "draws_per_task": int(t["draws"][0]),
                "eps_task": _r(float(t["fail"].mean())),
                "eps_task_exact": _r(float(t["exact"].mean())),
                "one_minus_v_star": _r(float(t["ideal"].mean())),
                "difference": _r(d.mean),
                "difference_ci95": _ci(d),
                "z_binomial": _r(z),
                "module_errors": int(t["events"].sum()),
                "grid_disagreements": int(
                    sum(p["grid_disagrees"] for row in rows for p in row.data["regimes"][regime]["policies"])
                ),
                "episodes": int(sum(len(row.data["regimes"][regime]["policies"]) for row in rows) * t["draws"][0]),
            }
        )
    return out


# ---- Markdown ---------------------------------------------------------------------------------
DEFINITIONS = """\
**Definitions** (per task; exact in the abstract model, which predicts MuJoCo within sampling error).
φ̂, ψ̂, M̂, π are the agent's goal, subgoal sequence, world model and policy; φ*, M the true task and model;
ψ* = M*_sub(φ*), the visit sequence of highest V* that satisfies φ*; τ = {tau}.
- **E_goal**: φ̂ ≢ φ* (their automata on the layout accept different traces).
- **E_sub**: ψ̂ does not imply φ*, or V*_M(ψ̂) < V*_M(ψ*) − τ.
- **E_world**: |V*_M̂(φ*) − V*_M(φ*)| > τ, or M̂'s optimal policy for φ* falls more than τ short on M (the issue's
  definition, "for φ*"); or M̂ mispredicts the agent: |value_M̂(π; ψ̂) − value_M(π; ψ̂)| > τ or |V*_M̂(ψ̂) − V*_M(ψ̂)| > τ
  ("for the agent"; without it the paper's open-loop baseline, optimal on its noise-free model, would fail with no module in error).
- **E_plan**: value_M̂(π; ψ̂) < V*_M̂(ψ̂) − τ.
- **E_fail**: the MuJoCo episode fails φ*.
ε_module is the share of tasks with the event (its count beside it); ε_task the mean over tasks of the share of failed
draws. **Theorem 1 as stated** is ε_task ≤ Σε; it cannot hold where the ideal agent fails (Σε = 0 there), because
the paper's proof bounds the second term of its Eq. 24 by ε_task where it needs ε_task(ideal). **Theorem 1 as it holds**
for these events is ε_task ≤ Σε + (1 − V*_M(ψ*)) + 4τ: with no event, value_M(π; φ*) ≥ V*_M(ψ*) − 4τ, and 1 − V*_M(ψ*)
is the ideal agent's failure for ψ* (its ε_task is at most that).
"""


def summary_md(cfg, hybrid, mono, curve, trees, ideal) -> str:
    """The report: the headline table, the ideal agent, Theorem 1, Assumption 1, labels, the world model, Theorem 2."""
    n, m = hybrid[0]["tasks"], hybrid[0]["draws_per_task"]
    lines = [
        "# Where agents fail: the four modules, their ideal versions, Theorems 1 and 2",
        "",
        f"{n} tasks of the speaker model (the ambiguity benchmark's), {m} MuJoCo draws per task and regime, the same "
        f"draws for every agent (paired). {CI_METHODS}.",
        "",
        DEFINITIONS.format(tau=cfg.tolerance),
        "Families (A^∅; A^S makes the modules in S ideal): **open**, the paper's baseline (first-mention parse, its BFS "
        "plan's order, a noise-free world, BFS open loop); **closed**, the reader's heaviest reading, its BFS plan's order, "
        f"a world learned from |D| = {cfg.family_transitions} MuJoCo transitions, the automaton closed loop; **searched**, "
        f"the heaviest reading, its BFS plan's order, the stated prior (p_slip {cfg.assume_p_slip:g}, radius "
        f"{cfg.assume_start_radius}), the best open-loop plan a beam of {cfg.search_width} finds in it. Ideal parts: φ*, "
        "M*_sub, the true model, the optimal policy.",
        "",
        "## The agents A^∅: ε per module (count of tasks), ε_task, Σε and Theorem 1",
        "",
        "| Family | Regime | ε_goal | ε_sub | ε_world | ε_plan | Σε | ε_task MuJoCo [95 % CI] | ε_task exact | "
        "Thm 1 as stated | 1 − V*(ψ*) | Thm 1 bound (Σε + 1 − V*(ψ*) + 4τ) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in (r for r in hybrid if r["subset"] == "{}"):
        lines.append(_headline(row))
    lines += [
        "",
        "Σε ≥ 1 makes the bound vacuous (marked *vacuous*); the open family is vacuous everywhere: its world model mispredicts "
        "its open-loop plan on nearly every task (and, once the world is made ideal, ε_plan takes its place: the open-loop "
        "plan is far from the optimum). The bound says something where Σε < 1, for the closed-loop family and the hybrids:",
        "",
        "| Family | Regime | S | ε_goal | ε_sub | ε_world | ε_plan | Σε | ε_task MuJoCo [95 % CI] | ε_task exact | bound | slack [95 % CI] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in hybrid:
        if not row["vacuous"] and row["subset"] != subset_name(MODULES):
            lines.append(_informative(row))
    stated_fail = [r for r in hybrid if r["theorem1_stated_violated"]]
    ideal_fail = [r for r in stated_fail if r["subset"] == subset_name(MODULES)]
    fail = [r for r in hybrid if r["theorem1_violated"]]
    lines += [
        "",
        f"Theorem 1 as stated (ε_task ≤ Σε) is violated, its slack's 95 % CI below 0, by {len(stated_fail)} of "
        f"{len(hybrid)} agents ({len(ideal_fail)} of them the ideal agent, whose Σε is 0 and whose ε_task is not); "
        f"Theorem 1 as it holds (ε_task ≤ Σε + 1 − V*(ψ*) + 4τ) by {len(fail)}"
        + (": " + ", ".join(f"{r['family']} {r['regime']} {r['subset']}" for r in fail) if fail else "")
        + ".",
        "",
        "## The ideal agent: MuJoCo against its exact value",
        "",
        "Its exact failure is 1 − its exact success for φ*, at most 1 − V*(ψ*) (φ* may hold where ψ* does not). "
        "The difference is MuJoCo's failure share minus the exact failure, paired over tasks; z is the failures' excess "
        "over the exact expectation in binomial standard deviations (|z| < 2 in 95 % of runs where the model holds); the "
        "last column counts the episodes, of every agent, where the grid replay's verdict differs from MuJoCo's.",
        "",
        "| Regime | tasks × draws | ε_task MuJoCo | ε_task exact | 1 − V*(ψ*) | MuJoCo − exact [95 % CI] | z | module errors | grid ≠ MuJoCo (of episodes) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in ideal:
        lines.append(
            f"| {r['regime']} | {r['tasks']} × {r['draws_per_task']} | {r['eps_task']:.4f} | {r['eps_task_exact']:.4f} | "
            f"{r['one_minus_v_star']:.4f} | "
            f"{r['difference']:+.4f} {_fmt_ci(r['difference_ci95'], 4)} | {r['z_binomial']:+.2f} | {r['module_errors']} | "
            f"{r['grid_disagreements']} (of {r['episodes']}) |"
        )
    lines += ["", "## Assumption 1 (monotonicity) on the 65 pairs S ⊊ T", ""]
    lines += _monotonicity_md(mono)
    lines += ["", "## Why the agents fail: failure labels (share of the failed episodes), of A^∅ and of A^{goal}", ""]
    lines += _labels_md(hybrid)
    lines += ["", "## The world model from data", ""]
    lines += _curve_md(curve)
    lines += ["", "## Theorem 2: tree-structured decompositions", ""]
    lines += _tree_md(cfg, trees)
    return "\n".join(lines) + "\n"


def _eps(cell: dict) -> str:
    return f"{cell['eps']:.3f} ({cell['count']})"


def _fmt_ci(ci, digits: int = 3) -> str:
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def _headline(row: dict) -> str:
    me = row["module_eps"]
    stated = "vacuous" if row["vacuous"] else ("violated" if row["theorem1_stated_violated"] else "holds")
    return (
        f"| {row['family']} | {row['regime']} | {_eps(me['goal'])} | {_eps(me['sub'])} | {_eps(me['world'])} | "
        f"{_eps(me['plan'])} | {row['sum_eps']:.3f} | {row['eps_task']:.3f} {_fmt_ci(row['eps_task_ci95'])} | "
        f"{row['eps_task_exact']:.3f} | {stated} | {row['ideal_failure']:.3f} | {row['theorem1_bound']:.3f} |"
    )


def _informative(row: dict) -> str:
    me = row["module_eps"]
    return (
        f"| {row['family']} | {row['regime']} | {row['subset']} | {_eps(me['goal'])} | {_eps(me['sub'])} | "
        f"{_eps(me['world'])} | {_eps(me['plan'])} | {row['sum_eps']:.3f} | {row['eps_task']:.3f} "
        f"{_fmt_ci(row['eps_task_ci95'])} | {row['eps_task_exact']:.3f} | {row['theorem1_bound']:.3f} | "
        f"{row['theorem1_slack']:+.3f} {_fmt_ci(row['theorem1_slack_ci95'])} |"
    )


def _monotonicity_md(mono: list[dict]) -> list[str]:
    n = len(mono)
    found = [r for r in mono if r["verdict"] == VIOLATED]
    exact_found = [r for r in mono if r["verdict_exact"] == VIOLATED]
    point = [r for r in mono if r["verdict_exact"] == POINT]
    lines = [
        f"{n} comparisons (65 pairs per family and regime). A violation: making the modules of T \\ S ideal *raises* ε_task, "
        "the paired increase's 95 % CI over tasks above 0. In MuJoCo: "
        f"{len(found)}; exactly (the abstract model, no sampling of draws): {len(exact_found)}; exact mean increase above 0 "
        f"but not significant: {len(point)}. At 95 % per comparison some false alarms are expected among {n}.",
        "",
    ]
    shown = sorted({(r["family"], r["regime"], r["S"], r["T"]) for r in found + exact_found})
    if shown:
        by = {(r["family"], r["regime"], r["S"], r["T"]): r for r in mono}
        lines += [
            "| Family | Regime | S | T | increase MuJoCo [95 % CI] | increase exact [95 % CI] | tasks worse (exact) |",
            "|---|---|---|---|---|---|---|",
        ]
        for key in shown:
            r = by[key]
            lines.append(
                f"| {r['family']} | {r['regime']} | {r['S']} | {r['T']} | {r['increase']:+.4f} {_fmt_ci(r['increase_ci95'], 4)} | "
                f"{r['increase_exact']:+.4f} {_fmt_ci(r['increase_exact_ci95'], 4)} | {r['tasks_worse_exact']} of {r['tasks']} |"
            )
    else:
        lines.append("No violation was found.")
    return lines


def _labels_md(hybrid: list[dict]) -> list[str]:
    names = (*LABELS, PHYSICS)
    lines = [
        "| Agent | Regime | failed episodes | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for row in (r for r in hybrid if r["subset"] in ("{}", "goal")):
        total = max(1, row["failures"])
        cells = [f"{row['labels'].get(label, 0) / total:.3f}" for label in names]
        agent = "A^∅" if row["subset"] == "{}" else "A^{goal}"
        lines.append(f"| {row['family']} {agent} | {row['regime']} | {row['failures']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Labels, the first that fits: misread (E_goal); start perturbation (no slip, and the policy succeeds from the nominal "
        "start); forbidden visit (φ* made impossible); wrong order (every object of a satisfying visit sequence entered); "
        "out of time while on course (the policy still under way at the horizon); missed goal (the policy ended without an "
        "object the task needs); physics (the grid replay of the draw disagrees with MuJoCo). Every hybrid's labels are "
        "in diagnose.json.",
    ]
    return lines


def _curve_md(curve: list[dict]) -> list[str]:
    lines = [
        "The agent ideal but for its world model, learned from the first |D| transitions of a MuJoCo log of the task "
        "(|D| = 0: the stated prior). p̂ with its mean Clopper–Pearson 95 % interval over tasks and how many intervals "
        "cover the true p_slip; r̂ right (and its likelihood-ratio set covering the true radius) on how many tasks:",
        "",
        "| Regime | |D| | p̂ (mean) [mean CI] | p CI covers | r̂ right | r set covers | ε_world (count) [95 % CI] | "
        "success MuJoCo [95 % CI] | exact | ideal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in curve:
        n = r["tasks"]
        p = "prior" if r["p_hat_mean"] is None else f"{r['p_hat_mean']:.3f} {_fmt_ci(r['p_ci95_mean'])}"
        lines.append(
            f"| {r['regime']} (p {r['p_slip']:g}, r {r['start_radius']}) | {r['transitions']} | {p} | "
            f"{r['p_ci_covers']} of {r['estimated']} | {r['r_hat_right']} of {r['estimated']} | {r['r_ci_covers']} of "
            f"{r['estimated']} | {r['eps_world']:.3f} ({r['eps_world_count']} of {n}) {_fmt_ci(r['eps_world_ci95'])} | "
            f"{r['robust_success']:.3f} {_fmt_ci(r['robust_success_ci95'])} | {r['exact_success']:.3f} | {r['ideal_success']:.3f} |"
        )
    return lines


def _tree_md(cfg, trees: list[dict]) -> list[str]:
    lines = [
        f'Tree tasks "A and B in any order, then C and D in any order, ..." of L leaves (horizon 2·(grid − 1)·L), regime '
        f"p_slip {cfg.tree.p_slip:g}, radius {cfg.tree.start_radius}; the agent ideal but for its decomposition, which "
        "mislabels each node at rate ε̄ (leaves only, or every node); the failure attributable to decomposition is its "
        "failure minus the ideal agent's on the same tree tasks and draws, against Theorem 2's L·ε̄ and against "
        "1 − (1 − ε̄)^places, the chance that some node is mislabelled:",
        "",
        "| ε̄ | nodes | L | tree tasks (mislabelled) | attributable MuJoCo [95 % CI] | exact | L·ε̄ | 1 − (1 − ε̄)^places | "
        "ideal failure | ratio to L·ε̄ |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in trees:
        flag = " **exceeds**" if r["bound_violated"] else ""
        lines.append(
            f"| {r['rate']:g} | {r['nodes']} | {r['leaves']} | {r['tree_tasks']} ({r['mislabelled_tasks']}) | "
            f"{r['attributable']:.3f} {_fmt_ci(r['attributable_ci95'])}{flag} | {r['attributable_exact']:.3f} | "
            f"{r['bound']:.3f} | {r['any_mislabel_probability']:.3f} | {r['ideal_failure']:.3f} | {r['tightness']:.2f} |"
        )
    return lines


# ---- the figure -----------------------------------------------------------------------------
def figure(path: Path, hybrid, curve, trees) -> None:
    """(a) ε_task of the 16 hybrids per family (moderate), (b) failure labels of A^∅, (c) the world model against |D|,
    (d) Theorem 2: attributable failure against L, with L·ε̄."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .figure import save_png

    fig, ((ax_a, ax_b), (ax_c, ax_d)) = plt.subplots(2, 2, figsize=(13, 9))
    colours = plt.get_cmap("tab10").colors
    regime0 = hybrid[0]["regime"]
    names = [subset_name(s) for s in subsets()]
    for i, family in enumerate(dict.fromkeys(r["family"] for r in hybrid)):
        rows = {r["subset"]: r for r in hybrid if r["family"] == family and r["regime"] == regime0}
        y = [rows[s]["eps_task"] for s in names]
        err = [
            [rows[s]["eps_task"] - rows[s]["eps_task_ci95"][0] for s in names],
            [rows[s]["eps_task_ci95"][1] - rows[s]["eps_task"] for s in names],
        ]
        ax_a.errorbar(
            np.arange(len(names)) + 0.15 * (i - 1),
            y,
            yerr=err,
            fmt="o",
            ms=4,
            color=colours[i],
            label=family,
            capsize=2,
        )
    ax_a.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax_a.set(ylabel="ε_task (MuJoCo)", title=f"(a) ε_task of the hybrids A^S ({regime0})", ylim=(-0.02, 1.02))
    ax_a.legend(fontsize=8)
    ax_a.grid(alpha=0.3)

    labels = (*LABELS, PHYSICS)
    bars = [r for r in hybrid if r["subset"] == "{}"]
    bottom = np.zeros(len(bars))
    for j, label in enumerate(labels):
        share = np.array([r["labels"].get(label, 0) / max(1, r["failures"]) for r in bars])
        ax_b.bar(range(len(bars)), share, bottom=bottom, color=plt.get_cmap("Set2").colors[j % 8], label=label)
        bottom += share
    ax_b.set_xticks(
        range(len(bars)), [f"{r['family']}\n{r['regime']}" for r in bars], rotation=60, ha="right", fontsize=7
    )
    ax_b.set(
        ylabel="share of failed episodes", title="(b) why A^∅ fails (labels of its failed episodes)", ylim=(0, 1.3)
    )
    ax_b.legend(fontsize=7, loc="upper center", ncol=4)

    for i, regime in enumerate(dict.fromkeys(r["regime"] for r in curve)):
        rows = [r for r in curve if r["regime"] == regime]
        x = [max(r["transitions"], 1) for r in rows]
        ax_c.plot(x, [r["eps_world"] for r in rows], "o--", color=colours[i], label=f"ε_world, {regime}")
        ax_c.plot(x, [r["robust_success"] for r in rows], "s-", color=colours[i], label=f"success, {regime}")
        ax_c.fill_between(
            x,
            [r["robust_success_ci95"][0] for r in rows],
            [r["robust_success_ci95"][1] for r in rows],
            color=colours[i],
            alpha=0.12,
        )
    ax_c.set_xscale("log")
    ax_c.set(
        xlabel="|D| transitions (1 = the prior, no data)",
        ylabel="ε_world / success",
        title="(c) the world model from data",
        ylim=(-0.02, 1.02),
    )
    ax_c.legend(fontsize=6, ncol=2)
    ax_c.grid(alpha=0.3)

    k = 0
    for rate in dict.fromkeys(r["rate"] for r in trees):
        for nodes, style in (("leaves", "o-"), ("all", "^:")):
            rows = [r for r in trees if r["rate"] == rate and r["nodes"] == nodes]
            x = [r["leaves"] for r in rows]
            ax_d.errorbar(
                x,
                [r["attributable"] for r in rows],
                yerr=[
                    [r["attributable"] - r["attributable_ci95"][0] for r in rows],
                    [r["attributable_ci95"][1] - r["attributable"] for r in rows],
                ],
                fmt=style,
                color=colours[k],
                capsize=2,
                label=f"ε̄ {rate:g}, {nodes}",
            )
            k += 1
        xs = np.arange(2, max(r["leaves"] for r in trees) + 1)
        ax_d.plot(xs, xs * rate, "k--", lw=1, alpha=0.6)
        ax_d.text(xs[-1], min(xs[-1] * rate, 1.05), f"L·{rate:g}", fontsize=7, va="bottom", ha="right")
    ax_d.set_xticks(range(2, max(r["leaves"] for r in trees) + 1))
    ax_d.set(
        xlabel="leaves L",
        ylabel="failure attributable to decomposition",
        title="(d) Theorem 2: attributable failure against L·ε̄",
        ylim=(-0.05, 1.1),
    )
    ax_d.legend(fontsize=7)
    ax_d.grid(alpha=0.3)
    save_png(plt, fig, path)


def _flat(row: dict) -> dict:
    """A hybrid row for the CSV: the module figures spread into columns."""
    out = {k: v for k, v in row.items() if k not in ("module_eps", "labels")}
    for m, cell in row["module_eps"].items():
        out[f"eps_{m}"], out[f"count_{m}"] = cell["eps"], cell["count"]
    for label in (*LABELS, PHYSICS):
        out[f"label_{label.replace(' ', '_')}"] = row["labels"].get(label, 0)
    return out


def write_diagnose_reports(out: Path, cfg, rows) -> dict:
    """``diagnose.json`` (every table), ``diagnose.csv`` (the hybrids), ``diagnose.md`` and ``diagnose.png`` in ``out``."""
    rows = sorted(rows, key=lambda r: r.task)
    hybrid, mono = hybrid_rows(cfg, rows), monotonicity_rows(cfg, rows)
    curve, trees, ideal = curve_rows(cfg, rows), tree_rows(cfg, rows), ideal_rows(cfg, rows)
    report = {
        "tolerance": cfg.tolerance,
        "hybrids": hybrid,
        "monotonicity": mono,
        "world_curve": curve,
        "theorem2": trees,
        "ideal": ideal,
    }
    write_atomic(out / "diagnose.json", dumps(report))
    write_atomic(out / "diagnose.csv", csv_text([_flat(r) for r in hybrid]))
    write_atomic(out / "diagnose.md", summary_md(cfg, hybrid, mono, curve, trees, ideal))
    figure(out / "diagnose.png", hybrid, curve, trees)
    return report

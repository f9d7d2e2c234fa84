"""Tables and paired differences from a reproduction's task outcomes: pure functions of the records.

:func:`write_reports` writes them (JSON rows, CSV, Markdown), Figure 1 and the sweep's recording.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..agents.decision import hoeffding_gap
from ..config import AGENTS
from ..io.files import dumps, write_atomic
from ..io.sweep_recording import SweepPoint, record_sweep
from .figure import PAPER_TABLE2, figure1
from .protocol import TaskOutcome
from .stats import CI_METHODS, MeanCI, difference_ci, success_ci

#: The paper's Table 1: regime -> (baseline robust, CRUX robust); clean success is 1.000 for both.
PAPER_TABLE1 = {"moderate": (0.032, 0.054), "more": (0.011, 0.019)}
#: The paper's 95 % CIs of Table 1, moderate regime only.
PAPER_TABLE1_CI = {"moderate": ((0.024, 0.039), (0.042, 0.065))}


@dataclass(frozen=True)
class RegimeSummary:
    """Per-regime aggregates over tasks."""

    name: str
    p_slip: float
    start_radius: int
    clean: dict[str, MeanCI]
    robust: dict[str, MeanCI]
    paired: MeanCI
    non_base_rate: float
    selection_estimate_chosen: float
    regret: MeanCI
    regret_above_gap: float
    gap: float
    tasks: int
    closed_loop: MeanCI | None
    optimal: MeanCI | None = None
    v_star: MeanCI | None = None


def summarise(cfg, rows: list[TaskOutcome]) -> dict[str, RegimeSummary]:
    """Aggregate every regime over the finished tasks."""
    m, n = cfg.eval_rollouts, cfg.selection_rollouts
    out = {}
    for name, noise in cfg.regimes().items():
        per = [r.regimes[name] for r in rows]
        fresh = [np.array(p.fresh_successes) / m for p in per]
        chosen = np.array([p.chosen for p in per])
        base = np.array([f[0] for f in fresh])
        crux = np.array([f[c] for f, c in zip(fresh, chosen)])
        best = np.array([f.max() for f in fresh])
        gaps = np.array([hoeffding_gap(len(f), n, cfg.delta) for f in fresh])
        sel = np.array([p.selection_successes[p.chosen] / n for p in per])
        closed = [p.closed_loop_successes for p in per]
        optimal = [p.optimal_successes for p in per]
        v_star = [p.v_star for p in per]
        out[name] = RegimeSummary(
            name=name,
            p_slip=noise.p_slip,
            start_radius=noise.start_radius,
            clean={
                "baseline": success_ci([float(p.baseline_clean) for p in per]),
                "crux": success_ci([float(p.crux_clean) for p in per]),
            },
            robust={"baseline": success_ci(base), "crux": success_ci(crux)},
            paired=difference_ci(crux - base),
            non_base_rate=float(np.mean(chosen != 0)),
            selection_estimate_chosen=float(sel.mean()),
            regret=difference_ci(best - crux),
            regret_above_gap=float(np.mean(best - crux > gaps)),
            gap=float(gaps.max()),
            tasks=len(per),
            closed_loop=None if any(c is None for c in closed) else success_ci(np.array(closed) / m),
            optimal=None if any(c is None for c in optimal) else success_ci(np.array(optimal) / m),
            # a probability summed in floating point may pass 1 in its last bit
            v_star=None if any(v is None for v in v_star) else success_ci(np.clip(v_star, 0.0, 1.0)),
        )
    return out


def _r(x: float) -> float:
    """Round for the results files (stable text, no float noise)."""
    return round(float(x), 6)


def table1_rows(s: dict[str, RegimeSummary]) -> list[dict]:
    """Table 1 as JSON rows."""
    rows = []
    for regime in ("moderate", "more"):
        r = s[regime]
        for agent in AGENTS:
            ci = r.robust[agent]
            rows.append(
                {
                    "regime": regime,
                    "agent": agent,
                    "p_slip": r.p_slip,
                    "start_radius": r.start_radius,
                    "clean_success": _r(r.clean[agent].mean),
                    "robust_success": _r(ci.mean),
                    "ci95": [_r(ci.lo), _r(ci.hi)],
                    "tasks": r.tasks,
                }
            )
    return rows


def _robust_row(r: RegimeSummary, agent: str, ci: MeanCI, **leading) -> dict:
    """One (regime, agent) row of robust success with its CI."""
    return {
        **leading,
        "p_slip": r.p_slip,
        "start_radius": r.start_radius,
        "agent": agent,
        "robust_success": _r(ci.mean),
        "ci95": [_r(ci.lo), _r(ci.hi)],
        "tasks": r.tasks,
    }


def table2_rows(cfg, s: dict[str, RegimeSummary]) -> list[dict]:
    """Table 2 as JSON rows."""
    return [
        _robust_row(s[f"sweep_{p:.2f}"], agent, s[f"sweep_{p:.2f}"].robust[agent])
        for p in cfg.sweep_p_slips
        for agent in AGENTS
    ]


def paired_rows(s: dict[str, RegimeSummary]) -> list[dict]:
    """CRUX - baseline per regime, with CRUX's selection diagnostics."""
    return [
        {
            "regime": r.name,
            "p_slip": r.p_slip,
            "start_radius": r.start_radius,
            "difference": _r(r.paired.mean),
            "ci95": [_r(r.paired.lo), _r(r.paired.hi)],
            "crux_chose_non_base": _r(r.non_base_rate),
            "selection_estimate_of_chosen": _r(r.selection_estimate_chosen),
            "fresh_estimate_of_chosen": _r(r.robust["crux"].mean),
            "regret_vs_best_candidate": _r(r.regret.mean),
            "regret_above_theorem3_gap": _r(r.regret_above_gap),
            "theorem3_gap": _r(r.gap),
            "tasks": r.tasks,
        }
        for r in s.values()
    ]


#: The extension table's agents, in its column order.
EXTENSION_AGENTS = (
    "baseline (open loop)",
    "crux (open loop)",
    "baseline (closed loop)",
    "optimal policy (MuJoCo)",
    "optimal, exact (V*)",
)
EXTENSION_HEADERS = (
    "Baseline open loop",
    "CRUX open loop",
    "Baseline closed loop",
    "Optimal policy in MuJoCo",
    "Optimal, exact (V*)",
)


def extension_rows(s: dict[str, RegimeSummary]) -> list[dict]:
    """The baseline's plan open loop (paper) and closed loop (extension), the optimal policy in MuJoCo and its exact
    value V* (where the regime has one), per regime."""
    rows = []
    for r in s.values():
        if r.closed_loop is None:
            continue
        variants = zip(EXTENSION_AGENTS, (r.robust["baseline"], r.robust["crux"], r.closed_loop, r.optimal, r.v_star))
        rows += [_robust_row(r, agent, ci, regime=r.name) for agent, ci in variants if ci is not None]
    return rows


def extension_md(rows: list[dict]) -> str:
    """Open-loop agents against the closed-loop baseline and the optimal policy, V* the ceiling."""
    by = {(r["regime"], r["agent"]): r for r in rows}
    lines = [
        "# Extension: closing the loop, and the ceiling",
        "",
        "The paper's policies are open-loop action sequences. Here the baseline's plan is also executed closed loop:",
        "before every action it re-plans (BFS) from the agent's physical cell to its next unvisited subgoal,",
        "under the same slip noise and on the same fresh noise draws. The optimal policy is the paper's M*_plan:",
        "the closed-loop policy of highest success for the true task within the horizon in the abstract model",
        "(the discrete slip-and-start model, by dynamic programming), run in MuJoCo on the same draws by its move",
        "table; V* is its exact value there, the best any policy can do, beside MuJoCo's estimate of it.",
        "",
        "| Regime | p_slip, r | " + " | ".join(EXTENSION_HEADERS) + " |",
        "|---|---|" + "---|" * len(EXTENSION_AGENTS),
    ]
    for regime in dict.fromkeys(r["regime"] for r in rows):
        cells = [by.get((regime, agent)) for agent in EXTENSION_AGENTS]
        o = cells[0]
        text = [f"{c['robust_success']:.3f} {_ci(c['ci95'])}" if c is not None else "—" for c in cells]
        lines.append(f"| {regime} | {o['p_slip']}, {o['start_radius']} | " + " | ".join(text) + " |")
    lines += [
        "",
        f"{CI_METHODS}. —: the regime pushes the agent or varies its dynamics, which the abstract model does not know.",
    ]
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict]) -> str:
    """Rows as CSV, a list value as ``a;b``."""
    buf = io.StringIO()
    flat = [{k: (f"{v[0]};{v[1]}" if isinstance(v, list) else v) for k, v in row.items()} for row in rows]
    writer = csv.DictWriter(buf, fieldnames=list(flat[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(flat)
    return buf.getvalue()


def write_table(out: Path, name: str, rows: list[dict], md: str | None = None) -> None:
    """``name.json`` and ``name.csv`` of ``rows`` in ``out``, and ``name.md`` if given, each written atomically."""
    write_atomic(out / f"{name}.json", dumps(rows))
    write_atomic(out / f"{name}.csv", csv_text(rows))
    if md is not None:
        write_atomic(out / f"{name}.md", md)


def _ci(ci: list[float], digits: int = 3) -> str:
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def table1_md(rows: list[dict], paired: list[dict]) -> str:
    """Table 1 laid out like the paper's, with the paper's values beside ours."""
    by = {(r["regime"], r["agent"]): r for r in rows}
    pd = {p["regime"]: p for p in paired}
    lines = [
        "# Table 1: clean and robust success",
        "",
        "| Regime | p_slip, r | Clean baseline | Clean CRUX | Robust baseline | Robust CRUX | CRUX - baseline (paired) | Paper robust baseline / CRUX |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for regime in ("moderate", "more"):
        b, c, p = by[(regime, "baseline")], by[(regime, "crux")], pd[regime]
        paper = PAPER_TABLE1[regime]
        paper_ci = PAPER_TABLE1_CI.get(regime)
        paper_txt = f"{paper[0]:.3f} / {paper[1]:.3f}"
        if paper_ci:
            paper_txt = f"{paper[0]:.3f} {_ci(list(paper_ci[0]))} / {paper[1]:.3f} {_ci(list(paper_ci[1]))}"
        lines.append(
            f"| {regime} | {b['p_slip']}, {b['start_radius']} | {b['clean_success']:.3f} | {c['clean_success']:.3f} | "
            f"{b['robust_success']:.3f} {_ci(b['ci95'])} | {c['robust_success']:.3f} {_ci(c['ci95'])} | "
            f"{p['difference']:+.4f} {_ci(p['ci95'], 4)} | {paper_txt} |"
        )
    lines += ["", f"Tasks per regime: {rows[0]['tasks']}. {CI_METHODS} (the paper's are normal approximations)."]
    return "\n".join(lines) + "\n"


def table2_md(rows: list[dict], paired: list[dict]) -> str:
    """Table 2 with the paper's values beside ours."""
    by = {(r["p_slip"], r["agent"]): r for r in rows}
    pd = {p["p_slip"]: p for p in paired if p["regime"].startswith("sweep_")}
    radius = rows[0]["start_radius"]
    lines = [
        f"# Table 2: robust success against p_slip (start radius {radius})",
        "",
        "| p_slip | Baseline robust | CRUX robust | CRUX - baseline (paired) | Paper baseline | Paper CRUX |",
        "|---|---|---|---|---|---|",
    ]
    for p in sorted({r["p_slip"] for r in rows}):
        b, c, d = by[(p, "baseline")], by[(p, "crux")], pd[p]
        paper = PAPER_TABLE2.get(round(p, 2), (float("nan"), float("nan")))
        lines.append(
            f"| {p:g} | {b['robust_success']:.3f} {_ci(b['ci95'])} | {c['robust_success']:.3f} {_ci(c['ci95'])} | "
            f"{d['difference']:+.4f} {_ci(d['ci95'], 4)} | {paper[0]:.3f} | {paper[1]:.3f} |"
        )
    lines += ["", f"Tasks per point: {rows[0]['tasks']}. {CI_METHODS}."]
    return "\n".join(lines) + "\n"


def paired_md(paired: list[dict]) -> str:
    """CRUX's selection diagnostics per regime."""
    lines = [
        "# CRUX - baseline, paired over tasks, and CRUX's selection",
        "",
        "| Regime | p_slip, r | CRUX - baseline | chose non-base | p-hat of chosen (selection) | fresh p of chosen | regret vs best candidate | regret > Thm 3 gap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in paired:
        lines.append(
            f"| {p['regime']} | {p['p_slip']}, {p['start_radius']} | {p['difference']:+.4f} {_ci(p['ci95'], 4)} | "
            f"{p['crux_chose_non_base']:.3f} | {p['selection_estimate_of_chosen']:.4f} | {p['fresh_estimate_of_chosen']:.4f} | "
            f"{p['regret_vs_best_candidate']:.4f} | {p['regret_above_theorem3_gap']:.3f} (gap {p['theorem3_gap']:.3f}) |"
        )
    lines += ["", f"{CI_METHODS}."]
    return "\n".join(lines) + "\n"


def write_reports(out: Path, cfg, rows: list[TaskOutcome]) -> dict[str, RegimeSummary]:
    """Write every table, Figure 1 and the sweep's recording into ``out``."""
    out = Path(out)
    s = summarise(cfg, rows)
    t1, t2, pd = table1_rows(s), table2_rows(cfg, s), paired_rows(s)
    for name, rows_, md in (
        ("table1", t1, table1_md(t1, pd)),
        ("table2", t2, table2_md(t2, pd)),
        ("paired", pd, paired_md(pd)),
    ):
        write_table(out, name, rows_, md)
    ext = extension_rows(s)
    if ext:
        write_table(out, "extension", ext, extension_md(ext))
    png = figure1(
        out / "figure1.png",
        t1,
        t2,
        {r.p_slip: r.v_star.mean for r in s.values() if r.name.startswith("sweep_") and r.v_star},
    )
    record_sweep(
        out / "sweep.rrd", [SweepPoint(r["p_slip"], r["agent"], r["robust_success"], *r["ci95"]) for r in t2], png
    )
    return s

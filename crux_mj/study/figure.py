"""Figure 1 of the paper, rebuilt: (a) robust success against p_slip, (b) the moderate regime."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..config import AGENTS
from ..io.files import write_atomic

#: The paper's Table 2: p_slip -> (baseline robust, CRUX robust).
PAPER_TABLE2 = {0.0: (0.340, 0.412), 0.1: (0.150, 0.160), 0.2: (0.074, 0.076), 0.3: (0.040, 0.056), 0.4: (0.022, 0.024)}


def two_panels():
    """A figure of two panels side by side, drawn off screen: ``(plt, fig, (ax_a, ax_b))``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    return plt, fig, axes


def sweep_panel(ax, table: list[dict], agents, colours: dict, alpha: float, legend_size: int) -> None:
    """Panel (a) of a study's figure: each agent's robust success against p_slip over the ``sweep_`` regimes, CI bands."""
    for agent in agents:
        pts = sorted(
            (r for r in table if r["agent"] == agent and r["regime"].startswith("sweep_")), key=lambda r: r["p_slip"]
        )
        x = [r["p_slip"] for r in pts]
        ax.plot(x, [r["robust_success"] for r in pts], "o-", color=colours[agent], label=agent)
        ax.fill_between(x, [r["ci95"][0] for r in pts], [r["ci95"][1] for r in pts], color=colours[agent], alpha=alpha)
    ax.set(xlabel="action slip probability p_slip", ylabel="robust success", title="(a) robust success vs p_slip")
    ax.legend(fontsize=legend_size)
    ax.grid(alpha=0.3)


def save_png(plt, fig, path: Path) -> bytes:
    """Write ``fig`` to ``path`` as a PNG without a timestamp or version (the same figure, the same bytes)."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return buf.getvalue()


def figure1(path: Path, t1: list[dict], t2: list[dict], ceiling: dict[float, float] | None = None) -> bytes:
    """Figure 1: (a) robust success against p_slip with CI bands, (b) moderate regime bars; written to ``path``,
    returned as PNG bytes.

    Args:
        ceiling: V* (mean over tasks) per p_slip of the sweep, drawn in (a) as the ceiling, where given.
    """
    plt, fig, (ax_a, ax_b) = two_panels()
    if ceiling:
        px = sorted(ceiling)
        ax_a.plot(px, [ceiling[p] for p in px], "k--", lw=1.2, label="V* (optimal, abstract model)")
    colours = {"baseline": "#1f77b4", "crux": "#ff7f0e"}
    for agent in AGENTS:
        rows = sorted((r for r in t2 if r["agent"] == agent), key=lambda r: r["p_slip"])
        x = [r["p_slip"] for r in rows]
        y = [r["robust_success"] for r in rows]
        ax_a.plot(x, y, "o-", color=colours[agent], label=f"{agent} (crux-mj)")
        ax_a.fill_between(
            x, [r["ci95"][0] for r in rows], [r["ci95"][1] for r in rows], color=colours[agent], alpha=0.2
        )
        px = sorted(PAPER_TABLE2)
        ax_a.plot(
            px,
            [PAPER_TABLE2[p][AGENTS.index(agent)] for p in px],
            "x--",
            color=colours[agent],
            alpha=0.6,
            label=f"{agent} (paper)",
        )
    ax_a.set_xlabel("action slip probability p_slip")
    ax_a.set_ylabel("robust success")
    ax_a.set_title(f"(a) robust success vs p_slip (start radius {t2[0]['start_radius']})")
    ax_a.legend(fontsize=8)
    ax_a.grid(alpha=0.3)

    mod = {r["agent"]: r for r in t1 if r["regime"] == "moderate"}
    xs = np.arange(2)
    width = 0.38
    for i, agent in enumerate(AGENTS):
        r = mod[agent]
        vals = [r["clean_success"], r["robust_success"]]
        err = [[0.0, r["robust_success"] - r["ci95"][0]], [0.0, r["ci95"][1] - r["robust_success"]]]
        ax_b.bar(xs + (i - 0.5) * width, vals, width, yerr=err, capsize=4, color=colours[agent], label=agent)
        for x, v in zip(xs + (i - 0.5) * width, vals):
            ax_b.text(x, v + 0.02, f"{v:.3f}", ha="center", fontsize=8)
    ax_b.set_xticks(xs, ["clean success", "robust success"])
    ax_b.set_ylim(0, 1.12)
    ax_b.set_title(f"(b) moderate regime (p_slip {mod['baseline']['p_slip']}, r {mod['baseline']['start_radius']})")
    ax_b.legend(fontsize=8)
    return save_png(plt, fig, path)

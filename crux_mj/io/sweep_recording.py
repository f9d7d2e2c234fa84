"""A noise sweep as a Rerun recording: robust success per agent against p_slip, with its 95 % interval.

Entities ``sweep/<agent>/robust_success``, ``sweep/<agent>/ci_lo`` and ``sweep/<agent>/ci_hi``
hold one scalar per p_slip on the ``p_slip_percent`` time line (Rerun time lines are
integers or times, so p_slip is counted in whole percent); ``info/table`` holds the same
numbers, and ``figure`` the reproduction's Figure 1 when given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from ..errors import ConfigError
from .recorder import Recorder

APPLICATION_ID = "crux_mj_sweep"
TIMELINE_P_SLIP = "p_slip_percent"
#: A colour per agent (matplotlib's first five), the first for the baseline.
SWEEP_RGB = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189))


@dataclass(frozen=True)
class SweepPoint:
    """One agent's robust success at one p_slip, with its 95 % interval over tasks.

    Raises:
        ConfigError: If p_slip is not a probability or the interval does not hold the estimate.
    """

    p_slip: float
    agent: str
    robust_success: float
    ci_lo: float
    ci_hi: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.p_slip <= 1.0:
            raise ConfigError(f"p_slip must be a probability in [0, 1], got {self.p_slip!r}")
        if not self.agent:
            raise ConfigError("a sweep point needs an agent name")
        if not self.ci_lo <= self.robust_success <= self.ci_hi:
            raise ConfigError(f"interval [{self.ci_lo}, {self.ci_hi}] does not hold the estimate {self.robust_success}")


def p_slip_percent(p_slip: float) -> int:
    """The ``p_slip_percent`` time of a p_slip value.

    Raises:
        ConfigError: If p_slip is not a whole percentage (the time line has no finer ticks).
    """
    pct = round(p_slip * 100.0)
    if abs(p_slip * 100.0 - pct) > 1e-6:
        raise ConfigError(f"p_slip {p_slip} is not a whole percentage; the sweep time line counts whole percent")
    return int(pct)


#: Head room above the largest upper bound on the sweep's y axis, as a share of it.
Y_HEADROOM = 0.1


def sweep_y_range(points: Sequence[SweepPoint]) -> tuple[float, float]:
    """The sweep's y axis: from 0 to a little above the largest upper bound, so the points and their CIs fill it."""
    top = max(max(p.ci_hi, p.robust_success) for p in points)
    return 0.0, min(1.0, top * (1.0 + Y_HEADROOM)) if top > 0 else 1.0


def sweep_blueprint(has_figure: bool, y_range: tuple[float, float] = (0.0, 1.0)) -> rrb.Blueprint:
    """The sweep layout: the series over p_slip, its y axis over ``y_range``, and the table, beside Figure 1."""
    series = rrb.TimeSeriesView(
        origin="sweep",
        name="Robust success (y) against p_slip in percent (x); faint: 95 % CI",
        axis_y=rrb.archetypes.ScalarAxis(range=y_range, zoom_lock=False),
        plot_legend=rrb.PlotLegend(corner=rrb.components.Corner2D.RightTop, visible=True),
    )
    left = rrb.Vertical(series, rrb.TextDocumentView(origin="info/table", name="Sweep"), row_shares=[3, 2])
    top = (
        rrb.Horizontal(left, rrb.Spatial2DView(origin="figure", name="Figure 1"), column_shares=[1, 1])
        if has_figure
        else left
    )
    return rrb.Blueprint(
        top,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE_P_SLIP, state="collapsed"),
    )


def record_sweep(path: Path, points: Sequence[SweepPoint], figure_png: bytes | None = None) -> Path:
    """Write a sweep: each agent's robust success and 95 % bounds as series over p_slip, the table, and the figure.

    The first agent's line is drawn thick with round markers and the others thinner with
    crosses, so curves that nearly coincide stay apart.

    Raises:
        ConfigError: If there are no points, or a p_slip is not a whole percentage.
        OutputPathError: If the path cannot be written.
    """
    if not points:
        raise ConfigError("a sweep recording needs at least one point")
    times = {p.p_slip: p_slip_percent(p.p_slip) for p in points}
    agents = list(dict.fromkeys(p.agent for p in points))
    table = ["| agent | p_slip | robust success | 95 % CI |", "|---|---|---|---|"]
    blueprint = sweep_blueprint(figure_png is not None, sweep_y_range(points))
    with Recorder(path, "crux_mj sweep", blueprint, APPLICATION_ID) as rec:
        for a, agent in enumerate(agents):
            mine = sorted((p for p in points if p.agent == agent), key=lambda p: p.p_slip)
            rgb = SWEEP_RGB[a % len(SWEEP_RGB)]
            index = [rr.TimeColumn(TIMELINE_P_SLIP, sequence=[times[p.p_slip] for p in mine])]
            first = a == 0
            for field, styles in (
                (
                    "robust_success",
                    [
                        rr.SeriesLines(colors=[rgb], widths=[5.0 if first else 2.0], names=[agent]),
                        rr.SeriesPoints(
                            colors=[rgb],
                            markers=["circle" if first else "cross"],
                            marker_sizes=[6.0 if first else 5.0],
                            names=[agent],
                        ),
                    ],
                ),
                ("ci_lo", [rr.SeriesLines(colors=[(*rgb, 170)], widths=[1.5], names=[f"{agent} 95% CI low"])]),
                ("ci_hi", [rr.SeriesLines(colors=[(*rgb, 170)], widths=[1.5], names=[f"{agent} 95% CI high"])]),
            ):
                entity = f"sweep/{agent}/{field}"
                for style in styles:
                    rec.stream.log(entity, style, static=True)
                rec.stream.send_columns(
                    entity, indexes=index, columns=rr.Scalars.columns(scalars=[getattr(p, field) for p in mine])
                )
            table += [
                f"| {agent} | {p.p_slip:g} | {p.robust_success:.3f} | [{p.ci_lo:.3f}, {p.ci_hi:.3f}] |" for p in mine
            ]
        rec.stream.log("info/table", rr.TextDocument("\n".join(table), media_type=rr.MediaType.MARKDOWN), static=True)
        if figure_png is not None:
            rec.stream.log("figure", rr.EncodedImage(contents=figure_png, media_type="image/png"), static=True)
    return Path(path)

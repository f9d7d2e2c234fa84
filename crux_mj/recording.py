"""Rerun recordings of episodes, written offline to ``.rrd`` files.

This is the only module that imports ``rerun``. A recording is written to a
temporary file next to the target and moved into place when the writer closes, on
success, error or Ctrl-C alike, so a file at the target path is always complete.

Layout of entity paths::

    world/floor, world/lines, world/walls        static arena
    world/objects/<L>                           static mesh + label per object
    world/agent                                 sphere on the time lines
    world/trajectory                            the executed path
    plans/<k>                                   each candidate's nominal plan
    rollouts/<k>                                a sample of counterfactual rollouts
    estimates/<k>                               robust-success estimate (bar chart)
    info/instruction, info/verdict, events      text
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .engine import MujocoBatchEngine
from .errors import OutputPathError
from .formal import ordered_visit_satisfied
from .meshes import object_mesh
from .noise import draw_noise_batch
from .physics import Physics
from .seeding import STREAM_SELECTION, child, root

APPLICATION_ID = "crux_mj"
TIMELINE_STEP = "step"
TIMELINE_SIM = "sim_time"

_CHOSEN_RGBA = (255, 140, 0, 255)
_PLAN_RGBA = (120, 120, 120, 200)
_OK_RGBA = (40, 170, 60, 60)
_FAIL_RGBA = (200, 40, 40, 60)


def check_output_path(path: Path, overwrite: bool = True) -> Path:
    """Validate a file path we are about to write.

    Raises:
        OutputPathError: If the folder is missing or unwritable, the path is a folder,
            or the file exists and ``overwrite`` is false.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputPathError(f"{path} is a folder; give a file name ending in .rrd")
    if not parent.is_dir():
        raise OutputPathError(f"cannot write {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputPathError(f"cannot write {path}: folder {parent} is not writable")
    if path.exists() and not overwrite:
        raise OutputPathError(f"{path} exists; remove it or choose another path")
    return path


class Recorder:
    """One ``.rrd`` stream for one episode (or one summary). Use as a context manager.

    Args:
        path: Target file.
        name: Recording name shown in the viewer.
    """

    def __init__(self, path: Path, name: str) -> None:
        self.path = check_output_path(Path(path))
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex[:8]}.part")
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid5(uuid.NAMESPACE_URL, str(self.path.resolve())))
        self.rec.save(self._tmp)
        self.rec.send_recording_name(name)
        self._closed = False

    def close(self) -> None:
        """Flush, finalise the file and move it into place. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()
        os.replace(self._tmp, self.path)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- static scene ---------------------------------------------------------------
    def log_arena(self, grid_size: int, cell_size_m: float, objects: list[tuple[str, np.ndarray]]) -> None:
        """The floor, the cell lines, the walls and the object meshes, all static."""
        half = grid_size * cell_size_m / 2.0
        self.rec.log(
            "world/floor",
            rr.Boxes3D(centers=[[0, 0, -0.005]], half_sizes=[[half, half, 0.005]], colors=[(235, 235, 225)], fill_mode="solid"),
            static=True,
        )
        ticks = np.linspace(-half, half, grid_size + 1)
        strips = [[[t, -half, 0.002], [t, half, 0.002]] for t in ticks] + [[[-half, t, 0.002], [half, t, 0.002]] for t in ticks]
        self.rec.log("world/lines", rr.LineStrips3D(strips, colors=[(90, 90, 90)], radii=0.004), static=True)
        w = 0.05
        self.rec.log(
            "world/walls",
            rr.Boxes3D(
                centers=[[0, half + w, 0.075], [0, -half - w, 0.075], [half + w, 0, 0.075], [-half - w, 0, 0.075]],
                half_sizes=[[half + 2 * w, w, 0.075]] * 2 + [[w, half, 0.075]] * 2,
                colors=[(115, 100, 90)],
                fill_mode="solid",
            ),
            static=True,
        )
        scale = 0.45 * cell_size_m
        for index, (label, xy) in enumerate(objects):
            mesh = object_mesh(index, len(objects))
            rgb = tuple(int(255 * c) for c in mesh.rgba[:3])
            verts = mesh.vertices * scale + np.array([xy[0], xy[1], scale / 2.0])
            self.rec.log(
                f"world/objects/{label}",
                rr.Mesh3D(vertex_positions=verts, triangle_indices=mesh.faces, vertex_colors=np.tile(rgb, (len(verts), 1))),
                static=True,
            )
            self.rec.log(
                f"world/objects/{label}/label",
                rr.Points3D([[xy[0], xy[1], 1.2 * scale]], labels=[label], radii=0.01, colors=[rgb], show_labels=True),
                static=True,
            )

    def log_text(self, path: str, text: str, markdown: bool = True) -> None:
        """A static text document."""
        media = rr.MediaType.MARKDOWN if markdown else rr.MediaType.TEXT
        self.rec.log(path, rr.TextDocument(text, media_type=media), static=True)

    # ---- plans and rollouts -----------------------------------------------------------
    def log_plans(self, paths_xy: list[np.ndarray], names: list[str], chosen: int, z_m: float) -> None:
        """Each candidate's nominal plan as a static line strip; the chosen one highlighted."""
        for k, (xy, name) in enumerate(zip(paths_xy, names)):
            pts = np.c_[xy, np.full(len(xy), z_m + 0.002 * k)]
            is_chosen = k == chosen
            self.rec.log(
                f"plans/{k}",
                rr.LineStrips3D(
                    [pts],
                    colors=[_CHOSEN_RGBA if is_chosen else _PLAN_RGBA],
                    radii=0.02 if is_chosen else 0.008,
                    labels=[f"{name}{' (chosen)' if is_chosen else ''}"],
                ),
                static=True,
            )

    def log_rollouts(self, k: int, trajectories_xy: np.ndarray, successes: np.ndarray, z_m: float) -> None:
        """A sample of candidate k's counterfactual rollouts, faint, green on success, red on failure."""
        strips = [np.c_[xy, np.full(len(xy), z_m)] for xy in trajectories_xy]
        colors = [_OK_RGBA if ok else _FAIL_RGBA for ok in successes]
        self.rec.log(f"rollouts/{k}", rr.LineStrips3D(strips, colors=colors, radii=0.004), static=True)

    def log_estimates(self, estimates: list[float], gap: float | None) -> None:
        """Robust-success estimates as a static bar chart, and the Hoeffding half-gap as text."""
        self.rec.log("estimates/bar", rr.BarChart(np.asarray(estimates, dtype=np.float64)), static=True)

    # ---- time lines ----------------------------------------------------------------
    def log_trajectory(self, positions_xy: np.ndarray, steps_per_action: int, timestep_s: float, z_m: float, radius_m: float) -> None:
        """The agent's executed trajectory on the ``step`` and ``sim_time`` time lines, in one batch."""
        n = len(positions_xy)
        pts = np.c_[positions_xy, np.full(n, z_m)]
        step = np.arange(n) // steps_per_action
        sim_time = np.arange(n) * timestep_s
        indexes = [rr.TimeColumn(TIMELINE_STEP, sequence=step), rr.TimeColumn(TIMELINE_SIM, duration=sim_time)]
        self.rec.send_columns(
            "world/agent",
            indexes=indexes,
            columns=rr.Points3D.columns(positions=pts, radii=np.full(n, radius_m)),
        )
        self.rec.log("world/agent", rr.Points3D.from_fields(colors=[(25, 75, 230)]), static=True)
        self.rec.log("world/trajectory", rr.LineStrips3D([pts], colors=[(25, 75, 230)], radii=0.01), static=True)

    def log_events(self, events: list[tuple[int, float, str]], steps_per_action: int) -> None:
        """Text events (physics step index, sim time, message) on both time lines."""
        if not events:
            return
        steps = np.array([e[0] for e in events])
        self.rec.send_columns(
            "events",
            indexes=[
                rr.TimeColumn(TIMELINE_STEP, sequence=steps // steps_per_action),
                rr.TimeColumn(TIMELINE_SIM, duration=np.array([e[1] for e in events])),
            ],
            columns=rr.TextLog.columns(text=[e[2] for e in events]),
        )

    def send_blueprint(self, has_rollouts: bool) -> None:
        """Store the default layout in the file."""
        side = [rrb.TextDocumentView(origin="info", name="Task and decision")]
        side.append(rrb.BarChartView(origin="estimates", name="Robust success estimates"))
        side.append(rrb.TextLogView(origin="events", name="Visits"))
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/", name="Arena", contents=["world/**", "plans/**", "rollouts/**"] if has_rollouts else ["world/**", "plans/**"]),
                rrb.Vertical(*side),
                column_shares=[3, 2],
            ),
            collapse_panels=False,
        )
        self.rec.send_blueprint(blueprint)


def _visit_events(result, physics) -> list[tuple[int, float, str]]:
    """(step, time, text) each time the executed trajectory enters an object's cell."""
    cells = physics.cell_indices(result.execution.positions)
    by_cell = dict(zip(physics.goal_cell_indices(physics.task.labels), physics.task.labels))
    dt = result.config.arena.timestep_s
    events = []
    prev = None
    for i, c in enumerate(cells):
        c = int(c)
        if c != prev and c in by_cell:
            events.append((i, i * dt, f"visit {by_cell[c]} at step {i} (t = {i * dt:.2f} s)"))
        prev = c
    n = len(cells) - 1
    verdict = "SUCCESS" if result.execution.success else "FAILURE"
    events.append((n, n * dt, f"verdict: {verdict} for true goal {' -> '.join(result.task.true_order)}"))
    return events


def _decision_markdown(result) -> str:
    d = result.decision
    lines = [
        f"**Instruction:** {result.task.instruction}",
        f"**True goal:** {' -> '.join(result.task.true_order)}  (`{result.task.true_goal}`)",
        f"**Agent:** {d.agent}   **World model:** {result.world_model}   **Seed:** {result.seed}",
        f"**Noise:** p_slip = {result.config.noise.p_slip}, start_radius = {result.config.noise.start_radius}",
        "",
        "| k | goal | origin | plan length | p-hat | rollouts |",
        "|---|---|---|---|---|---|",
    ]
    for k, s in enumerate(d.scores):
        mark = " **(chosen)**" if k == d.chosen_index else ""
        est = "-" if s.estimate is None else f"{s.estimate:.3f}"
        lines.append(f"| {k}{mark} | {' -> '.join(s.candidate.order)} | {s.candidate.origin} | {s.plan.length} | {est} | {s.rollouts} |")
    if d.hoeffding_gap is not None:
        lines.append("")
        lines.append(f"Theorem 3 gap (K = {len(d.scores)}, N = {d.chosen.rollouts}, delta = {d.delta}): {d.hoeffding_gap:.3f}")
    lines.append("")
    lines.append(f"**Verdict:** {'success' if result.execution.success else 'failure'}")
    return "\n".join(lines)


def record_episode(result, path: Path, rollout_sample: int = 16) -> Path:
    """Write one episode to ``path``: arena, plans, a rollout sample, estimates, trajectory, events.

    The rollout sample re-draws the first ``rollout_sample`` selection rollouts from
    their own streams (bit-identical to the ones CRUX used) and simulates them again
    in MuJoCo to get their trajectories.
    """
    cfg = result.config
    physics = Physics(cfg.arena, result.task)
    z = cfg.arena.agent_radius_m
    d = result.decision
    with Recorder(path, f"crux_mj {d.agent} seed {result.seed}") as rec:
        rec.log_arena(cfg.arena.grid_size, cfg.arena.cell_size_m, [(label, physics.cell_xy(c)) for label, c in result.task.objects])
        rec.log_text("info/decision", _decision_markdown(result))
        rec.log_plans(
            [physics.cells_xy(np.array(s.plan.cells)) for s in d.scores],
            [" -> ".join(s.candidate.order) for s in d.scores],
            d.chosen_index,
            z,
        )
        has_rollouts = any(s.rollouts for s in d.scores)
        if has_rollouts and rollout_sample > 0:
            horizon = cfg.task.horizon(cfg.arena)
            batch = draw_noise_batch(child(root(result.seed), STREAM_SELECTION), min(rollout_sample, d.chosen.rollouts), horizon)
            base = physics.get_state()
            goal_cells = physics.goal_cell_indices(result.task.true_order)
            with MujocoBatchEngine(nthread=1) as engine:
                for k, s in enumerate(d.scores):
                    xy = engine.trajectories(physics, base, np.array(s.plan.actions, dtype=np.int64), cfg.noise, batch)
                    ok = ordered_visit_satisfied(physics.cell_indices(xy), goal_cells)
                    rec.log_rollouts(k, xy, ok, z * 0.5)
            rec.log_estimates([s.estimate for s in d.scores], d.hoeffding_gap)
        rec.log_trajectory(result.execution.positions, cfg.arena.steps_per_action, cfg.arena.timestep_s, z, cfg.arena.agent_radius_m)
        rec.log_events(_visit_events(result, physics), cfg.arena.steps_per_action)
        rec.send_blueprint(has_rollouts)
    return Path(path)

"""Rerun recordings of episodes and sweeps, written offline to ``.rrd`` files.

This is the only module that imports ``rerun``. Each file has its own
``RecordingStream`` with a fresh random recording id, so any number of recordings
can be written at once (one per thread) and opened side by side without mixing.

A recording is written to a hidden temporary file next to the target and moved into
place when its :class:`Recorder` closes, on success, on an error and on Ctrl-C alike:
the file at the target path is always a finalised, readable ``.rrd`` (with Rerun's
footer). If logging stopped early, the file holds what was logged and the
recording property ``status`` says why (see :data:`STATUS_COMPLETE`). Only a hard
kill (SIGKILL, power loss) skips this; it leaves the ``.part`` file and never a
half-written target.

The layout (a Rerun blueprint) is stored in the file as a second store of kind
``blueprint`` next to the recording store, so ``rerun ep7.rrd`` opens it with no setup.

Entity paths of an episode::

    world/floor, world/lines, world/walls        static arena
    world/objects/<L>, world/labels             static mesh per object; all labels
    world/agent                                 sphere, one row per physics step
    world/trajectory                            the executed path (static)
    plans                                       strip k: candidate k's nominal plan; the chosen one thick
    rollouts/<k>                                a sample of candidate k's counterfactual rollouts
    estimates/p_hat, /chosen, /hoeffding        p-hat and Hoeffding bounds per candidate (bar chart)
    info/decision                               instruction, true goal, candidates, verdict
    events/visits, events/slips, events/verdict on the time lines
    camera/top                                  MuJoCo frames, one per action (with ``render``)

Time lines: ``step`` counts actions and ``sim_time`` physics seconds. Physics sample i
(the start is sample 0, then one per ``mj_step``) is at ``sim_time`` i * timestep and at
``step`` ceil(i / S) for S steps per action: the samples of action a (from 0) are at
step a + 1, so at step a the viewer shows the agent after a actions. A sweep uses the
one time line ``p_slip_percent`` (see :func:`record_sweep`).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..agents.decision import true_automaton
from ..config import ArenaConfig
from ..errors import ConfigError, OutputPathError
from ..world.grid import ACTION_DELTAS, Action, Cell, cell_index, cell_rowcol_to_xy, cells_of, cells_rowcol_to_xy
from ..world.meshes import object_mesh
from .render import render_frames

APPLICATION_ID = "crux_mj"
#: Sweeps get their own application id: the viewer keeps one active layout per
#: application, and a sweep's layout is not an episode's.
SWEEP_APPLICATION_ID = "crux_mj_sweep"
TIMELINE_STEP = "step"
TIMELINE_SIM = "sim_time"
#: A sequence time line counting p_slip in whole percent (Rerun time lines are
#: integers or times; a percentage reads naturally on the axis).
TIMELINE_P_SLIP = "p_slip_percent"

#: Value of the ``status`` recording property of a recording that was finished;
#: an interrupted one says ``incomplete: <reason>``.
STATUS_COMPLETE = "complete"
STATUS_PROPERTY = "status"

#: Faint rollout strips are fanned out by up to this much so overlapping paths stay visible.
ROLLOUT_FAN_M = 0.06

_CHOSEN_RGBA = (255, 140, 0, 255)
_PLAN_RGBA = (120, 120, 120, 200)
_OK_RGBA = (40, 170, 60, 70)
_FAIL_RGBA = (200, 40, 40, 70)
_AGENT_RGBA = (25, 75, 230, 255)  # as the agent's geom in arena.build_spec
_TILE_RGBA = ((235, 235, 225, 255), (215, 215, 205, 255))
_BOUNDS_RGBA = (190, 190, 190, 255)
_P_HAT_RGBA = (90, 90, 90, 255)
_SWEEP_RGBA = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189))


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
    """The life cycle of one ``.rrd`` file: open, log through :attr:`stream`, finalise.

    Use as a context manager. Leaving the block for any reason (including an
    exception or ``KeyboardInterrupt``, which are not swallowed) finalises the file
    and moves it to ``path``; the ``status`` property then records the reason.

    Args:
        path: Target file.
        name: Recording name shown in the viewer.
        blueprint: The layout to store in the file (it is made active on open).
        application_id: Rerun application id; recordings of one id share a layout.

    Raises:
        OutputPathError: If the path cannot be written.
    """

    def __init__(
        self, path: Path, name: str, blueprint: rrb.Blueprint | None = None, application_id: str = APPLICATION_ID
    ) -> None:
        self.path = check_output_path(Path(path))
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex[:8]}.part")
        self._closed = False
        #: The stream to log to; always pass it explicitly, never the global one.
        self.stream = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        try:
            self.stream.save(self._tmp)
        except Exception as exc:
            raise OutputPathError(f"cannot write {self.path}: {exc}") from exc
        try:
            if blueprint is not None:
                self.stream.send_blueprint(blueprint, make_active=True, make_default=True)
            self.stream.send_recording_name(name)
        except BaseException:
            self.close(status="incomplete: failed while opening")
            raise

    @property
    def closed(self) -> bool:
        """Whether the file has been finalised."""
        return self._closed

    def close(self, status: str = STATUS_COMPLETE) -> None:
        """Record ``status``, finalise the file and move it into place. Safe to call twice.

        Raises:
            OutputPathError: If the finished file could not be moved to the target path.
        """
        if self._closed:
            return
        self._closed = True
        # Each step runs even if the one before raised (say a second Ctrl-C): disconnect()
        # flushes every pending chunk and writes the footer, then the file moves into place.
        try:
            self.stream.send_property(STATUS_PROPERTY, rr.AnyValues(status=status))
        finally:
            try:
                self.stream.disconnect()
            finally:
                self._move_into_place()

    def _move_into_place(self) -> None:
        try:
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._tmp.unlink(missing_ok=True)
            raise OutputPathError(f"cannot write {self.path}: {exc}") from exc

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            reason = exc_type.__name__ + (f": {exc}" if str(exc) else "")
            self.close(status=f"incomplete: {reason}")


# ---- geometry helpers ---------------------------------------------------------------
def _rgba32(colors) -> np.ndarray:
    """Colours (r, g, b[, a]) in 0..255, one or (n, 3|4), packed as 0xRRGGBBAA: Rerun's fast path."""
    c = np.atleast_2d(np.asarray(colors, dtype=np.uint32))
    if c.shape[1] == 3:
        c = np.concatenate([c, np.full((len(c), 1), 255, dtype=np.uint32)], axis=1)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _cells_xy(rowcol: np.ndarray, arena: ArenaConfig) -> np.ndarray:
    """World (x, y) of an array ``(..., 2)`` of (row, col) cells."""
    return cells_rowcol_to_xy(rowcol, arena.grid_size, arena.cell_size_m)


def _with_z(xy: np.ndarray, z_m: float) -> np.ndarray:
    return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), z_m)], axis=-1)


def _time_columns(sample: np.ndarray, arena: ArenaConfig) -> list[rr.TimeColumn]:
    """Both time lines of physics samples ``sample`` (see the module docstring)."""
    sample = np.asarray(sample, dtype=np.int64)
    return [
        rr.TimeColumn(TIMELINE_STEP, sequence=-(-sample // arena.steps_per_action)),  # ceil(i / S)
        rr.TimeColumn(TIMELINE_SIM, duration=sample * arena.timestep_s),
    ]


# ---- the static scene -----------------------------------------------------------------
def _log_arena(stream: rr.RecordingStream, arena: ArenaConfig, objects: Sequence[tuple[str, Cell]]) -> None:
    """The floor tiles, the cell lines, the walls and the object meshes with labels, all static."""
    g, cell = arena.grid_size, arena.cell_size_m
    half = g * cell / 2.0
    stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rows, cols = np.divmod(np.arange(g * g), g)
    tiles = _with_z(_cells_xy(np.stack([rows, cols], axis=1), arena), -0.005)
    stream.log(
        "world/floor",
        rr.Boxes3D(
            centers=tiles,
            half_sizes=[[cell / 2.0, cell / 2.0, 0.005]],
            colors=np.where((rows + cols) % 2 == 0, *_rgba32(_TILE_RGBA)),
            fill_mode="solid",
        ),
        static=True,
    )
    ticks = np.linspace(-half, half, g + 1)
    lines = [[[t, -half, 0.002], [t, half, 0.002]] for t in ticks] + [
        [[-half, t, 0.002], [half, t, 0.002]] for t in ticks
    ]
    stream.log("world/lines", rr.LineStrips3D(lines, colors=_rgba32((90, 90, 90)), radii=0.004), static=True)
    w, h = arena.wall_half_thickness_m, arena.wall_height_m / 2.0
    stream.log(
        "world/walls",
        rr.Boxes3D(
            centers=[[0, half + w, h], [0, -half - w, h], [half + w, 0, h], [-half - w, 0, h]],
            half_sizes=[[half + 2 * w, w, h]] * 2 + [[w, half, h]] * 2,
            colors=_rgba32((115, 100, 90)),
            fill_mode="solid",
        ),
        static=True,
    )
    scale = arena.object_size_m  # as in arena.build_spec, so the meshes match what MuJoCo renders
    tags, colours = [], []
    for index, (label, obj_cell) in enumerate(objects):
        mesh = object_mesh(index, len(objects))
        rgba = tuple(int(255 * c) for c in mesh.rgba)
        x, y = cell_rowcol_to_xy(obj_cell, g, cell)
        stream.log(
            f"world/objects/{label}",
            rr.Mesh3D(
                vertex_positions=mesh.vertices * scale + [x, y, scale / 2.0],
                triangle_indices=mesh.faces,
                albedo_factor=int(_rgba32(rgba)[0]),
            ),
            static=True,
        )
        tags.append([x, y, 1.3 * scale])
        colours.append(rgba)
    labels = [label for label, _ in objects]
    stream.log(
        "world/labels", rr.Points3D(tags, labels=labels, radii=0.01, colors=_rgba32(colours), show_labels=True), static=True
    )


def _log_plans(stream: rr.RecordingStream, result, z_m: float) -> None:
    """Every candidate's nominal plan as one strip of the static entity ``plans``; the chosen one thick and orange.

    Strip k is candidate k, labelled with its goal (hover it in the viewer).
    """
    d, arena = result.decision, result.config.arena
    chosen = np.arange(len(d.scores)) == d.chosen_index
    strips = [_with_z(_cells_xy(np.array(s.plan.cells), arena), z_m + 0.002 * k) for k, s in enumerate(d.scores)]
    labels = [f"{k}: {' -> '.join(s.candidate.order)}" + (" (chosen)" if k == d.chosen_index else "") for k, s in enumerate(d.scores)]
    stream.log(
        "plans",
        rr.LineStrips3D(
            strips,
            colors=np.where(chosen, *_rgba32([_CHOSEN_RGBA, _PLAN_RGBA])),
            radii=np.where(chosen, 0.02, 0.008).astype(np.float32),
            labels=labels,
        ),
        static=True,
    )


def _rollout_sample(result, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Physics paths (n, T, 2) and outcomes (n,) of the first ``n`` selection rollouts of each candidate.

    They are the paths the engine ran for the decision (common random numbers: rollout j
    is the same draw for every candidate), up to the step where each stopped, held there.
    """
    d = result.decision
    return [(_hold_last(d.rollout_paths[k, :n]), d.rollout_ok[k, :n]) for k in range(len(d.scores))]


def _hold_last(xy: np.ndarray) -> np.ndarray:
    """Replace the NaN padding after a rollout's end with its last position."""
    n, t = xy.shape[:2]
    valid = ~np.isnan(xy[:, :, 0])
    last = np.maximum.accumulate(np.where(valid, np.arange(t)[None, :], 0), axis=1)
    return xy[np.arange(n)[:, None], last]


def _log_rollouts(
    stream: rr.RecordingStream, arena: ArenaConfig, sample: list[tuple[np.ndarray, np.ndarray]], z_m: float
) -> None:
    """Each candidate's rollout sample as faint strips, green where phi* held, red where not."""
    for k, (xy, ok) in enumerate(sample):
        n = len(ok)
        fan = (np.arange(n) / max(n - 1, 1) - 0.5) * ROLLOUT_FAN_M
        stream.log(
            f"rollouts/{k}",
            rr.LineStrips3D(_with_z(xy + fan[:, None, None], z_m), colors=np.where(ok, *_rgba32([_OK_RGBA, _FAIL_RGBA])), radii=0.004),
            static=True,
        )


def _log_estimates(stream: rr.RecordingStream, result) -> None:
    """p-hat of every candidate as bars, the chosen one orange on top, and the Hoeffding bounds beside each.

    ``estimates/p_hat`` has a bar per candidate at x = k, ``estimates/chosen`` the chosen
    candidate's bar again, and ``estimates/hoeffding`` each candidate's lower bound at
    k - 0.25 and upper bound at k + 0.25.
    """
    d = result.decision
    p = np.array([s.estimate for s in d.scores], dtype=np.float64)
    h = d.hoeffding_gap / 2.0  # each candidate's simultaneous Hoeffding half-width
    k = np.arange(len(p), dtype=np.float64)
    bar = 0.25
    bounds = np.stack([np.clip(p - h, 0.0, 1.0), np.clip(p + h, 0.0, 1.0)], axis=1).ravel()
    for name, x, values, rgba, width in (
        ("p_hat", k, p, _P_HAT_RGBA, 0.5),
        ("chosen", k[[d.chosen_index]], p[[d.chosen_index]], _CHOSEN_RGBA, 0.5),
        ("hoeffding", np.stack([k - bar, k + bar], axis=1).ravel(), bounds, _BOUNDS_RGBA, bar),
    ):
        stream.log(
            f"estimates/{name}",
            rr.BarChart(values, abscissa=x, widths=np.full(len(x), width, dtype=np.float32), color=int(_rgba32(rgba)[0])),
            static=True,
        )


# ---- the time lines ---------------------------------------------------------------------
def _log_agent(stream: rr.RecordingStream, result) -> None:
    """The agent as a sphere on both time lines, all physics steps in one batch, and its path."""
    arena = result.config.arena
    positions = result.execution.positions
    n = len(positions)
    pts = _with_z(positions, arena.agent_radius_m)
    stream.send_columns(
        "world/agent", indexes=_time_columns(np.arange(n), arena), columns=rr.Ellipsoids3D.columns(centers=pts)
    )
    r = arena.agent_radius_m
    stream.log(
        "world/agent", rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=_rgba32(_AGENT_RGBA), fill_mode="solid"), static=True
    )
    stream.log("world/trajectory", rr.LineStrips3D([pts], colors=_rgba32(_AGENT_RGBA), radii=0.01), static=True)


def _episode_events(result) -> dict[str, list[tuple[int, str, str]]]:
    """(physics step index, level, text) per event kind: visits, slips and the start, the verdict."""
    cfg, task = result.config, result.task
    g, steps = cfg.arena.grid_size, cfg.arena.steps_per_action
    positions, targets = result.execution.positions, result.execution.targets
    by_cell = {cell_index(c, g): label for label, c in task.objects}
    truth = true_automaton(task)
    visits, q, prev = [], truth.initial, None
    for i, c in enumerate(cells_of(positions, g, cfg.arena.cell_size_m).tolist()):
        if c == prev:
            continue
        before, q = q, int(truth.delta[q, c])
        if c in by_cell:
            if q != before:
                visits.append((i, "INFO", f"visit {by_cell[c]}: the true goal advances, {truth.dist[q, c]} moves from done"))
            else:
                visits.append((i, "DEBUG", f"visit {by_cell[c]}: no progress on the true goal"))
        prev = c
    slips = []
    if tuple(targets[0]) != tuple(task.start):
        slips.append((0, "WARN", f"start perturbed from {tuple(task.start)} to {tuple(int(v) for v in targets[0])}"))
    # Open loop, the commanded move of action t is the plan's; closed loop it depends on
    # where the agent was, which the policy knows, so only the open-loop case is shown.
    actions = () if cfg.agent.closed_loop else result.decision.chosen.plan.actions
    for t, a in enumerate(actions[: len(targets) - 1]):
        intended = np.clip(targets[t] + ACTION_DELTAS[a], 0, g - 1)
        if not np.array_equal(intended, targets[t + 1]):
            move = targets[t + 1] - targets[t]
            went = next((Action(b).name for b in range(4) if np.array_equal(ACTION_DELTAS[b], move)), "nowhere (wall)")
            slips.append((t * steps + 1, "WARN", f"action {t} slipped: commanded {Action(a).name}, moved {went}"))
    n = len(positions) - 1
    ok = result.execution.success
    verdict = f"verdict: {'SUCCESS' if ok else 'FAILURE'} on the true goal {' -> '.join(task.true_order)}"
    return {"visits": visits, "slips": slips, "verdict": [(n, "INFO" if ok else "ERROR", verdict)]}


def _log_events(stream: rr.RecordingStream, result) -> None:
    """Every event kind as a text log on both time lines, one batch each."""
    arena = result.config.arena
    for kind, events in _episode_events(result).items():
        if not events:
            continue
        stream.send_columns(
            f"events/{kind}",
            indexes=_time_columns([e[0] for e in events], arena),
            columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
        )


def _decision_markdown(result, sample: list[tuple[np.ndarray, np.ndarray]] | None) -> str:
    """The text panel: the task, every candidate with its estimate and interval, why, and the verdict."""
    d, noise = result.decision, result.config.noise
    lines = [
        f"**Instruction:** {result.task.instruction}",
        "",
        f"**True goal:** {' -> '.join(result.task.true_order)}  (`{true_automaton(result.task).name}`)",
        "",
        f"**Agent:** {d.agent}  **World model:** {result.world_model}  **Seed:** {result.seed}",
        "",
        f"**Noise:** p_slip = {noise.p_slip}, start_radius = {noise.start_radius}",
        "",
    ]
    if d.hoeffding_gap is not None:
        h = d.hoeffding_gap / 2.0
        lines += [
            "| k | goal | origin | plan | p-hat | Hoeffding interval | sample |",
            "|---|---|---|---|---|---|---|",
        ]
        for k, s in enumerate(d.scores):
            mark = " **chosen**" if k == d.chosen_index else ""
            lo, hi = max(s.estimate - h, 0.0), min(s.estimate + h, 1.0)
            shown = "" if sample is None else f"{int(sample[k][1].sum())} / {len(sample[k][1])}"
            lines.append(
                f"| {k}{mark} | {' -> '.join(s.candidate.order)} | {s.candidate.origin} | {s.plan.length} "
                f"| {s.estimate:.3f} ({s.successes} / {s.rollouts}) | [{lo:.3f}, {hi:.3f}] | {shown} |"
            )
        why = (
            f"CRUX executes the candidate whose plan met the true goal in the most of the N = {d.chosen.rollouts} "
            f"counterfactual rollouts (ties go to the earliest). With probability at least 1 - delta = "
            f"{1 - d.delta:g}, every p-hat is within {h:.3f} of its candidate's robust success, so the chosen "
            f"candidate's robust success is within the Theorem 3 gap {d.hoeffding_gap:.3f} of the best candidate's."
        )
        lines += ["", why]
    else:
        lines += ["| k | goal | origin | plan |", "|---|---|---|---|"]
        for k, s in enumerate(d.scores):
            lines.append(
                f"| {k} **chosen** | {' -> '.join(s.candidate.order)} | {s.candidate.origin} | {s.plan.length} |"
            )
        lines += ["", "The baseline executes the plan of its single parse; it runs no rollouts."]
    lines += ["", f"**Verdict:** {'success' if result.execution.success else 'failure'}"]
    return "\n".join(lines)


# ---- offscreen frames ---------------------------------------------------------------------
def _log_frames(stream: rr.RecordingStream, arena: ArenaConfig, sample: np.ndarray, frames: list[bytes]) -> None:
    """The camera frames on both time lines, in one batch."""
    stream.send_columns(
        "camera/top",
        indexes=_time_columns(sample, arena),
        columns=rr.EncodedImage.columns(blob=frames, media_type=["image/jpeg"] * len(frames)),
    )


# ---- layouts ---------------------------------------------------------------------------------
def episode_blueprint(arena: ArenaConfig, has_estimates: bool, has_camera: bool) -> rrb.Blueprint:
    """The episode layout: the arena in 3D (and the camera), the decision text, estimates, events."""
    half = arena.grid_size * arena.cell_size_m / 2.0
    scene = rrb.Spatial3DView(
        origin="/",
        name="Arena",
        contents=["+ /world/**", "+ /plans/**", "+ /rollouts/**"],
        line_grid=rrb.LineGrid3D(visible=False),
        eye_controls=rrb.EyeControls3D(
            position=[0.0, -2.2 * half, 2.4 * half], look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    left = (
        rrb.Vertical(scene, rrb.Spatial2DView(origin="camera", name="MuJoCo camera"), row_shares=[3, 2])
        if has_camera
        else scene
    )
    side: list[rrb.View] = [rrb.TextDocumentView(origin="info/decision", name="Task and decision")]
    if has_estimates:
        side.append(rrb.BarChartView(origin="estimates", name="p-hat and Hoeffding bounds per candidate"))
    side.append(rrb.TextLogView(origin="events", name="Events"))
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*side, row_shares=[3, 2, 2][: len(side)]), column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE_SIM, expanded=True),
        collapse_panels=False,
    )


def sweep_blueprint() -> rrb.Blueprint:
    """The sweep layout: robust success (and its interval) per agent over p_slip, and the table."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.TimeSeriesView(
                origin="sweep", name="Robust success vs p_slip (%)", axis_y=rrb.ScalarAxis(range=(0.0, 1.0))
            ),
            rrb.TextDocumentView(origin="info/table", name="Sweep"),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE_P_SLIP),
        collapse_panels=False,
    )


# ---- entry points --------------------------------------------------------------------------
def record_episode(result, path: Path, rollout_sample: int = 16, render: bool = False) -> Path:
    """Write one episode to ``path``: arena, plans, a rollout sample, estimates, trajectory, events.

    Args:
        result: An :class:`~crux_mj.episode.EpisodeResult`.
        path: Target ``.rrd`` file (overwritten if it exists; check first with
            :func:`check_output_path` to refuse).
        rollout_sample: How many of each candidate's counterfactual rollouts to draw
            (the first ones CRUX ran, see :func:`_rollout_sample`); 0 draws none.
        render: Also log MuJoCo camera frames, one per action. Needs an offscreen
            OpenGL context: on a headless Linux machine, ``MUJOCO_GL=egl`` must be set
            before ``mujoco`` is first imported.

    Returns:
        The path written.

    Raises:
        OutputPathError: If the path cannot be written.
        RenderError: If ``render`` is set and no OpenGL context can be made; raised
            before anything is written.
    """
    if rollout_sample < 0:
        raise ConfigError(f"rollout_sample must not be negative, got {rollout_sample}")
    frames = render_frames(result) if render else None
    cfg, d = result.config, result.decision
    has_estimates = d.hoeffding_gap is not None
    z = cfg.arena.agent_radius_m
    blueprint = episode_blueprint(cfg.arena, has_estimates, frames is not None)
    with Recorder(path, f"crux_mj {d.agent} seed {result.seed}", blueprint) as rec:
        s = rec.stream
        kept = 0 if d.rollout_paths is None else d.rollout_paths.shape[1]
        sample = _rollout_sample(result, min(rollout_sample, kept)) if has_estimates and rollout_sample and kept else None
        s.log(
            "info/decision",
            rr.TextDocument(_decision_markdown(result, sample), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        _log_arena(s, cfg.arena, result.task.objects)
        _log_plans(s, result, z)
        if sample is not None:
            _log_rollouts(s, cfg.arena, sample, 0.5 * z)
        if has_estimates:
            _log_estimates(s, result)
        _log_agent(s, result)
        _log_events(s, result)
        if frames is not None:
            _log_frames(s, cfg.arena, *frames)
    return Path(path)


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


def record_sweep(path: Path, points: Sequence[SweepPoint]) -> Path:
    """Write a sweep summary: each agent's robust success and 95 % bounds as time series over p_slip.

    Entities ``sweep/<agent>/robust_success``, ``sweep/<agent>/ci_lo`` and
    ``sweep/<agent>/ci_hi`` hold one scalar per p_slip on the ``p_slip_percent``
    time line; ``info/table`` holds the same numbers as a table.

    Raises:
        ConfigError: If there are no points, or a p_slip is not a whole percentage.
        OutputPathError: If the path cannot be written.
    """
    if not points:
        raise ConfigError("a sweep recording needs at least one point")
    times = {p.p_slip: p_slip_percent(p.p_slip) for p in points}
    agents = sorted({p.agent for p in points})
    table = ["| agent | p_slip | robust success | 95 % CI |", "|---|---|---|---|"]
    with Recorder(path, "crux_mj sweep", sweep_blueprint(), SWEEP_APPLICATION_ID) as rec:
        for a, agent in enumerate(agents):
            mine = sorted((p for p in points if p.agent == agent), key=lambda p: p.p_slip)
            rgb = _SWEEP_RGBA[a % len(_SWEEP_RGBA)]
            faint = (*rgb, 110)
            index = [rr.TimeColumn(TIMELINE_P_SLIP, sequence=[times[p.p_slip] for p in mine])]
            for field, style in (
                ("robust_success", rr.SeriesLines(colors=[rgb], widths=[2.5], names=[agent])),
                ("ci_lo", rr.SeriesLines(colors=[faint], widths=[1.0], names=[f"{agent} 95% CI low"])),
                ("ci_hi", rr.SeriesLines(colors=[faint], widths=[1.0], names=[f"{agent} 95% CI high"])),
            ):
                entity = f"sweep/{agent}/{field}"
                rec.stream.log(entity, style, static=True)
                rec.stream.send_columns(
                    entity, indexes=index, columns=rr.Scalars.columns(scalars=[getattr(p, field) for p in mine])
                )
            table += [
                f"| {agent} | {p.p_slip:g} | {p.robust_success:.3f} | [{p.ci_lo:.3f}, {p.ci_hi:.3f}] |" for p in mine
            ]
        rec.stream.log("info/table", rr.TextDocument("\n".join(table), media_type=rr.MediaType.MARKDOWN), static=True)
    return Path(path)

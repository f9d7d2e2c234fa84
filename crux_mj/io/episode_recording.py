"""An episode as a Rerun recording: the arena, the plans, the rollouts the decision ran, the estimates, the execution.

Entity paths::

    world/floor, world/lines, world/walls       static arena
    world/objects/<L>, world/labels            static mesh per object; all labels
    world/start                                the nominal and the perturbed start
    world/agent                                sphere, one row per physics step
    world/trajectory                           the executed path (static)
    plans                                      strip k: candidate k's nominal plan (hover for its goal); the chosen one thick
    plans/chosen                               the chosen plan's goal, at its end
    rollouts/succeeded/<k>, rollouts/failed/<k> the first rollouts of candidate k as the engine ran them
    estimates/p_hat, estimates/chosen          p-hat per candidate (bar chart)
    info/decision                              the verdict, the task, the candidates
    events/visits, events/slips, events/verdict on the time lines
    camera/top                                 MuJoCo frames, one per action (``render``)

Time lines: ``step`` counts actions and ``sim_time`` physics seconds. Physics sample i
(the start is sample 0, then one per ``mj_step``) is at ``sim_time`` i * timestep and at
``step`` ceil(i / S) for S steps per action: the samples of action a (from 0) are at
step a + 1, so at step a the viewer shows the agent after a actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..agents.decision import true_automaton
from ..agents.episode import EpisodeResult
from ..config import ArenaConfig
from ..errors import ConfigError
from ..logic.formulas import describe
from ..world.arena import wall_boxes
from ..world.grid import Action, Cell, cell_index, cell_rowcol_to_xy, cells_of, cells_rowcol_to_xy, step_cell
from ..world.meshes import AGENT_RGBA, object_mesh
from .recorder import Recorder, rgba32, with_z
from .render import render_frames

TIMELINE_STEP = "step"
TIMELINE_SIM = "sim_time"
#: Faint rollout strips are fanned out by up to this much so overlapping paths stay visible.
ROLLOUT_FAN_M = 0.06
CHOSEN_RGBA = (255, 140, 0, 255)
PLAN_RGBA = (120, 120, 120, 200)
SUCCEEDED_RGBA = (60, 175, 80, 110)
FAILED_RGBA = (235, 130, 130, 45)
START_RGBA = (255, 255, 255, 255)
_TILE_RGBA = ((235, 235, 225, 255), (215, 215, 205, 255))
_AGENT = tuple(int(255 * c) for c in AGENT_RGBA)


def application_id(agent: str, camera: bool) -> str:
    """The application id of an episode's layout: one per agent, with or without the camera view."""
    return f"crux_mj_{agent}" + ("_camera" if camera else "")


def _cells_xy(rowcol: np.ndarray, arena: ArenaConfig) -> np.ndarray:
    return cells_rowcol_to_xy(rowcol, arena.grid_size, arena.cell_size_m)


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
    tiles = with_z(_cells_xy(np.stack([rows, cols], axis=1), arena), -0.005)
    colors = np.where((rows + cols) % 2 == 0, *rgba32(_TILE_RGBA))
    stream.log(
        "world/floor",
        rr.Boxes3D(centers=tiles, half_sizes=[[cell / 2, cell / 2, 0.005]], colors=colors, fill_mode="solid"),
        static=True,
    )
    ticks = np.linspace(-half, half, g + 1)
    lines = [[[t, -half, 0.002], [t, half, 0.002]] for t in ticks] + [
        [[-half, t, 0.002], [half, t, 0.002]] for t in ticks
    ]
    stream.log("world/lines", rr.LineStrips3D(lines, colors=rgba32((90, 90, 90)), radii=0.004), static=True)
    boxes = wall_boxes(arena)
    walls = rr.Boxes3D(
        centers=[b[1] for b in boxes],
        half_sizes=[b[2] for b in boxes],
        colors=rgba32((115, 100, 90)),
        fill_mode="solid",
    )
    stream.log("world/walls", walls, static=True)
    scale = arena.object_size_m  # as in the arena's spec, so the meshes match what MuJoCo renders
    tags = []
    for index, (label, obj_cell) in enumerate(objects):
        mesh = object_mesh(index, len(objects))
        x, y = cell_rowcol_to_xy(obj_cell, g, cell)
        albedo = int(rgba32(tuple(int(255 * c) for c in mesh.rgba))[0])
        positions = mesh.vertices * scale + [x, y, scale / 2.0]
        stream.log(
            f"world/objects/{label}",
            rr.Mesh3D(vertex_positions=positions, triangle_indices=mesh.faces, albedo_factor=albedo),
            static=True,
        )
        tags.append([x, y, 1.3 * scale])
    # white tags: the labels' boxes take the points' colour, and dark text reads on white
    labels = rr.Points3D(
        tags, labels=[label for label, _ in objects], radii=0.01, colors=rgba32((255, 255, 255)), show_labels=True
    )
    stream.log("world/labels", labels, static=True)


def _log_start(stream: rr.RecordingStream, result: EpisodeResult) -> None:
    """The nominal start and, where the noise moved it, the perturbed start the execution began from."""
    arena, nominal = result.config.arena, result.task.start
    executed = Cell(*(int(v) for v in result.execution.targets[0]))
    if executed == nominal:
        cells, labels, colors = [nominal], ["start"], [_AGENT]
    else:
        cells, labels, colors = [nominal, executed], ["nominal start", "perturbed start"], [START_RGBA, _AGENT]
    points = with_z(_cells_xy(np.array(cells), arena), 0.02)
    stream.log(
        "world/start",
        rr.Points3D(points, labels=labels, colors=rgba32(colors), radii=0.05, show_labels=True),
        static=True,
    )


def _log_plans(stream: rr.RecordingStream, result: EpisodeResult, z_m: float) -> None:
    """Every candidate's nominal plan as strip k of ``plans`` (its goal on hover), the chosen one thick and orange,
    and the chosen goal at its plan's end."""
    d, arena = result.decision, result.config.arena
    chosen = np.arange(len(d.scores)) == d.chosen_index
    strips = [with_z(_cells_xy(np.array(s.plan.cells), arena), z_m + 0.002 * k) for k, s in enumerate(d.scores)]
    labels = [f"{k}: {describe(s.candidate.goal)}" for k, s in enumerate(d.scores)]
    plans = rr.LineStrips3D(
        strips,
        colors=np.where(chosen, *rgba32([CHOSEN_RGBA, PLAN_RGBA])),
        radii=np.where(chosen, 0.02, 0.008).astype(np.float32),
        labels=labels,
        show_labels=False,
    )
    stream.log("plans", plans, static=True)
    end = strips[d.chosen_index][-1] + [
        0.0,
        0.0,
        2.0 * result.config.arena.object_size_m,
    ]  # above the object's own label
    tag = rr.Points3D(
        [end],
        labels=[f"chosen: {describe(d.chosen.candidate.goal)}"],
        colors=rgba32(CHOSEN_RGBA),
        radii=0.02,
        show_labels=True,
    )
    stream.log("plans/chosen", tag, static=True)


def _rollout_sample(result: EpisodeResult, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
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
    """Each candidate's rollout sample as faint strips, under ``rollouts/succeeded`` and ``rollouts/failed``
    (each hidden with one click in the viewer)."""
    for k, (xy, ok) in enumerate(sample):
        fan = (np.arange(len(ok)) / max(len(ok) - 1, 1) - 0.5) * ROLLOUT_FAN_M
        strips = with_z(xy + fan[:, None, None], z_m)
        for kind, mask, rgba in (("succeeded", ok, SUCCEEDED_RGBA), ("failed", ~ok, FAILED_RGBA)):
            if mask.any():
                stream.log(
                    f"rollouts/{kind}/{k}", rr.LineStrips3D(strips[mask], colors=rgba32(rgba), radii=0.003), static=True
                )


def _log_estimates(stream: rr.RecordingStream, result: EpisodeResult) -> None:
    """p-hat of every candidate as a bar at x = k, the chosen one again in orange."""
    d = result.decision
    p = np.array([s.estimate for s in d.scores], dtype=np.float64)
    k = np.arange(len(p), dtype=np.float64)
    for name, x, values, rgba in (
        ("p_hat", k, p, PLAN_RGBA),
        ("chosen", k[[d.chosen_index]], p[[d.chosen_index]], CHOSEN_RGBA),
    ):
        chart = rr.BarChart(
            values, abscissa=x, widths=np.full(len(x), 0.6, dtype=np.float32), color=int(rgba32(rgba)[0])
        )
        stream.log(f"estimates/{name}", chart, static=True)


# ---- the time lines ---------------------------------------------------------------------
def _log_agent(stream: rr.RecordingStream, result: EpisodeResult) -> None:
    """The agent as a sphere on both time lines, all physics steps in one batch, and its path."""
    arena = result.config.arena
    pts = with_z(result.execution.positions, arena.agent_radius_m)
    columns = rr.Ellipsoids3D.columns(centers=pts)
    stream.send_columns("world/agent", indexes=_time_columns(np.arange(len(pts)), arena), columns=columns)
    r = arena.agent_radius_m
    stream.log(
        "world/agent", rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=rgba32(_AGENT), fill_mode="solid"), static=True
    )
    stream.log("world/trajectory", rr.LineStrips3D([pts], colors=rgba32(_AGENT), radii=0.01), static=True)


def _episode_events(result: EpisodeResult) -> dict[str, list[tuple[int, str, str]]]:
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
                visits.append(
                    (i, "INFO", f"visit {by_cell[c]}: the true goal advances, {truth.dist[q, c]} moves from done")
                )
            else:
                visits.append((i, "DEBUG", f"visit {by_cell[c]}: no progress on the true goal"))
        prev = c
    slips = []
    if tuple(targets[0]) != tuple(task.start):
        slips.append((0, "WARN", f"start perturbed from {tuple(task.start)} to {tuple(int(v) for v in targets[0])}"))
    # Open loop, the commanded move of action t is the plan's; closed loop (a move table too) it depends on
    # where the agent was, which the policy knows, so only the open-loop case is shown.
    chosen = result.decision.chosen
    actions = () if cfg.agent.closed_loop or chosen.table is not None else chosen.plan.actions
    for t, a in enumerate(actions[: len(targets) - 1]):
        here, there = Cell(*targets[t]), Cell(*targets[t + 1])
        if step_cell(here, a, g) != there:
            went = (
                "nowhere (wall)"
                if there == here
                else next(Action(b).name for b in Action if step_cell(here, b, g) == there)
            )
            slips.append((t * steps + 1, "WARN", f"action {t} slipped: commanded {Action(a).name}, moved {went}"))
    ok = result.execution.success
    verdict = f"verdict: {'SUCCESS' if ok else 'FAILURE'} on the true goal {describe(task.true_goal)}"
    return {"visits": visits, "slips": slips, "verdict": [(len(positions) - 1, "INFO" if ok else "ERROR", verdict)]}


def _log_events(stream: rr.RecordingStream, result: EpisodeResult) -> None:
    """Every event kind as a text log on both time lines, one batch each."""
    for kind, events in _episode_events(result).items():
        if events:
            columns = rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events])
            stream.send_columns(
                f"events/{kind}", indexes=_time_columns([e[0] for e in events], result.config.arena), columns=columns
            )


def decision_markdown(result: EpisodeResult, sample: list[tuple[np.ndarray, np.ndarray]] | None) -> str:
    """The text panel: the verdict first, then the task, every candidate with its estimate and interval, and why."""
    d, noise, task = result.decision, result.config.noise, result.task
    verdict = "SUCCESS" if result.execution.success else "FAILURE"
    lines = [
        f"**{verdict}**: executed candidate {d.chosen_index} ({describe(d.chosen.candidate.goal)}); "
        f"the true goal is {describe(task.true_goal)}",
        "",
        f"**Instruction:** {task.instruction}  **True goal:** `{task.true_goal}`",
        "",
        f"**Agent:** {d.agent} · **world model:** {result.world_model} · **seed:** {result.seed}"
        + ("" if result.task_index is None else f" · **task:** {result.task_index}")
        + " · "
        f"**p_slip** {noise.p_slip} · **start radius** {noise.start_radius}",
        "",
    ]
    if d.hoeffding_gap is None:
        lines += ["| k | goal | origin | plan |", "|---|---|---|---|"]
        lines += [
            f"| {k} | {describe(s.candidate.goal)} | {s.candidate.origin} | {s.plan.length} |"
            for k, s in enumerate(d.scores)
        ]
        if d.chosen.table is not None:
            lines += [
                "",
                f"The optimal agent executes the optimal policy for the true task in the abstract model (V* = "
                f"{d.chosen.value:.4f} there), closed loop by its move table; it runs no rollouts. Its plan is its "
                "path without noise.",
            ]
        else:
            lines += ["", "The baseline executes the plan of its single parse; it runs no rollouts."]
        return "\n".join(lines)
    h = d.hoeffding_gap / 2.0
    if d.scoring == "belief":
        lines += ["**Scoring: belief.** Readings of the instruction, with their prior weights:", ""]
        lines += [f"- {r.weight:.2f}: `{r.goal}`" for r in d.readings] + [""]
        rule = "expected satisfaction of the readings under their weights"
    else:
        lines += ["**Scoring: oracle**: against the true task, as the paper does.", ""]
        rule = "share of rollouts that met the true task"
    lines += [
        "| k | task | origin | plan | score | Hoeffding interval | drawn: met the true task |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, s in enumerate(d.scores):
        mark = " **chosen**" if k == d.chosen_index else ""
        drawn = "" if sample is None else f"{int(sample[k][1].sum())} / {len(sample[k][1])}"
        lines.append(
            f"| {k}{mark} | {describe(s.candidate.goal)} | {s.candidate.origin} | {s.plan.length} | {s.estimate:.3f} "
            f"| [{max(s.estimate - h, 0.0):.3f}, {min(s.estimate + h, 1.0):.3f}] | {drawn} |"
        )
    lines += [
        "",
        f"CRUX executes the candidate with the highest score, the {rule} over N = {d.chosen.rollouts} counterfactual "
        f"rollouts (ties go to the earliest). With probability at least {1 - d.delta:g}, every score is within {h:.3f} of "
        f"its expectation, so the chosen one's is within the Theorem 3 gap {d.hoeffding_gap:.3f} of the best.",
    ]
    return "\n".join(lines)


def episode_blueprint(arena: ArenaConfig, has_estimates: bool, has_camera: bool) -> rrb.Blueprint:
    """The episode layout: the arena in 3D (and the camera) over the events, beside the decision and the estimates."""
    half = arena.grid_size * arena.cell_size_m / 2.0
    scene = rrb.Spatial3DView(
        origin="/",
        name="Arena",
        contents=["+ /world/**", "+ /plans/**", "+ /rollouts/**"],
        line_grid=rrb.LineGrid3D(visible=False),
        eye_controls=rrb.EyeControls3D(
            position=[0.0, -1.25 * half, 2.1 * half], look_target=[0.0, -0.1 * half, 0.0], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    left = [scene] + ([rrb.Spatial2DView(origin="camera", name="MuJoCo camera")] if has_camera else [])
    left.append(rrb.TextLogView(origin="events", name="Events"))
    right: list[rrb.View] = [rrb.TextDocumentView(origin="info/decision", name="Decision")]
    if has_estimates:
        right.append(
            rrb.BarChartView(
                origin="estimates",
                name="p-hat per candidate k (orange: chosen)",
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left, row_shares=[4, 3, 2][: len(left)] if has_camera else [3, 1]),
            rrb.Vertical(*right, row_shares=[3, 2][: len(right)]),
            column_shares=[1, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE_SIM, state="collapsed"),
    )


def record_episode(result: EpisodeResult, path: Path, rollout_sample: int = 16, render: bool = False) -> Path:
    """Write one episode to ``path``: arena, plans, its rollouts as run, estimates, trajectory, events.

    Args:
        result: The episode; its decision's kept rollout paths (if any) are drawn.
        path: Target ``.rrd`` file (overwritten if it exists; check first with
            :func:`~crux_mj.io.files.check_output_file` to refuse).
        rollout_sample: How many of each candidate's kept rollouts to draw; 0 draws none.
        render: Also log MuJoCo camera frames, one per action. Needs an offscreen OpenGL
            context: on headless Linux, ``MUJOCO_GL=egl`` set before ``mujoco`` is first
            imported (:func:`crux_mj.environment.prepare` does it).

    Raises:
        OutputPathError: If the path cannot be written.
        RenderError: If ``render`` is set and no OpenGL context can be made; raised before anything is written.
    """
    if rollout_sample < 0:
        raise ConfigError(f"rollout_sample must not be negative, got {rollout_sample}")
    frames = render_frames(result) if render else None
    cfg, d = result.config, result.decision
    has_estimates = d.hoeffding_gap is not None
    kept = 0 if d.rollout_paths is None else d.rollout_paths.shape[1]
    sample = _rollout_sample(result, min(rollout_sample, kept)) if has_estimates and rollout_sample and kept else None
    blueprint = episode_blueprint(cfg.arena, has_estimates, frames is not None)
    with Recorder(path, f"crux_mj {result.title}", blueprint, application_id(d.agent, frames is not None)) as rec:
        s, z = rec.stream, cfg.arena.agent_radius_m
        s.log(
            "info/decision",
            rr.TextDocument(decision_markdown(result, sample), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        _log_arena(s, cfg.arena, result.task.objects)
        _log_start(s, result)
        _log_plans(s, result, z)
        if sample is not None:
            _log_rollouts(s, cfg.arena, sample, 0.5 * z)
        if has_estimates:
            _log_estimates(s, result)
        _log_agent(s, result)
        _log_events(s, result)
        if frames is not None:
            index, jpegs = frames
            columns = rr.EncodedImage.columns(blob=jpegs, media_type=["image/jpeg"] * len(jpegs))
            s.send_columns("camera/top", indexes=_time_columns(index, cfg.arena), columns=columns)
    return Path(path)

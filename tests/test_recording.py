"""Recordings read back with rerun.chunk.RrdReader: layout, time lines, blueprint, finalisation, viewer."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import threading
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from crux_mj.agents.episode import run_episode
from crux_mj.config import ROLLOUT_SAMPLE, AgentConfig, NoiseConfig, RunConfig
from crux_mj.errors import ConfigError, OutputPathError, RenderError
from crux_mj.io import viewer
from crux_mj.io.episode_recording import SUCCEEDED_RGBA, TIMELINE_SIM, TIMELINE_STEP, application_id, record_episode
from crux_mj.io.recorder import STATUS_COMPLETE, Recorder
from crux_mj.io.sweep_recording import APPLICATION_ID as SWEEP_APPLICATION_ID
from crux_mj.io.sweep_recording import TIMELINE_P_SLIP, SweepPoint, record_sweep
from crux_mj.logic.formulas import describe
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.world.grid import cell_rowcol_to_xy

ROLLOUTS = 20
#: Mild noise, so the rollouts of the base candidate both succeed and fail.
CFG = RunConfig(noise=NoiseConfig(p_slip=0.15, start_radius=1), agent=AgentConfig(rollouts=ROLLOUTS))


@pytest.fixture(scope="module")
def episodes():
    """CRUX episodes by seed, keeping every rollout's path, and one baseline episode."""
    with MujocoEngine(nthread=1) as engine:
        crux = {seed: run_episode(CFG, "crux", seed, engine, keep_paths=ROLLOUTS) for seed in (3, 4, 7)}
        baseline = run_episode(CFG, "baseline", 3, engine)
    return crux, baseline


class Rrd:
    """The recording store of one file, by entity path, and the file's blueprint stores."""

    def __init__(self, path):
        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.chunks = defaultdict(list)
        for chunk in reader.stream():
            self.chunks[chunk.entity_path].append(chunk)
        self.blueprint_chunks = [c for bp in self.blueprints for c in reader.stream(store=bp)]
        self.manifest = reader.store()  # only a finalised file (with Rerun's footer) has one

    def entities(self) -> set[str]:
        return set(self.chunks)

    def temporal(self, entity):
        return [c for c in self.chunks[entity] if not c.is_static]

    def column(self, entity, name, static=None):
        """All values of a column of an entity's chunks, in file order."""
        out = []
        for c in self.chunks[entity]:
            if static is not None and c.is_static != static:
                continue
            rb = c.to_record_batch()
            if name in rb.schema.names:
                col = rb.column(name)
                if pa.types.is_duration(col.type):
                    col = col.cast(pa.int64())
                out.extend(col.to_pylist())
        return out

    def status(self):
        return self.column("/__properties/status", "status")[-1][0]

    def blueprint_column(self, name) -> list:
        """Every value of a column of the file's blueprint, in file order."""
        out = []
        for c in self.blueprint_chunks:
            rb = c.to_record_batch()
            if name in rb.schema.names:
                out += rb.column(name).to_pylist()
        return out

    def view_classes(self) -> list[str]:
        classes = []
        for c in self.blueprint_chunks:
            rb = c.to_record_batch()
            if "ViewBlueprint:class_identifier" in rb.schema.names:
                classes += [v[0] for v in rb.column("ViewBlueprint:class_identifier").to_pylist()]
        return classes


def _cells_xy(cells, arena):
    return np.array([cell_rowcol_to_xy(c, arena.grid_size, arena.cell_size_m) for c in cells])


def test_episode_entities_plans_and_static_logging(episodes, tmp_path):
    result = episodes[0][3]
    path = record_episode(result, tmp_path / "ep.rrd")
    rrd = Rrd(path)
    d = result.decision
    expected = {
        "/world/floor",
        "/world/lines",
        "/world/walls",
        "/world/agent",
        "/world/trajectory",
        "/world/start",
        "/info/decision",
    }
    expected |= {f"/world/objects/{label}" for label in result.task.labels} | {
        "/world/labels",
        "/plans",
        "/plans/chosen",
    }
    expected |= {"/estimates/p_hat", "/estimates/chosen", "/events/visits", "/events/verdict"}
    assert expected <= rrd.entities()
    assert any(e.startswith("/rollouts/failed/") for e in rrd.entities()) and any(
        e.startswith("/rollouts/succeeded/") for e in rrd.entities()
    )
    assert not any(e.startswith("/camera") for e in rrd.entities())
    assert len(rrd.recordings) == 1 and rrd.recordings[0].application_id == application_id("crux", False)
    assert rrd.status() == STATUS_COMPLETE
    # only the agent and the events live on the time lines; everything else is static
    for entity, chunks in rrd.chunks.items():
        timed = entity == "/world/agent" or entity.startswith("/events")
        assert all(c.is_static for c in chunks if not timed), entity
    # every candidate's plan passes through its planned cells; only the chosen one is thick
    arena = result.config.arena
    strips = rrd.column("/plans", "LineStrips3D:strips")[0]
    labels = rrd.column("/plans", "LineStrips3D:labels")[0]
    radii = rrd.column("/plans", "LineStrips3D:radii")[0]
    assert len(strips) == len(labels) == len(radii) == len(d.scores)
    for k, s in enumerate(d.scores):
        assert np.allclose(np.array(strips[k])[:, :2], _cells_xy(s.plan.cells, arena), atol=1e-6)
        assert labels[k] == f"{k}: {describe(s.candidate.goal)}"
        assert (radii[k] == max(radii)) == (k == d.chosen_index)
    assert rrd.column("/plans", "LineStrips3D:show_labels")[0] == [False]  # on hover, not piled up in the arena
    (tag,) = rrd.column("/plans/chosen", "Points3D:labels")[0]
    assert tag == "chosen: " + describe(d.chosen.candidate.goal)
    assert np.allclose(
        rrd.column("/plans/chosen", "Points3D:positions")[0][0][:2], _cells_xy(d.chosen.plan.cells[-1:], arena)[0]
    )
    assert rrd.column("/world/labels", "Points3D:labels")[0] == list(result.task.labels)
    start_labels = rrd.column("/world/start", "Points3D:labels")[0]
    moved = tuple(result.execution.targets[0]) != tuple(result.task.start)
    assert start_labels == (["nominal start", "perturbed start"] if moved else ["start"])

    def bars(name):
        (row,) = rrd.column(f"/estimates/{name}", "BarChart:values")
        (x,) = rrd.column(f"/estimates/{name}", "BarChart:abscissa")
        return np.array(x[0]["buffer"]), np.array(row[0]["buffer"])

    p_hat = np.array([s.estimate for s in d.scores])
    x, v = bars("chosen")
    assert np.allclose(x, [d.chosen_index]) and np.allclose(v, p_hat[d.chosen_index])
    x, v = bars("p_hat")
    assert np.allclose(x, np.arange(len(p_hat))) and np.allclose(v, p_hat)
    text = rrd.column("/info/decision", "TextDocument:text")[0][0]
    first = text.splitlines()[0]
    assert (
        "SUCCESS" if result.execution.success else "FAILURE"
    ) in first and f"candidate {d.chosen_index}" in first  # the verdict first
    assert result.task.instruction in text and all(f"| {k}" in text for k in range(len(d.scores)))


def test_agent_has_one_row_per_physics_step_on_both_time_lines(episodes, tmp_path):
    result = episodes[0][4]
    rrd = Rrd(record_episode(result, tmp_path / "ep.rrd"))
    positions = result.execution.positions
    arena = result.config.arena
    assert all(set(c.timeline_names) == {TIMELINE_STEP, TIMELINE_SIM} for c in rrd.temporal("/world/agent"))
    assert sum(c.num_rows for c in rrd.temporal("/world/agent")) == len(positions)
    centers = np.array([row[0] for row in rrd.column("/world/agent", "Ellipsoids3D:centers", static=False)])
    steps = np.array(rrd.column("/world/agent", TIMELINE_STEP, static=False))
    sim_ns = np.array(rrd.column("/world/agent", TIMELINE_SIM, static=False))
    assert np.allclose(centers[:, :2], positions, atol=1e-6)
    i = np.arange(len(positions))
    assert np.allclose(sim_ns, i * arena.timestep_s * 1e9, atol=1.0)
    # physics samples of action a are at step a + 1; at step a the agent has done a actions
    assert np.array_equal(steps, np.ceil(i / arena.steps_per_action).astype(int))
    assert steps[-1] == len(result.execution.targets) - 1
    verdict_steps = rrd.column("/events/verdict", TIMELINE_STEP)
    assert verdict_steps == [steps[-1]]


def test_rollout_strips_are_the_rollouts_crux_counted(episodes, tmp_path):
    # With the whole budget drawn, the succeeded strips of each candidate are exactly the
    # rollouts CRUX counted as successes, and the strips are the paths the engine ran.
    result = episodes[0][7]
    rrd = Rrd(record_episode(result, tmp_path / "ep.rrd", rollout_sample=ROLLOUTS))
    d = result.decision
    counts = []
    for k, s in enumerate(d.scores):
        ok = [
            len(rrd.column(f"/rollouts/{kind}/{k}", "LineStrips3D:strips")[0])
            if f"/rollouts/{kind}/{k}" in rrd.entities()
            else 0
            for kind in ("succeeded", "failed")
        ]
        assert sum(ok) == ROLLOUTS
        counts.append(ok[0])
    assert counts == [s.successes[0] for s in d.scores]  # one reading, the true task
    assert 0 < sum(counts) < ROLLOUTS * len(counts)  # the test would be weak otherwise
    k = next(k for k, c in enumerate(counts) if c)
    assert rrd.column(f"/rollouts/succeeded/{k}", "LineStrips3D:colors")[0] == [
        int.from_bytes(bytes(SUCCEEDED_RGBA), "big")
    ]
    small = Rrd(record_episode(result, tmp_path / "small.rrd", rollout_sample=3))
    assert (
        sum(
            len(small.column(e, "LineStrips3D:strips")[0])
            for e in small.entities()
            if e.startswith("/rollouts/") and e.endswith("/0")
        )
        == 3
    )


def test_blueprint_is_stored_in_the_file_and_each_layout_has_its_own_application(episodes, tmp_path):
    rrd = Rrd(record_episode(episodes[0][3], tmp_path / "ep.rrd"))
    assert len(rrd.blueprints) == 1
    assert rrd.blueprints[0].application_id == rrd.recordings[0].application_id == application_id("crux", False)
    base = Rrd(record_episode(episodes[1], tmp_path / "base.rrd"))
    assert base.recordings[0].application_id == base.blueprints[0].application_id == application_id("baseline", False)
    ids = {application_id(a, c) for a in ("baseline", "crux") for c in (False, True)} | {SWEEP_APPLICATION_ID}
    assert len(ids) == 5  # a file never inherits another layout in the viewer
    assert {"3D", "TextDocument", "BarChart", "TextLog"} <= set(rrd.view_classes())
    queries = set()
    for c in rrd.blueprint_chunks:
        rb = c.to_record_batch()
        if "ViewContents:query" in rb.schema.names:
            queries.update(rb.column("ViewContents:query").to_pylist()[0])
    assert {"+ /world/**", "+ /plans/**", "+ /rollouts/**"} <= queries


def test_baseline_recording_has_no_rollouts_or_estimates(episodes, tmp_path):
    result = episodes[1]
    rrd = Rrd(record_episode(result, tmp_path / "base.rrd"))
    assert "/plans" in rrd.entities()
    assert not any(e.startswith(("/rollouts", "/estimates")) for e in rrd.entities())
    assert "BarChart" not in rrd.view_classes()
    assert sum(c.num_rows for c in rrd.temporal("/world/agent")) == len(result.execution.positions)


def test_default_episode_file_is_small(tmp_path):
    with MujocoEngine(nthread=1) as engine:
        result = run_episode(RunConfig(noise=NoiseConfig(0.3, 1)), "crux", 7, engine, keep_paths=ROLLOUT_SAMPLE)
    path = record_episode(result, tmp_path / "ep7.rrd")
    assert path.stat().st_size < 5_000_000


def test_concurrent_recordings_do_not_mix(episodes, tmp_path):
    a, b = episodes[0][3], episodes[0][4]
    assert len(a.execution.positions) != len(b.execution.positions) or not np.allclose(
        a.execution.positions, b.execution.positions
    )
    barrier = threading.Barrier(2)
    errors = []

    def write(result, path):
        try:
            barrier.wait()
            for _ in range(3):  # overwrite a few times so the writers overlap
                record_episode(result, path)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(r, tmp_path / f"{r.seed}.rrd")) for r in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    ids = set()
    for result in (a, b):
        rrd = Rrd(tmp_path / f"{result.seed}.rrd")
        assert len(rrd.recordings) == 1
        ids.add(rrd.recordings[0].recording_id)
        centers = np.array([row[0] for row in rrd.column("/world/agent", "Ellipsoids3D:centers", static=False)])
        assert centers.shape[0] == len(result.execution.positions)
        assert np.allclose(centers[:, :2], result.execution.positions, atol=1e-6)
        text = rrd.column("/info/decision", "TextDocument:text")[0][0]
        assert f"**seed:** {result.seed}" in text
    assert len(ids) == 2
    assert not list(tmp_path.glob(".*.part"))


def test_interrupted_writer_leaves_a_finalised_file(tmp_path):
    path = tmp_path / "broken.rrd"
    with pytest.raises(RuntimeError, match="boom"), Recorder(path, "interrupted", rrb.Blueprint(), "test") as rec:
        assert not path.exists()  # nothing half-written ever sits at the target
        rec.stream.log("world/thing", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
        raise RuntimeError("boom")
    rrd = Rrd(path)  # reads the footer: the file was finalised
    assert "/world/thing" in rrd.entities()
    assert rrd.status() == "incomplete: RuntimeError: boom"
    assert not list(tmp_path.glob(".*.part"))


class _InterruptedExecution:
    """An execution whose trajectory is interrupted (Ctrl-C) when the recording reaches it."""

    def __init__(self, execution):
        self.targets, self.success, self.settle_error_m = execution.targets, execution.success, execution.settle_error_m

    @property
    def positions(self):
        raise KeyboardInterrupt


def test_ctrl_c_during_an_episode_recording_leaves_what_was_logged(episodes, tmp_path):
    import dataclasses

    result = episodes[0][3]
    interrupted = dataclasses.replace(result, execution=_InterruptedExecution(result.execution))
    path = tmp_path / "ctrl-c.rrd"
    with pytest.raises(KeyboardInterrupt):
        record_episode(interrupted, path)
    rrd = Rrd(path)
    assert "/plans" in rrd.entities() and "/world/agent" not in rrd.entities()
    assert rrd.status() == "incomplete: KeyboardInterrupt"
    assert len(rrd.blueprints) == 1
    assert not list(tmp_path.glob(".*.part"))


def test_recorder_refuses_a_missing_folder(tmp_path):
    with pytest.raises(OutputPathError):
        Recorder(tmp_path / "no-such-folder" / "x.rrd", "x", rrb.Blueprint(), "test")
    with pytest.raises(ConfigError):
        record_episode(None, tmp_path / "x.rrd", rollout_sample=-1)


def test_sweep_recording_has_the_series(tmp_path):
    values = {"baseline": [0.9, 0.6, 0.3], "crux": [0.95, 0.8, 0.55]}
    # given out of p_slip order; the series must come out sorted
    points = [
        SweepPoint(p, agent, vs[i], vs[i] - 0.05, vs[i] + 0.05)
        for agent, vs in values.items()
        for i, p in ((2, 0.2), (0, 0.0), (1, 0.1))
    ]
    png = (Path(__file__).resolve().parents[1] / "assets" / "figures" / "figure1.png").read_bytes()
    rrd = Rrd(record_sweep(tmp_path / "sweep.rrd", points, png))
    assert rrd.recordings[0].application_id == SWEEP_APPLICATION_ID
    assert rrd.column("/figure", "EncodedImage:media_type")[0] == ["image/png"] and "2D" in rrd.view_classes()
    assert "TimeSeries" in rrd.view_classes()
    for agent in values:
        mine = sorted((p for p in points if p.agent == agent), key=lambda p: p.p_slip)
        for field in ("robust_success", "ci_lo", "ci_hi"):
            entity = f"/sweep/{agent}/{field}"
            assert all(c.timeline_names == [TIMELINE_P_SLIP] for c in rrd.temporal(entity))
            assert rrd.column(entity, TIMELINE_P_SLIP, static=False) == [0, 10, 20]
            got = [v[0] for v in rrd.column(entity, "Scalars:scalars", static=False)]
            assert np.allclose(got, [getattr(p, field) for p in mine])
    assert "crux" in rrd.column("/info/table", "TextDocument:text")[0][0]
    assert rrd.blueprint_column("ScalarAxis:range") == [[[0.0, pytest.approx(1.0)]]]  # 0.95 + 0.05, with no room left


def test_the_sweep_y_axis_runs_from_0_to_a_little_above_the_largest_upper_bound(tmp_path):
    points = [SweepPoint(p, "baseline", v, v - 0.004, v + 0.006) for p, v in ((0.0, 0.03), (0.2, 0.012), (0.4, 0.005))]
    (axis,) = Rrd(record_sweep(tmp_path / "sweep.rrd", points)).blueprint_column("ScalarAxis:range")
    low, high = axis[0]
    assert low == 0.0 and 0.036 < high <= 0.036 * 1.2  # the points fill the plot, not its top tenth


def test_sweep_rejects_bad_points(tmp_path):
    with pytest.raises(ConfigError):
        SweepPoint(0.1, "crux", 0.5, 0.6, 0.7)  # interval does not hold the estimate
    with pytest.raises(ConfigError):
        SweepPoint(1.5, "crux", 0.5, 0.4, 0.6)
    with pytest.raises(ConfigError):
        record_sweep(tmp_path / "s.rrd", [SweepPoint(0.125, "crux", 0.5, 0.4, 0.6)])
    with pytest.raises(ConfigError):
        record_sweep(tmp_path / "s.rrd", [])
    assert not (tmp_path / "s.rrd").exists()


# ---- rendering ---------------------------------------------------------------------
def test_render_without_an_opengl_context_raises_before_writing(episodes, tmp_path, monkeypatch):
    import mujoco

    path = tmp_path / "r.rrd"
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    glfw_context = type("GLContext", (), {"__module__": "mujoco.glfw"})
    monkeypatch.setattr(mujoco, "GLContext", glfw_context, raising=False)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    with pytest.raises(RenderError, match="no display"):
        record_episode(episodes[0][3], path, render=True)
    monkeypatch.setenv("MUJOCO_GL", "egl")  # too late: mujoco has chosen glfw already
    with pytest.raises(RenderError, match="set after mujoco"):
        record_episode(episodes[0][3], path, render=True)

    def no_context(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded")

    monkeypatch.setattr(mujoco, "GLContext", type("GLContext", (), {"__module__": "mujoco.egl"}))
    monkeypatch.setattr(mujoco, "Renderer", no_context)
    with pytest.raises(RenderError, match="OpenGL platform library"):
        record_episode(episodes[0][3], path, render=True)
    assert not path.exists()


_RENDER_SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    os.environ["MUJOCO_GL"] = "egl"  # before mujoco is imported
    try:
        import mujoco  # with MUJOCO_GL=egl this import itself fails where libEGL is missing
        probe = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8)
        probe.close()
    except Exception as exc:
        print(json.dumps({"skip": f"no EGL here: {exc}"}))
        sys.exit(0)
    from crux_mj.agents.episode import run_episode
    from crux_mj.config import AgentConfig, RunConfig
    from crux_mj.io.episode_recording import record_episode
    from crux_mj.rollouts.engine import MujocoEngine
    with MujocoEngine(nthread=1) as engine:
        result = run_episode(RunConfig(agent=AgentConfig(rollouts=5)), "crux", 3, engine, keep_paths=5)
    record_episode(result, sys.argv[1], render=True)
    print(json.dumps({"actions": len(result.execution.targets) - 1}))
    """
)


@pytest.mark.slow
def test_render_logs_one_jpeg_per_action(tmp_path):
    path = tmp_path / "render.rrd"
    r = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT, str(path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(out["skip"])
    rrd = Rrd(path)
    assert "2D" in rrd.view_classes()
    steps = rrd.column("/camera/top", TIMELINE_STEP)
    assert steps == list(range(out["actions"] + 1))
    for c in rrd.chunks["/camera/top"]:
        rb = c.to_record_batch()
        assert rb.column("EncodedImage:media_type").to_pylist()[0] == ["image/jpeg"]
        blob = rb.column("EncodedImage:blob")[0].values[0].values.to_numpy().tobytes()
        assert blob[:2] == b"\xff\xd8"  # a JPEG


# ---- the viewer ----------------------------------------------------------------------
def test_view_missing_file_raises(tmp_path):
    with pytest.raises(OutputPathError, match="does not exist"):
        viewer.view(tmp_path / "nope.rrd")
    with pytest.raises(OutputPathError):
        viewer.view(tmp_path)


def test_view_without_a_viewer_says_how(tmp_path, monkeypatch, capsys):
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"RRF2")
    monkeypatch.setattr(viewer.shutil, "which", lambda *a, **k: None)
    assert viewer.view(path) == viewer.EXIT_NO_VIEWER
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install rerun-sdk" in err[0] and str(path) in err[0]


def test_view_without_a_display_says_how(tmp_path, monkeypatch, capsys):
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"RRF2")
    monkeypatch.setattr(viewer.shutil, "which", lambda *a, **k: "/opt/bin/rerun")
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert viewer.view(path) == viewer.EXIT_NO_VIEWER
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--serve-web" in err[0] and str(path) in err[0]


def test_view_starts_the_viewer_on_the_file(tmp_path, monkeypatch):
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"RRF2")
    args_file = tmp_path / "args.txt"
    fake = tmp_path / "rerun"
    fake.write_text(f'#!/bin/sh\necho "$@" > {args_file}\nexit 3\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("DISPLAY", ":0")
    assert viewer.find_viewer() == str(fake)
    assert viewer.view(path) == 3  # the viewer's own exit code
    assert args_file.read_text().strip() == str(path)


def test_view_refuses_a_file_that_is_not_a_recording(tmp_path):
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    with pytest.raises(OutputPathError, match="not a Rerun recording"):
        viewer.view(other)

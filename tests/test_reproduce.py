"""The reproduction pipeline: files and schema, resume, determinism across workers, bad input."""

import json
import subprocess
import sys
from dataclasses import replace

import pytest

from crux_mj.errors import ConfigError, OutputPathError, ResultsMismatchError
from crux_mj.study.experiments import load_config
from crux_mj.study.protocol import RegimeOutcome, ReproduceConfig, TaskOutcome, run_task
from crux_mj.study.reproduce import run_reproduction
from crux_mj.study.runner import LOCK_FILE, TASKS_FILE, read_tasks

DETERMINISTIC = [
    "tasks.jsonl",
    *(f"{name}.{ext}" for name in ("table1", "table2", "paired", "extension") for ext in ("json", "csv", "md")),
    "figure1.png",
]


def tiny(**kw):
    base = dict(tasks=4, selection_rollouts=12, eval_rollouts=12, episodes_recorded=0)
    base.update(kw)
    return ReproduceConfig.quick(**base)


def _files(folder):
    return {name: (folder / name).read_bytes() for name in DETERMINISTIC}


def test_quick_end_to_end_in_a_subprocess(tmp_path):
    out = tmp_path / "results"
    r = subprocess.run(
        [sys.executable, "-m", "crux_mj", "reproduce", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    n = ReproduceConfig.quick().tasks
    assert (
        f"{n}/{n}" in r.stderr and f"wrote {out} ({n} tasks)" in r.stderr
    )  # the progress bar's last state, then the summary
    t1 = json.loads((out / "table1.json").read_text())
    assert {(row["regime"], row["agent"]) for row in t1} == {
        (g, a) for g in ("moderate", "more") for a in ("baseline", "crux")
    }
    for row in t1:
        assert set(row) >= {"regime", "agent", "clean_success", "robust_success", "ci95", "tasks"}
        lo, hi = row["ci95"]
        assert lo <= row["robust_success"] <= hi and 0 <= row["clean_success"] <= 1
        assert row["tasks"] == ReproduceConfig.quick().tasks
    t2 = json.loads((out / "table2.json").read_text())
    assert sorted({row["p_slip"] for row in t2}) == [0.0, 0.1, 0.2, 0.3, 0.4]
    for row in t2:
        assert set(row) >= {"p_slip", "start_radius", "agent", "robust_success", "ci95", "tasks"}
    # robust success falls with p_slip (the runs share tasks and noise draws, so this is exact)
    base = [
        r_["robust_success"]
        for r_ in sorted((r_ for r_ in t2 if r_["agent"] == "baseline"), key=lambda r_: r_["p_slip"])
    ]
    assert all(a >= b for a, b in zip(base, base[1:])) and base[0] > base[-1]
    ext = json.loads((out / "extension.json").read_text())
    closed = {(r_["regime"]): r_["robust_success"] for r_ in ext if r_["agent"] == "baseline (closed loop)"}
    # without slips, re-planning from the physical cell always finishes within the horizon
    assert closed["sweep_0.00"] == 1.0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["seed"] == 0 and cfg["timing"]["wall_time_s"] > 0
    assert (out / "figure1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Table 1" in (out / "table1.md").read_text()
    recorded = sorted(p.name for p in (out / "episodes").glob("*.rrd"))
    assert recorded == [f"task000_{g}_{a}.rrd" for g in ("moderate", "more") for a in ("baseline", "crux")]
    # an existing non-empty results folder is an error without --resume or --force
    again = subprocess.run(
        [sys.executable, "-m", "crux_mj", "reproduce", "--quick", "--out", str(out)], capture_output=True, text=True
    )
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1


def test_resume_after_interruption_gives_identical_files(tmp_path):
    cfg = tiny()
    whole, part = tmp_path / "whole", tmp_path / "part"
    run_reproduction(cfg, whole, workers=1, progress=False)
    run_reproduction(cfg, part, workers=1, progress=False, stop_after=2)
    assert len(read_tasks(part / TASKS_FILE)) == 2
    # a run killed mid-write leaves half a line behind
    with open(part / TASKS_FILE, "ab") as f:
        f.write(b'{"task": 2, "instr')
    with pytest.raises(OutputPathError):
        run_reproduction(cfg, part, progress=False)  # neither --resume nor --force
    run_reproduction(cfg, part, resume=True, workers=1, progress=False)
    assert _files(part) == _files(whole)


def test_identical_for_one_and_two_workers(tmp_path):
    cfg = tiny(tasks=3)
    run_reproduction(cfg, tmp_path / "w1", workers=1, progress=False)
    run_reproduction(cfg, tmp_path / "w2", workers=2, progress=False)
    assert _files(tmp_path / "w1") == _files(tmp_path / "w2")


def test_resume_refuses_other_parameters(tmp_path):
    run_reproduction(tiny(tasks=2), tmp_path, progress=False, workers=1)
    with pytest.raises(ResultsMismatchError):
        run_reproduction(tiny(tasks=2, seed=1), tmp_path, resume=True, progress=False)
    run_reproduction(tiny(tasks=2, seed=1), tmp_path, force=True, progress=False, workers=1)
    assert json.loads((tmp_path / "config.json").read_text())["config"]["seed"] == 1


def test_config_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError):
        load_config(ReproduceConfig, bad)
    bad.write_text(json.dumps({"taskz": 3}))
    with pytest.raises(ConfigError):
        load_config(ReproduceConfig, bad)
    bad.write_text(json.dumps({"moderate": {"p_slip": 2.0, "start_radius": 1}}))
    with pytest.raises(ConfigError):
        load_config(ReproduceConfig, bad)
    with pytest.raises(ConfigError):
        load_config(ReproduceConfig, tmp_path / "missing.json")
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"tasks": 7, "moderate": {"p_slip": 0.25, "start_radius": 1}}))
    cfg = load_config(ReproduceConfig, good, overrides={"seed": 3, "tasks": None})
    assert cfg.tasks == 7 and cfg.seed == 3 and cfg.moderate.p_slip == 0.25


@pytest.mark.parametrize(
    "args",
    [
        ["reproduce", "--quick", "--out", "/nonexistent-parent/results"],
        ["reproduce", "--quick", "--tasks", "0", "--out", "OUT"],
        ["reproduce", "--quick", "--config", "CFG", "--out", "OUT"],
        ["reproduce", "--quick", "--workers", "0", "--out", "OUT"],
    ],
)
def test_cli_bad_input(tmp_path, args, cli):
    cfg = tmp_path / "cfg.json"
    cfg.write_text("[1, 2")
    args = [a.replace("OUT", str(tmp_path / "o")).replace("CFG", str(cfg)) for a in args]
    r = cli(*args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_two_runs_never_share_a_folder(tmp_path):
    import fcntl

    out = tmp_path / "busy"
    out.mkdir()
    with open(out / LOCK_FILE, "a") as handle:  # a run in progress holds the lock
        fcntl.flock(handle, fcntl.LOCK_EX)
        for kwargs in ({}, {"resume": True}, {"force": True}):
            with pytest.raises(OutputPathError, match="another crux-mj run"):
                run_reproduction(tiny(tasks=1), out, progress=False, **kwargs)
    # the lock file alone is not "results": a new run may use the folder once it is free
    run_reproduction(tiny(tasks=1), out, progress=False, workers=1)
    assert len(read_tasks(out / TASKS_FILE)) == 1


def test_robust_success_comes_from_fresh_rollouts_not_the_selection_ones():
    from crux_mj.rollouts.engine import MujocoEngine

    # with N == M, evaluating on the selection draws would reproduce their counts exactly
    cfg = tiny(tasks=6, selection_rollouts=40, eval_rollouts=40, sweep_p_slips=(0.0,))
    with MujocoEngine(nthread=1) as eng:
        rows = [run_task(cfg, i, eng)[0] for i in range(cfg.tasks)]
    pairs = [(r.regimes[g].selection_successes, r.regimes[g].fresh_successes) for r in rows for g in r.regimes]
    assert any(sel != fresh for sel, fresh in pairs)


def test_recorded_episodes_are_the_decisions_the_task_made():
    from crux_mj.rollouts.engine import MujocoEngine

    cfg = tiny(tasks=1, episodes_recorded=1)
    with MujocoEngine(nthread=1) as eng:
        outcome, episodes, steps, _ = run_task(cfg, 0, eng)
    assert [(g, e.decision.agent) for g, e in episodes] == [
        (g, a) for g in ("moderate", "more") for a in ("baseline", "crux")
    ]
    assert steps > 0
    for regime, episode in episodes:
        if episode.decision.agent == "crux":
            r = outcome.regimes[regime]
            assert episode.decision.chosen_index == r.chosen
            assert [s.successes[0] for s in episode.decision.scores] == list(r.selection_successes)
            assert episode.decision.rollout_ok.sum(axis=1).tolist() == list(
                r.selection_successes
            )  # every draw kept (N = 12)
    assert TaskOutcome.from_json(json.loads(json.dumps(outcome.to_json()))) == outcome


def test_summary_statistics_on_hand_made_rows():
    from crux_mj.study.report import paired_rows, summarise, table1_rows

    cfg = tiny(tasks=2, selection_rollouts=10, eval_rollouts=10, sweep_p_slips=(0.0,))

    def regime(chosen, sel, fresh, clean_crux=True):
        return RegimeOutcome(True, clean_crux, chosen, "x", tuple(sel), tuple(fresh), 10)

    rows = []
    for i, (chosen, sel, fresh) in enumerate([(1, [2, 9], [3, 5]), (0, [4, 1], [1, 6])]):
        regimes = {name: regime(chosen, sel, fresh, clean_crux=i == 0) for name in cfg.regimes()}
        rows.append(TaskOutcome(i, "x", ("A", "B"), 2, regimes))
    s = summarise(cfg, rows)["moderate"]
    # baseline = base candidate on fresh draws: 0.3 and 0.1; CRUX = its pick: 0.5 and 0.1
    assert s.robust["baseline"].mean == pytest.approx(0.2)
    assert s.robust["crux"].mean == pytest.approx(0.3)
    assert s.paired.mean == pytest.approx(0.1)  # differences 0.2 and 0.0
    assert s.selection_estimate_chosen == pytest.approx((0.9 + 0.4) / 2)  # in-sample, reported apart
    assert s.regret.mean == pytest.approx((0.0 + 0.5) / 2)  # best fresh 0.5 and 0.6
    assert s.clean["crux"].mean == pytest.approx(0.5) and s.non_base_rate == pytest.approx(0.5)
    t1 = {(r["regime"], r["agent"]): r for r in table1_rows(summarise(cfg, rows))}
    assert t1[("moderate", "crux")]["robust_success"] == pytest.approx(0.3)
    assert {p["regime"] for p in paired_rows(summarise(cfg, rows))} == set(cfg.regimes())


@pytest.mark.parametrize(
    "values",
    [
        {"tasks": 1.5},
        {"tasks": True},
        {"tasks": "ten"},
        {"seed": -1},
        {"seed": 1.5},
        {"seed": "x"},
        {"eval_rollouts": 1.5},
        {"closed_loop_extension": "no"},
        {"sweep_p_slips": 0.2},
        {"sweep_p_slips": []},
        {"sweep_p_slips": [0.123]},
        {"sweep_p_slips": [0.1, 0.1]},
        {"sweep_p_slips": [1.2]},
        {"world_model": "dream"},
        {"moderate": {"p_slip": 0.1}},
        {"candidates": 0},
        {"grid_size": 1},
        {"n_objects": 40},
    ],
)
def test_config_file_rejects_bad_values(tmp_path, values):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(values))
    with pytest.raises(ConfigError):
        load_config(ReproduceConfig, path)


def test_resume_refuses_tasks_without_their_config(tmp_path):
    run_reproduction(tiny(tasks=2), tmp_path, progress=False, workers=1, stop_after=1)
    (tmp_path / "config.json").unlink()
    with pytest.raises(ResultsMismatchError):
        run_reproduction(tiny(tasks=2), tmp_path, resume=True, progress=False)


def test_the_ceiling_leaves_the_papers_tables_as_they_were_and_is_v_star_to_1e_9(tmp_path):
    from crux_mj.agents.decision import abstract_model, true_automaton
    from crux_mj.language.tasks import sample_task
    from crux_mj.rollouts.abstract_model import optimal_policy
    from crux_mj.study.protocol import task_setting
    from crux_mj.world.seeding import STREAM_TASK, generator

    cfg = tiny(tasks=3)
    run_reproduction(cfg, tmp_path / "with", workers=1, progress=False)
    run_reproduction(replace(cfg, closed_loop_extension=False), tmp_path / "without", workers=1, progress=False)
    # the paper's tables do not read the extension, nor V*
    for name in ("table1", "table2", "paired"):
        for ext in ("json", "csv", "md"):
            assert (tmp_path / "with" / f"{name}.{ext}").read_bytes() == (
                tmp_path / "without" / f"{name}.{ext}"
            ).read_bytes()
    for line in read_tasks(tmp_path / "with" / TASKS_FILE):
        arena, task_cfg, _, horizon, streams = task_setting(cfg, line["task"])
        task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
        for name, noise in cfg.regimes().items():
            v = optimal_policy(abstract_model(task, noise), true_automaton(task), horizon).value
            cell = line["regimes"][name]
            assert abs(cell["v_star"] - v) < 1e-9 and 0 <= cell["optimal_successes"] <= cfg.eval_rollouts
    ext = {(r["regime"], r["agent"]): r for r in json.loads((tmp_path / "with" / "extension.json").read_text())}
    assert ext["sweep_0.00", "optimal, exact (V*)"]["robust_success"] == pytest.approx(1.0)
    assert ext["sweep_0.00", "optimal policy (MuJoCo)"]["robust_success"] == 1.0
    assert "Optimal, exact (V*)" in (tmp_path / "with" / "extension.md").read_text()
    assert not (tmp_path / "without" / "extension.json").exists()

"""The hardened command line: experiment files, --set, -q and -v, help with examples, and exit codes 0/1/2/130."""

import json
from pathlib import Path

import pytest

from crux_mj.config import ArenaConfig
from crux_mj.study.protocol import StudyConfig

EXPERIMENTS = Path(__file__).parent.parent / "experiments"


def one_error_line(r, code=2, start="crux-mj: error:"):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code and len(lines) == 1 and lines[0].startswith(start), r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.mark.parametrize(
    "command", ["episode", "interpret", "task", "reproduce", "ambiguity", "robustness", "run", "view", "bench"]
)
def test_every_command_has_help_with_an_example_and_the_exit_codes(command, cli):
    r = cli(command, "--help")
    assert r.returncode == 0 and f"example:\n  crux-mj {command}" in r.stdout and "exit codes: 0 done; 1" in r.stdout
    assert "-q, --quiet" in r.stdout and "-v, --verbose" in r.stdout


@pytest.mark.parametrize(
    "body, key, kind",
    [
        ("taskz = 3", "taskz", "unknown key"),
        ('tasks = "3"', "tasks", "must be an integer"),
        ("more = { p_slip = 0.3, start_radius = 3, mass = 2 }", "more.mass", "unknown key"),
    ],
)
def test_a_bad_experiment_file_exits_2_naming_the_key(tmp_path, body, key, kind, cli):
    path = tmp_path / "bad.toml"
    path.write_text(f'experiment = "reproduce"\n[config]\n{body}\n')
    line = one_error_line(cli("run", str(path), "--out", str(tmp_path / "out")))
    assert key in line and kind in line
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_a_flag_of_the_wrong_type_in_set_exits_2_naming_the_key(tmp_path, cli):
    line = one_error_line(cli("reproduce", "--quick", "--out", str(tmp_path), "--set", "delta=[1]"))
    assert "delta" in line and "a number" in line


def test_run_a_file_with_overrides_quietly_and_record_the_resolved_config(tmp_path, cli):
    out = tmp_path / "r"
    r = cli(
        "run",
        str(EXPERIMENTS / "ambiguity.toml"),
        "--quick",
        "--tasks",
        "2",
        "--seed",
        "5",
        "--out",
        str(out),
        "--set",
        "episodes_recorded=0",
        "--set",
        "moderate={ p_slip = 0.25, start_radius = 1 }",
        "-q",
    )
    assert r.returncode == 0 and r.stderr == "", r.stderr
    config = json.loads((out / "config.json").read_text())["config"]
    assert (config["tasks"], config["seed"], config["episodes_recorded"]) == (2, 5, 0)
    assert config["moderate"] == {"p_slip": 0.25, "start_radius": 1}
    assert len((out / "tasks.jsonl").read_text().splitlines()) == 2


def test_verbose_prints_the_resolved_configuration(tmp_path, cli):
    r = cli(
        "reproduce",
        "--quick",
        "--tasks",
        "1",
        "--out",
        str(tmp_path),
        "-v",
        "--no-progress",
        "--set",
        "episodes_recorded=0",
    )
    assert r.returncode == 0
    assert json.loads(r.stderr.splitlines()[0].partition(": ")[2].partition(": ")[2])["tasks"] == 1


def test_an_unstable_arena_is_reported_with_task_and_seed_and_not_counted(tmp_path, monkeypatch, cli):
    monkeypatch.setattr(StudyConfig, "arena_config", lambda self: ArenaConfig(natural_frequency_rad_s=3000.0))
    r = cli("reproduce", "--quick", "--tasks", "2", "--seed", "3", "--out", str(tmp_path), "-q")
    err = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(err) == 1 and err[-1].startswith("crux-mj: run failed: task 0 of reproduce (seed 3)")
    assert "unstable" in err[-1] and (tmp_path / "tasks.jsonl").read_text() == ""  # no task counted


def test_a_bug_is_one_line_and_exit_1_with_the_traceback_under_verbose(tmp_path, monkeypatch, cli):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr("crux_mj.agents.episode.run_episode", broken)
    r = cli("episode", "--seed", "1")
    assert r.returncode == 1
    assert r.stderr.strip() == "crux-mj: run failed: ZeroDivisionError: a bug (-v shows the traceback)"
    r = cli("episode", "--seed", "1", "-v")
    assert r.returncode == 1 and "Traceback" in r.stderr


def test_help_shows_the_defaults_and_they_are_the_experiments_own(cli):
    from crux_mj.cli import _STUDY_FLAGS
    from crux_mj.study.experiments import experiment

    text = cli("episode", "--help").stdout
    for shown in ("(default: 0)", "(default: 6)", "(default: 3)", "(default: 200)", "(default: moderate)"):
        assert shown in " ".join(text.split()), shown
    for name, flags in _STUDY_FLAGS.items():
        cls, _ = experiment(name)
        for flag, field, _, default in flags:
            assert getattr(cls(), field) == default, (name, flag)
            assert f"(default {default})" in " ".join(cli(name, "--help").stdout.split())


def test_run_takes_the_study_flags_of_its_experiment_only(tmp_path, cli):
    r = cli("run", EXPERIMENTS / "reproduce.toml", "--draws", "3", "--out", tmp_path / "o")
    assert r.returncode == 2 and "--draws is not a flag of the reproduce experiment" in r.stderr
    r = cli("run", EXPERIMENTS / "reproduce.toml", "--quick", "--tasks", "1", "--selection-rollouts", "7",
            "--set", "episodes_recorded=0", "--out", tmp_path / "r", "-q")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "r" / "config.json").read_text())["config"]["selection_rollouts"] == 7


def test_force_removes_the_old_results_and_nothing_else(tmp_path, cli):
    out = tmp_path / "o"
    args = ("reproduce", "--quick", "--tasks", "1", "--set", "episodes_recorded=1", "--out", out, "-q")
    assert cli(*args).returncode == 0
    (out / "notes.txt").write_text("mine")
    (out / "stale_table.md").write_text("from an older version")
    assert cli(*args, "--set", "episodes_recorded=0", "--force").returncode == 0
    assert not (out / "stale_table.md").exists() and not list((out / "episodes").glob("*.rrd"))
    assert (out / "notes.txt").read_text() == "mine" and (out / "table1.md").exists()

"""The command line: bad input is one line on stderr and exit 2; --json carries the documented keys."""

import json
import subprocess
import sys

import pytest

CMD = [sys.executable, "-m", "crux_mj"]


def run(*args, cwd=None):
    return subprocess.run([*CMD, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize(
    "args",
    [
        ["episode", "--instruction", "Please visit D, then A."],
        ["episode", "--instruction", ""],
        ["episode", "--p-slip", "1.5"],
        ["episode", "--p-slip", "-0.1"],
        ["episode", "--start-radius", "-1"],
        ["episode", "--candidates", "0"],
        ["episode", "--rollouts", "0"],
        ["episode", "--grid-size", "1"],
        ["episode", "--grid-size", "2", "--objects", "4"],
        ["episode", "--noise", "extreme"],
        ["episode", "--record", "/nonexistent-dir/ep.rrd"],
        ["episode", "--agent", "oracle"],
        ["episode", "--p-slip", "abc"],
        ["no-such-command"],
        ["episode", "--record", ""],
        ["episode", "--record", "runs.txt"],
        ["episode", "--record", "/proc/x.rrd"],
        ["episode", "--record", "/tmp/" + "a" * 300 + ".rrd"],
        ["reproduce", "--quick", "--out", "/tmp/" + "a" * 300],
        ["episode", "--objects", "17"],
        ["episode", "--instruction", "Visit A.", "--goal", "(" * 200 + "F A" + ")" * 200],
        ["episode", "--instruction", "Visit A.", "--goal", "A & " * 2000 + "A"],
        ["episode", "--closed-loop", "--decompose"],
        ["episode", "--layout", "A=0,0 B=0,0"],
        ["episode", "--start", "9,9"],
    ],
)
def test_bad_input_exits_2_with_one_line(args, cli):
    r = cli(*args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and lines[0].startswith("crux-mj: error:")


def test_record_path_under_a_file_or_onto_a_folder(tmp_path, cli):
    # (a read-only folder cannot be tested here: CI runs as root, who may write anywhere)
    blocker = tmp_path / "plain-file"
    blocker.write_text("x")
    for target in (blocker / "x.rrd", tmp_path):
        r = cli("episode", "--record", str(target))
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_episode_json_keys_and_recording(tmp_path, cli):
    out = tmp_path / "ep7.rrd"
    r = cli(
        "episode",
        "--agent",
        "crux",
        "--noise",
        "moderate",
        "--seed",
        "7",
        "--rollouts",
        "40",
        "--record",
        str(out),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("instruction", "true_goal", "agent", "candidates", "chosen", "hoeffding_gap", "success", "seed"):
        assert key in s
    assert s["agent"] == "crux" and s["seed"] == 7
    for c in s["candidates"]:
        assert set(c) >= {"goal", "formula", "plan_length", "score", "rollouts"}
        assert c["rollouts"] == 40 and 0.0 <= c["score"] <= 1.0
    assert s["candidates"][0]["formula"] == s["true_goal"]
    assert out.stat().st_size > 0
    # an existing recording is not overwritten silently
    again = cli("episode", "--seed", "7", "--rollouts", "5", "--record", str(out))
    assert again.returncode == 2 and "exists" in again.stderr


def test_baseline_episode_json(cli):
    r = cli("episode", "--agent", "baseline", "--seed", "3", "--noise", "clean", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert len(s["candidates"]) == 1 and s["candidates"][0]["rollouts"] == 0
    assert s["hoeffding_gap"] is None and s["success"] is True


def test_a_real_process_gives_exit_2_and_one_line_without_a_traceback():
    r = run("episode", "--p-slip", "1.5")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()] and "Traceback" not in r.stderr
    assert r.stderr.startswith("crux-mj: error: --p-slip must be a probability")  # the flag, not the field


def test_no_library_module_changes_the_environment_on_import():
    code = (
        "import os, sys; before = dict(os.environ)\n"
        "import crux_mj.study.reproduce, crux_mj.study.bench, crux_mj.io.render, crux_mj.rollouts.kernel\n"
        "changed = {k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)}\n"
        "print(sorted(changed))"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("GOMP_SPINCOUNT", "MUJOCO_GL")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_a_config_file_that_is_not_utf8_is_bad_input(tmp_path, cli):
    for name in ("bin.json", "bin.toml"):
        (tmp_path / name).write_bytes(b"\xff\xfe\x00 tasks = 3")
    for args in (["reproduce", "--quick", "--config", tmp_path / "bin.json", "--out", tmp_path / "o"], ["run", tmp_path / "bin.toml"]):
        r = cli(*args)
        assert r.returncode == 2 and "is not UTF-8" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def test_errors_name_the_flag_the_user_gave(cli):
    for args, start in (
        (["episode", "--threads", "0"], "--threads must be at least 1"),
        (["episode", "--objects", "20"], "--objects must be at most 16"),
        (["episode", "--horizon", "0"], "--horizon must be at least 1"),
        (["reproduce", "--quick", "--selection-rollouts", "0"], "--selection-rollouts must be at least 1"),
        (["robustness", "--quick", "--draws", "0"], "--draws must be at least 1"),
    ):
        r = cli(*args)
        assert r.returncode == 2 and r.stderr.startswith(f"crux-mj: error: {start}"), r.stderr


def test_candidates_caps_every_kind_also_with_decompositions(cli):
    one = json.loads(cli("episode", "--candidates", "1", "--decompose", "--rollouts", "5", "--json").stdout)
    assert [c["origin"] for c in one["candidates"]] == ["base"]
    many = json.loads(cli("episode", "--decompose", "--rollouts", "5", "--json").stdout)
    origins = [c["origin"] for c in many["candidates"]]
    assert 8 < len(origins) <= 64 and any("+" in o for o in origins) and many["decompose"] is True


def test_pinned_layout_and_start_and_a_named_push_regime(cli):
    r = cli("episode", "--layout", "A=0,5 B=5,0 C=5,5", "--start", "2,2", "--noise", "push", "--rollouts", "5", "--json")
    s = json.loads(r.stdout)
    assert s["objects"] == {"A": [0, 5], "B": [5, 0], "C": [5, 5]} and s["start"] == [2, 2]
    assert s["noise"] == {"p_slip": 0.1, "start_radius": 2, "push_rate": 0.25, "push_newtons": 500.0}
    assert s["cell_path"][0] == s["executed_start"]
    assert len(s["commanded"]) == len(s["executed"]) == s["executed_actions"]
    assert s["slips"] == [t for t, (a, b) in enumerate(zip(s["commanded"], s["executed"])) if a != b]


def test_the_true_goal_says_where_it_came_from(cli):
    r = cli("episode", "--instruction", "A and B, then C.", "--rollouts", "5", "--json")
    s = json.loads(r.stdout)
    assert s["true_goal_source"]["kind"] == "reading" and 0 < s["true_goal_source"]["weight"] < 1
    assert "not certain" in r.stderr and "--goal" in r.stderr
    r = cli("episode", "--instruction", "A and B, then C.", "--goal", "F(A & F(B & F C))", "--rollouts", "5", "--json")
    assert json.loads(r.stdout)["true_goal_source"] == {"kind": "given", "weight": None} and r.stderr == ""
    assert json.loads(cli("episode", "--rollouts", "5", "--json").stdout)["true_goal_source"]["kind"] == "sampled"


def test_task_shows_the_automaton_and_exports_it_as_dot(tmp_path, cli):
    dot = tmp_path / "t.dot"
    r = cli("task", "F(A & F B) & G !C", "--layout", "A=0,5 B=5,0 C=2,2", "--start", "0,0", "--dot", dot, "--json")
    s = json.loads(r.stdout)
    assert s["satisfiable"] and s["met_from_start"] and s["states"] == 4 and s["accepting"] == 1 and s["sinks"] == 0
    assert s["shortest_plan"] == 15  # (0,0) -> (0,5) -> (5,0) around C's cell or not: 5 + 10 moves
    text = dot.read_text()
    assert text.startswith('digraph "F(A & F B) & G !C"') and text.count("doublecircle") == 1
    edges = [line for line in text.splitlines() if "->" in line and "start" not in line]
    letters = {}
    for line in edges:  # each state reads each letter (A, B, C, none) exactly once: delta is a function
        q = line.split()[0]
        letters.setdefault(q, []).extend(line.split('label="')[1].rstrip('"];').split(", "))
    assert all(sorted(v) == ["A", "B", "C", "none"] for v in letters.values()) and len(letters) == 4
    assert cli("task", "F A", "--dot", dot).returncode == 2  # the file exists: not overwritten without --force
    s = json.loads(cli("task", "F A & G !A", "--json").stdout)
    assert s["satisfiable"] is False and "contradicts itself" in s["reason"]
    assert "no Next" in cli("task", "--help").stdout

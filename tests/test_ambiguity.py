"""crux-mj ambiguity and crux-mj interpret: files, the properties that hold exactly, resume, bad input."""

import json
import subprocess
import sys

import pytest

from crux_mj.errors import OutputPathError
from crux_mj.study.ambiguity import STUDY_AGENTS, AmbiguityConfig, run_ambiguity
from crux_mj.study.runner import TASKS_FILE, read_tasks

CMD = [sys.executable, "-m", "crux_mj"]
DETERMINISTIC = ["tasks.jsonl", "ambiguity.json", "ambiguity.csv", "ambiguity.md", "ambiguity.png"]


def run(*args):
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=600)


def tiny(**kw):
    base = dict(tasks=4, selection_rollouts=12, eval_rollouts=12, episodes_recorded=0)
    base.update(kw)
    return AmbiguityConfig.quick(**base)


@pytest.mark.slow
def test_quick_end_to_end_in_a_subprocess(tmp_path):
    out = tmp_path / "amb"
    r = run("ambiguity", "--quick", "--out", str(out))
    assert r.returncode == 0, r.stderr
    n = AmbiguityConfig.quick().tasks
    assert f"wrote {out} ({n} tasks)" in r.stderr
    table = json.loads((out / "ambiguity.json").read_text())
    regimes = list(AmbiguityConfig.quick().regimes())
    assert [(row["regime"], row["agent"]) for row in table] == [(g, a) for g in regimes for a in STUDY_AGENTS]
    rows = {(row["regime"], row["agent"]): row for row in table}
    for row in table:
        lo, hi = row["ci95"]
        assert lo <= row["robust_success"] <= hi and row["tasks"] == n
        assert 0 <= row["eps_goal"] <= 1 and 0 <= row["hedge_rate"] <= 1
    for agent in STUDY_AGENTS[1:]:
        assert rows["clean", agent]["clean_success"] == rows["clean", agent]["robust_success"]  # no noise: exact
    # with no noise the rollouts are exact, so the oracle meets the truth wherever any candidate does,
    # the base parse (the baseline's plan) among them
    assert rows["clean", "crux_oracle"]["robust_success"] >= rows["clean", "baseline"]["robust_success"]
    assert rows["clean", "crux_belief_no_hedge"]["hedge_rate"] == 0.0
    for line in read_tasks(out / TASKS_FILE):
        weights = [w for _, w in line["readings"]]
        assert abs(sum(weights) - 1) < 1e-9 and weights == sorted(weights, reverse=True)
        chosen = line["chosen"]["clean"]["crux_oracle"]
        assert line["fresh"]["clean"][chosen] == max(line["fresh"]["clean"])
    assert (out / "ambiguity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (out / "episodes").glob("*.rrd")) == [
        "task000_moderate_baseline.rrd",
        "task000_moderate_crux.rrd",
    ]
    again = run("ambiguity", "--quick", "--out", str(out))
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1


def test_resume_after_interruption_gives_identical_files(tmp_path):
    cfg = tiny()
    whole, part = tmp_path / "whole", tmp_path / "part"
    run_ambiguity(cfg, whole, workers=1, progress=False)
    run_ambiguity(cfg, part, workers=1, progress=False, stop_after=2)
    assert len(read_tasks(part / TASKS_FILE)) == 2
    with pytest.raises(OutputPathError):
        run_ambiguity(cfg, part, progress=False)
    run_ambiguity(cfg, part, resume=True, workers=2, progress=False)
    for name in DETERMINISTIC:
        assert (part / name).read_bytes() == (whole / name).read_bytes(), name


def test_interpret_json_lists_the_readings_heaviest_first(cli):
    r = cli("interpret", "A and B, then C.", "--json", "--layout", "A=0,5 B=5,0 C=5,5")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {"instruction", "objects", "candidates"}
    assert out["objects"] == {"A": [0, 5], "B": [5, 0], "C": [5, 5]}
    weights = [c["weight"] for c in out["candidates"]]
    assert len(weights) == 2 and weights == sorted(weights, reverse=True) and abs(sum(weights) - 1) < 1e-12
    for c in out["candidates"]:
        assert set(c) == {"formula", "weight", "plan_length"} and c["plan_length"] >= 15  # start, then A, B, C


@pytest.mark.parametrize(
    "args,words",
    [
        (["interpret", "Visit Q."], "'Q'"),
        (["interpret", "Visit A after."], "after"),
        (["interpret", "A then B", "--layout", "A=9,9"], "object A must be a (row, col) cell of the 6x6 grid"),
        (["interpret", "A then B", "--layout", "A=1"], "--layout"),
        (["interpret", "A then B", "--layout", "A=1,1 B=1,1"], "distinct"),
        (["episode", "--instruction", "Visit A.", "--goal", "F (A &"], "position"),
        (["episode", "--goal", "F A"], "--instruction"),
        (["episode", "--scoring", "psychic"], "psychic"),
        (["ambiguity", "--tasks", "0"], "tasks"),
    ],
)
def test_bad_input_gets_one_line_naming_the_problem(args, words, cli):
    r = cli(*args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("crux-mj: error:") and words in lines[0], r.stderr

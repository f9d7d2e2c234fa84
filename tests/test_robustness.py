"""crux-mj robustness: the rows, the properties that hold exactly, resume, and the command line."""

import json

import pytest

from crux_mj.agents.allocation import uniform_rollouts
from crux_mj.study.robustness import STUDY_AGENTS, RobustnessConfig, run_robustness
from crux_mj.study.runner import TASKS_FILE, read_tasks

KEYS = {
    "agent",
    "regime",
    "clean_success",
    "robust_success",
    "ci95",
    "paired_diff_vs_baseline",
    "paired_ci95",
    "rollouts_per_decision",
    "wall_s",
}


def tiny(**kw):
    base = {
        "tasks": 2,
        "selection_rollouts": 16,
        "eval_rollouts": 16,
        "closed_draws": 2,
        "adaptive_draws": 1,
        "closed_rollouts": 4,
        "epsilon": 0.5,
        "closed_epsilon": 0.5,
        "sweep_p_slips": (0.3,),
    }
    return RobustnessConfig.quick(**{**base, **kw})


def _without_timings(path):
    lines = []
    for line in read_tasks(path):
        for agents in line["regimes"].values():
            for row in agents.values():
                row.pop("wall_s")
        lines.append(line)
    return lines


@pytest.mark.slow
def test_rows_and_what_holds_exactly(tmp_path):
    cfg = tiny()
    run_robustness(cfg, tmp_path / "a", workers=1, progress=False)
    table = json.loads((tmp_path / "a" / "robustness.json").read_text())
    assert [(r["regime"], r["agent"]) for r in table] == [(g, a) for g in cfg.regimes() for a in STUDY_AGENTS]
    rows = {(r["regime"], r["agent"]): r for r in table}
    for r in table:
        assert set(r) >= KEYS and r["ci95"][0] <= r["robust_success"] <= r["ci95"][1]
    # no noise: every plan is judged exactly, so every open-loop agent and the closed loop succeed
    for agent in STUDY_AGENTS:
        assert rows["clean", agent]["robust_success"] == 1.0, agent
    # paper CRUX spends K * N rollouts per decision; the decompositions add candidates, so more
    assert rows["moderate", "crux"]["rollouts_per_decision"] == cfg.candidates * cfg.selection_rollouts
    assert (
        rows["moderate", "crux_decompose"]["rollouts_per_decision"] > rows["moderate", "crux"]["rollouts_per_decision"]
    )
    lines = read_tasks(tmp_path / "a" / TASKS_FILE)
    for line in lines:
        n_all = len(line["candidates"]["3"])
        cell = line["regimes"]["moderate"]["crux_decompose_adaptive"]
        assert cell["uniform_rollouts"] == uniform_rollouts(n_all, cfg.epsilon, cfg.delta) * n_all
        assert line["candidates"]["3"][: cfg.candidates] == line["candidates"]["0"][: cfg.candidates]
        assert any(o.startswith("base+localise") for o in line["candidates"]["3"])
        # the closed-loop baseline on the draws closed-loop CRUX is paired on
        assert len(line["regimes"]["moderate"]["baseline_closed"]["closed_draws"]) == cfg.closed_draws
    alloc = json.loads((tmp_path / "a" / "allocation.json").read_text())
    assert [a["regime"] for a in alloc] == list(cfg.regimes())
    assert (tmp_path / "a" / "robustness.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_resume_and_workers_change_nothing_but_the_timings(tmp_path):
    cfg = tiny()
    run_robustness(cfg, tmp_path / "whole", workers=2, progress=False)
    run_robustness(cfg, tmp_path / "part", workers=1, progress=False, stop_after=1)
    run_robustness(cfg, tmp_path / "part", workers=1, progress=False, resume=True)
    assert _without_timings(tmp_path / "whole" / TASKS_FILE) == _without_timings(tmp_path / "part" / TASKS_FILE)
    for name in ("allocation.json", "allocation.csv"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "part" / name).read_bytes()


def test_bad_input_is_one_line(cli):
    for args in (["--draws", "0"], ["--tasks", "-1"]):
        r = cli("robustness", "--quick", *args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr

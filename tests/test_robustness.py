"""crux-mj robustness: the rows, the properties that hold exactly, resume, and the command line."""

import json

import numpy as np
import pytest

from crux_mj.agents.allocation import uniform_rollouts
from crux_mj.agents.decision import abstract_model, true_automaton
from crux_mj.language.tasks import sample_task
from crux_mj.rollouts.abstract_model import optimal_policy
from crux_mj.study.protocol import task_setting
from crux_mj.study.robustness import STUDY_AGENTS, RobustnessConfig, RobustnessOutcome, run_robustness
from crux_mj.study.robustness_report import (
    STRICT_EPSILON,
    allocation_rows,
    ceiling_rows,
    detectable_shortfall,
    physics_rows,
    summary_rows,
)
from crux_mj.study.runner import TASKS_FILE, read_tasks
from crux_mj.world.seeding import STREAM_TASK, generator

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
                row.pop("search_s", None)
        lines.append(line)
    return lines


@pytest.mark.slow
def test_rows_and_what_holds_exactly(tmp_path):
    cfg = tiny()
    run_robustness(cfg, tmp_path / "a", workers=1, progress=False)
    table = json.loads((tmp_path / "a" / "robustness.json").read_text())
    known = [g for g, nz in cfg.regimes().items() if not nz.needs_physics]
    assert [(r["regime"], r["agent"]) for r in table] == [
        (g, a) for g in cfg.regimes() for a in STUDY_AGENTS if a != "optimal_exact" or g in known
    ]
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
        # V* per regime the abstract model knows, to 1e-9, and none under pushes
        arena, task_cfg, _, horizon, streams = task_setting(cfg, line["task"])
        task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
        assert set(line["v_star"]) == set(known)
        for g in known:
            v = optimal_policy(abstract_model(task, cfg.regimes()[g]), true_automaton(task), horizon).value
            assert abs(line["v_star"][g] - v) < 1e-9
            cells = line["regimes"][g]
            assert cells["optimal_exact"]["value"] == line["v_star"][g]
            # no open-loop plan beats V*; the abstract model's pick is the best of the plans it ranks (the
            # agents that choose among its candidates under the noise-free rule)
            for agent in ("baseline", "crux", "crux_decompose", "crux_searched", "abstract_best"):
                assert cells[agent]["exact"] <= line["v_star"][g] + 1e-12
                assert cells[agent]["exact"] <= cells["abstract_best"]["exact"] + 1e-12
            assert cells["crux_decompose_adaptive"]["best_exact"] >= cells["crux_decompose"]["exact"]
            assert max(line["searched"][g]) <= line["v_star"][g] + 1e-12
        for g in ("push", "shove"):
            assert "optimal_exact" not in line["regimes"][g] and line["regimes"][g]["crux_searched"]["exact"] is None
    alloc = json.loads((tmp_path / "a" / "allocation.json").read_text())
    assert [a["regime"] for a in alloc] == list(cfg.regimes())
    assert [a["exact_check"] for a in alloc] == [g in known for g in cfg.regimes()]
    ceiling = json.loads((tmp_path / "a" / "ceiling.json").read_text())
    assert {c["regime"] for c in ceiling} == set(known)
    assert [p["regime"] for p in json.loads((tmp_path / "a" / "physics.json").read_text())] == list(cfg.regimes())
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


def _cell(successes, draws=10, **kw):
    return {"successes": successes, "draws": draws, "clean": True, "rollouts": 0, "decisions": 1, "wall_s": 0.0, **kw}


def _hand_made(cfg):
    """Two tasks whose figures are known: regime ``moderate`` (V* 0.9 and 0.8) and ``push`` (no V*)."""
    rows = []
    for t, (v, adaptive, uniform, best) in enumerate([(0.9, 0.50, 0.45, 0.515), (0.8, 0.30, 0.31, 0.40)]):
        regimes = {}
        for name in cfg.regimes():
            exact = name != "push"
            cells = {
                a: _cell(5, chosen=0, exact=0.1 if exact else None, best_successes=8, uniform_rollouts=100)
                for a in (
                    "baseline",
                    "crux",
                    "crux_decompose_adaptive",
                    "crux_decompose",
                    "crux_searched",
                    "abstract_best",
                )
            }
            cells["crux_decompose_adaptive"].update(
                exact=adaptive if exact else None, best_exact=best if exact else None, rollouts=50
            )
            cells["crux_decompose"]["exact"] = uniform if exact else None
            cells["crux_searched"].update(successes=6 + t, chosen=1)
            cells["abstract_best"].update(successes=6, chosen=t)
            for a in ("baseline_closed", "baseline_closed_slack", "optimal"):
                cells[a] = _cell(8, closed_draws=[True, False])
            for a in ("crux_closed", "crux_closed_adaptive"):
                cells[a] = _cell(2, 2, closed_draws=[True, t == 0])
            if exact:
                cells["optimal_exact"] = {"value": v, "clean": True, "rollouts": 0, "decisions": 0, "wall_s": 0.0}
            regimes[name] = cells
        v_star = {name: v for name in cfg.regimes() if name != "push"}
        rows.append(RobustnessOutcome(t, {}, regimes, v_star, {}))
    return rows


def test_reports_on_hand_made_rows():
    cfg = tiny(eval_rollouts=10)
    rows = _hand_made(cfg)
    table = {(r["regime"], r["agent"]): r for r in summary_rows(cfg, rows)}
    assert ("push", "optimal_exact") not in table and table["moderate", "optimal_exact"]["robust_success"] == 0.85
    assert table["moderate", "optimal_exact"]["paired_against"] == "baseline_closed"
    assert table["moderate", "optimal_exact"]["paired_diff_vs_baseline"] == pytest.approx(0.05)
    ceiling = {(r["regime"], r["agent"]): r for r in ceiling_rows(cfg, rows)}
    assert "push" not in {r for r, _ in ceiling}
    assert ceiling["moderate", "crux_closed"]["diff_vs_v_star"] == pytest.approx((1.0 - 0.9 + 0.5 - 0.8) / 2)
    assert ceiling["moderate", "optimal"]["diff_vs_v_star"] == pytest.approx(0.8 - 0.85)
    # against the optimal policy on the same draws: closed-loop CRUX's first two, [True, False] for both tasks
    assert ceiling["moderate", "crux_closed"]["diff_vs_optimal_same_draws"] == pytest.approx((0.5 + 0.0) / 2)
    assert ceiling["moderate", "optimal"]["diff_vs_optimal_same_draws"] == 0.0
    physics = {r["regime"]: r for r in physics_rows(cfg, rows)}
    assert physics["push"]["difference"] == pytest.approx(0.05) and physics["push"]["chose_differently"] == 0.5
    assert not physics["push"]["abstract_model_knows"] and physics["moderate"]["abstract_model_knows"]
    alloc = {r["regime"]: r for r in allocation_rows(cfg, rows)}
    m = alloc["moderate"]
    # shortfalls: adaptive 0.015 and 0.10, uniform 0.065 and 0.09
    assert m["exact_shortfall_adaptive"] == pytest.approx(0.0575) and m["exact_shortfall_uniform"] == pytest.approx(
        0.0775
    )
    assert m["exact_strict_suboptimal_adaptive"] == 0.5 and m["exact_strict_suboptimal_uniform"] == 1.0
    assert m["exact_eps_suboptimal_adaptive"] == 0.0  # epsilon 0.5 in the tiny config
    assert alloc["push"]["exact_check"] is False and alloc["push"]["exact_shortfall_adaptive"] is None
    assert m["eps_suboptimal_rate"] == 0.0 and m["fresh_strict_suboptimal_adaptive"] == 1.0  # (8 - 5) / 10 = 0.3
    assert m["fresh_detects_80_strict"] == pytest.approx(detectable_shortfall(STRICT_EPSILON, 10), abs=1e-6)


def test_the_fresh_check_detects_its_stated_shortfall_four_times_in_five():
    # the worst case of its variance bound: shares near 1/2, independent draws
    m, eps, rng = 200, 0.02, np.random.default_rng(0)
    gap = detectable_shortfall(eps, m)
    best = rng.binomial(m, 0.5 + gap / 2, 20000) / m
    chosen = rng.binomial(m, 0.5 - gap / 2, 20000) / m
    assert 0.79 <= np.mean(best - chosen > eps) <= 0.83
    smaller = rng.binomial(m, 0.5 - gap / 4, 20000) / m - rng.binomial(m, 0.5 + gap / 4, 20000) / m
    assert np.mean(-smaller > eps) < 0.7  # half the shortfall is found far less often

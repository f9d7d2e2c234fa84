"""The scripts in experiments/ run and say what they measured (tiny budgets)."""

import json
import subprocess
import sys
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(EXPERIMENTS / script), *args], capture_output=True, text=True, timeout=600
    )


def test_preset_search_reports_every_setting_and_clean_success_is_one():
    r = _run(
        "preset_search.py", "--tasks", "3", "--rollouts", "8", "--p-slip", "0", "0.3", "--radius", "0", "2", "--json"
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    rows = {(row["p_slip"], row["start_radius"]): row for row in out["rows"]}
    assert set(rows) == {(0.0, 0), (0.3, 0), (0.0, 2), (0.3, 2)}
    # no noise at all: the baseline's BFS plan of the true parse always succeeds
    assert rows[(0.0, 0)]["robust_success"] == 1.0
    for row in rows.values():
        lo, hi = row["ci95"]
        assert 0.0 <= lo <= row["robust_success"] <= hi


def test_preset_search_refuses_a_bad_probability():
    r = _run("preset_search.py", "--tasks", "1", "--p-slip", "1.5")
    assert r.returncode == 2
    assert "probability" in r.stderr and "Traceback" not in r.stderr


def test_differential_review_finds_no_mismatch_on_a_few_cases():
    r = _run("differential_review.py", "0", "3")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 run, 0 mismatches" in r.stdout


def test_searched_crux_reports_each_width_with_its_decision_time():
    r = _run("searched_crux.py", "--tasks", "1", "--widths", "4", "--regimes", "moderate")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)["per_regime"]["moderate"]["4"]
    assert set(out) >= {"baseline", "crux_searched", "ratio", "paired_ci95", "abstract_best", "decision_s_mean"}
    row = out["per_task"][0]
    assert 0.0 <= row["baseline"] <= 1.0 and 0.0 <= row["crux_searched"] <= 1.0
    assert 0.0 < row["search_s"] < row["decision_s"] and row["candidates"] > 8
    bad = _run("searched_crux.py", "--tasks", "0")
    assert bad.returncode != 0 and "Traceback" not in bad.stderr

"""``crux-mj diagnose``: the files, raw counts that recompute every rate, labels for every failure, determinism
(the same seed, workers and resume give the same files), Theorem 2's mislabelling, and the command line."""

import json

import numpy as np
import pytest

from crux_mj.errors import ConfigError
from crux_mj.modules import MODULES, subset_name, subsets
from crux_mj.study.diagnose import DiagnoseConfig, run_diagnose
from crux_mj.study.diagnose_tree import tree_agent, tree_situation, tree_steps
from crux_mj.study.failures import LABELS, PHYSICS
from crux_mj.world.seeding import child, root

#: A budget smaller than --quick, for the tests that run the study several times.
TINY = {
    "tasks": 2,
    "eval_rollouts": 16,
    "sweep_p_slips": (0.1,),
    "largest_log": 100,
    "tree_max_leaves": 3,
    "tree_repeats": 1,
    "tree_draws": 8,
    "search_width": 4,
}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("diag")
    cfg = DiagnoseConfig(**{**TINY, "tasks": 3})
    run_diagnose(cfg, out, progress=False, workers=2)
    return cfg, out


def test_the_study_writes_its_files(quick_run):
    _, out = quick_run
    for name in ("diagnose.json", "diagnose.csv", "diagnose.md", "diagnose.png", "tasks.jsonl", "config.json"):
        assert (out / name).stat().st_size > 0, name
    md = (out / "diagnose.md").read_text()
    for heading in (
        "E_goal",
        "Theorem 1 as stated",
        "Assumption 1",
        "failure labels",
        "world model from data",
        "Theorem 2",
    ):
        assert heading in md


def test_the_raw_counts_recompute_every_rate(quick_run):
    cfg, out = quick_run
    report = json.loads((out / "diagnose.json").read_text())
    lines = [json.loads(line) for line in (out / "tasks.jsonl").read_text().splitlines()]
    assert len(report["hybrids"]) == len(cfg.regimes()) * 3 * 16
    assert len(report["monotonicity"]) == len(cfg.regimes()) * 3 * 65
    for row in report["hybrids"]:
        n, m = row["tasks"], row["draws_per_task"]
        for module in MODULES:
            cell = row["module_eps"][module]
            assert cell["eps"] == pytest.approx(cell["count"] / n, abs=1e-6)
        assert row["eps_task"] == pytest.approx(row["failures"] / (n * m), abs=1e-6)
        assert sum(row["labels"].values()) == row["failures"]  # every failed episode has exactly one label
        assert set(row["labels"]) <= set(LABELS) | {PHYSICS}
        # the rates from the task lines themselves
        cells = [line["regimes"][row["regime"]]["agents"][row["family"]][row["subset"]] for line in lines]
        successes = [
            line["regimes"][row["regime"]]["policies"][c["policy"]]["successes"] for line, c in zip(lines, cells)
        ]
        assert row["failures"] == n * m - sum(successes)
        assert row["module_eps"]["goal"]["count"] == sum(c["events"][0] for c in cells)


def test_the_ideal_agent_has_no_module_error_and_a_world_made_ideal_has_none(quick_run):
    _, out = quick_run
    report = json.loads((out / "diagnose.json").read_text())
    everything = subset_name(MODULES)
    for row in report["hybrids"]:
        s = row["subset"].split("+")
        if row["subset"] == everything:
            assert all(row["module_eps"][m]["count"] == 0 for m in MODULES)
            assert row["eps_task_exact"] <= row["ideal_failure"] + 1e-6  # it meets φ* at least when it meets ψ*
        if "world" in s:
            assert row["module_eps"]["world"]["count"] == 0
        if "plan" in s:
            assert row["module_eps"]["plan"]["count"] == 0
        if "goal" in s:
            assert row["module_eps"]["goal"]["count"] == 0
    assert all(r["grid_disagreements"] == 0 for r in report["ideal"])


@pytest.mark.slow
def test_same_seed_same_files_whatever_the_workers_and_a_resumed_run(tmp_path):
    cfg = DiagnoseConfig(**TINY)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    run_diagnose(cfg, a, progress=False, workers=1)
    run_diagnose(cfg, b, progress=False, workers=2)
    run_diagnose(cfg, c, progress=False, workers=2, stop_after=1)  # interrupted after one task ...
    assert len((c / "tasks.jsonl").read_text().splitlines()) == 1
    run_diagnose(cfg, c, progress=False, workers=1, resume=True)  # ... and resumed
    for name in ("tasks.jsonl", "diagnose.json", "diagnose.md", "diagnose.csv", "diagnose.png"):
        assert (a / name).read_bytes() == (b / name).read_bytes() == (c / name).read_bytes(), name


def test_the_config_refuses_bad_values_by_name():
    with pytest.raises(ConfigError, match="assume_p_slip|p_slip"):
        DiagnoseConfig(assume_p_slip=1.5)
    with pytest.raises(ConfigError, match="tree_rates"):
        DiagnoseConfig(tree_rates=(0.0,))
    with pytest.raises(ConfigError, match="family_transitions"):
        DiagnoseConfig(family_transitions=20000)
    assert DiagnoseConfig().log_sizes() == (0, 10, 100, 1000, 10000)
    assert DiagnoseConfig(largest_log=500).log_sizes() == (0, 10, 100, 500)


def test_tree_tasks_and_their_mislabelling_grow_with_the_rate():
    cfg = DiagnoseConfig(**TINY)
    assert tree_steps(("A", "B", "C", "D", "E")) == (("A", "B"), ("C", "D"), ("E",))
    streams = child(root(0), 0)
    wrong_before = None
    for leaves in (4, 7):
        sit = tree_situation(cfg, streams, leaves, 0)
        ideal, wrong = tree_agent(0.0, True).sub.mislabelled(sit)
        assert wrong == 0 and ideal.steps == sit.tree
        counts = [tree_agent(rate, True).sub.mislabelled(sit)[1] for rate in (0.1, 0.3, 0.6, 1.0)]
        assert counts == sorted(counts) and counts[-1] == leaves + len(sit.tree)  # every node at rate 1
        wrong_before = counts
    assert wrong_before is not None


def test_a_mislabelled_leaf_names_another_object_and_a_mislabelled_step_a_neighbours_label():
    cfg = DiagnoseConfig(**TINY)
    sit = tree_situation(cfg, child(root(0), 0), 4, 0)
    psi, _ = tree_agent(1.0, False).sub.mislabelled(sit)
    assert all(a != b for s, t in zip(psi.steps, sit.tree) for a, b in zip(s, t))
    steps_only = tree_agent(1.0, True).sub.mislabelled(
        type(sit)(sit.task, sit.horizon, sit.truth, tree=sit.tree, mislabel_u=np.ones((4, 2)), step_u=sit.step_u)
    )[0]
    assert steps_only.steps == (sit.tree[1], sit.tree[0])  # each of the two steps takes the other's label


def test_the_command_line_runs_the_study_and_refuses_bad_input(tmp_path, cli):
    out = tmp_path / "d"
    args = ["diagnose", "--quick", "--tasks", "1", "--eval-rollouts", "8", "--assume-p-slip", "0.1", "--out", out, "-q"]
    args += ["--set", "tree_max_leaves=2", "--set", "largest_log=100", "--set", "sweep_p_slips=[0.1]"]
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    saved = json.loads((out / "config.json").read_text())["config"]
    assert saved["assume_p_slip"] == 0.1 and saved["eval_rollouts"] == 8
    bad = cli("diagnose", "--quick", "--assume-p-slip", "2", "--out", tmp_path / "e")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "p_slip" in bad.stderr


def test_every_subset_is_in_every_task_line(quick_run):
    _, out = quick_run
    line = json.loads((out / "tasks.jsonl").read_text().splitlines()[0])
    for regime in line["regimes"].values():
        for family in regime["agents"].values():
            assert list(family) == [subset_name(s) for s in subsets()]

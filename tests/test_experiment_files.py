"""Experiments as TOML files: the shipped ones are the defaults, and bad keys and types are refused by name."""

import dataclasses
import json
from pathlib import Path

import pytest

from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.study.experiments import EXPERIMENTS, experiment, load_config, read_experiment_file

FILES = sorted((Path(__file__).parent.parent / "experiments").glob("*.toml"))


def test_every_experiment_has_a_file():
    assert sorted(read_experiment_file(f)[0] for f in FILES) == sorted(EXPERIMENTS)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_a_shipped_file_is_its_experiments_defaults_spelled_out(path):
    name, out, values = read_experiment_file(path)
    cls, _ = experiment(name)
    assert load_config(cls, path) == cls() and out
    assert set(values) == {f.name for f in dataclasses.fields(cls)}  # every parameter written down


def _file(tmp_path, body: str) -> Path:
    path = tmp_path / "e.toml"
    path.write_text('experiment = "reproduce"\n[config]\n' + body)
    return path


def test_values_and_overrides_resolve_in_order(tmp_path):
    cls, _ = experiment("reproduce")
    path = _file(tmp_path, "tasks = 7\nseed = 4\nmore = { p_slip = 0.25, start_radius = 1, mass_spread = 0.2 }\n")
    cfg = load_config(cls, path, overrides={"seed": 9, "tasks": None})
    assert (cfg.tasks, cfg.seed) == (7, 9) and cfg.more == NoiseConfig(0.25, 1, mass_spread=0.2)
    assert load_config(cls, path, quick=True).selection_rollouts == cls.quick().selection_rollouts


@pytest.mark.parametrize(
    "body, key, expected",
    [
        ("taskz = 3\n", "taskz", "unknown key"),
        ('tasks = "20"\n', "tasks", "an integer"),
        ("tasks = 2.5\n", "tasks", "an integer"),
        ("delta = true\n", "delta", "a number"),
        ("world_model = 3\n", "world_model", "a string"),
        ("closed_loop_extension = 1\n", "closed_loop_extension", "true or false"),
        ("sweep_p_slips = 0.1\n", "sweep_p_slips", "a list of numbers"),
        ('sweep_p_slips = [0.1, "x"]\n', "sweep_p_slips[1]", "a number"),
        ("moderate = 0.2\n", "moderate", "a table"),
        ("moderate = { p_slip = 0.2 }\n", "moderate", "start_radius"),
        ("moderate = { p_slip = 0.2, start_radius = 3, pushes = 2 }\n", "moderate.pushes", "unknown key"),
        ("moderate = { p_slip = 0.2, start_radius = 1.5 }\n", "moderate.start_radius", "an integer"),
    ],
)
def test_bad_keys_and_types_are_named(tmp_path, body, key, expected):
    cls, _ = experiment("reproduce")
    with pytest.raises(ConfigError, match=expected) as info:
        load_config(cls, _file(tmp_path, body))
    assert repr(key) in str(info.value) or f"{key} " in str(info.value)


def test_bad_files_are_refused(tmp_path):
    cls, _ = experiment("reproduce")
    bad = tmp_path / "bad.toml"
    for text, message in (
        ("experiment = ", "not valid TOML"),
        ('experiment = "tables"', "unknown experiment"),
        ('experiment = "reproduce"\nworkers = 2', "unknown top-level key 'workers'"),
        ('experiment = "ambiguity"', "is a ambiguity experiment"),
    ):
        bad.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_config(cls, bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(cls, tmp_path / "missing.toml")
    js = tmp_path / "c.json"
    js.write_text(json.dumps({"tasks": 3, "moderate": {"p_slip": 0.1, "start_radius": 1}}))
    assert load_config(cls, js).tasks == 3


def test_regimes_that_need_physics_are_refused_for_the_grid_world_model(tmp_path):
    cls, _ = experiment("reproduce")
    path = _file(
        tmp_path,
        'world_model = "grid"\nmore = { p_slip = 0.1, start_radius = 1, push_rate = 0.5, push_newtons = 100.0 }\n',
    )
    with pytest.raises(ConfigError, match="grid world model has no physics"):
        load_config(cls, path)
    assert load_config(cls, _file(tmp_path, 'world_model = "grid"\n')).world_model == "grid"


def test_an_experiment_file_must_be_toml(tmp_path):
    path = tmp_path / "e.json"
    path.write_text(json.dumps({"experiment": "reproduce", "config": {"tasks": 2}}))
    with pytest.raises(ConfigError, match="an experiment file is TOML"):
        read_experiment_file(path)

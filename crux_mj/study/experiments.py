"""Experiments as files: which study, where its results go, and its parameters, checked key by key.

An experiment file is TOML (read with the standard library's ``tomllib``)::

    experiment = "reproduce"        # reproduce, ambiguity, robustness or diagnose
    out = "results"                 # the results folder (a command-line --out overrides it)

    [config]                        # fields of the study's config class; omitted ones keep their defaults
    tasks = 500
    moderate = { p_slip = 0.2, start_radius = 3 }

``crux-mj run FILE.toml`` runs it; ``--config FILE`` of the study's own command reads the
same ``[config]`` table, or a JSON object of the same fields. Every key is checked against
the config class's fields and their types, so a misspelt key or a value of the wrong type
is refused with the key's name and the type it needs. What the run used is in its
``config.json``.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import tomllib
import typing
from collections.abc import Callable
from pathlib import Path

from ..config import NoiseConfig
from ..errors import ConfigError
from .protocol import StudyConfig

#: Each experiment: its module under ``crux_mj.study``, config class and run function.
EXPERIMENTS: dict[str, tuple[str, str, str]] = {
    "reproduce": ("reproduce", "ReproduceConfig", "run_reproduction"),
    "ambiguity": ("ambiguity", "AmbiguityConfig", "run_ambiguity"),
    "robustness": ("robustness", "RobustnessConfig", "run_robustness"),
    "diagnose": ("diagnose", "DiagnoseConfig", "run_diagnose"),
}
#: The top-level keys of an experiment file.
FILE_KEYS = ("experiment", "out", "config")


def experiment(name: str) -> tuple[type[StudyConfig], Callable[..., dict]]:
    """The config class and run function of the experiment ``name``.

    Raises:
        ConfigError: If there is no such experiment.
    """
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}; choose one of: {', '.join(EXPERIMENTS)}")
    module, cls, run = EXPERIMENTS[name]
    mod = importlib.import_module(f"{__package__}.{module}")
    return getattr(mod, cls), getattr(mod, run)


def read_experiment_file(path: str | Path) -> tuple[str, str | None, dict]:
    """The experiment's name, its results folder (None if not given) and its ``[config]`` table, unchecked.

    Raises:
        ConfigError: If the file cannot be read, is not TOML, or its top level is not as documented.
    """
    if Path(path).suffix != ".toml":
        raise ConfigError(f"{path}: an experiment file is TOML (e.g. experiments/reproduce.toml)")
    data = _parse(Path(path))
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise ConfigError(
            f"{path}: unknown top-level key {unknown[0]!r}; an experiment file has {', '.join(FILE_KEYS)}"
        )
    name = data.get("experiment")
    if not isinstance(name, str):
        raise ConfigError(f"{path}: experiment must be a string, one of: {', '.join(EXPERIMENTS)}")
    experiment(name)
    out = data.get("out")
    if out is not None and not isinstance(out, str):
        raise ConfigError(f"{path}: out must be a string (a folder), got {out!r}")
    config = data.get("config", {})
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: config must be a table of {name}'s parameters")
    return name, out, config


def load_config(
    cls: type[StudyConfig], path: str | Path | None = None, quick: bool = False, overrides: dict | None = None
) -> StudyConfig:
    """Build a study's config: its defaults < the file's values < the quick budget (if ``quick``) < overrides that
    are not None.

    ``path`` is an experiment file (``.toml``, whose experiment must be ``cls``'s) or a JSON
    object of ``cls``'s fields.

    Raises:
        ConfigError: If the file cannot be used, or a key is unknown or has a value of the wrong type or range.
    """
    values, where = {}, "command line"
    if path is not None:
        where = str(path)
        if Path(path).suffix == ".toml":
            name, _, values = read_experiment_file(path)
            if experiment(name)[0] is not cls:
                raise ConfigError(
                    f"{path} is a {name} experiment, not {cls.__name__}'s; run it with crux-mj run {path}"
                )
        else:
            values = _parse(Path(path))
    checked = check_fields(cls, values, where)
    if quick:  # the fields the quick budget changes
        small, default = cls.quick(), cls()
        for f in dataclasses.fields(cls):
            if getattr(small, f.name) != getattr(default, f.name):
                checked[f.name] = getattr(small, f.name)
    checked.update(check_fields(cls, {k: v for k, v in (overrides or {}).items() if v is not None}, "command line"))
    return cls(**checked)


def check_fields(cls: type, values: dict, where: str, prefix: str = "") -> dict:
    """``values`` checked against the fields of dataclass ``cls`` and their types, noise regimes built.

    Raises:
        ConfigError: Naming the first unknown key, or a key whose value has the wrong type, and the type it needs.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    out = {}
    for key, value in values.items():
        name = prefix + key
        if key not in fields:
            raise ConfigError(f"{where}: unknown key {name!r}; {cls.__name__} has: {', '.join(sorted(fields))}")
        out[key] = _typed(fields[key], value, name, where)
    return out


def _typed(hint, value, name: str, where: str):
    """``value`` as a value of type ``hint``, or a ConfigError naming ``name`` and the type."""
    if hint is NoiseConfig:
        if isinstance(value, NoiseConfig):
            return value
        if not isinstance(value, dict):
            raise ConfigError(
                f"{where}: {name} must be a table of noise fields, e.g. {{ p_slip = 0.2, start_radius = 3 }}"
            )
        missing = {"p_slip", "start_radius"} - set(value)
        if missing:
            raise ConfigError(f"{where}: {name} must set {' and '.join(sorted(missing))}")
        return NoiseConfig(**check_fields(NoiseConfig, value, where, prefix=name + "."))
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {name} must be a list of numbers, got {value!r}")
        return tuple(_typed(float, v, f"{name}[{i}]", where) for i, v in enumerate(value))
    kinds = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
    ok = {
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        str: isinstance(value, str),
        bool: isinstance(value, bool),
    }
    if hint not in ok:  # pragma: no cover - a field type this reader does not know
        raise ConfigError(f"{where}: {name} cannot be set from a file")
    if not ok[hint]:
        raise ConfigError(f"{where}: {name} must be {kinds[hint]}, got {value!r}")
    return float(value) if hint is float else value


def _parse(path: Path) -> dict:
    """The file's top-level table (TOML by suffix, else JSON)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path} is not UTF-8 text (byte {exc.start}); save it as UTF-8 TOML or JSON") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold an object of config fields")
    return data

"""The world models by name: ``mujoco`` (default), ``mujoco-reference`` and ``grid``."""

from __future__ import annotations

from ..config import WORLD_MODELS
from ..errors import ConfigError
from .engine import GridWorldModel, MujocoEngine
from .reference import ReferenceWorldModel
from .request import WorldModel


def make_world_model(name: str, nthread: int | None = None) -> WorldModel:
    """Build a world model by its name.

    Args:
        name: ``mujoco`` (real physics, the compiled engine), ``mujoco-reference`` (the same
            physics one step at a time in Python; slow) or ``grid`` (the paper's abstract
            gridworld, no physics).
        nthread: Threads of the compiled engines; default all cores.

    Raises:
        ConfigError: If the name is unknown.
    """
    if name == "mujoco":
        return MujocoEngine(nthread=nthread)
    if name == "mujoco-reference":
        return ReferenceWorldModel()
    if name == "grid":
        return GridWorldModel(nthread=nthread)
    raise ConfigError(f"unknown world model {name!r}; choose one of: {', '.join(WORLD_MODELS)}")

"""Shared fixtures: small configurations that keep the suite fast."""

from __future__ import annotations

import numpy as np
import pytest

from crux_mj.config import ArenaConfig, TaskConfig
from crux_mj.engine import MujocoBatchEngine
from crux_mj.physics import Physics
from crux_mj.tasks import sample_task


@pytest.fixture(scope="session")
def arena() -> ArenaConfig:
    return ArenaConfig()


@pytest.fixture(scope="session")
def engine():
    eng = MujocoBatchEngine(nthread=2)
    yield eng
    eng.close()


@pytest.fixture
def physics(arena) -> Physics:
    task = sample_task(arena, TaskConfig(), np.random.default_rng(1234))
    return Physics(arena, task)

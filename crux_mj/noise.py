"""Execution noise: action slip and start perturbation, drawn from explicit streams.

Each rollout draws only uniforms in [0, 1): one for the start offset, and per action
one for "does it slip" and one for "which other move". The noise configuration turns
them into events. So the same rollout stream gives coupled draws across noise levels
and across candidates (common random numbers), which sharpens every comparison.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .config import NoiseConfig
from .grid import ACTION_DELTAS, OTHER_ACTIONS, Cell
from .seeding import generator


@lru_cache(maxsize=64)
def l1_offsets(radius: int) -> np.ndarray:
    """All integer offsets (d_row, d_col) with L1 norm at most ``radius``, sorted, shape (n, 2)."""
    pts = [(dr, dc) for dr in range(-radius, radius + 1) for dc in range(-radius, radius + 1) if abs(dr) + abs(dc) <= radius]
    return np.array(pts, dtype=np.int64)


@dataclass(frozen=True)
class NoiseBatch:
    """Raw uniforms for a batch of rollouts.

    Attributes:
        start_u: Shape (B,), picks the start offset.
        slip_u: Shape (B, H), an action slips when its entry is below ``p_slip``.
        choice_u: Shape (B, H), picks which of the three other moves a slip takes.
    """

    start_u: np.ndarray
    slip_u: np.ndarray
    choice_u: np.ndarray

    @property
    def size(self) -> int:
        """Number of rollouts B."""
        return int(self.start_u.shape[0])

    @property
    def horizon(self) -> int:
        """Number of actions H each rollout has draws for."""
        return int(self.slip_u.shape[1])

    def subset(self, index: slice | np.ndarray) -> "NoiseBatch":
        """The rollouts selected by ``index``."""
        return NoiseBatch(self.start_u[index], self.slip_u[index], self.choice_u[index])


def draw_noise(rng: np.random.Generator, horizon: int) -> NoiseBatch:
    """Draw the uniforms of one rollout (a batch of size 1), in one call to ``rng``."""
    u = rng.random(1 + 2 * horizon)
    return NoiseBatch(u[:1], u[None, 1 : 1 + horizon], u[None, 1 + horizon :])


def draw_noise_batch(parent: np.random.SeedSequence, count: int, horizon: int, first: int = 0) -> NoiseBatch:
    """Draw rollouts ``first .. first + count - 1``, each from its own child stream of ``parent``."""
    draws = [draw_noise(generator(parent, first + j), horizon) for j in range(count)]
    return NoiseBatch(
        np.concatenate([d.start_u for d in draws]),
        np.concatenate([d.slip_u for d in draws]),
        np.concatenate([d.choice_u for d in draws]),
    )


def start_offsets(noise: NoiseConfig, batch: NoiseBatch) -> np.ndarray:
    """The start offset (d_row, d_col) of each rollout, shape (B, 2)."""
    offsets = l1_offsets(noise.start_radius)
    idx = np.minimum((batch.start_u * len(offsets)).astype(np.int64), len(offsets) - 1)
    return offsets[idx]


def executed_actions(noise: NoiseConfig, batch: NoiseBatch, actions: np.ndarray) -> np.ndarray:
    """The actions actually executed when ``actions`` (shape (L,), L <= H) is commanded.

    Returns:
        Shape (B, L): a slipped action is replaced by one of the three other moves.
    """
    length = len(actions)
    cmd = np.broadcast_to(np.asarray(actions, dtype=np.int64), (batch.size, length))
    slip = batch.slip_u[:, :length] < noise.p_slip
    choice = np.minimum((batch.choice_u[:, :length] * 3).astype(np.int64), 2)
    return np.where(slip, OTHER_ACTIONS[cmd, choice], cmd)


def target_cells(
    noise: NoiseConfig, batch: NoiseBatch, start: Cell, actions: np.ndarray, grid_size: int
) -> np.ndarray:
    """The cell targets of each rollout, shape (B, L + 1, 2) as (row, col).

    Entry 0 is the perturbed start, clamped to the grid; entry t + 1 is one executed
    move from entry t, clamped at the borders. This is also the abstract grid world's
    whole dynamics.
    """
    start_rc = np.array(start, dtype=np.int64)[None, :] + start_offsets(noise, batch)
    np.clip(start_rc, 0, grid_size - 1, out=start_rc)
    moves = ACTION_DELTAS[executed_actions(noise, batch, actions)]  # (B, L, 2)
    out = np.empty((batch.size, len(actions) + 1, 2), dtype=np.int64)
    out[:, 0] = start_rc
    here = start_rc
    for t in range(len(actions)):
        here = np.clip(here + moves[:, t], 0, grid_size - 1)
        out[:, t + 1] = here
    return out

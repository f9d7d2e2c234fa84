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
from .grid import OTHER_ACTIONS, STAY, Cell, move_table
from .seeding import child_generators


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
    """Draw rollouts ``first .. first + count - 1``, each from its own child stream of ``parent``.

    Rollout j gets exactly what :func:`draw_noise` draws from ``generator(parent, first + j)``
    (``Generator(PCG64(child SeedSequence))``, one call to ``random``), bit for bit; the
    streams are computed in bulk by compiled kernels (:mod:`crux_mj.kernels`): 0.14 ms for
    200 rollouts of 30 actions, against 0.85 ms with a Generator each (session 5).
    :func:`draw_noise_batch_generators`
    makes them with NumPy's own Generators (tested equal).
    """
    from . import kernels

    u = kernels.seeded_uniforms(parent, first, count, 1 + 2 * horizon)
    return NoiseBatch(u[:, 0].copy(), u[:, 1 : 1 + horizon], u[:, 1 + horizon :])


def draw_noise_batch_generators(parent: np.random.SeedSequence, count: int, horizon: int, first: int = 0) -> NoiseBatch:
    """:func:`draw_noise_batch` with one NumPy ``Generator`` per rollout (the reference)."""
    u = np.empty((count, 1 + 2 * horizon))
    # the same streams as ``generator(parent, first + j)``, seeded in bulk (see seeding.py)
    for j, rng in enumerate(child_generators(parent, first, count)):
        rng.random(out=u[j])  # exactly the one call draw_noise makes
    return NoiseBatch(u[:, 0].copy(), u[:, 1 : 1 + horizon], u[:, 1 + horizon :])


def start_offsets(noise: NoiseConfig, batch: NoiseBatch) -> np.ndarray:
    """The start offset (d_row, d_col) of each rollout, shape (B, 2)."""
    offsets = l1_offsets(noise.start_radius)
    idx = np.minimum((batch.start_u * len(offsets)).astype(np.int64), len(offsets) - 1)
    return offsets[idx]


def start_cells(noise: NoiseConfig, batch: NoiseBatch, start: Cell, grid_size: int) -> np.ndarray:
    """The perturbed start cell (row, col) of each rollout, clamped to the grid, shape (B, 2)."""
    cells = np.array(start, dtype=np.int64)[None, :] + start_offsets(noise, batch)
    return np.minimum(np.maximum(cells, 0, out=cells), grid_size - 1, out=cells)


def slipped(p_slip: float | np.ndarray, commanded: np.ndarray, slip_u: np.ndarray, choice_u: np.ndarray) -> np.ndarray:
    """The executed actions: where ``slip_u < p_slip`` the command becomes the other move ``choice_u`` picks.

    All arguments broadcast together: the slip probability (one, or one per action
    when the actions come from several noise regimes), the commands and the uniforms
    of the same actions.
    """
    choice = np.minimum((choice_u * 3).astype(np.int64), 2)
    return np.where(slip_u < p_slip, OTHER_ACTIONS[commanded, choice], commanded)


def executed_actions(noise: NoiseConfig, batch: NoiseBatch, actions: np.ndarray) -> np.ndarray:
    """The actions actually executed when ``actions`` is commanded.

    Args:
        actions: Shape (L,) for one command sequence shared by all rollouts, or (B, L)
            for one per rollout; L <= H.

    Returns:
        Shape (B, L): a slipped action is replaced by one of the three other moves.
    """
    actions = np.asarray(actions, dtype=np.int64)
    length = actions.shape[-1]
    cmd = np.broadcast_to(actions, (batch.size, length))
    return slipped(noise.p_slip, cmd, batch.slip_u[:, :length], batch.choice_u[:, :length])


def target_cells(
    noise: NoiseConfig,
    batch: NoiseBatch,
    start: Cell,
    actions: np.ndarray,
    grid_size: int,
    lengths: np.ndarray | None = None,
) -> np.ndarray:
    """The cell targets of each rollout, shape (B, L + 1, 2) as (row, col).

    Entry 0 is the perturbed start, clamped to the grid; entry t + 1 is one executed
    move from entry t, clamped at the borders. This is also the abstract grid world's
    whole dynamics.

    Args:
        actions: The commanded actions, (L,) shared or (B, L) one row per rollout.
        lengths: Optional (B,): rollout b runs only its first ``lengths[b]`` actions and
            then holds its last target (its later entries repeat it).
    """
    g = grid_size
    start_rc = start_cells(noise, batch, start, g)
    executed = executed_actions(noise, batch, actions)  # (B, L)
    length = executed.shape[1]
    if lengths is not None:
        executed[np.arange(length)[None, :] >= np.asarray(lengths)[:, None]] = STAY
    table = move_table(g)
    idx = np.empty((batch.size, length + 1), dtype=np.int64)
    idx[:, 0] = start_rc[:, 0] * g + start_rc[:, 1]
    for t in range(length):
        idx[:, t + 1] = table[idx[:, t], executed[:, t]]
    return np.stack([idx // g, idx % g], axis=-1)

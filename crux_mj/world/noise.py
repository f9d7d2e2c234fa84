"""Execution noise draws: each rollout's uniforms, drawn from its own explicit stream.

Each rollout draws only uniforms in [0, 1): one for the start offset, and per action
one for "does it slip", one for "which other move", one for "is it pushed" and one for
the push's direction; then three for its servo gain, mass and damping. A noise regime
(:class:`~crux_mj.config.NoiseConfig`) turns them into events, by the rules of
:mod:`crux_mj.rollouts.rules`. So the same draw gives coupled rollouts across noise
regimes and candidates (common random numbers), which sharpens every comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .streams import seeded_uniforms


@lru_cache(maxsize=64)
def l1_offsets(radius: int) -> np.ndarray:
    """All integer offsets (d_row, d_col) with L1 norm at most ``radius``, sorted, shape (n, 2)."""
    pts = [
        (dr, dc)
        for dr in range(-radius, radius + 1)
        for dc in range(-radius, radius + 1)
        if abs(dr) + abs(dc) <= radius
    ]
    table = np.array(pts, dtype=np.int64)
    table.setflags(write=False)
    return table


@lru_cache(maxsize=64)
def offset_tables(radii: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The :func:`l1_offsets` of each radius padded into one array (R, n, 2), and their counts (R,)."""
    tables = [l1_offsets(r) for r in radii]
    out = np.zeros((len(tables), max(len(t) for t in tables), 2), dtype=np.int64)
    for i, t in enumerate(tables):
        out[i, : len(t)] = t
    return out, np.array([len(t) for t in tables], dtype=np.int64)


@dataclass(frozen=True)
class NoiseBatch:
    """Raw uniforms for a batch of rollouts (draws).

    Attributes:
        start_u: Shape (B,), picks the start offset.
        slip_u: Shape (B, H), an action slips when its entry is below ``p_slip``.
        choice_u: Shape (B, H), picks which of the three other moves a slip takes.
        push_u: Shape (B, H), an action begins with a push when its entry is below
            ``push_rate`` (no push anywhere when not given).
        angle_u: Shape (B, H), the push's direction as a fraction of a turn.
        dynamics_u: Shape (B, 3), the draw's servo gain, mass and damping, each
            ``1 + spread * (2u - 1)`` times the nominal one (0.5, the nominal, when not given).
    """

    start_u: np.ndarray
    slip_u: np.ndarray
    choice_u: np.ndarray
    push_u: np.ndarray | None = None
    angle_u: np.ndarray | None = None
    dynamics_u: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.push_u is None:
            object.__setattr__(self, "push_u", np.ones_like(self.slip_u))
        if self.angle_u is None:
            object.__setattr__(self, "angle_u", np.zeros_like(self.slip_u))
        if self.dynamics_u is None:
            object.__setattr__(self, "dynamics_u", np.full((self.size, 3), 0.5))

    @property
    def size(self) -> int:
        """Number of draws B."""
        return int(self.start_u.shape[0])

    @property
    def horizon(self) -> int:
        """Number of actions H each draw covers."""
        return int(self.slip_u.shape[1])

    def subset(self, index: slice | np.ndarray | Sequence[int]) -> NoiseBatch:
        """The draws selected by ``index``."""
        return NoiseBatch(
            self.start_u[index],
            self.slip_u[index],
            self.choice_u[index],
            self.push_u[index],
            self.angle_u[index],
            self.dynamics_u[index],
        )

    def steps(self, first: int, count: int) -> NoiseBatch:
        """The uniforms of actions ``first .. first + count - 1`` (the start's too, unused after it, and the dynamics)."""
        cut = slice(first, first + count)
        return NoiseBatch(
            self.start_u,
            self.slip_u[:, cut],
            self.choice_u[:, cut],
            self.push_u[:, cut],
            self.angle_u[:, cut],
            self.dynamics_u,
        )

    @classmethod
    def from_uniforms(cls, u: np.ndarray, horizon: int) -> NoiseBatch:
        """Split rows of :func:`noise_width` uniforms: the start, the slips, the choices, the pushes, their angles,
        the dynamics.

        The disturbances' uniforms come after the others in each rollout's stream, so the
        start, slips and choices are those a stream drawing none of them gives.
        """
        h = horizon
        return cls(
            np.ascontiguousarray(u[:, 0]),
            *(u[:, 1 + i * h : 1 + (i + 1) * h] for i in range(4)),
            u[:, 1 + 4 * h : 4 + 4 * h],
        )


def noise_width(horizon: int) -> int:
    """Uniforms each rollout draws: the start, four per action, three for its dynamics."""
    return 4 + 4 * horizon


def draw_noise(rng: np.random.Generator, horizon: int) -> NoiseBatch:
    """Draw the uniforms of one rollout (a batch of size 1), in one call to ``rng``."""
    return NoiseBatch.from_uniforms(rng.random((1, noise_width(horizon))), horizon)


def draw_noise_batch(parent: np.random.SeedSequence, count: int, horizon: int, first: int = 0) -> NoiseBatch:
    """Draw rollouts ``first .. first + count - 1``, each from its own child stream of ``parent``.

    Rollout j gets exactly what :func:`draw_noise` draws from
    ``seeding.generator(parent, first + j)``, bit for bit, computed in bulk
    (:func:`crux_mj.world.streams.seeded_uniforms`).
    """
    return NoiseBatch.from_uniforms(seeded_uniforms(parent, first, count, noise_width(horizon)), horizon)

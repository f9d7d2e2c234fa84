"""Seed streams: one root seed fixes everything, every consumer gets its own stream.

Streams are addressed by a key path, e.g. ``(STREAM_TASK, task_index)``. The child for
key path ``k`` is exactly the ``SeedSequence`` that ``SeedSequence.spawn`` would hand
out at those positions, but it is built statelessly, so the stream a rollout gets does
not depend on how many other streams were made before it, on thread count or on batch size.
"""

from __future__ import annotations

import numpy as np

from .config import check_int

# Top-level purposes, the first element of every key path.
STREAM_TASK = 0  #: sampling a task
STREAM_CANDIDATES = 1  #: CRUX's shuffled candidates
STREAM_SELECTION = 2  #: CRUX's counterfactual rollouts (one child per rollout)
STREAM_EXECUTION = 3  #: the noise of the executed episode
STREAM_EVALUATION = 4  #: fresh rollouts that estimate robust success (one child per rollout)


def child(parent: np.random.SeedSequence, *keys: int) -> np.random.SeedSequence:
    """The descendant of ``parent`` at spawn positions ``keys``, built without mutating ``parent``."""
    return np.random.SeedSequence(
        parent.entropy, spawn_key=tuple(parent.spawn_key) + tuple(int(k) for k in keys), pool_size=parent.pool_size
    )


def generator(parent: np.random.SeedSequence, *keys: int) -> np.random.Generator:
    """A ``Generator`` on the stream at ``keys`` below ``parent``."""
    return np.random.Generator(np.random.PCG64(child(parent, *keys)))


def root(seed: int) -> np.random.SeedSequence:
    """The root of all streams for one run.

    Raises:
        ConfigError: If ``seed`` is not a non-negative integer.
    """
    check_int("seed", seed, 0)
    return np.random.SeedSequence(seed)

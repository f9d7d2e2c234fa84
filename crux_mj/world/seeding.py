"""Seed streams: one root seed fixes everything, every consumer gets its own stream.

Streams are addressed by a key path, e.g. ``(STREAM_TASK, task_index)``. The child for
key path ``k`` is exactly the ``SeedSequence`` that ``SeedSequence.spawn`` would hand
out at those positions, but it is built statelessly, so the stream a rollout gets does
not depend on how many other streams were made before it, on thread count or on batch size.
"""

from __future__ import annotations

import numpy as np

from ..config import check_int

_MASK32 = 0xFFFFFFFF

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


# ---- many children at once ---------------------------------------------------------
# NumPy's SeedSequence costs about 12 us to build and hash, which for one stream per
# rollout was the largest cost outside the physics. crux_mj.world.streams computes, for
# a whole range of children at once, exactly the words ``child(parent, j).generate_state``
# returns (NumPy's seed_seq algorithm); these helpers give it the entropy they share.


def _uint32_words(value) -> list[int]:
    """NumPy's coercion of an entropy value (int or sequence of ints) into 32-bit words, low first."""
    if isinstance(value, (int, np.integer)):
        n = int(value)
        if n < 0:
            raise ValueError("expected non-negative integer")
        words = [0] if n == 0 else []
        while n > 0:
            words.append(n & _MASK32)
            n >>= 32
        return words
    return [w for v in value for w in _uint32_words(v)]


def _int_entropy(value) -> bool:
    """Whether ``value`` is a non-negative int or a (nested) sequence of them, as :func:`_uint32_words` takes."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return value >= 0
    if isinstance(value, (list, tuple)):
        return all(_int_entropy(v) for v in value)
    return False


def entropy_prefix(parent: np.random.SeedSequence, first: int, count: int) -> list[int] | None:
    """The 32-bit entropy words that children ``first .. first + count - 1`` of ``parent`` share.

    Child j's entropy is these words followed by its own key ``first + j``. None when the
    bulk computation does not apply: a key of more than one 32-bit word changes the
    layout, and NumPy also takes strings and arrays as entropy (not worth vectorising:
    ask NumPy).
    """
    plain = _int_entropy(parent.entropy) and _int_entropy(parent.spawn_key)
    if not plain or (count and (first < 0 or first + count - 1 > _MASK32)):
        return None
    run = _uint32_words(parent.entropy)
    run += [0] * max(0, parent.pool_size - len(run))  # a spawn key is always present here
    return run + _uint32_words(tuple(parent.spawn_key))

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


# ---- many children at once ---------------------------------------------------------
# NumPy's SeedSequence costs about 12 us to build and hash, which for one stream per
# rollout was the largest cost outside the physics. The functions below compute, for
# a whole range of children at once and with numpy arithmetic, exactly the words that
# ``child(parent, j).generate_state(...)`` returns (the algorithm of NumPy's
# ``bit_generator.pyx``, a port of O'Neill's seed_seq); tests compare them with NumPy's
# own for many parents. The streams are the same ones, only cheaper to reach.
_MASK32 = 0xFFFFFFFF
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_XSHIFT = 16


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


class _HashConst:
    """The running multiplier of seed_seq's hash (a Python int mod 2**32)."""

    def __init__(self, init: int) -> None:
        self.value = init

    def hashmix(self, value: np.ndarray) -> np.ndarray:
        value = value ^ np.uint32(self.value)
        self.value = (self.value * _MULT_A) & _MASK32
        value = value * np.uint32(self.value)
        return value ^ (value >> np.uint32(_XSHIFT))


def _mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    result = np.uint32(_MIX_MULT_L) * x - np.uint32(_MIX_MULT_R) * y
    return result ^ (result >> np.uint32(_XSHIFT))


def entropy_prefix(parent: np.random.SeedSequence, first: int, count: int) -> list[int] | None:
    """The 32-bit entropy words that children ``first .. first + count - 1`` of ``parent`` share.

    Child j's entropy is these words followed by its own key ``first + j``. None when the
    bulk computation does not apply: a key of more than one 32-bit word changes the
    layout, and NumPy also takes strings and arrays as entropy (not worth vectorising:
    ask NumPy).
    """
    plain = _int_entropy(parent.entropy) and _int_entropy(parent.spawn_key)
    if count and (first < 0 or first + count - 1 > _MASK32 or not plain):
        return None
    run = _uint32_words(parent.entropy)
    run += [0] * max(0, parent.pool_size - len(run))  # a spawn key is always present here
    return run + _uint32_words(tuple(parent.spawn_key))


def child_seed_words(parent: np.random.SeedSequence, first: int, count: int, n_words: int = 4) -> np.ndarray:
    """``child(parent, first + j).generate_state(n_words, np.uint64)`` for j in range(count).

    Returns:
        Shape (count, n_words), dtype uint64.
    """
    keys = np.arange(first, first + count, dtype=np.int64)
    prefix = entropy_prefix(parent, first, count)
    if prefix is None:
        return np.array([child(parent, int(k)).generate_state(n_words, np.uint64) for k in keys]).reshape(count, n_words)
    entropy = np.empty((count, len(prefix) + 1), dtype=np.uint32)
    entropy[:, :-1] = np.array(prefix, dtype=np.uint32)
    entropy[:, -1] = keys.astype(np.uint32)
    size = parent.pool_size
    h = _HashConst(_INIT_A)
    zero = np.zeros(count, dtype=np.uint32)
    pool = [h.hashmix(entropy[:, i] if i < entropy.shape[1] else zero) for i in range(size)]
    for src in range(size):
        for dst in range(size):
            if src != dst:
                pool[dst] = _mix(pool[dst], h.hashmix(pool[src]))
    for src in range(size, entropy.shape[1]):
        for dst in range(size):
            pool[dst] = _mix(pool[dst], h.hashmix(entropy[:, src]))
    out = np.empty((count, 2 * n_words), dtype=np.uint32)
    hash_b = _INIT_B
    for i in range(2 * n_words):
        value = pool[i % size] ^ np.uint32(hash_b)
        hash_b = (hash_b * _MULT_B) & _MASK32
        value = value * np.uint32(hash_b)
        out[:, i] = value ^ (value >> np.uint32(_XSHIFT))
    return np.ascontiguousarray(out.astype("<u4")).view("<u8").astype(np.uint64)


class _FixedSeedWords(np.random.bit_generator.ISeedSequence):
    """Seeds a bit generator with words already computed by :func:`child_seed_words`."""

    def __init__(self, words: np.ndarray) -> None:
        self.words = words

    def generate_state(self, n_words, dtype=np.uint32):  # noqa: D102
        if np.dtype(dtype) != np.uint64 or n_words != len(self.words):
            raise ValueError("these seed words were computed for a PCG64 (4 uint64 words)")
        return self.words.copy()


def child_generators(parent: np.random.SeedSequence, first: int, count: int):
    """The generators ``generator(parent, first + j)`` for j in range(count), bit-identical, built in bulk."""
    words = child_seed_words(parent, first, count)
    for row in words:
        yield np.random.Generator(np.random.PCG64(_FixedSeedWords(row)))

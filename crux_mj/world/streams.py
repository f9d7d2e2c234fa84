"""The noise streams in bulk, compiled: NumPy's SeedSequence children and PCG64, bit for bit.

:func:`seeded_uniforms` returns, for children ``first .. first + count - 1`` of a parent
SeedSequence, exactly ``Generator(PCG64(seeding.child(parent, j))).random(width)``: NumPy's
seed hashing (seed_seq), PCG64 seeding, its 128-bit LCG step (on pairs of uint64), XSL-RR
output and ``next_double``. 200 streams of 61 uniforms take about 0.14 ms, against 0.85 ms
with a Generator each. Tested against NumPy's own for many parents.
"""

from __future__ import annotations

import numba
import numpy as np

from . import seeding

# ---- PCG64 (NumPy's), 128-bit values as (high, low) uint64 pairs --------------------
_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_MUL_HI = np.uint64(0x2360ED051FC65DA4)
_MUL_LO = np.uint64(0x4385DF649FCCF645)
_ONE = np.uint64(1)
_S63 = np.uint64(63)
_S58 = np.uint64(58)
_S11 = np.uint64(11)
_MASK6 = np.uint64(63)
_SIXTY4 = np.uint64(64)
_TWO_M53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _mul_64_128(a, b):
    """The full 128-bit product of two uint64, as (high, low)."""
    a0, a1 = a & _M32, a >> _S32
    b0, b1 = b & _M32, b >> _S32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    lo = (mid << _S32) | (p00 & _M32)
    hi = p11 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)
    return hi, lo


@numba.njit(cache=True, inline="always")
def _step(s_hi, s_lo, i_hi, i_lo):
    """state * MULT + inc, mod 2**128."""
    hi, lo = _mul_64_128(s_lo, _MUL_LO)
    hi = hi + s_lo * _MUL_HI + s_hi * _MUL_LO
    lo2 = lo + i_lo
    carry = _ONE if lo2 < lo else np.uint64(0)
    return hi + i_hi + carry, lo2


@numba.njit(cache=True)
def noise_uniforms(words, width):
    """``Generator(PCG64(seed words)).random(width)`` for every row of ``words`` (count, 4) uint64.

    Returns:
        Shape (count, width) float64, bit-identical to NumPy.
    """
    count = words.shape[0]
    u = np.empty((count, width), dtype=np.float64)
    for j in range(count):
        # pcg64_set_seed: initstate = (w0, w1), initseq = (w2, w3); pcg_setseq_128_srandom_r
        i_hi = (words[j, 2] << _ONE) | (words[j, 3] >> _S63)
        i_lo = (words[j, 3] << _ONE) | _ONE
        s_hi, s_lo = _step(np.uint64(0), np.uint64(0), i_hi, i_lo)
        lo = s_lo + words[j, 1]
        carry = _ONE if lo < s_lo else np.uint64(0)
        s_hi, s_lo = s_hi + words[j, 0] + carry, lo
        s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
        for i in range(width):
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            x = s_hi ^ s_lo  # XSL-RR
            r = s_hi >> _S58
            out = (x >> r) | (x << ((_SIXTY4 - r) & _MASK6))
            u[j, i] = np.float64(out >> _S11) * _TWO_M53
    return u


# ---- SeedSequence children in bulk (child_seed_words) ------------------------------
_U32 = _M32
_X16 = np.uint64(16)


@numba.njit(cache=True, inline="always")
def _hashmix(value, h):
    """seed_seq's ``hashmix`` of ``value`` with the running multiplier ``h``; returns (hashed, next h)."""
    value = value ^ h
    h = (h * np.uint64(0x931E8875)) & _U32
    value = (value * h) & _U32
    return value ^ (value >> _X16), h


@numba.njit(cache=True, inline="always")
def _mix(x, y):
    """seed_seq's ``mix`` of two 32-bit words (held in uint64)."""
    r = (np.uint64(0xCA01F9DD) * x - np.uint64(0x4973F715) * y) & _U32
    return r ^ (r >> _X16)


@numba.njit(cache=True)
def _child_words_kernel(prefix, keys, pool_size, n_words):
    """:func:`child_seed_words` for entropy rows ``prefix + [key]``; 32-bit arithmetic on uint64, masked."""
    count = keys.shape[0]
    n_ent = prefix.shape[0] + 1
    out = np.empty((count, n_words), dtype=np.uint64)
    mult_b = np.uint64(0x58F38DED)
    entropy = np.empty(n_ent, dtype=np.uint64)
    entropy[: n_ent - 1] = prefix
    pool = np.empty(pool_size, dtype=np.uint64)
    for j in range(count):
        entropy[n_ent - 1] = keys[j] & _U32
        h = np.uint64(0x43B0D7E5)
        for i in range(pool_size):
            pool[i], h = _hashmix(entropy[i] if i < n_ent else np.uint64(0), h)
        for src in range(pool_size):
            for dst in range(pool_size):
                if src != dst:
                    v, h = _hashmix(pool[src], h)
                    pool[dst] = _mix(pool[dst], v)
        for src in range(pool_size, n_ent):
            for dst in range(pool_size):
                v, h = _hashmix(entropy[src], h)
                pool[dst] = _mix(pool[dst], v)
        hb = np.uint64(0x8B51F9DD)
        for w in range(n_words):  # two 32-bit words of output make one uint64, low first
            word = np.uint64(0)
            for half in range(2):
                v = pool[(2 * w + half) % pool_size] ^ hb
                hb = (hb * mult_b) & _U32
                v = (v * hb) & _U32
                word |= (v ^ (v >> _X16)) << (_S32 * np.uint64(half))
            out[j, w] = word
    return out


def child_seed_words(parent: np.random.SeedSequence, first: int, count: int) -> np.ndarray:
    """``seeding.child(parent, first + j).generate_state(4, np.uint64)`` for j in range(count), shape (count, 4).

    Parents whose children the bulk hash does not cover (see ``seeding.entropy_prefix``)
    are hashed by NumPy itself, one child at a time.
    """
    prefix = seeding.entropy_prefix(parent, first, count)
    if not count or prefix is None:
        words = [seeding.child(parent, first + j).generate_state(4, np.uint64) for j in range(count)]
        return np.array(words, dtype=np.uint64).reshape(count, 4)
    return _child_words_kernel(
        np.array(prefix, dtype=np.uint64), np.arange(first, first + count), int(parent.pool_size), 4
    )


@numba.njit(cache=True)
def _seeded_uniforms_kernel(prefix, first, count, pool_size, width):
    return noise_uniforms(_child_words_kernel(prefix, np.arange(first, first + count), pool_size, 4), width)


def seeded_uniforms(parent: np.random.SeedSequence, first: int, count: int, width: int) -> np.ndarray:
    """``Generator(PCG64(seeding.child(parent, first + j))).random(width)`` for j in range(count), shape (count, width).

    One compiled call where the bulk hash applies: the Python around two calls costs more
    than their arithmetic when its code is cold, as it is after a rollout call.
    """
    prefix = seeding.entropy_prefix(parent, first, count)
    if not count or prefix is None:
        return noise_uniforms(child_seed_words(parent, first, count), width)
    return _seeded_uniforms_kernel(np.array(prefix, dtype=np.uint64), first, count, int(parent.pool_size), width)

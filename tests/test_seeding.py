"""Seed streams: stateless children, and the compiled bulk streams bit for bit against NumPy's own."""

import numpy as np
import pytest

from crux_mj.world import streams
from crux_mj.world.noise import draw_noise, draw_noise_batch
from crux_mj.world.seeding import child, generator


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


def test_child_is_what_spawn_hands_out():
    parent = np.random.SeedSequence(42)
    spawned = np.random.SeedSequence(42).spawn(5)
    for i in range(5):
        assert np.array_equal(child(parent, i).generate_state(4), spawned[i].generate_state(4))
    grand = np.random.SeedSequence(42).spawn(3)[2].spawn(4)[1]
    assert np.array_equal(child(parent, 2, 1).generate_state(4), grand.generate_state(4))
    assert parent.n_children_spawned == 0  # building a child does not consume or mutate the parent


def test_streams_are_distinct_and_repeatable():
    parent = np.random.SeedSequence(1)
    a = generator(parent, 0).random(8)
    assert not np.array_equal(a, generator(parent, 1).random(8))
    assert np.array_equal(a, generator(parent, 0).random(8))


class _Words(np.random.bit_generator.ISeedSequence):
    """Seeds PCG64 with given words."""

    def __init__(self, words):
        self.words = words

    def generate_state(self, n_words, dtype=np.uint32):
        return self.words.copy()


def test_pcg64_uniforms_are_numpys_for_any_seed_words():
    rng = np.random.default_rng(0)
    words = rng.integers(0, 2**63, (500, 4), dtype=np.uint64) * np.uint64(2) + rng.integers(
        0, 2, (500, 4), dtype=np.uint64
    )
    words[:3] = 0
    words[3:6] = np.uint64(2**64 - 1)  # carries through every word
    ours = streams.noise_uniforms(words, 23)
    ref = np.array([np.random.Generator(np.random.PCG64(_Words(w))).random(23) for w in words])
    assert np.array_equal(_bits(ours), _bits(ref))


@pytest.mark.parametrize(
    "entropy", [0, 7, 2**32 + 5, 2**127 - 1, [3, 2**40], ["12", "0x10"], np.array([3, 4], dtype=np.uint32)]
)
@pytest.mark.parametrize("spawn_key,pool_size", [((), 4), ((2,), 4), ((2, 5, 1, 0, 9), 8)])
def test_bulk_streams_are_numpys_own(entropy, spawn_key, pool_size):
    parent = np.random.SeedSequence(entropy, spawn_key=spawn_key, pool_size=pool_size)
    for first, count in ((0, 0), (0, 40), (977, 7), (2**32 - 3, 5)):  # the last crosses into two-word keys
        words = streams.child_seed_words(parent, first, count)
        want = np.array([child(parent, first + j).generate_state(4, np.uint64) for j in range(count)], dtype=np.uint64)
        assert words.dtype == np.uint64 and np.array_equal(words, want.reshape(count, 4))
        u = streams.seeded_uniforms(parent, first, count, 9)
        ref = np.array([generator(parent, first + j).random(9) for j in range(count)]).reshape(count, 9)
        assert np.array_equal(_bits(u), _bits(ref))


def test_noise_batch_is_one_generator_call_per_rollout_stream():
    parent = np.random.SeedSequence(5, spawn_key=(2, 1))
    batch = draw_noise_batch(parent, 25, 9, first=3)
    for j in range(25):
        one = draw_noise(generator(parent, 3 + j), 9)
        assert one.start_u[0] == batch.start_u[j]
        assert np.array_equal(one.slip_u[0], batch.slip_u[j]) and np.array_equal(one.choice_u[0], batch.choice_u[j])
        assert np.array_equal(one.dynamics_u[0], batch.dynamics_u[j])

import numpy as np

import pytest

from crux_mj.noise import draw_noise, draw_noise_batch
from crux_mj.seeding import child, child_generators, child_seed_words, generator


def test_child_is_what_spawn_hands_out():
    parent = np.random.SeedSequence(42)
    spawned = np.random.SeedSequence(42).spawn(5)
    for i in range(5):
        assert np.array_equal(child(parent, i).generate_state(4), spawned[i].generate_state(4))
    grand = np.random.SeedSequence(42).spawn(3)[2].spawn(4)[1]
    assert np.array_equal(child(parent, 2, 1).generate_state(4), grand.generate_state(4))
    # building a child does not consume or mutate the parent
    assert parent.n_children_spawned == 0


def test_streams_are_distinct_and_repeatable():
    parent = np.random.SeedSequence(1)
    a = generator(parent, 0).random(8)
    b = generator(parent, 1).random(8)
    assert not np.array_equal(a, b)
    assert np.array_equal(a, generator(parent, 0).random(8))


@pytest.mark.parametrize("entropy", [0, 7, 2**32 + 5, 2**127 - 1, [3, 2**40]])
@pytest.mark.parametrize("spawn_key", [(), (2,), (2, 5, 1, 0, 9)])
@pytest.mark.parametrize("pool_size", [4, 8])
def test_bulk_child_words_equal_numpys_seed_sequence(entropy, spawn_key, pool_size):
    parent = np.random.SeedSequence(entropy, spawn_key=spawn_key, pool_size=pool_size)
    for first, count in [(0, 40), (977, 7), (2**32 - 3, 5)]:  # the last crosses into two-word keys
        words = child_seed_words(parent, first, count)
        expected = np.array([child(parent, first + j).generate_state(4, np.uint64) for j in range(count)])
        assert words.dtype == np.uint64 and np.array_equal(words, expected)


def test_bulk_generators_are_the_per_child_generators():
    parent = np.random.SeedSequence(3, spawn_key=(2, 11))
    bulk = [g.random(6) for g in child_generators(parent, 5, 30)]
    one_by_one = [generator(parent, 5 + j).random(6) for j in range(30)]
    assert np.array_equal(bulk, one_by_one)


def test_noise_batch_is_one_generator_call_per_rollout_stream():
    parent = np.random.SeedSequence(5, spawn_key=(2, 1))
    batch = draw_noise_batch(parent, 25, 9, first=3)
    for j in range(25):
        one = draw_noise(generator(parent, 3 + j), 9)
        assert one.start_u[0] == batch.start_u[j]
        assert np.array_equal(one.slip_u[0], batch.slip_u[j]) and np.array_equal(one.choice_u[0], batch.choice_u[j])


@pytest.mark.parametrize("entropy", [["12", "0x10"], np.array([3, 4], dtype=np.uint32), [1, [2, 3]]])
def test_bulk_child_words_take_every_entropy_numpy_takes(entropy):
    parent = np.random.SeedSequence(entropy, spawn_key=(2,))
    expected = np.array([child(parent, j).generate_state(4, np.uint64) for j in range(6)])
    assert np.array_equal(child_seed_words(parent, 0, 6), expected)

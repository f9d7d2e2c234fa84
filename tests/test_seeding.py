import numpy as np

from crux_mj.seeding import child, generator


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

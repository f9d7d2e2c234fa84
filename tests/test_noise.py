"""The noise rules: slips, start offsets, and the draws behind them."""

import math

import numpy as np
import pytest
from conftest import draws

from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.rollouts.rules import executed_move, start_cell
from crux_mj.world.noise import l1_offsets, offset_tables

SIGMAS = 4.5  # a false alarm rate of about 7e-6 per check


def _within(count, n, p):
    return abs(count - n * p) <= SIGMAS * math.sqrt(n * p * (1 - p))


def _executed(p_slip, batch, commanded):
    return np.array(
        [
            [executed_move(int(c), u, v, p_slip) for c, u, v in zip(commanded, su, cu)]
            for su, cu in zip(batch.slip_u, batch.choice_u)
        ]
    )


@pytest.mark.parametrize("p_slip", [0.0, 0.1, 0.3, 0.7, 1.0])
def test_slip_rate_matches_p_and_never_repeats_the_command(p_slip):
    batch = draws(11, 300, 30)
    commanded = np.random.default_rng(3).integers(0, 4, size=30)
    executed = _executed(p_slip, batch, commanded)
    slipped = executed != commanded
    assert _within(int(slipped.sum()), slipped.size, p_slip)
    assert np.array_equal(slipped, batch.slip_u < p_slip)  # every slip is a *different* move
    if p_slip > 0:
        for a in range(4):  # the replacement is uniform over the three other moves
            mask = slipped & (commanded[None, :] == a)
            counts = np.bincount(executed[mask], minlength=4)
            assert counts[a] == 0
            for b in set(range(4)) - {a}:
                assert _within(int(counts[b]), int(mask.sum()), 1 / 3)


@pytest.mark.parametrize("radius", [0, 1, 2, 3])
def test_start_offsets_are_uniform_over_the_l1_ball(radius):
    offsets = l1_offsets(radius)
    assert len(offsets) == 2 * radius * radius + 2 * radius + 1
    assert np.abs(offsets).sum(axis=1).max() == radius
    batch = draws(5, 6000, 1)
    g, nominal = 12, 6 * 12 + 6  # far from the borders: no clamping
    cells = np.array([start_cell(nominal, u, offsets, len(offsets), g) for u in batch.start_u])
    keys, counts = np.unique(cells, return_counts=True)
    assert len(keys) == len(offsets)
    assert all(_within(int(c), len(cells), 1 / len(offsets)) for c in counts)
    d = np.abs(keys // g - 6) + np.abs(keys % g - 6)
    assert d.max() == radius


def test_start_offsets_are_clamped_at_a_corner():
    # from (0, 0) with r = 1, offsets up and left clamp back onto (0, 0): P = 3/5
    batch = draws(6, 5000, 1)
    offsets = l1_offsets(1)
    starts = np.array([start_cell(0, u, offsets, len(offsets), 6) for u in batch.start_u])
    keys, counts = np.unique(starts, return_counts=True)
    got = dict(zip(keys.tolist(), counts.tolist()))
    assert set(got) == {0, 1, 6}
    assert _within(got[0], 5000, 3 / 5) and _within(got[1], 5000, 1 / 5) and _within(got[6], 5000, 1 / 5)


def test_padded_offset_tables_hold_each_radius():
    table, counts = offset_tables((2, 0, 1))
    assert counts.tolist() == [13, 1, 5]
    for i, r in enumerate((2, 0, 1)):
        assert np.array_equal(table[i, : counts[i]], l1_offsets(r))


def test_draws_do_not_depend_on_batch_size():
    from crux_mj.world.noise import draw_noise_batch

    whole = draw_noise_batch(np.random.SeedSequence(9), 50, 10)
    part = draw_noise_batch(np.random.SeedSequence(9), 20, 10, first=30)
    for f in ("start_u", "slip_u", "choice_u"):
        assert np.array_equal(getattr(whole, f)[30:], getattr(part, f))


@pytest.mark.parametrize("kwargs", [{"p_slip": -0.1}, {"p_slip": 1.5}, {"start_radius": -1}, {"start_radius": 1.5}])
def test_invalid_noise_is_rejected(kwargs):
    with pytest.raises(ConfigError):
        NoiseConfig(**kwargs)

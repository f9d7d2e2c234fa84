import math

import numpy as np
import pytest

from crux_mj.config import NoiseConfig
from crux_mj.errors import ConfigError
from crux_mj.grid import Cell
from crux_mj.noise import draw_noise_batch, executed_actions, l1_offsets, start_offsets, target_cells

SIGMAS = 4.5  # a false alarm rate of about 7e-6 per check


def _within(count, n, p):
    return abs(count - n * p) <= SIGMAS * math.sqrt(n * p * (1 - p))


@pytest.mark.parametrize("p_slip", [0.0, 0.1, 0.3, 0.7, 1.0])
def test_slip_rate_matches_p_and_never_repeats_the_command(p_slip):
    batch = draw_noise_batch(np.random.SeedSequence(11), 400, 30)
    rng = np.random.default_rng(3)
    commanded = rng.integers(0, 4, size=30)
    executed = executed_actions(NoiseConfig(p_slip, 0), batch, commanded)
    slipped = executed != commanded
    n = slipped.size
    assert _within(int(slipped.sum()), n, p_slip)
    # every slip is a *different* move, so "changed" and "slipped" coincide:
    assert np.array_equal(slipped, batch.slip_u < p_slip)
    if p_slip > 0:
        # the replacement is uniform over the three other moves
        for a in range(4):
            mask = slipped & (commanded[None, :] == a)
            counts = np.bincount(executed[mask], minlength=4)
            assert counts[a] == 0
            m = int(mask.sum())
            for b in range(4):
                if b != a:
                    assert _within(int(counts[b]), m, 1 / 3)


@pytest.mark.parametrize("radius", [0, 1, 2, 3])
def test_start_offsets_are_uniform_over_the_l1_ball(radius):
    offsets = l1_offsets(radius)
    assert len(offsets) == 2 * radius * radius + 2 * radius + 1
    assert np.abs(offsets).sum(axis=1).max() == radius
    batch = draw_noise_batch(np.random.SeedSequence(5), 6000, 1)
    drawn = start_offsets(NoiseConfig(0.0, radius), batch)
    assert np.abs(drawn).sum(axis=1).max() <= radius
    keys, counts = np.unique(drawn, axis=0, return_counts=True)
    assert len(keys) == len(offsets)
    for c in counts:
        assert _within(int(c), len(drawn), 1 / len(offsets))


def test_targets_stay_on_grid_and_move_one_cell_at_most():
    batch = draw_noise_batch(np.random.SeedSequence(2), 300, 20)
    actions = np.random.default_rng(0).integers(0, 4, 20)
    t = target_cells(NoiseConfig(0.5, 3), batch, Cell(0, 5), actions, 6)
    assert t.min() >= 0 and t.max() <= 5
    assert np.abs(np.diff(t, axis=1)).sum(axis=2).max() <= 1


def test_clean_noise_follows_the_plan_exactly():
    batch = draw_noise_batch(np.random.SeedSequence(2), 10, 4)
    t = target_cells(NoiseConfig(0.0, 0), batch, Cell(2, 2), np.array([0, 3, 3, 1]), 6)
    assert (t == np.array([[2, 2], [1, 2], [1, 3], [1, 4], [2, 4]])).all()


def test_draws_do_not_depend_on_batch_size():
    whole = draw_noise_batch(np.random.SeedSequence(9), 50, 10)
    part = draw_noise_batch(np.random.SeedSequence(9), 20, 10, first=30)
    assert np.array_equal(whole.slip_u[30:], part.slip_u)
    assert np.array_equal(whole.start_u[30:], part.start_u)
    assert np.array_equal(whole.choice_u[30:], part.choice_u)


@pytest.mark.parametrize("kwargs", [{"p_slip": -0.1}, {"p_slip": 1.5}, {"start_radius": -1}, {"start_radius": 1.5}])
def test_invalid_noise_is_rejected(kwargs):
    with pytest.raises(ConfigError):
        NoiseConfig(**kwargs)


def test_start_offsets_are_clamped_at_a_corner():
    # from (0, 0) with r = 1, offsets up and left clamp back onto (0, 0): P = 3/5
    batch = draw_noise_batch(np.random.SeedSequence(6), 5000, 1)
    starts = target_cells(NoiseConfig(0.0, 1), batch, Cell(0, 0), np.zeros(0, dtype=np.int64), 6)[:, 0]
    keys, counts = np.unique(starts, axis=0, return_counts=True)
    got = {tuple(int(v) for v in k): int(c) for k, c in zip(keys, counts)}
    assert set(got) == {(0, 0), (0, 1), (1, 0)}
    assert _within(got[(0, 0)], 5000, 3 / 5)
    assert _within(got[(0, 1)], 5000, 1 / 5) and _within(got[(1, 0)], 5000, 1 / 5)


def test_per_rollout_commands_and_lengths_match_one_plan_at_a_time():
    """The open-loop controller's one-pass targets equal each plan's own targets, held after its end."""
    batch = draw_noise_batch(np.random.SeedSequence(4), 40, 12)
    noise = NoiseConfig(0.4, 2)
    rng = np.random.default_rng(0)
    commands = rng.integers(0, 4, size=(40, 12))
    lengths = rng.integers(0, 13, size=40)
    together = target_cells(noise, batch, Cell(1, 4), commands, 6, lengths)
    for b in range(40):
        alone = target_cells(noise, batch.subset(slice(b, b + 1)), Cell(1, 4), commands[b, : lengths[b]], 6)[0]
        assert np.array_equal(together[b, : lengths[b] + 1], alone)
        assert (together[b, lengths[b] :] == alone[-1]).all()

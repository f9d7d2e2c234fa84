"""The abstract model's exact values against brute force, the kernel, MuJoCo, and each other; the optimal policy."""

import itertools

import numpy as np
import pytest

from crux_mj.agents.decision import decide_baseline, true_automaton
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import ConfigError
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import compile_task
from crux_mj.logic.decompose import decompositions
from crux_mj.logic.formulas import Always, And, Eventually, Not, Prop, Until, ordered_visit
from crux_mj.rollouts.abstract_model import AbstractModel, exact_success, exact_successes, optimal_policy
from crux_mj.rollouts.engine import GridWorldModel
from crux_mj.rollouts.request import ClosedLoop, MoveTable, OpenLoop, RolloutRequest
from crux_mj.world.grid import Cell, cell_index
from crux_mj.world.noise import NoiseBatch, draw_noise_batch
from crux_mj.world.physics import Physics

# the model's rules restated plainly, for the brute force: (d_row, d_col) of UP, DOWN, LEFT, RIGHT
DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))


def _clamp(v, g):
    return min(max(v, 0), g - 1)


def _starts(g, start, r):
    """Each start cell with its probability: every offset of L1 length <= r alike, clamped per axis."""
    offsets = [(dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1) if abs(dr) + abs(dc) <= r]
    out = {}
    for dr, dc in offsets:
        c = _clamp(start // g + dr, g) * g + _clamp(start % g + dc, g)
        out[c] = out.get(c, 0.0) + 1.0 / len(offsets)
    return out


def _step(c, m, g):
    return _clamp(c // g + DELTAS[m][0], g) * g + _clamp(c % g + DELTAS[m][1], g)


def _executed(a, p):
    """(move, probability) of each move executed when ``a`` is commanded."""
    return [(m, 1.0 - p if m == a else p / 3.0) for m in range(4)]


def brute_success(policy, judge, g, start, p, r, horizon):
    """Every start and every sequence of executed moves, each weighted, the policy's rules applied plainly."""
    closed = not isinstance(policy, OpenLoop)
    own = policy.automaton if closed else None

    def branch(t, c, q_own, q_judge):
        over = t >= (horizon if closed else len(policy.actions)) or (closed and own.accepting[q_own])
        if over:
            return float(judge.accepting[q_judge])
        if closed:
            a = int(policy.moves[min(t, len(policy.moves) - 1), q_own, c])
            a = max(a, 0)  # an entry of -1 commands UP
        else:
            a = policy.actions[t]
        total = 0.0
        for m, w in _executed(a, p):
            n = _step(c, m, g)
            if w == 0.0:
                continue
            qo = q_own if (not closed or n == c) else int(own.delta[q_own, n])
            qj = q_judge if n == c else int(judge.delta[q_judge, n])
            total += w * branch(t + 1, n, qo, qj)
        return total

    total = 0.0
    for c, w in _starts(g, start, r).items():
        qo = int(own.delta[own.initial, c]) if closed else 0
        total += w * branch(0, c, qo, int(judge.delta[judge.initial, c]))
    return total


def brute_optimum(automaton, g, start, p, r, horizon):
    """The best any policy can do: at every node of the tree of histories, the best commanded move."""

    def best(t, c, q):
        if automaton.accepting[q]:
            return 1.0
        if t == horizon:
            return 0.0
        out = 0.0
        for a in range(4):
            v = 0.0
            for m, w in _executed(a, p):
                n = _step(c, m, g)
                v += w * best(t + 1, n, q if n == c else int(automaton.delta[q, n]))
            out = max(out, v)
        return out

    return sum(w * best(0, c, int(automaton.delta[automaton.initial, c])) for c, w in _starts(g, start, r).items())


LAYOUT = (("A", Cell(0, 2)), ("B", Cell(2, 0)), ("C", Cell(2, 2)))
FORMULAS = (
    ordered_visit(("A", "B")),
    And(Eventually(Prop("B")), Always(Not(Prop("A")))),
    Until(Not(Prop("C")), Prop("A")),
    ordered_visit(("C", "A", "B")),
)


def _tiny_tasks():
    """Task automata over a 3x3 grid: visits, avoidance, until."""
    return [compile_task(f, LAYOUT, 3) for f in FORMULAS]


def _random_table(rng, automaton, rows):
    return MoveTable(automaton, rng.integers(-1, 4, (rows, automaton.n_states, 9)))


def test_the_start_and_slip_distributions_are_the_rules():
    model = AbstractModel(3, 0, 0.3, 1)  # a corner: offsets up and left clamp back onto it
    start = model.start_distribution()
    assert start[0] == pytest.approx(3 / 5) and start[1] == start[3] == pytest.approx(1 / 5)
    assert start.sum() == pytest.approx(1.0) and np.count_nonzero(start) == 3
    moves = model.move_distribution()
    assert np.allclose(np.diag(moves), 0.7) and np.allclose(moves[~np.eye(4, dtype=bool)], 0.1)
    # 25 offsets; (-3, 0) clamps onto (-2, 0)'s cell (0, 3), and (0, 3) onto (0, 2)'s (2, 5)
    wide = AbstractModel(6, cell_index(Cell(2, 3), 6), 0.0, 3).start_distribution()
    assert np.count_nonzero(wide) == 23 and wide[3] == wide[17] == pytest.approx(2 / 25)
    for g, start, r in ((6, 0, 3), (6, 14, 2), (4, 5, 5), (3, 8, 0)):
        want = np.zeros(g * g)
        for c, w in _starts(g, start, r).items():
            want[c] = w
        assert np.allclose(AbstractModel(g, start, 0.1, r).start_distribution(), want, rtol=0, atol=1e-15)


@pytest.mark.parametrize("p,r,horizon", [(0.3, 0, 4), (0.25, 1, 4), (0.6, 2, 3), (1.0, 1, 3)])
def test_exact_success_is_brute_force_over_every_slip_and_start(p, r, horizon):
    rng = np.random.default_rng(int(p * 100) + r)
    start = 4
    model = AbstractModel(3, start, p, r)
    automata = _tiny_tasks()
    for judge in automata:
        plans = [tuple(int(a) for a in rng.integers(0, 4, int(rng.integers(0, horizon + 1)))) for _ in range(6)]
        policies = [OpenLoop(pl) for pl in plans] + [ClosedLoop(a) for a in automata]
        policies += [_random_table(rng, a, rows) for a in automata for rows in (1, 2, horizon + 1)]
        policies.append(optimal_policy(model, judge, horizon).table)
        for policy in policies:
            want = brute_success(policy, judge, 3, start, p, r, horizon)
            assert exact_success(model, policy, judge, horizon) == pytest.approx(want, abs=1e-12)


def _enumerated_draws(n_offsets, horizon):
    """One draw per (start offset, executed-move outcome of each action), and each outcome's slip (or -1)."""
    outcomes = list(itertools.product(range(4), repeat=horizon))  # 0 no slip, k > 0 the k-th other move
    starts = [(i + 0.5) / n_offsets for i in range(n_offsets)]
    o = np.array([oc for _ in starts for oc in outcomes], dtype=np.int64).reshape(-1, horizon)
    start_u = np.repeat(starts, len(outcomes))
    slip_u = np.where(o == 0, 1.0, 0.0)  # 1.0 never slips, 0.0 always does (p_slip > 0)
    choice_u = np.where(o == 0, 0.0, (np.maximum(o, 1) - 0.5) / 3.0)
    return NoiseBatch(start_u, slip_u, choice_u), o


@pytest.mark.parametrize("world", ["grid", "mujoco"])
def test_the_world_models_on_every_draw_weighted_are_the_exact_value(world, engine):
    # every start offset and every outcome of every action, as draws: the kernel (abstract or MuJoCo) run on all
    # of them, each weighted by its probability, is the abstract model's exact value
    arena, horizon, r = ArenaConfig(grid_size=3), 4, 1
    task = sample_task(arena, TaskConfig(n_objects=2), np.random.default_rng(7))
    physics = Physics(arena, task)
    draws, outcomes = _enumerated_draws(5, horizon)
    regimes = (NoiseConfig(0.2, r), NoiseConfig(0.5, r))
    judges = tuple(compile_task(f, task.objects, 3) for f in (ordered_visit(task.labels), Eventually(Prop("B"))))
    rng = np.random.default_rng(3)
    policy_sets = [
        tuple(OpenLoop(tuple(int(a) for a in rng.integers(0, 4, n))) for n in (0, 2, 4, 4)),
        (
            ClosedLoop(judges[0]),
            _random_table(rng, judges[0], 3),
            optimal_policy(AbstractModel(3, physics.start_index, 0.2, r), judges[0], horizon).table,
        ),
    ]
    model = GridWorldModel(nthread=2) if world == "grid" else engine
    for policies in policy_sets:
        request = RolloutRequest(physics, physics.get_state(), policies, judges, regimes, draws, horizon)
        success = model.evaluate(request).success
        exact = exact_successes(request)
        for rho, nz in enumerate(regimes):
            w = np.prod(np.where(outcomes == 0, 1.0 - nz.p_slip, nz.p_slip / 3.0), axis=1) / 5
            assert w.sum() == pytest.approx(1.0)
            assert np.allclose(success[:, :, rho] @ w, exact[:, :, rho], rtol=0, atol=1e-12)


def test_the_optimal_value_is_brute_force_optimum_and_its_table_meets_it():
    for p, r, horizon in ((0.3, 1, 3), (0.5, 0, 4), (0.15, 2, 3)):
        model = AbstractModel(3, 4, p, r)
        for automaton in _tiny_tasks():
            opt = optimal_policy(model, automaton, horizon)
            assert opt.value == pytest.approx(brute_optimum(automaton, 3, 4, p, r, horizon), abs=1e-12)
            assert exact_success(model, opt.table, automaton, horizon) == pytest.approx(opt.value, abs=1e-12)
            best_open = max(
                exact_success(model, OpenLoop(plan), automaton, horizon)
                for n in range(horizon + 1)
                for plan in itertools.product(range(4), repeat=n)
            )
            assert best_open <= opt.value + 1e-12
            assert exact_success(model, ClosedLoop(automaton), automaton, horizon) <= opt.value + 1e-12


def test_the_optimal_value_dominates_the_agents_plans_on_sampled_tasks():
    arena, horizon = ArenaConfig(), 30
    for seed in range(6):
        task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
        truth = true_automaton(task)
        for nz in (NoiseConfig(0.2, 3), NoiseConfig(0.4, 2)):
            model = AbstractModel.of(6, task.start, nz)
            opt = optimal_policy(model, truth, horizon)
            plans = [decide_baseline(task, horizon).chosen.plan] + [
                d.plan for d in decompositions(truth, task.start, nz.start_radius, horizon)
            ]
            values = [exact_success(model, OpenLoop(pl.actions), truth, horizon) for pl in plans]
            closed = exact_success(model, ClosedLoop(truth), truth, horizon)
            assert max(values) <= opt.value + 1e-12 and closed <= opt.value + 1e-12
            assert exact_success(model, opt.table, truth, horizon) == pytest.approx(opt.value, abs=1e-12)
            # the values per state: an accepting state is met, more actions never hurt
            assert (opt.values[:, truth.accepting] == 1.0).all()
            assert (np.diff(opt.values, axis=0) >= -1e-12).all()


def test_without_noise_the_optimal_table_commands_the_closed_loop_moves():
    # no move beats another where the shortest way is certain: ties go to the automaton's first move
    arena, horizon = ArenaConfig(), 30
    for seed in range(4):
        task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))
        truth = true_automaton(task)
        opt = optimal_policy(AbstractModel.of(6, task.start, NoiseConfig()), truth, horizon)
        assert opt.value == 1.0
        c = cell_index(task.start, 6)
        q = truth.start(c)
        for t in range(horizon):
            if truth.accepting[q]:
                break
            move = int(opt.table.moves[t, q, c])
            assert move == truth.first_move[q, c]
            n = _step(c, move, 6)
            q, c = truth.run((n,), q, last=c), n
        assert truth.accepting[q]


def _z(successes, n, p):
    """The standard score of ``successes`` in ``n`` Bernoulli(``p``) trials."""
    if p in (0.0, 1.0):
        return 0.0 if successes == n * p else np.inf
    return (successes - n * p) / np.sqrt(n * p * (1 - p))


@pytest.mark.slow
def test_mujoco_monte_carlo_agrees_with_the_exact_values(engine):
    # a handful of tasks, three slip-and-start regimes, open and closed loop: within 4.5 standard errors each
    # (about 60 comparisons: a false alarm once in some 5000 runs, were the draws not fixed)
    arena, horizon, n = ArenaConfig(), 30, 1000
    regimes = (NoiseConfig(0.2, 3), NoiseConfig(0.3, 3), NoiseConfig(0.4, 2))
    worst = 0.0
    for seed in range(5):
        task = sample_task(arena, TaskConfig(), np.random.default_rng(100 + seed))
        physics, truth = Physics(arena, task), true_automaton(task)
        draws = draw_noise_batch(np.random.SeedSequence(seed), n, horizon)
        opt = optimal_policy(AbstractModel.of(6, task.start, regimes[0]), truth, horizon)
        for policies in (
            (OpenLoop(decide_baseline(task, horizon).chosen.plan.actions),),
            (ClosedLoop(truth), opt.table),
        ):
            request = RolloutRequest(physics, physics.get_state(), policies, (truth,), regimes, draws, horizon)
            successes = engine.evaluate(request).successes()
            exact = exact_successes(request)
            for k, rho in itertools.product(range(len(policies)), range(len(regimes))):
                worst = max(worst, abs(_z(successes[k, 0, rho], n, exact[k, 0, rho])))
    assert worst < 4.5


def test_move_tables_are_checked_and_kept_unchanged():
    automaton = _tiny_tasks()[0]
    q = automaton.n_states
    with pytest.raises(ConfigError, match="shape"):
        MoveTable(automaton, np.zeros((2, q, 8), dtype=np.int64))
    with pytest.raises(ConfigError, match="shape"):
        MoveTable(automaton, np.zeros((0, q, 9), dtype=np.int64))
    with pytest.raises(ConfigError, match="integers"):
        MoveTable(automaton, np.zeros((2, q, 9)))
    with pytest.raises(ConfigError, match="-1"):
        MoveTable(automaton, np.full((2, q, 9), 4))
    given = np.ones((2, q, 9), dtype=np.int64)
    table = MoveTable(automaton, given)
    given[:] = 2
    assert (table.moves == 1).all()
    with pytest.raises(ValueError):
        table.moves[0, 0, 0] = 3


def test_the_abstract_model_refuses_what_it_does_not_model():
    push = NoiseConfig(0.1, 2, push_rate=0.2, push_newtons=500.0)
    with pytest.raises(ConfigError, match="physics_ignored"):
        AbstractModel.of(6, Cell(1, 1), push)
    assert AbstractModel.of(6, Cell(1, 1), push, physics_ignored=True) == AbstractModel(6, 7, 0.1, 2)
    with pytest.raises(ConfigError):
        AbstractModel(6, 36, 0.1, 2)
    automaton = _tiny_tasks()[0]
    with pytest.raises(ConfigError, match="does not fit"):
        exact_success(AbstractModel(3, 4, 0.1, 1), OpenLoop((0, 1, 2)), automaton, 2)
    with pytest.raises(ConfigError, match="grid"):
        optimal_policy(AbstractModel(4, 4, 0.1, 1), automaton, 2)

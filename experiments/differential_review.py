"""Randomised differential review: the compiled kernel against the one-step Python reference.

Each case draws a random arena (grids of 2-8 cells, short actions that may not settle), a
random live state (sometimes off the cell centre and moving), random policies (CRUX's
candidates, truncated plans, random action sequences, empty plans, duplicates; open or
closed loop, closed loop an automaton's first moves, or a time-indexed move table: the optimal
policy of the abstract model, or random entries with -1 among them and any number of rows), regimes that push the agent (``xfrc_applied``) and draw its servo gain, mass and
damping as well as slip, one to three judged task automata (ordered visits, or random LTLf formulas with
avoidance, alternatives, until and negation), up to five noise regimes (duplicates, p_slip
0 and 1) and up to 40 draws with uniforms placed on the slip and choice thresholds. It then
checks that the kernel gives the reference's verdicts, with 1 to 3 threads, chunk sizes from
1 to the whole request and early stopping on and off, and the reference's trajectories for
the kept paths when early stopping is off.

Usage: python experiments/differential_review.py START COUNT [--verbose]

Case i is fully determined by ``np.random.default_rng(1000 + i)`` (its formulas by
``np.random.default_rng(1_000_000 + i)``, its move tables by ``np.random.default_rng(2_000_000 + i)``,
so that the cases are otherwise those of the review before move tables). Prints one summary line:
cases run, mismatches (their numbers), how many were closed loop and how many had move tables.
Exits 1 on a mismatch.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

import crux_mj
from crux_mj.agents.decision import crux_candidates
from crux_mj.config import DYNAMICS_FIELDS, AgentConfig, ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import UnsatisfiableTaskError
from crux_mj.language.tasks import sample_task
from crux_mj.logic.automata import compile_task
from crux_mj.logic.formulas import Always, And, Eventually, Not, Or, Prop, Until, ordered_visit
from crux_mj.rollouts.abstract_model import AbstractModel, optimal_policy
from crux_mj.rollouts.engine import MujocoEngine
from crux_mj.rollouts.reference import ReferenceWorldModel
from crux_mj.rollouts.request import ClosedLoop, MoveTable, OpenLoop, RolloutRequest
from crux_mj.world.noise import NoiseBatch, draw_noise_batch
from crux_mj.world.physics import Physics

P_POOL = [0.0, 0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]
R_POOL = [0, 0, 1, 2, 3, 5]
TIES = np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.999999])
PUSH_RATES = [0.1, 0.3, 1.0]
PUSH_NEWTONS = [150.0, 600.0, 2000.0]
SPREADS = (0.1, 0.3)  # gain, mass and damping spreads, the widest accepted among them
PUSH_TIES = np.array([0.0, 0.1, 0.0999999, 0.3, 0.2999, 0.9999999])  # on the rates and the step boundaries


def _random_order(rng, labels):
    return tuple(labels[j] for j in rng.permutation(len(labels))[: int(rng.integers(1, len(labels) + 1))])


def _random_formula(rng, labels, depth=3):
    """A random LTLf formula over ``labels``: visits, avoidance, alternatives, until, negation."""
    if depth == 0 or rng.random() < 0.25:
        return Prop(labels[int(rng.integers(len(labels)))])
    kind = int(rng.integers(7))
    a = _random_formula(rng, labels, depth - 1)
    if kind == 0:
        return Eventually(a)
    if kind == 1:
        return Always(Not(a))
    if kind == 2:
        return Not(a)
    b = _random_formula(rng, labels, depth - 1)
    return (And(Eventually(a), Eventually(b)), Or(a, b), Until(Not(a), b), Eventually(And(a, Eventually(b))))[kind - 3]


def _task_automaton(rng, frng, task, g):
    """An ordered visit drawn from ``rng`` (as ever), or half the time a satisfiable random formula from ``frng``."""
    order = _random_order(rng, task.labels)
    while frng.random() < 0.5:
        try:
            return compile_task(_random_formula(frng, task.labels), task.objects, g)
        except UnsatisfiableTaskError:
            continue
    return compile_task(ordered_visit(order), task.objects, g)


def _move_table(mrng, automaton, physics, horizon):
    """A move table for ``automaton``: the abstract model's optimal policy for a random regime, or random entries."""
    g = automaton.grid_size
    if mrng.random() < 0.5:
        model = AbstractModel(g, physics.start_index, float(mrng.choice(P_POOL)), int(mrng.choice(R_POOL)))
        return optimal_policy(model, automaton, horizon).table
    rows = int(mrng.choice([1, 2, max(1, horizon), horizon + 3]))
    return MoveTable(automaton, mrng.integers(-1, 4, (rows, automaton.n_states, g * g)))


def make_case(i: int) -> tuple[RolloutRequest, dict]:
    """Case ``i``: a request, and the engine settings to run it with."""
    rng, frng = np.random.default_rng(1000 + i), np.random.default_rng(1_000_000 + i)
    mrng = np.random.default_rng(2_000_000 + i)
    g = int(rng.choice([2, 3, 4, 5, 6, 6, 8]))
    arena = ArenaConfig(
        grid_size=g, action_duration_s=float(rng.choice([0.24, 0.24, 0.1, 0.06]))
    )  # short: may not settle
    n_obj = int(rng.integers(1, min(4, g * g - 1) + 1))
    task = sample_task(arena, TaskConfig(n_objects=n_obj), np.random.default_rng(int(rng.integers(1 << 30))))
    physics = Physics(arena, task)
    if rng.random() < 0.3:  # a live state off the cell centre, moving
        physics.data.qpos[:2] += rng.normal(0, 0.02, 2)
        physics.data.qvel[:2] = rng.normal(0, 0.1, 2)
    closed = bool(rng.random() < 0.45)
    horizon = int(rng.choice([0, 1, 3, 8, 15, 25]))
    scores = crux_candidates(
        task, AgentConfig(max_candidates=24), np.random.default_rng(int(rng.integers(1 << 30))), horizon
    )
    policies = []
    for _ in range(int(rng.choice([1, 1, 2, 3, 5, 8, 13]))):
        if closed:
            automaton = _task_automaton(rng, frng, task, g)
            tabled = mrng.random() < 0.5
            policies.append(_move_table(mrng, automaton, physics, horizon) if tabled else ClosedLoop(automaton))
        elif rng.random() < 0.5:
            actions = scores[int(rng.integers(len(scores)))].plan.actions
            policies.append(
                OpenLoop(actions[: int(rng.integers(0, len(actions) + 1))] if rng.random() < 0.3 else actions)
            )
        else:
            policies.append(OpenLoop(tuple(int(a) for a in rng.integers(0, 4, int(rng.integers(0, horizon + 1))))))
    if rng.random() < 0.15:
        policies += policies[: max(1, len(policies) // 2)]  # duplicates
    judges = tuple(_task_automaton(rng, frng, task, g) for _ in range(int(rng.integers(1, 4))))
    regimes = []
    for _ in range(int(rng.integers(1, 6))):
        if regimes and rng.random() < 0.2:
            regimes.append(regimes[int(rng.integers(len(regimes)))])
        else:
            p = float(rng.random()) if rng.random() < 0.2 else float(rng.choice(P_POOL))
            push = (float(frng.choice(PUSH_RATES)), float(frng.choice(PUSH_NEWTONS))) if frng.random() < 0.4 else (0, 0)
            dynamics = {f: float(frng.choice(SPREADS)) for f in DYNAMICS_FIELDS if frng.random() < 0.25}
            regimes.append(NoiseConfig(p, int(rng.choice(R_POOL)), *push, **dynamics))
    size = int(min(rng.choice([0, 1, 2, 5, 13, 40]), max(1, 400 // (len(policies) * len(regimes)))))
    draws = draw_noise_batch(
        np.random.SeedSequence(int(rng.integers(1 << 30))), size, horizon + int(rng.choice([0, 0, 2]))
    )
    if rng.random() < 0.5:  # uniforms exactly on the regimes' p_slip and on the choice / start boundaries
        shape = draws.slip_u.shape
        draws = NoiseBatch(
            np.where(rng.random(size) < 0.5, rng.integers(0, 13, size) / 13.0, draws.start_u),
            np.where(rng.random(shape) < 0.6, rng.choice(TIES, shape), draws.slip_u),
            np.where(rng.random(shape) < 0.5, rng.choice([0.0, 1 / 3, 2 / 3, 0.9999999], shape), draws.choice_u),
            np.where(frng.random(shape) < 0.3, frng.choice(PUSH_TIES, shape), draws.push_u),
            draws.angle_u,
            draws.dynamics_u,
        )
    request = RolloutRequest(
        physics,
        physics.get_state(),
        tuple(policies),
        judges,
        tuple(regimes),
        draws,
        horizon,
        keep=int(rng.choice([0, 0, 1, 3])),
    )
    settings = {"nthread": int(rng.integers(1, 4)), "max_members": int(rng.choice([1, 2, 7, 50, 4096]))}
    return request, settings


def run_case(i: int, verbose: bool = False) -> tuple[bool, bool, bool]:
    """Whether case ``i`` agrees on every path, whether it was closed loop, and whether it had a move table."""
    request, settings = make_case(i)
    ref = ReferenceWorldModel().evaluate(request)
    ok = True
    with MujocoEngine(**settings) as engine:
        for early in (True, False):
            got = engine.evaluate(dataclasses.replace(request, early_stop=early))
            ok &= np.array_equal(got.success, ref.success)
            if not early and ref.paths is not None:
                ok &= got.paths is not None and np.array_equal(got.paths, ref.paths, equal_nan=True)
    if verbose or not ok:
        print(
            i,
            "OK" if ok else "MISMATCH",
            request.shape,
            settings,
            "closed" if request.closed_loop else "open",
            flush=True,
        )
    return ok, request.closed_loop, any(isinstance(p, MoveTable) for p in request.policies)


def main() -> int:
    if len(sys.argv) < 3:
        sys.exit("usage: python experiments/differential_review.py START COUNT [--verbose]")
    start, count = int(sys.argv[1]), int(sys.argv[2])
    verbose = "--verbose" in sys.argv
    print("package:", crux_mj.__file__, flush=True)
    t0 = time.time()
    bad, closed, tabled = [], 0, 0
    for i in range(start, start + count):
        ok, was_closed, had_table = run_case(i, verbose)
        closed += was_closed
        tabled += had_table
        if not ok:
            bad.append(i)
    print(
        f"cases {start}..{start + count - 1}: {count} run, {len(bad)} mismatches {bad}, {closed} closed loop "
        f"({tabled} with move tables), "
        f"{time.time() - t0:.0f}s",
        flush=True,
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""Randomised differential review of the rollout engine's shared paths.

Each case draws a random arena (grids of 2-8 cells, short actions that may not settle),
random plans (candidates, truncated, random, empty, duplicated; K up to 65), up to 9 noise
regimes (duplicates, ties, p_slip 0 and 1), batches of 0 to 60 draws with uniforms placed on
the slip and choice thresholds, open or closed loop, 1 or 2 threads and chunk sizes from 1 to
4096. It then checks that ``evaluate_many``, one ``evaluate`` per run (on a fresh and on a
reused engine), the engine with the compiled kernel off (``compiled=False``: open and closed loop in
``mujoco.batch.Batch`` with numpy between actions) and the unshared engine
(``share_prefixes=False``, early stop flipped) give identical outcomes, or all raise.

Usage: python experiments/differential_review.py START COUNT [--verbose]

Case i is fully determined by ``np.random.default_rng(1000 + i)``. Prints one summary line:
cases run, mismatches (their numbers), and how many cases exercised each path. Exits 1 on a
mismatch.
"""

from __future__ import annotations

import sys
import time
import traceback

import numpy as np

import crux_mj
from crux_mj.config import ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.engine import MujocoBatchEngine
from crux_mj.formal import ordered_visit
from crux_mj.grid import Cell
from crux_mj.interpret import generate_candidates
from crux_mj.noise import draw_noise_batch
from crux_mj.physics import Physics
from crux_mj.planner import Plan, Subgoal, plan_for
from crux_mj.tasks import sample_task

P_POOL = [0.0, 0, 0.05, 0.1, 0.2, 0.2, 0.3, 0.5, 0.9, 1.0, 1]
R_POOL = [0, 0, 1, 2, 3, 5]


def truncate(plan, h):
    if plan.length <= h:
        return plan
    return Plan(plan.subgoals, plan.actions[:h], plan.cells[: h + 1])


def make_case(i):
    rng = np.random.default_rng(1000 + i)
    info = {}
    g = int(rng.choice([2, 3, 4, 5, 6, 6, 8]))
    dur = float(rng.choice([0.24, 0.24, 0.24, 0.1, 0.06]))  # short actions: the agent may not settle
    arena = ArenaConfig(grid_size=g, action_duration_s=dur)
    n_obj = int(rng.integers(1, min(5, g * g - 1) + 1))
    task = sample_task(arena, TaskConfig(n_objects=n_obj), np.random.default_rng(int(rng.integers(1 << 30))))
    ph = Physics(arena, task)
    closed = bool(rng.random() < 0.45)
    # plans
    kind = rng.choice(["cands", "cands", "random", "mixed"])
    k_choice = int(rng.choice([1, 1, 2, 3, 5, 8, 8, 12, 13, 21, 32, 33, 64, 65]))
    cands = generate_candidates(task.true_order, 256, np.random.default_rng(int(rng.integers(1 << 30))))
    plans = []
    cells = task.object_cells
    for _ in range(k_choice):
        r = rng.random()
        if kind == "cands" or (kind == "mixed" and r < 0.5):
            c = cands[int(rng.integers(len(cands)))]
            p = plan_for(c.goal, task.start, cells, g)
            if rng.random() < 0.3:
                p = truncate(p, int(rng.integers(0, p.length + 1)))
        else:
            # random action sequence with random subgoals (closed loop uses the subgoals)
            length = int(rng.choice([0, 0, 1, 2, 3, 5, 8, 13, 20]))
            actions = tuple(int(a) for a in rng.integers(0, 4, length))
            labs = list(task.labels)
            m = int(rng.integers(1, len(labs) + 1))
            order = [labs[j] for j in rng.permutation(len(labs))[:m]]
            subgoals = tuple(Subgoal(l, cells[l]) for l in order)
            if rng.random() < 0.2:  # a plan planned from the first object's cell: goal is the start
                first = order[0]
                p = plan_for(ordered_visit((first,)), cells[first], cells, g)
            else:
                p = Plan(subgoals, actions, (task.start,) * (length + 1))
        plans.append(p)
    if rng.random() < 0.1:  # identical plans
        plans = plans + plans[: max(1, len(plans) // 3)]
    k = len(plans)
    max_len = max((p.length for p in plans), default=0)
    # goal order
    goal_order = task.true_order
    if rng.random() < 0.2:
        labs = list(task.labels)
        m = int(rng.integers(1, len(labs) + 1))
        goal_order = tuple(labs[j] for j in rng.permutation(len(labs))[:m])
    # regimes
    n_reg = int(rng.choice([1, 1, 2, 3, 4, 6, 7, 9]))
    regimes = []
    for _ in range(n_reg):
        if regimes and rng.random() < 0.2:
            regimes.append(regimes[int(rng.integers(len(regimes)))])  # duplicate (same object)
        elif regimes and rng.random() < 0.15:
            o = regimes[int(rng.integers(len(regimes)))]
            regimes.append(NoiseConfig(o.p_slip, int(rng.choice(R_POOL))))  # equal p_slip, other radius
        else:
            p = P_POOL[int(rng.integers(len(P_POOL)))]
            if rng.random() < 0.2:
                p = float(rng.random())
            regimes.append(NoiseConfig(p, int(rng.choice(R_POOL))))
    # batches
    budget = 2500  # rollouts (plans x draws x runs) per engine, roughly
    n_batches = int(rng.choice([1, 1, 2, 2, 3]))
    batches = []
    for bi in range(n_batches):
        hmin = 0 if closed else max_len
        h = hmin + int(rng.choice([0, 0, 1, 3, 10]))
        if closed:
            h = int(rng.choice([0, 1, 2, 5, 10, 20, 30]))
            h = max(h, 0)
        size_cap = max(1, budget // max(1, k * n_reg * n_batches))
        size = int(rng.choice([0, 1, 1, 2, 5, 13, 30, 60]))
        size = min(size, size_cap) if size > 1 else size
        nb = draw_noise_batch(np.random.SeedSequence(int(rng.integers(1 << 30))), size, h)
        if rng.random() < 0.5:  # uniforms exactly on the regimes' p_slip and on the choice / start boundaries
            ties = np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.9, 0.0, 0.999999])
            slip_u = np.where(rng.random((size, h)) < 0.6, rng.choice(ties, (size, h)), nb.slip_u)
            choice_u = np.where(rng.random((size, h)) < 0.5, rng.choice([0.0, 1 / 3, 2 / 3, 0.9999999], (size, h)), nb.choice_u)
            start_u = np.where(rng.random(size) < 0.5, rng.integers(0, 13, size) / 13.0, nb.start_u)
            nb = type(nb)(start_u, slip_u, choice_u)
        batches.append(nb)
    if n_batches >= 2 and rng.random() < 0.3:  # an equal-content but distinct batch object
        b0 = batches[0]
        batches.append(type(b0)(b0.start_u.copy(), b0.slip_u.copy(), b0.choice_u.copy()))
    runs = []
    n_runs = int(rng.choice([1, 2, 3, 5, 8, 12, 14])) if rng.random() < 0.95 else 0
    for _ in range(n_runs):
        runs.append((regimes[int(rng.integers(len(regimes)))], batches[int(rng.integers(len(batches)))]))
    # base state
    if rng.random() < 0.3:
        ph.data.qpos[:2] += rng.normal(0, 0.02, 2)
        ph.data.qvel[:2] = rng.normal(0, 0.1, 2)
    state = ph.get_state()
    nthread = int(rng.choice([1, 2]))
    max_sims = int(rng.choice([1, 2, 3, 7, 50, 300, 4096]))
    early = bool(rng.random() < 0.7)
    nthread2 = int(rng.choice([1, 2]))
    max_sims2 = int(rng.choice([5, 64, 4096]))
    info.update(g=g, dur=dur, n_obj=n_obj, closed=closed, k=k, max_len=max_len, n_reg=n_reg,
                sizes=[b.size for b in batches], horizons=[b.horizon for b in batches], n_runs=len(runs),
                nthread=nthread, max_sims=max_sims, early=early, kind=str(kind), n_empty=sum(p.length == 0 for p in plans))
    return dict(arena=arena, task=task, ph=ph, plans=plans, goal_order=goal_order, runs=runs, state=state,
                closed=closed, nthread=nthread, max_sims=max_sims, early=early, nthread2=nthread2,
                max_sims2=max_sims2, info=info)


def call(f):
    try:
        return ("ok", f())
    except Exception as exc:  # noqa: BLE001
        return ("err", f"{type(exc).__name__}: {exc}")


def same(a, b):
    if a[0] != b[0]:
        return False
    if a[0] == "err":
        return True  # both raise (messages may differ)
    x, y = a[1], b[1]
    if len(x) != len(y):
        return False
    for u, v in zip(x, y):
        u, v = np.asarray(u), np.asarray(v)
        if u.shape != v.shape or u.dtype != v.dtype or not np.array_equal(u, v):
            return False
    return True


SEEN = {"open_shared_r>1": 0, "open_shared_r*k=64": 0, "closed_shared_r>1": 0, "open_shared_calls": 0, "closed_shared_calls": 0}
_orig_rs, _orig_rcs = MujocoBatchEngine._run_shared, MujocoBatchEngine._run_closed_shared


def _rs(self, physics, base_state, plans, goal_order, noises, *a, **kw):
    SEEN["open_shared_calls"] += 1
    SEEN["open_shared_r>1"] += len(noises) > 1
    SEEN["open_shared_r*k=64"] += len(noises) * len(plans) == 64
    return _orig_rs(self, physics, base_state, plans, goal_order, noises, *a, **kw)


def _rcs(self, physics, base_state, plan, goal_order, noises, *a, **kw):
    SEEN["closed_shared_calls"] += 1
    SEEN["closed_shared_r>1"] += len(noises) > 1
    return _orig_rcs(self, physics, base_state, plan, goal_order, noises, *a, **kw)


MujocoBatchEngine._run_shared, MujocoBatchEngine._run_closed_shared = _rs, _rcs


def run_case(i, verbose=False):
    c = make_case(i)
    ph, plans, go, runs, st, cl = c["ph"], c["plans"], c["goal_order"], c["runs"], c["state"], c["closed"]
    with MujocoBatchEngine(nthread=c["nthread"], max_sims=c["max_sims"], early_stop=c["early"]) as eng:
        many = call(lambda: eng.evaluate_many(ph, st, plans, go, runs, closed_loop=cl))
        # the same engine again (batch reused) must give the same
        each_same_engine = call(lambda: [eng.evaluate(ph, st, plans, go, nz, b, cl) for nz, b in runs])
    with MujocoBatchEngine(nthread=c["nthread2"], max_sims=c["max_sims2"], early_stop=c["early"]) as eng2:
        each = call(lambda: [eng2.evaluate(ph, st, plans, go, nz, b, cl) for nz, b in runs])
    with MujocoBatchEngine(nthread=c["nthread2"], max_sims=c["max_sims"], early_stop=c["early"], compiled=False) as eng4:
        batch_path = call(lambda: eng4.evaluate_many(ph, st, plans, go, runs, closed_loop=cl))
    with MujocoBatchEngine(nthread=c["nthread2"], max_sims=c["max_sims2"], early_stop=not c["early"], share_prefixes=False) as eng3:
        generic = call(lambda: [eng3.evaluate(ph, st, plans, go, nz, b, cl) for nz, b in runs])
        generic_many = call(lambda: eng3.evaluate_many(ph, st, plans, go, runs, closed_loop=cl))
    res = {
        "many_vs_each": same(many, each),
        "many_vs_batch_path": same(many, batch_path),
        "many_vs_generic": same(many, generic),
        "each_vs_generic": same(each, generic),
        "each_same_engine": same(each_same_engine, each),
        "generic_many": same(generic_many, generic),
    }
    # the expected output shape / dtype
    if many[0] == "ok":
        for (nz, b), o in zip(runs, many[1]):
            if o.shape != (len(plans), b.size) or o.dtype != bool:
                res["shape"] = False
    ok = all(res.values())
    status = [many[0], each[0], generic[0]]
    if verbose or not ok:
        print(i, "OK" if ok else "MISMATCH", res, status, c["info"], flush=True)
        if not ok:
            for name, v in (("many", many), ("each", each), ("generic", generic)):
                if v[0] == "err":
                    print("   ", name, v[1])
    return ok, c["info"], status


def main():
    if len(sys.argv) < 3:
        sys.exit("usage: python experiments/differential_review.py START COUNT [--verbose]")
    start, count = int(sys.argv[1]), int(sys.argv[2])
    verbose = "--verbose" in sys.argv
    print("package:", crux_mj.__file__, flush=True)
    t0 = time.time()
    bad, errs, stats = [], 0, {"closed": 0, "open": 0, "k>64": 0, "rk>64": 0, "empty_plan": 0, "b0": 0, "b1": 0, "noruns": 0}
    for i in range(start, start + count):
        try:
            ok, info, status = run_case(i, verbose)
        except Exception:
            traceback.print_exc()
            print("case", i, "crashed in setup")
            bad.append(i)
            continue
        if not ok:
            bad.append(i)
        errs += status[0] == "err"
        stats["closed" if info["closed"] else "open"] += 1
        stats["k>64"] += info["k"] > 64
        stats["rk>64"] += info["k"] * info["n_reg"] > 64
        stats["b0"] += 0 in info["sizes"]
        stats["b1"] += 1 in info["sizes"]
        stats["noruns"] += info["n_runs"] == 0
        stats["empty_plan"] += info["n_empty"] > 0
    print(f"cases {start}..{start + count - 1}: {count} run, {len(bad)} mismatches {bad}, {errs} raised (in all paths alike)",
          stats, SEEN, f"{time.time() - t0:.0f}s", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""Theorem 2 measured: tree-structured tasks, a decomposition that mislabels each node at rate ε̄, and the failure it causes.

A tree task of L leaves is "A and B in any order, then C and D in any order, then ...": L
objects on the grid, in steps of two (the last of one when L is odd), with the horizon
``2 (grid - 1) L`` (:class:`~crux_mj.config.TaskConfig`'s rule). Its ideal decomposition is the
tree itself: the root, a node per step, a leaf per object.

Every other module is ideal (φ*, the true model, the optimal policy), so the agent
``Agent(IdealGoal(), TreeDecomposition(ε̄), TrueWorld(), OptimalPlan())`` fails beyond the
ideal agent only through its decomposition
(:class:`~crux_mj.modules.sub.TreeDecomposition`). The failure attributable to decomposition
is its failure minus the ideal agent's, on the same tree task and the same MuJoCo draws, and
Theorem 2 bounds it by L·ε̄. Mislabelled are either the leaves only (the theorem's union
bound runs over leaves) or the steps too.

The uniforms that decide each node's mislabelling come from the tree task's own stream, and
the same uniforms serve every rate, so a larger ε̄ mislabels a superset of the nodes.
"""

from __future__ import annotations

import numpy as np

from ..config import TaskConfig
from ..language.tasks import Task
from ..logic.steps import Steps, steps_automaton, steps_formula
from ..modules import Agent, IdealGoal, OptimalPlan, TreeDecomposition, TreeSituation, TrueWorld
from ..rollouts.abstract_model import AbstractModel, exact_success
from ..rollouts.request import RolloutRequest, WorldModel
from ..world.layout import sample_layout
from ..world.noise import draw_noise_batch
from ..world.physics import Physics
from ..world.seeding import child, generator

#: Which nodes a variant mislabels.
NODE_SETS = ("leaves", "all")
#: Theorem 2's tree tasks: child (STREAM_TREE, L, repeat) of a task's streams.
STREAM_TREE = 7


def tree_steps(labels: tuple[str, ...]) -> Steps:
    """The steps of a tree task over ``labels``: consecutive pairs, the last alone when their number is odd."""
    return tuple(tuple(labels[i : i + 2]) for i in range(0, len(labels), 2))


def describe_steps(steps: Steps) -> str:
    """``A and B in any order, then C and D in any order``."""
    return ", then ".join(" and ".join(s) + (" in any order" if len(s) > 1 else "") for s in steps)


def tree_situation(cfg, streams: np.random.SeedSequence, leaves: int, repeat: int) -> TreeSituation:
    """Tree task (``leaves``, ``repeat``) of a task index: its layout, steps, truth and mislabelling uniforms."""
    arena = cfg.arena_config()
    stream = child(streams, STREAM_TREE, leaves, repeat)
    task_cfg = TaskConfig(n_objects=leaves)
    objects, start = sample_layout(arena, task_cfg, generator(stream, 0))
    steps = tree_steps(tuple(label for label, _ in objects))
    task = Task(arena.grid_size, objects, start, describe_steps(steps) + ".", steps_formula(steps))
    truth = AbstractModel.of(arena.grid_size, start, cfg.tree)
    return TreeSituation(
        task,
        task_cfg.horizon(arena),
        truth,
        tree=steps,
        mislabel_u=generator(stream, 1).random((leaves, 2)),
        step_u=generator(stream, 2).random(len(steps)),
    )


def tree_agent(rate: float, inner: bool) -> Agent:
    """Theorem 2's agent: ideal but for its decomposition, which mislabels at ``rate`` (0: the ideal tree)."""
    return Agent(IdealGoal(), TreeDecomposition(rate, inner), TrueWorld(), OptimalPlan())


def run_trees(cfg, streams: np.random.SeedSequence, world_model: WorldModel) -> tuple[list[dict], int, int]:
    """Every tree task of a task index: per L and repeat, the ideal agent and each (rate, node set) variant.

    Returns:
        One record per tree task (L, repeat, steps, horizon; the ideal agent's exact success and MuJoCo
        successes; per variant the nodes mislabelled, exact success and MuJoCo successes), the physics
        steps and the rollouts simulated.
    """
    out, steps, rollouts = [], 0, 0
    for leaves in range(2, cfg.tree_max_leaves + 1):
        for repeat in range(cfg.tree_repeats):
            situation = tree_situation(cfg, streams, leaves, repeat)
            task, h = situation.task, situation.horizon
            judge = steps_automaton(situation.tree, (), task.objects, task.grid_size)
            ideal = tree_agent(0.0, False).act(situation).policy
            policies, variants = [ideal], []
            for rate in cfg.tree_rates:
                for nodes in NODE_SETS:
                    agent = tree_agent(rate, nodes == "all")
                    psi, wrong = agent.sub.mislabelled(situation)
                    policy = agent.act(situation).policy if wrong else ideal
                    if policy not in policies:
                        policies.append(policy)
                    variants.append(
                        {
                            "rate": rate,
                            "nodes": nodes,
                            "mislabelled": wrong,
                            "subgoals": [list(s) for s in psi.steps],
                            "policy": policies.index(policy),
                            "exact": round(exact_success(situation.truth, policy, judge, h), 6),
                        }
                    )
            physics = Physics(cfg.arena_config(), task)
            draws = draw_noise_batch(child(streams, STREAM_TREE, leaves, repeat, 3), cfg.tree_draws, h)
            request = RolloutRequest(physics, physics.get_state(), tuple(policies), (judge,), (cfg.tree,), draws, h)
            result = world_model.evaluate(request)
            successes = [int(v) for v in result.successes()[:, 0, 0]]
            steps, rollouts = steps + result.steps, rollouts + len(policies) * draws.size
            out.append(
                {
                    "leaves": leaves,
                    "repeat": repeat,
                    "steps": [list(s) for s in situation.tree],
                    "horizon": h,
                    "draws": draws.size,
                    "ideal": {
                        "exact": round(exact_success(situation.truth, ideal, judge, h), 6),
                        "successes": successes[0],
                    },
                    "variants": [{**v, "successes": successes[v["policy"]]} for v in variants],
                }
            )
    return out, steps, rollouts

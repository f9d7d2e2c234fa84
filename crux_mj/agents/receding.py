"""Closed-loop CRUX: a receding-horizon agent that chooses again before every action.

Its candidates are closed-loop policies: each meaning of the instruction (the base parse,
and each reading when scoring by belief) with each tie-break of
:data:`~crux_mj.logic.planner.TIE_BREAKS`, i.e. which of the equally short moves towards
acceptance it commands from the agent's physical cell, and each meaning's optimal policy in
the abstract model (:func:`optimal_candidates`, a time-indexed move table: the move that
maximises the chance of meeting the task in the actions left, which may not be a shortest
one). Before every action it reads the
agent's cell from the live MuJoCo state, carries every candidate and judge on from the
automaton state the executed path has reached, and, where the candidates would command
different moves, runs counterfactual rollouts of each from a copy of the live state for
the rest of the horizon (slips and pushes: the start is behind it) and executes the first move of
the best. Where they agree there is nothing to choose, and no rollout runs.

The rollouts are N per candidate (``uniform``) or as many as successive elimination needs
for ``epsilon`` and ``delta`` (``adaptive``, :mod:`crux_mj.agents.allocation`). With a
single candidate the agent is the closed-loop baseline, bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..config import NoiseConfig
from ..language.interpret import Candidate
from ..language.tasks import Task
from ..logic.automata import TaskAutomaton
from ..logic.planner import TIE_BREAKS, noise_free_cells, tie_broken
from ..rollouts.abstract_model import table_cells
from ..rollouts.reference import simulate
from ..rollouts.request import ClosedLoop, MoveTable, RolloutRequest, WorldModel
from ..rollouts.rules import start_cell, start_state, table_row
from ..world.grid import cells_of
from ..world.noise import NoiseBatch, l1_offsets
from ..world.physics import Physics
from ..world.seeding import child
from .allocation import rollout_scores, successive_elimination
from .decision import optimal_candidate, select_index

#: A closed-loop candidate: a task automaton, executed by its ``first_move``, or a time-indexed move table.
ClosedLoopCandidate = TaskAutomaton | MoveTable


@dataclass(frozen=True)
class RecedingResult:
    """One closed-loop CRUX episode.

    Attributes:
        success: Whether the true task held at the end.
        actions: Actions executed.
        decisions: Actions before which the candidates disagreed, so rollouts ran.
        rollouts: Rollouts run in all.
        chosen: The candidate executed at each action.
    """

    success: bool
    actions: int
    decisions: int
    rollouts: int
    chosen: tuple[int, ...]


def closed_loop_candidates(meanings: list[tuple[Candidate, TaskAutomaton]]) -> list[tuple[Candidate, TaskAutomaton]]:
    """Each meaning with each tie-break, the meaning's own (``vertical``) first."""
    return [
        (replace(c, origin=f"{c.origin}+tie:{rule}"), tie_broken(a, rule)) for c, a in meanings for rule in TIE_BREAKS
    ]


def optimal_candidates(
    task: Task, meanings: list[tuple[Candidate, TaskAutomaton]], noise: NoiseConfig, horizon: int
) -> list[tuple[Candidate, MoveTable]]:
    """Each meaning's optimal policy for ``horizon`` actions in the abstract model of ``noise``, origin
    ``<meaning>+optimal``. A regime that pushes the agent or varies its dynamics is modelled by its slip and start
    noise alone (the abstract model knows nothing else): the table is then optimal for that part of the noise."""
    out = []
    for c, a in meanings:
        found = optimal_candidate(task, c, a, noise, horizon, physics_ignored=True)
        out.append((replace(c, origin=f"{c.origin}+optimal"), found.table))
    return out


def run_receding(
    physics: Physics,
    candidates: Sequence[ClosedLoopCandidate],
    judges: tuple[TaskAutomaton, ...],
    weights: tuple[float, ...],
    truth: TaskAutomaton,
    world_model: WorldModel,
    noise: NoiseConfig,
    episode_draw: NoiseBatch,
    streams: np.random.SeedSequence,
    horizon: int,
    rollouts: int = 50,
    adaptive: tuple[float, float] | None = None,
) -> RecedingResult:
    """One episode of closed-loop CRUX in the live simulation, from the task's nominal start.

    Args:
        candidates: The closed-loop policies: a task automaton for its closed-loop policy
            (:func:`closed_loop_candidates`), a move table for its own (:func:`optimal_candidates`), whose row t
            is read before action t of the episode.
        judges: What a rollout is scored against, with ``weights`` (the readings, or the truth alone).
        truth: The true task, for the verdict only.
        noise: The execution noise, of the episode and of the rollouts.
        episode_draw: The episode's own draw (a batch of one).
        streams: The rollouts' draws: step t draws from child t.
        rollouts: N per candidate, when not ``adaptive``.
        adaptive: ``(epsilon, delta)`` for successive elimination instead.
    """
    arena = physics.arena
    g, size = arena.grid_size, arena.cell_size_m
    _perturb_start(physics, noise, float(episode_draw.start_u[0]))
    here = _cell(physics)
    automata = [c.automaton if isinstance(c, MoveTable) else c for c in candidates]
    tables = [c.moves if isinstance(c, MoveTable) else c.first_move[None] for c in candidates]
    own = [a.start(here) for a in automata]
    judged = [a.start(here) for a in judges]
    q_truth = truth.start(here)
    step_noise = replace(noise, start_radius=0)
    chosen, decisions, used = [], 0, 0
    for t in range(horizon):
        may = _meeting(candidates, own, judges, judged, here, t, horizon - t)
        moves = {
            int(tables[k][table_row(t, len(tables[k])), own[k], here]) for k in may if not automata[k].accepting[own[k]]
        }
        done = {k: bool(automata[k].accepting[own[k]]) for k in may}
        if len(moves) > 1 or (moves and any(done.values())):
            decisions += 1
            j, n = _choose(
                physics, [_from_here(candidates[k], own[k], t) for k in may], judges, judged, weights, world_model,
                step_noise, child(streams, t), horizon - t, rollouts, adaptive,
            )  # fmt: skip
            k, used = may[j], used + n
        else:
            k = next((k for k in may if not done[k]), may[0])
        if done[k]:
            break
        chosen.append(k)
        policy = _from_here(candidates[k], own[k], t)
        one = episode_draw.steps(t, 1)
        request = RolloutRequest(physics, physics.get_state(), (policy,), (truth,), (step_noise,), one, 1)
        positions = simulate(request, 0, 0, 0, physics.data).positions
        cells = cells_of(positions[1:], g, size).tolist()
        own = [a.run(cells, q, last=here) for a, q in zip(automata, own)]
        judged = [a.run(cells, q, last=here) for a, q in zip(judges, judged)]
        q_truth = truth.run(cells, q_truth, last=here)
        here = cells[-1]
    return RecedingResult(bool(truth.accepting[q_truth]), len(chosen), decisions, used, tuple(chosen))


def _from_here(candidate: ClosedLoopCandidate, state: int, t: int) -> ClosedLoop | MoveTable:
    """A candidate's policy from action ``t`` on, its automaton in ``state``: a table's rows from row ``t``."""
    if isinstance(candidate, MoveTable):
        moves = candidate.moves
        return MoveTable(replace(candidate.automaton, initial=state), moves[min(t, len(moves) - 1) :])
    return ClosedLoop(replace(candidate, initial=state))


def _meeting(candidates, own, judges, judged, here, t, actions_left) -> list[int]:
    """The candidates whose noise-free continuation from here, before action ``t``, meets a judged task
    (decision.py's rule, closed loop), or all of them where none does."""

    def continuation(c, q):
        if isinstance(c, MoveTable):
            return table_cells(c, t, q, here, actions_left)
        return noise_free_cells(c, q, here, actions_left)

    meets = [
        k
        for k, (c, q) in enumerate(zip(candidates, own))
        if any(j.accepting[j.run(continuation(c, q), s, last=here)] for j, s in zip(judges, judged))
    ]
    return meets or list(range(len(candidates)))


def _choose(physics, policies, judges, judged, weights, world_model, noise, stream, horizon, rollouts, adaptive):
    """The candidate to execute now, and the rollouts run to choose it."""
    policies = tuple(policies)
    residual = tuple(replace(a, initial=q) for a, q in zip(judges, judged))
    scores = rollout_scores(world_model, physics, policies, residual, weights, noise, stream, horizon)
    if adaptive is None:
        values = scores(np.arange(len(policies)), 0, rollouts)
        return select_index(values.sum(axis=1)), values.size
    allocation = successive_elimination(scores, len(policies), *adaptive)
    return allocation.chosen, allocation.rollouts


def _perturb_start(physics: Physics, noise: NoiseConfig, start_u: float) -> None:
    """Move the agent to the perturbed start the draw picks, as every rollout's start is picked (rules.start_cell)."""
    offsets = l1_offsets(noise.start_radius)
    cell = start_cell(physics.start_index, start_u, offsets, len(offsets), physics.arena.grid_size)
    physics.set_state(start_state(physics.get_state(), physics.centres_xy, physics.start_index, cell))


def _cell(physics: Physics) -> int:
    arena = physics.arena
    return int(cells_of(physics.data.qpos[None, :2], arena.grid_size, arena.cell_size_m)[0])

"""Controllers: how a plan turns into a position target before each action, for many rollouts at once.

Every world model (batched physics, the one-step reference, the abstract grid) drives
its rollouts through the same controllers, so they differ only in how targets become
motion and how visits are read.

* :class:`OpenLoopController` - the paper's protocol: the action sequence planned from
  the nominal start; each target is one executed move from the previous *target*.
* :class:`ClosedLoopController` - an extension: before each action the policy reads the
  agent's *physical* cell and commands the first BFS move towards the next subgoal of
  its candidate not yet visited, so slips and start offsets are corrected as they happen.

Both apply the same action-slip noise, drawn per action index from each rollout's
own stream.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from .config import NoiseConfig
from .grid import ACTION_DELTAS, Action, Cell, manhattan_table, step_cell
from .noise import NoiseBatch, slipped, start_cells, target_cells
from .planner import Plan


@lru_cache(maxsize=8)
def first_move_table(grid_size: int) -> np.ndarray:
    """``table[a, b]``: the first action of the BFS plan from cell index a to b (-1 when a == b).

    One BFS per source with the planner's expansion order and first-discoverer parents
    (so the same paths as :func:`crux_mj.planner.bfs_actions`); each cell inherits its
    parent's first move, in discovery order. O(cells**2) in all.
    """
    g = grid_size
    n = g * g
    table = np.full((n, n), -1, dtype=np.int64)
    for a in range(n):
        first = table[a]
        seen = {a}
        queue = deque([Cell(a // g, a % g)])
        while queue:
            cell = queue.popleft()
            here = cell.row * g + cell.col
            for action in Action:
                nxt = step_cell(cell, action, g)
                idx = nxt.row * g + nxt.col
                if idx not in seen:
                    seen.add(idx)
                    first[idx] = int(action) if here == a else first[here]
                    queue.append(nxt)
    return table


class VisitProgress:
    """Ordered-visit progress of many rollouts, each against one of a few goal sequences.

    Args:
        goals: The distinct goal sequences (cell indices, in order; lengths may differ).
        goal_of: For each rollout, the index of its goal sequence.
        grid_size: Cells per side.
    """

    def __init__(self, goals: Sequence[Sequence[int]], goal_of: np.ndarray, grid_size: int) -> None:
        for g in goals:
            # observe() skips steps at which no rollout changed cell; that is exact only
            # when a goal is never followed by a goal in the same cell (true of every
            # ordered visit of distinct objects, the only tasks there are)
            if any(a == b for a, b in zip(g, g[1:])):
                raise ValueError(f"goal sequence {list(g)} repeats a cell in a row; merge the repeats first")
        width = max(len(g) for g in goals)
        table = np.full((len(goals), width + 1), -1, dtype=np.int64)  # column m: no further goal
        for i, g in enumerate(goals):
            table[i, : len(g)] = g
        m = np.array([len(g) for g in goals], dtype=np.int64)
        rc = np.stack([table // grid_size, table % grid_size], axis=2)
        legs = np.abs(np.diff(rc, axis=1)).sum(axis=2)  # (G, width)
        legs = np.where(np.arange(width)[None, :] < (m - 1)[:, None], legs, 0)
        # tail[g, j]: moves still needed after goal j is reached, sum of legs j .. m_g - 2
        tail = np.zeros((len(goals), width + 1), dtype=np.int64)
        tail[:, :width] = np.cumsum(legs[:, ::-1], axis=1)[:, ::-1]
        # Per-goal tables, looked up by (goal of the rollout, goals done); with a single
        # goal sequence (the true task) the lookups are 1-D.
        self._table, self._m, self._tail = table, m, tail
        self._dist = manhattan_table(grid_size)
        self.goal_of = np.asarray(goal_of, dtype=np.int64)
        self._single = len(goals) == 1
        self.done = np.zeros(len(self.goal_of), dtype=np.int64)
        self.grid_size = grid_size

    @classmethod
    def shared(cls, goal: Sequence[int], n: int, grid_size: int) -> "VisitProgress":
        """``n`` rollouts that all pursue ``goal``."""
        return cls([goal], np.zeros(n, dtype=np.int64), grid_size)

    def _lookup(self, table: np.ndarray, ids: np.ndarray | slice, col: np.ndarray) -> np.ndarray:
        return table[0, col] if self._single else table[self.goal_of[ids], col]

    def copy_rows(self, new: np.ndarray, origin: np.ndarray) -> None:
        """Give rollouts ``new`` the goal sequences and progress of rollouts ``origin``."""
        self.goal_of[new] = self.goal_of[origin]
        self.done[new] = self.done[origin]

    def observe(self, ids: np.ndarray, cells: np.ndarray) -> None:
        """Advance rollouts ``ids`` through the cells (len(ids), steps) they occupied, in time order."""
        done = self.done[ids]
        # Only the steps at which some rollout changed cell can count anything new: a goal
        # just reached is followed by a goal in another cell. The servo moves every
        # rollout alike, so these are a few of an action's steps.
        changed = np.ones(cells.shape[1], dtype=bool)
        if cells.shape[1] > 1:
            changed[1:] = (cells[:, 1:] != cells[:, :-1]).any(axis=0)
        for s in np.flatnonzero(changed).tolist():
            done += cells[:, s] == self._lookup(self._table, ids, done)
        self.done[ids] = done

    def complete(self, ids: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Whether each rollout has visited all its goals."""
        m = self._m[0] if self._single else self._m[self.goal_of[ids]]
        return self.done[ids] >= m

    def next_goal(self, ids: np.ndarray) -> np.ndarray:
        """Cell index of each rollout's next unvisited goal (-1 when complete)."""
        return self._lookup(self._table, ids, self.done[ids])

    def min_moves(self, ids: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Fewest one-cell moves that could still complete the goals from cell indices ``cells``."""
        done = self.done[ids]
        m = self._m[0] if self._single else self._m[self.goal_of[ids]]
        last = np.minimum(done, m - 1)
        moves = self._dist[self._lookup(self._table, ids, last), cells]
        moves += self._lookup(self._tail, ids, last)
        moves[done >= m] = 0
        return moves


class OpenLoopController:
    """The paper's open-loop policies: every target is known before the rollout starts.

    Args:
        plans: One plan per candidate.
        plan_of: For each rollout, which plan it runs.
        draw_of: For each rollout, which noise draw of ``batch`` it uses.
        start: The nominal start cell.
        noise: The noise model.
        batch: The noise draws.
        grid_size: Cells per side.
    """

    def __init__(self, plans, plan_of, draw_of, start, noise: NoiseConfig, batch: NoiseBatch, grid_size: int) -> None:
        plan_of = np.asarray(plan_of, dtype=np.int64)
        self.lengths = np.array([p.length for p in plans], dtype=np.int64)[plan_of]
        self.max_actions = int(self.lengths.max()) if len(plan_of) else 0
        commands = np.zeros((len(plans), self.max_actions), dtype=np.int64)
        for k, plan in enumerate(plans):
            if plan.length <= self.max_actions:  # longer plans are run by no rollout here
                commands[k, : plan.length] = plan.actions
        # all rollouts of all plans in one pass; a plan's targets hold once it has ended
        self.cells = target_cells(noise, batch.subset(draw_of), start, commands[plan_of], grid_size, self.lengths)

    def start_cells(self) -> np.ndarray:
        """Perturbed start cell of each rollout, (n, 2)."""
        return self.cells[:, 0]

    def targets(self, t: int, ids: np.ndarray, here: np.ndarray) -> np.ndarray:
        """Target cells of action t for rollouts ``ids`` (``here`` is ignored: open loop)."""
        return self.cells[ids, t + 1]

    def observe(self, ids: np.ndarray, cells: np.ndarray) -> None:
        """Open-loop policies do not look."""

    def running(self, t: int, ids: np.ndarray) -> np.ndarray:
        """Whether rollouts ``ids`` have an action t."""
        return self.lengths[ids] > t

    def actions_left(self, t: int, ids: np.ndarray) -> np.ndarray:
        """Actions rollouts ``ids`` still have after action t."""
        return self.lengths[ids] - (t + 1)


class ClosedLoopController:
    """Closed-loop policies: re-plan from the agent's physical cell before each action.

    Args:
        plans: One plan per candidate (its subgoals are pursued in order).
        plan_of: For each rollout, which plan it runs.
        draw_of: For each rollout, which noise draw of ``batch`` it uses.
        start: The nominal start cell.
        noise: The noise model.
        batch: The noise draws (``batch.horizon`` actions each).
        grid_size: Cells per side.
        horizon: The episode horizon in actions.
    """

    def __init__(self, plans, plan_of, draw_of, start, noise: NoiseConfig, batch: NoiseBatch, grid_size: int, horizon: int) -> None:
        if horizon > batch.horizon:
            raise ValueError(f"the noise draws cover {batch.horizon} actions, fewer than the horizon {horizon}")
        g = grid_size
        self.grid_size = g
        self.noise = noise
        self.horizon = horizon
        self.slip_u = batch.slip_u[draw_of]
        self.choice_u = batch.choice_u[draw_of]
        self._start = start_cells(noise, batch.subset(draw_of), start, g)
        self.progress = VisitProgress([[sg.cell.row * g + sg.cell.col for sg in p.subgoals] for p in plans], plan_of, g)
        self.table = first_move_table(g)
        self.max_actions = horizon

    def start_cells(self) -> np.ndarray:
        """Perturbed start cell of each rollout, (n, 2)."""
        return self._start

    def targets(self, t: int, ids: np.ndarray, here: np.ndarray) -> np.ndarray:
        """Target cells of action t: one executed move from the physical cell ``here``, (len(ids), 2)."""
        g = self.grid_size
        here_idx = here[:, 0] * g + here[:, 1]
        commanded = self.table[here_idx, self.progress.next_goal(ids)]
        commanded = np.where(commanded < 0, 0, commanded)  # only for finished rollouts, which do not run
        executed = slipped(self.noise.p_slip, commanded, self.slip_u[ids, t], self.choice_u[ids, t])
        return np.clip(here + ACTION_DELTAS[executed], 0, g - 1)

    def observe(self, ids: np.ndarray, cells: np.ndarray) -> None:
        """Track which of its own subgoals each rollout has reached."""
        self.progress.observe(ids, cells)

    def running(self, t: int, ids: np.ndarray) -> np.ndarray:
        """Whether rollouts ``ids`` act at step t: within the horizon and subgoals left."""
        return (t < self.horizon) & ~self.progress.complete(ids)

    def actions_left(self, t: int, ids: np.ndarray) -> np.ndarray:
        """Actions rollouts ``ids`` may still take after action t."""
        return np.full(len(ids), self.horizon - (t + 1), dtype=np.int64)


def make_controller(
    plans: Sequence[Plan],
    plan_of: np.ndarray,
    draw_of: np.ndarray,
    start: Cell,
    noise: NoiseConfig,
    batch: NoiseBatch,
    grid_size: int,
    closed_loop: bool,
    horizon: int,
):
    """The controller for rollouts ``(plan_of[i], draw_of[i])``."""
    if closed_loop:
        return ClosedLoopController(plans, plan_of, draw_of, start, noise, batch, grid_size, horizon)
    return OpenLoopController(plans, plan_of, draw_of, start, noise, batch, grid_size)

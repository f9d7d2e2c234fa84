"""The one rollout interface: a :class:`RolloutRequest` in, a :class:`RolloutResult` out.

A request asks: starting from the live state, if each policy is executed under each
noise regime on each draw of the noise, which of the judged task automata does the trace
satisfy? Every policy is scored on the same draws (common random numbers), and every
judge on the same rollouts. Every world model answers through :meth:`WorldModel.evaluate`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..config import NoiseConfig, check_int
from ..errors import ConfigError
from ..logic.automata import TaskAutomaton
from ..world.noise import NoiseBatch
from ..world.physics import Physics


@dataclass(frozen=True)
class OpenLoop:
    """The paper's policy: a fixed action sequence, each action one cell from the last target.

    Raises:
        ConfigError: If an action is not one of the four moves (0 .. 3).
    """

    actions: tuple[int, ...]

    def __post_init__(self) -> None:
        if not all(isinstance(a, (int, np.integer)) and not isinstance(a, bool) and 0 <= a < 4 for a in self.actions):
            raise ConfigError(f"an open-loop plan's actions must be moves 0 .. 3, got {self.actions}")


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Before each action, command the first move towards acceptance of ``automaton`` from the agent's physical cell.

    The policy ends when ``automaton`` accepts, or at the horizon.
    """

    automaton: TaskAutomaton

    @property
    def moves(self) -> np.ndarray:
        """Its move table (1, states, cells): the automaton's ``first_move``, one row for every action."""
        return self.automaton.first_move[None]


@dataclass(frozen=True, eq=False)
class MoveTable:
    """A time-indexed closed-loop policy: before action t, command ``moves[t, q, cell]`` from the agent's physical
    cell, ``q`` the state ``automaton`` has reached on the cells the agent passed through.

    Like :class:`ClosedLoop`, which is the table of one row ``automaton.first_move``, the policy ends when
    ``automaton`` accepts, or at the horizon. Beyond its last row the last row holds
    (:func:`~crux_mj.rollouts.rules.table_row`); an entry of -1 commands UP (:func:`~crux_mj.rollouts.rules.command`).

    Attributes:
        automaton: The policy's own task automaton: what it reads, and when it stops.
        moves: int64 (rows, automaton states, cells), each entry a move 0 .. 3 or -1; stored read-only.

    Raises:
        ConfigError: If the table's shape does not fit the automaton, or an entry is not -1 .. 3.
    """

    automaton: TaskAutomaton
    moves: np.ndarray

    def __post_init__(self) -> None:
        a, given = self.automaton, np.asarray(self.moves)
        want = (a.n_states, a.grid_size * a.grid_size)
        if given.ndim != 3 or given.shape[0] < 1 or given.shape[1:] != want or given.dtype.kind not in "iu":
            raise ConfigError(
                f"a move table for this automaton needs integers of shape (rows >= 1, {want[0]}, {want[1]}), "
                f"got {given.dtype} {given.shape}"
            )
        moves = np.array(given, dtype=np.int64)  # a copy the caller cannot change afterwards
        if not ((moves >= -1) & (moves < 4)).all():
            raise ConfigError("a move table's entries must be moves 0 .. 3, or -1 for none")
        moves.setflags(write=False)
        object.__setattr__(self, "moves", moves)


Policy = OpenLoop | ClosedLoop | MoveTable
#: The closed-loop policy kinds: a move table read from the agent's physical cell (they may share a request).
CLOSED_LOOP = (ClosedLoop, MoveTable)


@dataclass(frozen=True, eq=False)
class RolloutRequest:
    """Counterfactual rollouts to run.

    Attributes:
        physics: The live simulation: its arena, task and rollout model.
        base_state: The live state every rollout starts from (before its start perturbation).
        policies: One per candidate, all open loop (:class:`OpenLoop`) or all closed loop
            (:class:`ClosedLoop` and :class:`MoveTable`, which may be mixed).
        judges: The task automata each rollout's trace is judged against.
        regimes: The noise regimes.
        draws: The noise draws, one per rollout of each (policy, regime).
        horizon: Actions a closed-loop policy may take; open-loop plans must fit in it.
        keep: Keep the physics paths of the first ``keep`` draws of every (policy, regime).
        early_stop: Stop each rollout once its verdicts are final (outcomes are unchanged). The
            compiled world models do; the one-step reference always runs to the end.
    """

    physics: Physics
    base_state: np.ndarray
    policies: tuple[Policy, ...]
    judges: tuple[TaskAutomaton, ...]
    regimes: tuple[NoiseConfig, ...]
    draws: NoiseBatch
    horizon: int
    keep: int = 0
    early_stop: bool = True

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, 0)
        check_int("keep", self.keep, 0)
        for name in ("policies", "judges", "regimes"):
            if not isinstance(getattr(self, name), tuple) or not getattr(self, name):
                raise ConfigError(f"a rollout request needs a non-empty tuple of {name}")
        open_loop = [isinstance(p, OpenLoop) for p in self.policies]
        if not all(isinstance(p, (OpenLoop, *CLOSED_LOOP)) for p in self.policies) or len(set(open_loop)) != 1:
            raise ConfigError(
                "a rollout request's policies must be all OpenLoop or all ClosedLoop (ClosedLoop and MoveTable, "
                "both closed loop, may be mixed)"
            )
        if self.draws.horizon < self.horizon:
            raise ConfigError(
                f"the noise draws cover {self.draws.horizon} actions, fewer than the horizon {self.horizon}"
            )
        longest = max(len(p.actions) for p in self.policies) if not self.closed_loop else 0
        if longest > self.horizon:
            raise ConfigError(f"a plan of {longest} actions does not fit the horizon of {self.horizon}")
        g = self.physics.arena.grid_size
        automata = self.judges + tuple(p.automaton for p in self.policies if isinstance(p, CLOSED_LOOP))
        if any(a.grid_size != g for a in automata):
            raise ConfigError(f"every task automaton must be compiled for the {g}x{g} grid of the arena")
        if np.shape(self.base_state) != (self.physics.state_size(),):
            raise ConfigError(
                f"base_state must have shape ({self.physics.state_size()},), got {np.shape(self.base_state)}"
            )

    @property
    def closed_loop(self) -> bool:
        """Whether the policies are closed loop."""
        return isinstance(self.policies[0], CLOSED_LOOP)

    @functools.cached_property
    def limits(self) -> np.ndarray:
        """The actions after which each policy ends at the latest: its plan's length, or the horizon closed loop."""
        if self.closed_loop:
            return np.full(len(self.policies), self.horizon, dtype=np.int64)
        return np.array([len(p.actions) for p in self.policies], dtype=np.int64)

    @property
    def path_length(self) -> int:
        """Samples in a kept path of real physics: the start, then one per physics step of the longest policy."""
        return int(self.limits.max()) * self.physics.arena.steps_per_action + 1

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(policies, judges, regimes, draws)."""
        return len(self.policies), len(self.judges), len(self.regimes), self.draws.size


@dataclass(frozen=True, eq=False)
class RolloutResult:
    """What the rollouts gave.

    Attributes:
        success: Bool (policies, judges, regimes, draws): whether judge j holds on the rollout.
        steps: Physics steps simulated (0 for a world model without physics).
        paths: Agent (x, y) paths (policies, regimes, keep, samples, 2) of the kept draws, NaN
            after a rollout stopped; None when nothing was kept.
    """

    success: np.ndarray
    steps: int
    paths: np.ndarray | None = None

    def successes(self) -> np.ndarray:
        """Successful draws per (policy, judge, regime), int (policies, judges, regimes)."""
        return self.success.sum(axis=3)


class WorldModel(Protocol):
    """Where counterfactual rollouts run."""

    name: str

    def evaluate(self, request: RolloutRequest) -> RolloutResult:
        """Run every rollout of ``request``."""
        ...

    def close(self) -> None:
        """Release threads and buffers."""
        ...


def stack_tables(tables: Sequence[np.ndarray], fill: int | bool) -> np.ndarray:
    """Automaton tables of different state counts, padded along their first axis into one array."""
    width = max(t.shape[0] for t in tables)
    out = np.full((len(tables), width, *tables[0].shape[1:]), fill, dtype=tables[0].dtype)
    for i, t in enumerate(tables):
        out[i, : t.shape[0]] = t
    return out

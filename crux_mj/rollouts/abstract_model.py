"""The paper's abstract model, exactly: a policy's probability of meeting a task, with no sampling.

The abstract model is the paper's discrete gridworld as crux-mj's rules
(:mod:`crux_mj.rollouts.rules`) state it, with slip and start noise and nothing else:

* the start is the nominal start cell moved by an offset drawn uniformly from the L1 ball
  of radius ``start_radius``, clamped per axis (:func:`~crux_mj.rollouts.rules.start_cell`);
* before action t the policy commands a move (:func:`~crux_mj.rollouts.rules.command`): an
  open-loop plan's action t, or a closed-loop policy's move table entry for (row t, its own
  automaton's state, the agent's cell) (:func:`~crux_mj.rollouts.rules.table_row`);
* with probability ``p_slip`` one of the other three moves is executed instead, uniformly
  (:func:`~crux_mj.rollouts.rules.executed_move`), and the agent moves one cell, clamped at
  the walls (:func:`~crux_mj.world.grid.step_index`);
* every automaton reads the cell the agent enters, once per change (the stutter rule of
  :meth:`~crux_mj.logic.automata.TaskAutomaton.run`);
* an open-loop policy ends after its plan's last action, a closed-loop one when its own
  automaton accepts or at the horizon (:func:`~crux_mj.rollouts.rules.policy_over`), and a
  judge's verdict is whether it accepts then.

The model's state is (automaton states, cell), finitely many, so a policy's success is the
mass of a distribution over them propagated action by action (:func:`exact_success`), and
the best any policy can do within H actions is a finite-horizon dynamic programme over
(actions left, automaton state, cell) (:func:`optimal_policy`): the paper's M*_plan, as a
time-indexed :class:`~crux_mj.rollouts.request.MoveTable` that every world model executes.

This is what the ``grid`` world model samples, and, where the agent settles in its cell
after each action, what MuJoCo does too (``experiments/exact_vs_mujoco.py`` measures it). It
knows nothing of pushes or of gain, mass and damping spreads: it is a model to search and to
bound with, never a stand-in for MuJoCo's own outcomes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from ..config import NoiseConfig, check_int
from ..errors import ConfigError
from ..logic.automata import TaskAutomaton
from ..logic.planner import Plan
from ..world.grid import Cell, cell_index, index_cell, neighbour_table
from ..world.noise import l1_offsets
from .request import CLOSED_LOOP, MoveTable, Policy, RolloutRequest
from .rules import command, executed_move, start_cell, table_row

#: Values closer than this are a tie in :func:`optimal_policy`, broken by the stated order: float sums of
#: equal probabilities taken in different orders differ in their last bits, and a tie must not hang on that.
TIE = 1e-12


@dataclass(frozen=True)
class AbstractModel:
    """The abstract model of one arena, start and noise regime (module docstring).

    Attributes:
        grid_size: Cells per side.
        start: The nominal start cell, a row-major index.
        p_slip: Probability that a commanded move is replaced by one of the other three.
        start_radius: L1 radius of the start offset.

    Raises:
        ConfigError: If a field is out of range.
    """

    grid_size: int
    start: int
    p_slip: float
    start_radius: int

    def __post_init__(self) -> None:
        check_int("grid_size", self.grid_size, 2)
        check_int("start", self.start, 0, self.grid_size * self.grid_size - 1)
        NoiseConfig(self.p_slip, self.start_radius)  # the regime's own checks

    @classmethod
    def of(cls, grid_size: int, start: Cell | int, noise: NoiseConfig, physics_ignored: bool = False) -> AbstractModel:
        """The abstract model of ``noise`` from ``start`` on a ``grid_size`` grid: its slip and start noise.

        Args:
            physics_ignored: Accept a regime that pushes the agent or varies its dynamics, of which the
                model knows nothing (its slip and start noise are kept): a deliberate choice, stated by the caller.

        Raises:
            ConfigError: If the regime disturbs the physics and ``physics_ignored`` is not set.
        """
        if noise.needs_physics and not physics_ignored:
            raise ConfigError(
                "the abstract model knows slip and start noise only, not pushes or gain, mass and damping spreads; "
                "pass physics_ignored=True to model the regime without them"
            )
        index = cell_index(Cell(*start), grid_size) if isinstance(start, tuple) else int(start)
        return cls(grid_size, index, float(noise.p_slip), int(noise.start_radius))

    @property
    def n_cells(self) -> int:
        """Cells of the grid."""
        return self.grid_size * self.grid_size

    def start_distribution(self) -> np.ndarray:
        """The probability of each start cell (cells,): each of the L1 ball's offsets alike, clamped by
        :func:`~crux_mj.rollouts.rules.start_cell` (the uniform ``(i + 0.5) / n`` picks offset ``i``)."""
        offsets = l1_offsets(self.start_radius)
        n = len(offsets)
        out = np.zeros(self.n_cells)
        for i in range(n):
            out[start_cell(self.start, (i + 0.5) / n, offsets, n, self.grid_size)] += 1.0 / n
        return out

    def move_distribution(self) -> np.ndarray:
        """``P[commanded, executed]`` (4, 4), by :func:`~crux_mj.rollouts.rules.executed_move`: ``1 - p_slip`` on
        the commanded move, ``p_slip / 3`` on each other (the choice uniform ``(k + 0.5) / 3`` picks the k-th)."""
        p = self.p_slip
        out = np.zeros((4, 4))
        for a in range(4):
            out[a, executed_move(a, 1.0, 0.0, p)] += 1.0 - p  # slip_u 1.0 never slips
            for k in range(3):
                out[a, executed_move(a, 0.0, (k + 0.5) / 3.0, 1.0)] += p / 3.0
        return out


@functools.lru_cache(maxsize=1024)
def successors(automaton: TaskAutomaton) -> np.ndarray:
    """``next[q, c, m]`` (states, cells, 4): the state after the agent in cell ``c`` in state ``q`` executes move
    ``m``, by the stutter rule (a move into a wall reads nothing). Made once per automaton."""
    g = automaton.grid_size
    nbr = neighbour_table(g)
    out = np.empty((automaton.n_states, g * g, 4), dtype=np.int64)
    for q in range(automaton.n_states):
        for c in range(g * g):
            for m in range(4):
                out[q, c, m] = automaton.run((int(nbr[c, m]),), q, last=c)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=64)
def product_successors(automata: tuple[TaskAutomaton, ...]) -> np.ndarray:
    """``dest[s, m]`` (states, 4) over the product of ``automata`` and the cells, a state ``s`` numbered
    ``(q_1, ..., q_n, c)`` row-major: the state after executing move ``m``. Made once per tuple."""
    g = automata[0].grid_size
    nbr = neighbour_table(g)
    shape = tuple(a.n_states for a in automata) + (g * g,)
    index = np.indices(shape).reshape(len(shape), -1)  # (q_1 .. q_n, c) of every product state
    cells = index[-1]
    parts = [successors(a)[index[i][:, None], cells[:, None], np.arange(4)] for i, a in enumerate(automata)]
    dest = np.ravel_multi_index((*parts, nbr[cells]), shape)
    dest.setflags(write=False)
    return dest


@numba.njit(cache=True)
def advance_into(
    out: np.ndarray, mu: np.ndarray, dest: np.ndarray, entries: np.ndarray, closed: bool, moves: np.ndarray
) -> None:
    """Write into ``out`` the distribution after one action from ``mu`` (states,): state ``s`` commands
    ``command(closed, entries[s], entries[s])`` (a plan's action, or a move table's entry) and executes move
    ``m`` with probability ``moves[commanded, m]``, to ``dest[s, m]``. States in index order, moves in order,
    so the sums are the same on every run."""
    out[:] = 0.0
    for s in range(mu.shape[0]):
        w = mu[s]
        if w == 0.0:
            continue
        a = command(closed, entries[s], entries[s])
        for m in range(4):
            out[dest[s, m]] += w * moves[a, m]


def advance(mu: np.ndarray, dest: np.ndarray, entries: np.ndarray, closed: bool, moves: np.ndarray) -> np.ndarray:
    """The distribution after one action from ``mu`` (:func:`advance_into`)."""
    out = np.empty_like(mu)
    advance_into(out, mu, dest, np.ascontiguousarray(entries, dtype=np.int64), closed, moves)
    return out


def exact_success(model: AbstractModel, policy: Policy, judge: TaskAutomaton, horizon: int) -> float:
    """The probability, in ``model``, that ``judge`` accepts when ``policy`` ends (module docstring).

    Args:
        policy: An :class:`~crux_mj.rollouts.request.OpenLoop` plan, a
            :class:`~crux_mj.rollouts.request.ClosedLoop` automaton or a
            :class:`~crux_mj.rollouts.request.MoveTable`.
        horizon: Actions a closed-loop policy may take; an open-loop plan must fit in it.

    Raises:
        ConfigError: If a plan is longer than the horizon, or an automaton reads another grid.
    """
    check_int("horizon", horizon, 0)
    closed = isinstance(policy, CLOSED_LOOP)
    automata = (policy.automaton, judge) if closed else (judge,)
    if any(a.grid_size != model.grid_size for a in automata):
        raise ConfigError(f"every task automaton must be compiled for the {model.grid_size}x{model.grid_size} grid")
    if not closed and len(policy.actions) > horizon:
        raise ConfigError(f"a plan of {len(policy.actions)} actions does not fit the horizon of {horizon}")
    shape = tuple(a.n_states for a in automata) + (model.n_cells,)
    dest, moves = product_successors(automata), model.move_distribution()
    start = model.start_distribution()
    mu = np.zeros(shape)
    for c in np.flatnonzero(start):
        mu[(*(a.start(int(c)) for a in automata), c)] += start[c]
    mu = mu.reshape(-1)
    judged = np.broadcast_to(judge.accepting[(None,) * closed + (slice(None), None)], shape).reshape(-1)
    if not closed:
        for a in policy.actions:
            mu = advance(mu, dest, np.full(mu.shape, a, dtype=np.int64), False, moves)
        return float(mu[judged].sum())
    own_accepting = np.broadcast_to(policy.automaton.accepting[:, None, None], shape).reshape(-1)
    table = policy.moves
    success = 0.0
    for t in range(horizon):
        # the policy is over where its own automaton accepts: the judge's verdict is read there
        success += float(mu[own_accepting & judged].sum())
        mu = np.where(own_accepting, 0.0, mu)
        entries = np.broadcast_to(table[table_row(t, len(table))][:, None, :], shape).reshape(-1)
        mu = advance(mu, dest, np.ascontiguousarray(entries), True, moves)
    return success + float(mu[judged].sum())


def exact_successes(request: RolloutRequest) -> np.ndarray:
    """The probability of each (policy, judge, regime) of ``request`` in the abstract model, float (K, J, R): what
    the ``grid`` world model's success rates estimate. Its noise draws and live state are not read: the
    rollouts start in the nominal start cell, as the ``grid`` world model's do.

    Raises:
        ConfigError: If a regime pushes the agent or varies its dynamics.
    """
    g = request.physics.arena.grid_size
    models = [AbstractModel.of(g, request.physics.start_index, nz) for nz in request.regimes]
    out = np.empty(request.shape[:3])
    for k, p in enumerate(request.policies):
        for j, judge in enumerate(request.judges):
            for r, model in enumerate(models):
                out[k, j, r] = exact_success(model, p, judge, request.horizon)
    return out


@dataclass(frozen=True, eq=False)
class OptimalPolicy:
    """The best closed-loop policy for a task within a horizon in the abstract model (:func:`optimal_policy`).

    Attributes:
        value: V*, the probability that it meets the task from the model's start distribution.
        values: float (horizon + 1, states, cells): ``values[n, q, c]``, the probability that it meets the task
            with ``n`` actions left from cell ``c`` in state ``q`` (the state after reading ``c``).
        table: The policy: ``table.moves[t]`` is the move with ``horizon - t`` actions left.
    """

    value: float
    values: np.ndarray
    table: MoveTable


@numba.njit(cache=True)
def _backup(prev, dest, moves, accepting, first, values, chosen):
    """One step of the programme: from the values with n - 1 actions left (``prev``), those with n (``values``)
    and the move taken (``chosen``), over the flat (state, cell) states; ties within :data:`TIE` go to the
    automaton's first move, then UP, DOWN, LEFT, RIGHT."""
    q_value = np.empty(4)
    for s in range(prev.shape[0]):
        if accepting[s]:
            values[s], chosen[s] = 1.0, -1
            continue
        for a in range(4):
            v = 0.0
            for m in range(4):
                v += moves[a, m] * prev[dest[s, m]]
            q_value[a] = v
        best = q_value.max()
        pick = first[s] if first[s] >= 0 and q_value[first[s]] >= best - TIE else -1
        if pick < 0:
            for a in range(4):
                if q_value[a] >= best - TIE:
                    pick = a
                    break
        values[s], chosen[s] = q_value[pick], pick


@functools.lru_cache(maxsize=256)
def optimal_policy(model: AbstractModel, automaton: TaskAutomaton, horizon: int) -> OptimalPolicy:
    """M*_plan: the policy that maximises the probability that ``automaton`` accepts within ``horizon`` actions in
    ``model``, by dynamic programming over (actions left, automaton state, cell).

    It stops where the automaton accepts, like every closed-loop policy, which is optimal: a verdict
    met is kept by stopping. Among moves whose values tie (within :data:`TIE`) it takes the automaton's
    ``first_move``, then the first of UP, DOWN, LEFT, RIGHT; so where no move does better than another it
    commands what :class:`~crux_mj.rollouts.request.ClosedLoop` does. Each value is that of the move taken,
    so the table's exact success is V* (to rounding), within ``horizon * TIE`` of the supremum.

    Raises:
        ConfigError: If the automaton reads another grid.
    """
    check_int("horizon", horizon, 0)
    if automaton.grid_size != model.grid_size:
        raise ConfigError(f"the task automaton must be compiled for the {model.grid_size}x{model.grid_size} grid")
    q_n, c_n = automaton.n_states, model.n_cells
    dest, moves = product_successors((automaton,)), model.move_distribution()
    accepting = np.repeat(automaton.accepting, c_n)
    first = np.ascontiguousarray(automaton.first_move.reshape(-1))
    values = np.empty((horizon + 1, q_n * c_n))
    values[0] = accepting
    rows = max(horizon, 1)  # a table has a row at least (horizon 0: never read)
    chosen = np.empty((rows + 1, q_n * c_n), dtype=np.int64)
    chosen[0] = -1
    for n in range(1, rows + 1):
        prev = values[n - 1] if n <= horizon else values[0]
        out = np.empty(q_n * c_n)
        _backup(prev, dest, moves, accepting, first, out, chosen[n])
        if n <= horizon:
            values[n] = out
    values = values.reshape(horizon + 1, q_n, c_n)
    values.setflags(write=False)
    start = model.start_distribution()
    value = float(sum(start[c] * values[horizon, automaton.start(int(c)), c] for c in np.flatnonzero(start)))
    table = MoveTable(automaton, chosen[rows:0:-1].reshape(rows, q_n, c_n))
    return OptimalPolicy(value, values, table)


def _noise_free(table: MoveTable, row: int, state: int, cell: int, limit: int) -> list[tuple[int, int]]:
    """The (commanded move, cell entered) of each action a move table's policy makes without noise, from its
    automaton's state ``state`` in cell ``cell`` before action ``row``, until its automaton accepts or ``limit``
    actions are made: the table's entry (:func:`~crux_mj.rollouts.rules.command`), a move into a wall staying
    in the cell and reading nothing (the stutter rule)."""
    a, moves = table.automaton, table.moves
    nbr = neighbour_table(a.grid_size)
    out = []
    for t in range(row, row + limit):
        if a.accepting[state]:
            break
        move = command(True, 0, int(moves[table_row(t, len(moves)), state, cell]))
        nxt = int(nbr[cell, move])
        if nxt != cell:
            state, cell = int(a.delta[state, nxt]), nxt
        out.append((move, cell))
    return out


def table_cells(table: MoveTable, row: int, state: int, cell: int, limit: int) -> list[int]:
    """The cells (row-major indices) a move table's policy enters without noise, from its automaton's state
    ``state`` in cell ``cell`` before action ``row``, within ``limit`` actions (one per action, a wall's repeated)."""
    return [c for _, c in _noise_free(table, row, state, cell, limit)]


def table_plan(table: MoveTable, start: Cell, horizon: int) -> Plan:
    """The path a move table's policy takes without noise from the nominal ``start`` within ``horizon`` actions, as
    a :class:`~crux_mj.logic.planner.Plan` (its commanded moves and cells): what the noise-free rule of
    :mod:`crux_mj.agents.decision` reads, and what an episode shows as its plan."""
    g = table.automaton.grid_size
    here = cell_index(Cell(*start), g)
    steps = _noise_free(table, 0, table.automaton.start(here), here, horizon)
    return Plan(tuple(m for m, _ in steps), (Cell(*start), *(index_cell(c, g) for _, c in steps)))

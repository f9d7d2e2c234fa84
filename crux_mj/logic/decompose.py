"""Decompositions: other plans for the same task, which differ in robustness rather than in meaning.

A decomposition is a sequence of subgoals planned one after the other; each is an open-loop
plan of the same task automaton, and CRUX's rollouts judge it as any other candidate:

* ``tie:<rule>``: a shortest plan with another tie-break (:data:`~crux_mj.logic.planner.TIE_BREAKS`):
  horizontal moves first, or the path keeping away from the walls, or hugging them.
* ``localise:<corner>.<order>+<slack>``: first press into a corner, then the task. The walls
  are the slide joints' limits, so pressing against one clamps the agent whatever its
  perturbed start: ``|row − corner row| + radius`` vertical presses bring every start within
  the L1 ``radius`` to the corner's row, and as many horizontal ones to its column. ``order``
  is ``vh`` or ``hv`` (which wall first) or ``vhv`` / ``hvh`` (two more presses against the
  first wall, to undo a slip made while pressing the second); ``slack`` presses more of each,
  for slips made while pressing. From the corner, the rest is the shortest plan of the whole
  task: what the presses passed on the way depends on where the agent really started.
* ``revisit:<direction>``: after each step that advances the task, one step out in
  ``direction`` and back in, so that a path shifted by a slip the other way still enters the
  cell; a way to meet a goal under open-loop slip without knowing where the slip put the agent.

Plans longer than the horizon are left out: they cannot succeed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UnsatisfiableTaskError
from ..world.grid import Action, Cell, cell_index, neighbour_table
from .automata import TaskAutomaton
from .planner import TIE_BREAKS, Plan, plan

CORNERS = {"tl": (0, 0), "tr": (0, 1), "bl": (1, 0), "br": (1, 1)}  # (bottom?, right?)
ORDERS = ("vh", "hv", "vhv", "hvh")
SLACKS = (0, 1)
_OPPOSITE = {Action.UP: Action.DOWN, Action.DOWN: Action.UP, Action.LEFT: Action.RIGHT, Action.RIGHT: Action.LEFT}


@dataclass(frozen=True)
class Decomposition:
    """A named plan for a task (module docstring for the names)."""

    name: str
    plan: Plan


def decompositions(automaton: TaskAutomaton, start: Cell, radius: int, horizon: int) -> list[Decomposition]:
    """Every decomposition of the task from ``start`` that fits ``horizon``, distinct by actions, the base plan excluded.

    Args:
        radius: The start perturbation's L1 radius the localising presses must absorb.
    """
    base = plan(automaton, start)
    out: list[Decomposition] = []
    seen = {base.actions}

    def add(name: str, make) -> None:
        try:
            p = make()
        except UnsatisfiableTaskError:
            return
        if p.length <= horizon and p.actions not in seen:
            seen.add(p.actions)
            out.append(Decomposition(name, p))

    for rule in TIE_BREAKS[1:]:
        add(f"tie:{rule}", lambda rule=rule: plan(automaton, start, rule))
    for corner, (bottom, right) in CORNERS.items():
        for order in ORDERS:
            for slack in SLACKS:
                prefix = localising_presses(start, automaton.grid_size, radius, bottom, right, order, slack)
                add(
                    f"localise:{corner}.{order}+{slack}",
                    lambda prefix=prefix: plan(automaton, start, prefix=prefix, prefix_counts=False),
                )
    for direction in Action:
        add(f"revisit:{direction.name.lower()}", lambda d=direction: revisiting(automaton, start, int(d)))
    return out


def localising_presses(
    start: Cell, grid_size: int, radius: int, bottom: int, right: int, order: str, slack: int
) -> tuple[int, ...]:
    """Presses that bring every start within L1 ``radius`` of ``start`` into a corner (module docstring)."""
    row, col = start
    last = grid_size - 1
    rows = (last - max(row - radius, 0)) if bottom else min(row + radius, last)
    cols = (last - max(col - radius, 0)) if right else min(col + radius, last)
    v = (int(Action.DOWN if bottom else Action.UP),) * (rows + slack)
    h = (int(Action.RIGHT if right else Action.LEFT),) * (cols + slack)
    return {"vh": v + h, "hv": h + v, "vhv": v + h + v[:2], "hvh": h + v + h[:2]}[order]


def revisiting(automaton: TaskAutomaton, start: Cell, direction: int) -> Plan:
    """The shortest plan with, after each step that changes the automaton's state, a step out in ``direction``
    and back (where there is no wall that way)."""
    g = automaton.grid_size
    nbr = neighbour_table(g)
    prefix: tuple[int, ...] = ()
    while True:
        p = plan(automaton, start, prefix=prefix)
        states = _states(automaton, p)
        later = [i for i in range(len(prefix), p.length) if states[i + 1] != states[i]]
        if not later or len(prefix) > 4 * g * g:  # (a task whose state keeps changing: enough)
            return p
        i = later[0]
        here = cell_index(p.cells[i + 1], g)
        step = (direction, int(_OPPOSITE[Action(direction)])) if nbr[here, direction] != here else ()
        prefix = p.actions[: i + 1] + step


def _states(automaton: TaskAutomaton, p: Plan) -> np.ndarray:
    """The automaton's state after each cell of ``p``'s nominal path (the start included)."""
    g = automaton.grid_size
    cells = [cell_index(c, g) for c in p.cells]
    states = [automaton.start(cells[0])]
    for prev, c in zip(cells, cells[1:]):
        states.append(states[-1] if c == prev else int(automaton.delta[states[-1], c]))
    return np.array(states)

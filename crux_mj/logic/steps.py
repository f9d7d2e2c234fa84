"""Subgoal sequences as task automata: steps of objects in order, each step's objects in any order, some never entered.

A subgoal sequence ψ is ``steps`` and ``avoid``:

* ``steps = (("A",), ("B",), ("C",))`` is the ordered visit A, then B, then C;
* ``steps = (("A", "B"), ("C", "D"))`` is "A and B in any order, then C and D in any order",
  the tree-structured tasks of the paper's Theorem 2;
* ``avoid = ("D",)`` adds "never enter D" (``G !D``).

As LTLf (:func:`steps_formula`), a step is the disjunction over its orders of nested
eventualities, and each step's last visit is where the next step may begin::

    T_k = OR over orders (o_1 .. o_m) of S_k of  F(o_1 & F(o_2 & ... F(o_m & T_{k+1})))

with ``T_{n+1} = true`` (so the ordered visit is exactly :func:`~crux_mj.logic.formulas.ordered_visit`).

The automaton (:func:`steps_automaton`) is built directly, not by
:func:`~crux_mj.logic.automata.compile_task`: the formula of eight leaves in four steps has
more temporal operators than the compiler takes (:data:`~crux_mj.config.MAX_TEMPORAL`). Its
state is the step under way and the set of that step's objects already visited; a visit
adds its object, and a step complete hands the same position to the next (an eventuality
includes the present). Completing each step as early as possible is exact for this
formula: each ``T_{k+1}`` holds from a position if it holds from any later one. It is
tested equivalent to the compiled formula on every small case (tests/test_steps.py).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ..world.grid import cell_index
from .automata import Layout, TaskAutomaton
from .formulas import TRUE, Always, And, Eventually, Formula, Not, Or, Prop, conjunction

Steps = tuple[tuple[str, ...], ...]


def steps_formula(steps: Steps, avoid: Sequence[str] = ()) -> Formula:
    """ψ as an LTLf formula (module docstring); ``true`` for no steps and nothing avoided."""
    rest: Formula | None = None
    for step in reversed(steps):
        objects = tuple(dict.fromkeys(step))
        orders = [_chain(order, rest) for order in itertools.permutations(objects)] if objects else []
        if orders:
            rest = orders[0]
            for other in orders[1:]:
                rest = Or(rest, other)
    guards = [Always(Not(Prop(a))) for a in dict.fromkeys(avoid)]
    return conjunction(([rest] if rest is not None else []) + guards) if (rest or guards) else TRUE


def _chain(order: tuple[str, ...], then: Formula | None) -> Formula:
    """``F(o_1 & F(o_2 & ... F(o_m & then)))``, the last ``F o_m`` where nothing follows."""
    inner = then
    for name in reversed(order):
        inner = Eventually(Prop(name)) if inner is None else Eventually(And(Prop(name), inner))
    return inner


def steps_automaton(steps: Steps, avoid: Sequence[str], layout: Layout, grid_size: int) -> TaskAutomaton:
    """The task automaton of ψ over the cells of ``layout`` (module docstring); made once per arguments.

    Objects a step names that are not in the layout can never be visited, so such a step is never met.
    """
    return _build(tuple(tuple(s) for s in steps), tuple(avoid), tuple(layout), grid_size)


@lru_cache(maxsize=4096)
def _build(steps: Steps, avoid: tuple[str, ...], layout: Layout, grid_size: int) -> TaskAutomaton:
    sets = tuple(frozenset(s) for s in steps)
    avoided = frozenset(avoid)
    label = [None] * (grid_size * grid_size)  # the object in each cell, or None
    for name, cell in layout:
        label[cell_index(cell, grid_size)] = name
    letters = list(dict.fromkeys([None, *label]))
    dead = ("dead",)  # an avoided object entered: never accepted again

    def read(state, obj):
        if state == dead or obj in avoided:
            return dead
        k, seen = state
        while k < len(sets):
            seen = seen | (sets[k] & {obj})
            if seen != sets[k]:
                return (k, seen)
            k, seen = k + 1, frozenset()  # the next step may begin at the same position
        return (k, frozenset())

    start = (0, frozenset())
    states, rows, frontier = {start: 0}, {}, [start]
    while frontier:
        state = frontier.pop()
        rows[state] = []
        for obj in letters:
            nxt = read(state, obj)
            if nxt not in states:
                states[nxt] = len(states)
                frontier.append(nxt)
            rows[state].append(states[nxt])
    order = sorted(states, key=states.get)
    letter_of = np.array([letters.index(obj) for obj in label], dtype=np.int64)
    by_letter = np.array([rows[s] for s in order], dtype=np.int64)
    accepting = np.array([s != dead and s[0] == len(sets) for s in order])
    name = str(steps_formula(steps, avoid))
    return TaskAutomaton.build(name, grid_size, 0, by_letter[:, letter_of], accepting)

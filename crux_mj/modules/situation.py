"""What an agent's modules are given for one task: the task, the horizon, a log of data, and the truth kept aside.

The paper's agent reads an instruction ℓ and a log of interaction data D (Eqs. 8-11); its
ideal modules know what no agent knows, the true task φ* and the true environment M
(Eq. 12). A :class:`Situation` carries both, and each module reads only what it is
entitled to: a non-ideal module the instruction, the layout, the start, the horizon and D;
an ideal one also ``task.true_goal`` and ``truth``. That rule is kept by the modules
themselves (:mod:`crux_mj.modules.goal` and its siblings say which fields each reads), and
tested by running the non-ideal modules with the truth replaced.

A situation also remembers what its modules computed (:meth:`Situation.memo`), so the
sixteen hybrid agents of a diagnosis, which share most of their stages, compute each
interpretation, subgoal sequence, model and policy once.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from ..language.tasks import Task
from ..logic.automata import TaskAutomaton, compile_task
from ..logic.formulas import Formula
from ..rollouts.abstract_model import AbstractModel
from ..world.grid import cell_index
from .world_log import TransitionLog

T = TypeVar("T")


@dataclass(frozen=True, eq=False)
class Situation:
    """One task as an agent's modules meet it.

    Attributes:
        task: The layout, the nominal start and the instruction (its ``true_goal`` is φ*, for ideal modules only).
        horizon: Actions the agent may take.
        truth: The true environment M as the abstract model (slip and start noise), for ideal modules only.
        log: D, transitions observed in MuJoCo under the true regime, for a world model that learns
            (None: no data).
    """

    task: Task
    horizon: int
    truth: AbstractModel
    log: TransitionLog | None = None
    _memo: dict = field(default_factory=dict, repr=False)

    @property
    def grid_size(self) -> int:
        """Cells per side."""
        return self.task.grid_size

    @property
    def start_index(self) -> int:
        """The nominal start cell, row-major."""
        return cell_index(self.task.start, self.task.grid_size)

    def automaton(self, formula: Formula) -> TaskAutomaton:
        """``formula`` compiled over this task's layout (compiled once per process for a layout and formula).

        Raises:
            UnsatisfiableTaskError: If no trace satisfies it.
            InstructionError: If it names an object not in the arena.
        """
        return compile_task(formula, self.task.objects, self.task.grid_size)

    def memo(self, key: Hashable, make: Callable[[], T]) -> T:
        """``make()``, computed once per ``key`` for this situation."""
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def truth_goal(self) -> Any:
        """φ*'s automaton (for ideal modules and for judging)."""
        return self.automaton(self.task.true_goal)

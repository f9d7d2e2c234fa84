"""Tasks: a layout, the true goal (an LTLf formula) and the instruction the agents read; the paper's sampler."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..config import ArenaConfig, TaskConfig
from ..errors import ConfigError
from ..logic.formulas import Formula, ordered_visit, parse_formula
from ..world.grid import Cell
from ..world.layout import object_labels, sample_layout
from .speaker import Intent, phrase, sample_intent

#: Instruction templates; ``{seq}`` is the visit order joined by the template's joiner.
INSTRUCTION_TEMPLATES: tuple[tuple[str, str], ...] = (
    ("Please visit {seq}.", ", then "),
    ("Go to {seq}.", ", then "),
    ("Visit {seq}, in that order.", ", "),
    ("First reach {seq}.", ", after that "),
    ("Head to {seq}.", " and then "),
)


def render_instruction(order: tuple[str, ...], template_index: int) -> str:
    """Render the visit order with the chosen template."""
    template, joiner = INSTRUCTION_TEMPLATES[template_index % len(INSTRUCTION_TEMPLATES)]
    return template.format(seq=joiner.join(order))


@dataclass(frozen=True)
class Task:
    """One task.

    Attributes:
        grid_size: Cells per side of the grid the task lives on.
        objects: ``(label, cell)`` pairs at distinct cells.
        start: The agent's nominal start cell (holds no object).
        instruction: The natural-language instruction shown to the agents.
        true_goal: The true task phi*, which no agent sees (CRUX's oracle scoring excepted).
    """

    grid_size: int
    objects: tuple[tuple[str, Cell], ...]
    start: Cell
    instruction: str
    true_goal: Formula

    @property
    def object_cells(self) -> dict[str, Cell]:
        """Label -> cell."""
        return dict(self.objects)

    @property
    def labels(self) -> tuple[str, ...]:
        """The labels of the objects in the arena."""
        return tuple(label for label, _ in self.objects)

    def to_json(self) -> dict:
        """The task as plain data (:meth:`from_json` reads it back)."""
        return {
            "grid_size": self.grid_size,
            "objects": {label: list(cell) for label, cell in self.objects},
            "start": list(self.start),
            "instruction": self.instruction,
            "true_goal": str(self.true_goal),
        }

    @classmethod
    def from_json(cls, data: dict) -> Task:
        """The task :meth:`to_json` wrote."""
        return cls(
            grid_size=int(data["grid_size"]),
            objects=tuple((label, Cell(*cell)) for label, cell in data["objects"].items()),
            start=Cell(*data["start"]),
            instruction=data["instruction"],
            true_goal=parse_formula(data["true_goal"]),
        )


def pinned(task: Task, objects: Sequence[tuple[str, Cell]] | None = None, start: Cell | None = None) -> Task:
    """``task`` with its objects and / or its start pinned where a user says, checked.

    Args:
        objects: ``(label, (row, col))`` pairs, replacing the sampled layout.
        start: The nominal start cell.

    Raises:
        ConfigError: If a label is not one letter A-Z, a cell lies off the grid, two objects share
            a label or a cell, or the start holds an object.
    """
    g = task.grid_size
    if objects is not None:
        objects = tuple((label, _cell(f"object {label}", cell, g)) for label, cell in objects)
        for label, _ in objects:
            if not (isinstance(label, str) and len(label) == 1 and "A" <= label <= "Z"):
                raise ConfigError(f"an object's label is one letter A-Z, got {label!r}")
        if len({c for _, c in objects}) != len(objects) or len({lab for lab, _ in objects}) != len(objects):
            raise ConfigError(f"the objects need distinct labels at distinct cells, got {objects}")
        task = replace(task, objects=objects)
    if start is not None:
        task = replace(task, start=_cell("the start", start, g))
    taken = [label for label, cell in task.objects if cell == task.start]
    if taken:
        raise ConfigError(f"the start {tuple(task.start)} holds object {taken[0]}; choose a free start cell")
    return task


def _cell(what: str, value: object, grid_size: int) -> Cell:
    """``value`` as a cell of the grid."""
    try:
        row, col = value
        ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (row, col))
    except (TypeError, ValueError):
        ok = False
    if not ok or not (0 <= row < grid_size and 0 <= col < grid_size):
        raise ConfigError(f"{what} must be a (row, col) cell of the {grid_size}x{grid_size} grid, got {value!r}")
    return Cell(int(row), int(col))


def sample_task(arena: ArenaConfig, task_cfg: TaskConfig, rng: np.random.Generator) -> Task:
    """The paper's task: objects at distinct random cells, an empty start, a random visit order, a templated instruction.

    Args:
        arena: Grid size.
        task_cfg: Number of objects.
        rng: The only source of randomness.

    Raises:
        ConfigError: If the objects and the agent do not fit on the grid.
    """
    objects, start = sample_layout(arena, task_cfg, rng)
    labels = object_labels(task_cfg.n_objects)
    order = tuple(labels[i] for i in rng.permutation(task_cfg.n_objects))
    template_index = int(rng.integers(len(INSTRUCTION_TEMPLATES)))
    return Task(arena.grid_size, objects, start, render_instruction(order, template_index), ordered_visit(order))


def sample_spoken_task(arena: ArenaConfig, task_cfg: TaskConfig, rng: np.random.Generator) -> tuple[Task, Intent]:
    """A task of the speaker model (:mod:`crux_mj.language.speaker`): the paper's layout, an intent, and its phrasing.

    Raises:
        ConfigError: If the objects and the agent do not fit, or there are fewer than three objects.
    """
    if task_cfg.n_objects < 3:
        raise ConfigError(f"the speaker's intents need three objects, got {task_cfg.n_objects}")
    objects, start = sample_layout(arena, task_cfg, rng)
    intent = sample_intent(object_labels(task_cfg.n_objects), rng)
    return Task(arena.grid_size, objects, start, phrase(intent, rng), intent.goal), intent

"""Task sampling: objects at distinct cells, a start cell, a true goal and its instruction."""

from __future__ import annotations

import string
from dataclasses import dataclass

import numpy as np

from ..config import ArenaConfig, TaskConfig
from .grid import Cell

#: Instruction templates; ``{seq}`` is the visit order joined by the template's joiner.
INSTRUCTION_TEMPLATES: tuple[tuple[str, str], ...] = (
    ("Please visit {seq}.", ", then "),
    ("Go to {seq}.", ", then "),
    ("Visit {seq}, in that order.", ", "),
    ("First reach {seq}.", ", after that "),
    ("Head to {seq}.", " and then "),
)


def object_labels(n: int) -> tuple[str, ...]:
    """The first ``n`` labels: A, B, C, ..."""
    return tuple(string.ascii_uppercase[:n])


def render_instruction(order: tuple[str, ...], template_index: int) -> str:
    """Render the visit order with the chosen template."""
    template, joiner = INSTRUCTION_TEMPLATES[template_index % len(INSTRUCTION_TEMPLATES)]
    return template.format(seq=joiner.join(order))


@dataclass(frozen=True)
class Task:
    """One sampled task.

    Attributes:
        grid_size: Cells per side of the grid the task lives on.
        objects: ``(label, cell)`` pairs at distinct cells.
        start: The agent's nominal start cell (holds no object).
        true_order: The true visit order: the paper's phi* is the ordered visit of it.
        instruction: The natural-language instruction shown to the agents.
    """

    grid_size: int
    objects: tuple[tuple[str, Cell], ...]
    start: Cell
    true_order: tuple[str, ...]
    instruction: str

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
            "true_order": list(self.true_order),
            "instruction": self.instruction,
        }

    @classmethod
    def from_json(cls, data: dict) -> Task:
        """The task :meth:`to_json` wrote."""
        return cls(
            grid_size=int(data["grid_size"]),
            objects=tuple((label, Cell(*cell)) for label, cell in data["objects"].items()),
            start=Cell(*data["start"]),
            true_order=tuple(data["true_order"]),
            instruction=data["instruction"],
        )


def sample_task(arena: ArenaConfig, task_cfg: TaskConfig, rng: np.random.Generator) -> Task:
    """Sample objects at distinct random cells, an empty start, a random order and an instruction.

    Args:
        arena: Grid size.
        task_cfg: Number of objects.
        rng: The only source of randomness.

    Raises:
        ConfigError: If the objects and the agent do not fit on the grid.
    """
    task_cfg.check_fits(arena)
    g = arena.grid_size
    n = task_cfg.n_objects
    picks = rng.choice(g * g, size=n + 1, replace=False)
    cells = [Cell(int(i) // g, int(i) % g) for i in picks]
    labels = object_labels(n)
    order = tuple(labels[i] for i in rng.permutation(n))
    template_index = int(rng.integers(len(INSTRUCTION_TEMPLATES)))
    return Task(
        grid_size=g,
        objects=tuple(zip(labels, cells[:n])),
        start=cells[n],
        true_order=order,
        instruction=render_instruction(order, template_index),
    )

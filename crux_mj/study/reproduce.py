"""``crux-mj reproduce``: the paper's Section 5 protocol (:mod:`crux_mj.study.protocol`) into a results folder."""

from __future__ import annotations

from pathlib import Path

from .protocol import ReproduceConfig, TaskOutcome, run_task
from .report import write_reports
from .runner import Study, run_study


def run_reproduction(cfg: ReproduceConfig, out: Path, **options) -> dict:
    """Run (or continue) a reproduction into ``out`` and write every report file.

    ``options`` are those of :func:`~crux_mj.study.runner.run_study` (``resume``, ``force``,
    ``workers``, ``progress``, ``stop_after``).

    Returns:
        The timing figures, also stored in ``config.json``.
    """
    return run_study(Study("reproduce", cfg, run_task, TaskOutcome.from_json, write_reports), out, **options)

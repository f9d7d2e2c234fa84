"""Running a study of many tasks into a results folder: task by task, resumable, locked, reported at the end.

Each finished task is appended as one JSON line to ``tasks.jsonl`` and flushed, so an
interrupted run loses at most the tasks in flight; ``--resume`` continues after the
last complete line. The first tasks' episodes are recorded as they run, from the
rollouts they ran; tables and figures are made from ``tasks.jsonl`` at the end. A
backend (:mod:`~crux_mj.study.backends`) runs the tasks, here or on a Ray cluster, and
hands them back in task order, so that this loop alone writes results. A study
(:class:`Study`) says how one task runs, how its line reads back and how the reports are written.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError, OutputPathError, ResultsMismatchError
from ..io.episode_recording import record_episode
from ..io.files import dumps, write_atomic
from ..rollouts.request import WorldModel
from .backends import make_backend
from .protocol import StudyConfig, TaskRun

TASKS_FILE = "tasks.jsonl"
CONFIG_FILE = "config.json"
LOCK_FILE = ".crux-mj.lock"
EPISODES_FOLDER = "episodes"


@dataclass(frozen=True)
class Study:
    """A study: its parameters, how a task runs, how a task's line reads back, and how the reports are written."""

    name: str
    cfg: StudyConfig
    run_task: Callable[[StudyConfig, int, WorldModel], TaskRun]
    read_outcome: Callable[[dict], Any]
    write_reports: Callable[[Path, StudyConfig, list], Any]


# ---- the results folder -------------------------------------------------------------


def prepare_output(out: Path, study: Study, resume: bool, force: bool, ignore: tuple[str, ...] = ()) -> list:
    """Check the folder and return the tasks already finished (when resuming).

    Files named in ``ignore`` do not count as results.

    Raises:
        OutputPathError: If the folder cannot be used, or holds results and neither
            ``resume`` nor ``force`` was given.
        ResultsMismatchError: If resuming results made with other parameters.
    """
    out = Path(out)
    if not os.access(out, os.W_OK):
        raise OutputPathError(f"cannot write into {out}")
    nonempty = any(p.name not in ignore for p in out.iterdir())
    if nonempty and not (resume or force):
        raise OutputPathError(f"{out} already holds results; pass --resume to continue them or --force to replace them")
    if force and not resume:
        remove_results(out)
        return []
    config_path = out / CONFIG_FILE
    if not config_path.exists() and (out / TASKS_FILE).exists() and (out / TASKS_FILE).stat().st_size:
        raise ResultsMismatchError(
            f"{out} holds {TASKS_FILE} but no {CONFIG_FILE}, so its parameters are unknown; use --force to start again"
        )
    if config_path.exists():
        try:
            saved = json.loads(config_path.read_text())
        except json.JSONDecodeError:
            raise ResultsMismatchError(f"{config_path} is not valid JSON; use --force to start again") from None
        if saved.get("fingerprint") != study.cfg.fingerprint():
            raise ResultsMismatchError(
                f"{out} holds results of other parameters (fingerprint {saved.get('fingerprint')} vs "
                f"{study.cfg.fingerprint()}); use the same options, another folder, or --force"
            )
    return [study.read_outcome(row) for row in read_tasks(out / TASKS_FILE, repair=True)]


#: What a study writes into its folder, and what ``--force`` removes: nothing else in the folder is touched.
RESULT_SUFFIXES = (".json", ".jsonl", ".csv", ".md", ".png", ".rrd")


def remove_results(out: Path) -> None:
    """Remove what a study wrote into ``out`` (files of :data:`RESULT_SUFFIXES`, and ``episodes/``'s recordings),
    so that nothing stale looks current after a forced run."""
    for path in [*out.iterdir(), *((out / EPISODES_FOLDER).glob("*.rrd"))]:
        if path.is_file() and path.suffix in RESULT_SUFFIXES:
            path.unlink()


def _ensure_folder(out: Path) -> None:
    """Create the results folder if its parent exists.

    Raises:
        OutputPathError: If ``out`` is a file, its parent folder is missing, or it cannot be made
            (a name too long for the file system, a read-only folder).
    """
    try:
        if out.exists() and not out.is_dir():
            raise OutputPathError(f"{out} exists and is not a folder")
        if not out.exists():
            parent = out.parent if str(out.parent) else Path(".")
            if not parent.is_dir():
                raise OutputPathError(f"cannot create {out}: folder {parent} does not exist")
            out.mkdir()
    except OSError as exc:
        raise OutputPathError(f"cannot create {out}: {exc.strerror or exc}") from None


def read_tasks(path: Path, repair: bool = False) -> list[dict]:
    """Complete task lines of ``tasks.jsonl``, in file order.

    Reading stops at the first line that is not a complete JSON object (a run killed
    mid-write leaves one at the end); with ``repair`` the file is cut there, so
    appending continues on a clean line. Tasks after a damaged line are recomputed,
    which gives the same lines again.
    """
    if not path.exists():
        return []
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    done, good_bytes = [], 0
    for i, line in enumerate(lines):
        if not line:
            continue
        complete = i < len(lines) - 1  # followed by a newline
        try:
            row = json.loads(line) if complete else None
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict):
            break
        if row.get("task") != len(done):
            raise ResultsMismatchError(f"{path} line {i + 1}: expected task {len(done)}, found {row.get('task')}")
        done.append(row)
        good_bytes += len(line) + 1
    if repair and good_bytes != len(raw):
        with open(path, "r+b") as f:
            f.truncate(good_bytes)
    return done


def run_study(
    study: Study,
    out: Path,
    resume: bool = False,
    force: bool = False,
    workers: int | None = None,
    progress: bool = True,
    stop_after: int | None = None,
    backend: str = "local",
    address: str | None = None,
) -> dict:
    """Run (or continue) a study into ``out`` and write every report file.

    Args:
        study: What to run.
        out: Results folder.
        resume: Continue the finished tasks found in ``out``.
        force: Replace results found in ``out``.
        workers: Rollout threads of each engine (results do not depend on it); default all cores, or 1 per Ray worker.
        progress: Show a progress bar on stderr.
        stop_after: Stop after this many new tasks without writing reports (simulates an interruption).
        backend: Where tasks run: ``local`` (this process) or ``ray`` (see :mod:`crux_mj.study.backends`).
        address: With ``ray``, the cluster to connect to; default a local instance started for this run.

    Returns:
        The timing figures, also stored in ``config.json``.
    """
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    task_backend = make_backend(backend, workers, address)  # a bad choice fails before the folder is touched
    out = Path(out)
    with _folder_lock(out, study, resume, force) as done:
        return _run_locked(study, out, done, task_backend, progress, stop_after)


def _run_locked(study: Study, out: Path, done: list, backend, progress: bool, stop_after: int | None) -> dict:
    cfg = study.cfg
    write_atomic(out / CONFIG_FILE, dumps({"fingerprint": cfg.fingerprint(), "config": cfg.to_json()}))
    (out / EPISODES_FOLDER).mkdir(exist_ok=True)
    start = time.perf_counter()
    steps, rollouts, new_tasks = 0, 0, 0
    end = cfg.tasks if stop_after is None else min(cfg.tasks, len(done) + stop_after)
    indices = range(len(done), end)
    bar = _progress_bar(study.name, cfg.tasks, len(done), progress)
    try:
        with (
            open(out / TASKS_FILE, "a", encoding="utf-8") as f,
            contextlib.closing(backend.runs(study, indices)) as runs,
        ):
            for index, run in zip(indices, runs, strict=True):
                for regime, episode in run.episodes:  # before the task's line: a finished task has its recordings
                    record_episode(
                        episode, out / EPISODES_FOLDER / f"task{index:03d}_{regime}_{episode.decision.agent}.rrd"
                    )
                f.write(json.dumps(run.outcome.to_json(), separators=(",", ":")) + "\n")
                f.flush()
                os.fsync(f.fileno())
                done.append(run.outcome)
                steps, rollouts, new_tasks = steps + run.steps, rollouts + run.rollouts, new_tasks + 1
                bar.update(1)
    finally:
        bar.close()
    if end < cfg.tasks:
        return {}
    wall = time.perf_counter() - start
    timing = {
        "backend": backend.name,
        "wall_time_s": wall,
        "tasks_run_now": new_tasks,
        "rollouts_run_now": rollouts,
        "rollouts_per_s": rollouts / wall if wall > 0 else None,
        "physics_steps_per_s": steps / wall if wall > 0 and steps else None,
        "workers": backend.workers,
    }
    report_start = time.perf_counter()
    study.write_reports(out, cfg, done)
    timing["report_time_s"] = time.perf_counter() - report_start
    write_atomic(
        out / CONFIG_FILE, dumps({"fingerprint": cfg.fingerprint(), "config": cfg.to_json(), "timing": timing})
    )
    return timing


@contextlib.contextmanager
def _folder_lock(out: Path, study: Study, resume: bool, force: bool):
    """Prepare ``out`` and hold an exclusive lock on it, so two runs never append to one folder.

    The lock is an ``flock`` on a file in the folder: the kernel drops it when the
    process ends, however it ends, so a killed run never leaves a stale lock.
    """
    _ensure_folder(out)
    try:
        handle = open(out / LOCK_FILE, "a")
    except OSError as exc:
        raise OutputPathError(f"cannot write into {out}: {exc.strerror}") from None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputPathError(
                f"another crux-mj run is writing into {out}; wait for it or choose another folder"
            ) from None
        try:
            yield prepare_output(out, study, resume, force, ignore=(LOCK_FILE,))
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(name: str, total: int, initial: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="task", desc=name, dynamic_ncols=True, smoothing=0.1)

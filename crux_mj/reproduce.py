"""``crux-mj reproduce``: the paper's Section 5 protocol, task by task, resumable.

For every task i (its streams are child i of the run's root seed) and every noise
regime, both agents decide, their policies are executed once in the clean live
simulation (clean success), and *all* K candidates are scored on M fresh evaluation
rollouts under the regime's noise, which are not the ones CRUX chose with. From
those the per-task robust success of the baseline (the base candidate, which is the
baseline's plan) and of CRUX (its chosen candidate) follow on the same noise draws
(common random numbers), and so does the regret of Theorem 3.

Each finished task is appended as one JSON line to ``tasks.jsonl`` and flushed, so an
interrupted run loses at most the task in flight; ``--resume`` continues after the
last complete line. Tables, figures and recordings are made from that file.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .agents import crux_decision, crux_plans, decide_baseline
from .config import MAX_ROLLOUTS, AgentConfig, ArenaConfig, NoiseConfig, RunConfig, TaskConfig, check_int, noise_preset
from .engine import WORLD_MODELS, WorldModel, evaluate_many, make_world_model
from .episode import execute
from .errors import ConfigError, OutputPathError, ResultsMismatchError
from .files import dumps, write_atomic
from .noise import draw_noise_batch
from .physics import Physics
from .report import write_reports
from .seeding import STREAM_CANDIDATES, STREAM_EVALUATION, STREAM_SELECTION, STREAM_TASK, child, generator, root
from .tasks import sample_task

TASKS_FILE = "tasks.jsonl"
CONFIG_FILE = "config.json"
LOCK_FILE = ".crux-mj.lock"
SWEEP_P_SLIPS = (0.0, 0.1, 0.2, 0.3, 0.4)
#: Largest task count of one run (a safeguard against typos; the default is 500).
MAX_TASKS = 1_000_000


@dataclass(frozen=True)
class ReproduceConfig:
    """Everything a reproduction run depends on.

    Attributes:
        tasks: Independently sampled tasks (shared by all regimes: common random numbers).
        selection_rollouts: N, CRUX's counterfactual rollouts per candidate.
        eval_rollouts: M, fresh rollouts per task that estimate robust success.
        candidates: K, CRUX's candidate cap.
        delta: Theorem 3's delta.
        seed: The root seed.
        n_objects: Objects per task.
        grid_size: Cells per side.
        moderate: The "moderate" regime of Table 1.
        more: The "more noise" regime of Table 1.
        sweep_start_radius: Start radius held fixed in the Table 2 sweep.
        sweep_p_slips: The p_slip values of Table 2.
        world_model: Where all rollouts run (``mujoco`` unless asked otherwise).
        episodes_recorded: Tasks whose episodes are written as ``.rrd`` (per agent and Table 1 regime).
        closed_loop_extension: Also score the baseline's plan executed closed loop
            (re-planned from the physical cell before every action) on the same fresh draws.
    """

    tasks: int = 500
    selection_rollouts: int = 200
    eval_rollouts: int = 200
    candidates: int = 8
    delta: float = 0.05
    seed: int = 0
    n_objects: int = 3
    grid_size: int = 6
    moderate: NoiseConfig = field(default_factory=lambda: noise_preset("moderate"))
    more: NoiseConfig = field(default_factory=lambda: noise_preset("more"))
    sweep_start_radius: int = 2
    sweep_p_slips: tuple[float, ...] = SWEEP_P_SLIPS
    world_model: str = "mujoco"
    episodes_recorded: int = 2
    closed_loop_extension: bool = True

    def __post_init__(self) -> None:
        check_int("tasks", self.tasks, 1, MAX_TASKS)
        check_int("eval_rollouts (M)", self.eval_rollouts, 1, MAX_ROLLOUTS)
        check_int("episodes_recorded", self.episodes_recorded, 0)
        check_int("seed", self.seed, 0)
        if not isinstance(self.closed_loop_extension, bool):
            raise ConfigError(f"closed_loop_extension must be true or false, got {self.closed_loop_extension!r}")
        if self.world_model not in WORLD_MODELS:
            raise ConfigError(f"unknown world model {self.world_model!r}; choose one of: {', '.join(WORLD_MODELS)}")
        for name in ("moderate", "more"):
            if not isinstance(getattr(self, name), NoiseConfig):
                raise ConfigError(f"{name} must be a noise regime with p_slip and start_radius")
        NoiseConfig(0.0, self.sweep_start_radius)  # validates the radius
        if not isinstance(self.sweep_p_slips, tuple) or not self.sweep_p_slips:
            raise ConfigError("sweep_p_slips must be a non-empty list of probabilities")
        for p in self.sweep_p_slips:
            NoiseConfig(p, self.sweep_start_radius)
            if abs(p * 100 - round(p * 100)) > 1e-9:
                raise ConfigError(f"sweep_p_slips must be whole percentages (0.05, 0.1, ...), got {p}")
        if len({round(p * 100) for p in self.sweep_p_slips}) != len(self.sweep_p_slips):
            raise ConfigError(f"sweep_p_slips must be distinct, got {list(self.sweep_p_slips)}")
        self.agent_config()  # validates K, N, delta
        self.task_config().check_fits(self.arena_config())

    @classmethod
    def quick(cls, **overrides) -> "ReproduceConfig":
        """A small budget for smoke tests (well under a minute)."""
        base = dict(tasks=16, selection_rollouts=40, eval_rollouts=40, episodes_recorded=1)
        base.update(overrides)
        return cls(**base)

    def arena_config(self) -> ArenaConfig:
        """The arena."""
        return ArenaConfig(grid_size=self.grid_size)

    def task_config(self) -> TaskConfig:
        """How tasks are sampled."""
        return TaskConfig(n_objects=self.n_objects)

    def agent_config(self) -> AgentConfig:
        """CRUX's budget."""
        return AgentConfig(max_candidates=self.candidates, rollouts=self.selection_rollouts, delta=self.delta)

    def run_config(self, noise: NoiseConfig) -> RunConfig:
        """The episode configuration of this run under ``noise``."""
        return RunConfig(arena=self.arena_config(), task=self.task_config(), noise=noise, agent=self.agent_config())

    def regimes(self) -> dict[str, NoiseConfig]:
        """Every regime by name: Table 1's two, then the sweep points ``sweep_<p>``."""
        out = {"moderate": self.moderate, "more": self.more}
        for p in self.sweep_p_slips:
            out[f"sweep_{p:.2f}"] = NoiseConfig(p, self.sweep_start_radius)
        return out

    def to_json(self) -> dict:
        """All parameters as plain data."""
        d = asdict(self)
        d["sweep_p_slips"] = list(self.sweep_p_slips)
        return d

    def fingerprint(self) -> str:
        """A hash of the parameters; a resumed run must match it."""
        blob = json.dumps(self.to_json(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass(frozen=True)
class RegimeOutcome:
    """One task under one regime."""

    baseline_clean: bool
    crux_clean: bool
    chosen: int
    chosen_origin: str
    selection_successes: tuple[int, ...]
    fresh_successes: tuple[int, ...]
    closed_loop_successes: int | None

    def to_json(self) -> dict:
        """Plain data."""
        return {
            "closed_loop_successes": self.closed_loop_successes,
            "baseline_clean": self.baseline_clean,
            "crux_clean": self.crux_clean,
            "chosen": self.chosen,
            "chosen_origin": self.chosen_origin,
            "selection_successes": list(self.selection_successes),
            "fresh_successes": list(self.fresh_successes),
        }


def run_task(cfg: ReproduceConfig, index: int, world_model: WorldModel) -> dict:
    """Run task ``index`` under every regime; returns its JSON line as a dict."""
    arena, task_cfg, agent_cfg = cfg.arena_config(), cfg.task_config(), cfg.agent_config()
    horizon = task_cfg.horizon(arena)
    streams = child(root(cfg.seed), index)
    task = sample_task(arena, task_cfg, generator(streams, STREAM_TASK))
    physics = Physics(arena, task)
    base_state = physics.get_state()
    baseline = decide_baseline(physics, horizon)
    selection = draw_noise_batch(child(streams, STREAM_SELECTION), cfg.selection_rollouts, horizon)
    fresh = draw_noise_batch(child(streams, STREAM_EVALUATION), cfg.eval_rollouts, horizon)
    clean_cache: dict[tuple[int, ...], bool] = {}

    def clean_success(plan) -> bool:
        if plan.actions not in clean_cache:
            physics.set_state(base_state)
            clean_cache[plan.actions] = execute(physics, cfg.run_config(NoiseConfig()), plan, np.random.default_rng(0)).success
            physics.set_state(base_state)
        return clean_cache[plan.actions]

    # All regimes at once: the engine simulates a draw's regimes together while their
    # physics agrees (results are those of one evaluation per regime).
    candidates, plans = crux_plans(physics, agent_cfg, generator(streams, STREAM_CANDIDATES), horizon)
    if plans[0].actions != baseline.chosen.plan.actions:
        raise AssertionError("the base candidate must be the baseline's plan")
    named = cfg.regimes()
    noises = list(named.values())
    runs = [(noise, selection) for noise in noises] + [(noise, fresh) for noise in noises]
    scored = evaluate_many(world_model, physics, base_state, plans, task.true_order, runs)
    closed = [None] * len(noises)
    if cfg.closed_loop_extension:
        fresh_runs = [(noise, fresh) for noise in noises]
        closed_ok = evaluate_many(world_model, physics, base_state, plans[:1], task.true_order, fresh_runs, closed_loop=True)
        closed = [int(ok.sum()) for ok in closed_ok]
    regimes = {}
    for i, name in enumerate(named):
        crux = crux_decision(candidates, plans, scored[i], agent_cfg)
        ok = scored[len(noises) + i]
        regimes[name] = RegimeOutcome(
            baseline_clean=clean_success(baseline.chosen.plan),
            crux_clean=clean_success(crux.chosen.plan),
            chosen=crux.chosen_index,
            chosen_origin=crux.chosen.candidate.origin,
            selection_successes=tuple(s.successes for s in crux.scores),
            fresh_successes=tuple(int(v) for v in ok.sum(axis=1)),
            closed_loop_successes=closed[i],
        ).to_json()
    return {
        "task": index,
        "instruction": task.instruction,
        "true_goal": list(task.true_order),
        "n_candidates": len(plans),
        "regimes": regimes,
    }


def load_config_file(path: str | Path | None, quick: bool = False, overrides: dict | None = None) -> ReproduceConfig:
    """Build a :class:`ReproduceConfig` from an optional JSON file, the quick preset and overrides.

    Precedence: defaults (or the quick budget) < file < overrides that are not None.

    Raises:
        ConfigError: If the file is missing, is not valid JSON, or holds unknown or invalid fields.
    """
    values: dict = {}
    if path is not None:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
        try:
            values = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"config file {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
        if not isinstance(values, dict):
            raise ConfigError(f"config file {path} must hold a JSON object of ReproduceConfig fields")
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    known = set(ReproduceConfig.__dataclass_fields__)
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown config field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    for key in ("moderate", "more"):
        if key in values:
            v = values[key]
            if not isinstance(v, dict) or set(v) != {"p_slip", "start_radius"}:
                raise ConfigError(f"{key} must be an object with exactly p_slip and start_radius")
            values[key] = NoiseConfig(**v)
    if "sweep_p_slips" in values:
        if not isinstance(values["sweep_p_slips"], list):
            raise ConfigError("sweep_p_slips must be a list of probabilities, e.g. [0.0, 0.1, 0.2]")
        values["sweep_p_slips"] = tuple(values["sweep_p_slips"])
    try:
        return ReproduceConfig.quick(**values) if quick else ReproduceConfig(**values)
    except TypeError as exc:
        raise ConfigError(f"invalid config: {exc}") from None


# ---- the results folder -------------------------------------------------------------


def prepare_output(out: Path, cfg: ReproduceConfig, resume: bool, force: bool, ignore: tuple[str, ...] = ()) -> list[dict]:
    """Check the folder and return the tasks already finished (when resuming).

    Files named in ``ignore`` do not count as results.

    Raises:
        OutputPathError: If the folder cannot be used, or holds results and neither
            ``resume`` nor ``force`` was given.
        ResultsMismatchError: If resuming results made with other parameters.
    """
    out = Path(out)
    _ensure_folder(out)
    if not os.access(out, os.W_OK):
        raise OutputPathError(f"cannot write into {out}")
    nonempty = any(p.name not in ignore for p in out.iterdir())
    if nonempty and not (resume or force):
        raise OutputPathError(f"{out} already holds results; pass --resume to continue them or --force to replace them")
    if force and not resume:
        for name in (TASKS_FILE, CONFIG_FILE):
            (out / name).unlink(missing_ok=True)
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
        if saved.get("fingerprint") != cfg.fingerprint():
            raise ResultsMismatchError(
                f"{out} holds results of other parameters (fingerprint {saved.get('fingerprint')} vs "
                f"{cfg.fingerprint()}); use the same options, another folder, or --force"
            )
    return read_tasks(out / TASKS_FILE, repair=True)


def _ensure_folder(out: Path) -> None:
    """Create the results folder if its parent exists.

    Raises:
        OutputPathError: If ``out`` is a file, or its parent folder is missing.
    """
    if out.exists() and not out.is_dir():
        raise OutputPathError(f"{out} exists and is not a folder")
    if not out.exists():
        parent = out.parent if str(out.parent) else Path(".")
        if not parent.is_dir():
            raise OutputPathError(f"cannot create {out}: folder {parent} does not exist")
        try:
            out.mkdir()
        except OSError as exc:
            raise OutputPathError(f"cannot create {out}: {exc.strerror}") from None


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


def run_reproduction(
    cfg: ReproduceConfig,
    out: Path,
    resume: bool = False,
    force: bool = False,
    workers: int | None = None,
    progress: bool = True,
    stop_after: int | None = None,
) -> dict:
    """Run (or continue) a reproduction into ``out`` and write every report file.

    Args:
        cfg: Parameters.
        out: Results folder.
        resume: Continue the finished tasks found in ``out``.
        force: Replace results found in ``out``.
        workers: Rollout threads, default all cores (results do not depend on it).
        progress: Show a progress bar on stderr.
        stop_after: Stop after this many new tasks without writing reports (simulates an interruption).

    Returns:
        The timing figures, also stored in ``config.json``.
    """
    workers = workers if workers is not None else max(1, os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    out = Path(out)
    with _folder_lock(out, cfg, resume, force) as done:
        return _run_locked(cfg, out, done, workers, progress, stop_after)


def _run_locked(cfg: ReproduceConfig, out: Path, done: list[dict], workers: int, progress: bool, stop_after: int | None) -> dict:
    write_atomic(out / CONFIG_FILE, dumps({"fingerprint": cfg.fingerprint(), "config": cfg.to_json()}))
    world_model = make_world_model(cfg.world_model, nthread=workers)
    start = time.perf_counter()
    steps_before = getattr(world_model, "steps_simulated", 0)
    new_tasks = 0
    bar = _progress_bar(cfg.tasks, len(done), progress)
    try:
        with open(out / TASKS_FILE, "a", encoding="utf-8") as f:
            for index in range(len(done), cfg.tasks):
                if stop_after is not None and new_tasks >= stop_after:
                    return {}
                row = run_task(cfg, index, world_model)
                f.write(json.dumps(row, separators=(",", ":")) + "\n")
                f.flush()
                os.fsync(f.fileno())
                done.append(row)
                new_tasks += 1
                bar.update(1)
    finally:
        bar.close()
        steps = getattr(world_model, "steps_simulated", 0) - steps_before
        world_model.close()
    wall = time.perf_counter() - start
    n_regimes = len(cfg.regimes())
    rollouts = new_tasks * n_regimes * (done[0]["n_candidates"] if done else 0) * (cfg.selection_rollouts + cfg.eval_rollouts)
    timing = {
        "wall_time_s": wall,
        "tasks_run_now": new_tasks,
        "rollouts_run_now": rollouts,
        "rollouts_per_s": rollouts / wall if wall > 0 else None,
        "physics_steps_per_s": steps / wall if wall > 0 and steps else None,
        "workers": workers,
    }
    report_start = time.perf_counter()
    write_reports(out, cfg, done)
    timing["report_time_s"] = time.perf_counter() - report_start
    write_atomic(out / CONFIG_FILE, dumps({"fingerprint": cfg.fingerprint(), "config": cfg.to_json(), "timing": timing}))
    return timing


@contextlib.contextmanager
def _folder_lock(out: Path, cfg: ReproduceConfig, resume: bool, force: bool):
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
            raise OutputPathError(f"another crux-mj run is writing into {out}; wait for it or choose another folder") from None
        try:
            yield prepare_output(out, cfg, resume, force, ignore=(LOCK_FILE,))
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, initial: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="task", desc="reproduce", dynamic_ncols=True, smoothing=0.1)



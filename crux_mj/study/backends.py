"""Where a study's tasks run: in this process (``local``), or spread over a Ray cluster (``ray``).

A backend turns task indices into :class:`~crux_mj.study.protocol.TaskRun` s, yielded in
index order whatever order they finish in, so the runner writes the same ``tasks.jsonl``
from either. Each task draws from its own seed streams, so where it runs changes nothing.
Ray is an optional extra (``pip install "crux-mj[ray]"``), imported only by the ray backend.
"""

from __future__ import annotations

import ipaddress
import os
import socket
from collections.abc import Iterator, Sequence

from .. import environment
from ..errors import ConfigError, CruxError, SimulationUnstableError

#: The backends by name; ``local`` is the default.
BACKENDS = ("local", "ray")
#: How many tasks each Ray worker may run or hold finished ahead of the next task to be written.
TASKS_AHEAD_PER_WORKER = 2
#: How long to wait for a cluster's address to accept a connection before giving up on it.
CONNECT_TIMEOUT_S = 5.0


def make_backend(name: str, workers: int | None = None, address: str | None = None):
    """The backend called ``name``.

    Args:
        name: ``local`` or ``ray``.
        workers: Rollout threads of each engine: of the one engine (default all cores) or of each Ray worker
            (default 1, and one worker per CPU of the cluster).
        address: The Ray cluster to connect to (``ray.init(address=...)``); without it a local Ray instance is
            started on 127.0.0.1 and stopped at the end. Only with ``ray``.

    Raises:
        ConfigError: If the name is unknown, ``address`` is given to the local backend, or Ray is not installed.
    """
    if name not in BACKENDS:
        raise ConfigError(f"unknown backend {name!r}; choose one of: {', '.join(BACKENDS)}")
    if name == "local":
        if address is not None:
            raise ConfigError("--address is the address of a Ray cluster; give --backend ray too")
        return LocalBackend(workers)
    return RayBackend(workers, address)


class LocalBackend:
    """Every task in this process, one after another, on one engine of ``workers`` threads."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers if workers is not None else max(1, os.cpu_count() or 1)

    def runs(self, study, indices: Sequence[int]) -> Iterator:
        """Run ``study``'s tasks ``indices`` and yield their :class:`TaskRun` s in that order."""
        world_model = _engine(study, self.workers)
        try:
            for index in indices:
                yield run_one(study, index, world_model)
        finally:
            world_model.close()


class RayBackend:
    """Tasks spread over Ray workers (actors), each keeping one warm engine of ``workers`` threads."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None):
        if address is not None and not address.strip():
            raise ConfigError("--address must be the address of a Ray cluster, e.g. 10.0.0.5:6379 or auto")
        self.workers = workers if workers is not None else 1
        self.address = address
        self._ray = _import_ray(local=address is None or _on_loopback(address))
        if address is not None:
            _check_answers(address)

    def runs(self, study, indices: Sequence[int]) -> Iterator:
        """Run ``study``'s tasks ``indices`` on Ray workers and yield their :class:`TaskRun` s in that order.

        At most :data:`TASKS_AHEAD_PER_WORKER` tasks per worker are submitted or held finished beyond the
        next one to yield. Uses the Ray this process is connected to, if any; otherwise connects to
        ``address`` or starts a local instance, and disconnects (stopping what it started) at the end.

        Raises:
            CruxError: The error a task raised on its worker, as it was raised there.
        """
        if not indices:
            return
        ray = self._ray
        ours = not ray.is_initialized()
        if ours and self.address is None:
            start_local_ray()
        elif ours:
            _connect(ray, self.address)
        workers = []
        try:
            cpus = int(ray.cluster_resources().get("CPU", 1))
            if self.workers > cpus:  # Ray would wait for such a worker for ever
                raise ConfigError(
                    f"--workers {self.workers} asks for more CPUs per Ray worker than the cluster has ({cpus})"
                )
            count = max(1, min(len(indices), cpus // self.workers))
            worker_class = ray.remote(num_cpus=self.workers)(_Worker)
            timers_off = _mujoco_timers_off()
            workers = [worker_class.remote(study, self.workers, timers_off) for _ in range(count)]
            idle, running, finished = list(workers), {}, {}
            ahead = TASKS_AHEAD_PER_WORKER * count
            submitted = 0
            for position in range(len(indices)):
                while position not in finished:
                    while idle and submitted < min(len(indices), position + ahead):
                        worker = idle.pop()
                        running[worker.run.remote(indices[submitted])] = (submitted, worker)
                        submitted += 1
                    (ready,), _ = ray.wait(list(running), num_returns=1)
                    done, worker = running.pop(ready)
                    finished[done] = ready  # a failed task raises in its turn, after the tasks before it
                    idle.append(worker)
                yield _result(ray, finished.pop(position))
        finally:
            for worker in workers:
                ray.kill(worker)
            if ours:
                ray.shutdown()


class _Worker:
    """A Ray actor: one study's tasks on one warm engine, in a process set up as the command line sets up its own."""

    def __init__(self, study, threads: int, timers_off: bool):
        environment.prepare()  # before the engine first runs compiled code (it loads the OpenMP runtime then)
        if timers_off:
            from ..rollouts.native import disable_mujoco_timers

            disable_mujoco_timers()
        self.study, self.threads, self.world_model = study, threads, None

    def run(self, index: int):
        """Task ``index``'s :class:`TaskRun`."""
        if self.world_model is None:  # made by the first task, not in __init__: its errors then reach the driver
            self.world_model = _engine(self.study, self.threads)
        return run_one(self.study, index, self.world_model)


def start_local_ray() -> str:
    """Start a Ray instance on this machine that listens on 127.0.0.1 only, without dashboard, and connect to it.

    Ray's node address is then the loopback address, which every Ray server binds to. Ray keeps
    "127.0.0.1" only where it does not build clusters (it reads ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER``
    when imported); usage statistics stay off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise.

    Returns:
        The instance's address, for ``ray.init(address=...)`` or ``--address`` from other processes.

    Raises:
        ConfigError: If Ray is not installed, or was imported before and so listens on another address.
    """
    ray = _import_ray(local=True)
    context = ray.init(_node_ip_address="127.0.0.1", include_dashboard=False, logging_level="WARNING")
    host = context.address_info["node_ip_address"]
    if not ipaddress.ip_address(host).is_loopback:
        ray.shutdown()
        raise ConfigError(
            f"a local Ray instance would listen on {host}, not 127.0.0.1, because Ray was imported before "
            "crux-mj could keep it local; start Ray yourself, or pass --address"
        )
    return context.address_info["gcs_address"]


def _import_ray(local: bool):
    """The ``ray`` module; ``local``: set up first so that Ray keeps to this machine's loopback address.

    Raises:
        ConfigError: If Ray is not installed.
    """
    if local:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise ConfigError('--backend ray needs Ray, which is not installed here: pip install "crux-mj[ray]"') from None
    return ray


def _on_loopback(address: str) -> bool:
    """Whether ``address`` (``host:port``) names a Ray instance on the loopback address, as :func:`start_local_ray`
    starts one (Ray would otherwise replace a loopback host by this machine's network address)."""
    host = address.rpartition(":")[0].strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _check_answers(address: str) -> None:
    """Fail at once if nothing listens at a ``host:port`` address, where Ray would retry for minutes.

    Raises:
        ConfigError: If the address refuses or does not answer within :data:`CONNECT_TIMEOUT_S`.
    """
    host, _, port = address.rpartition(":")
    if host and port.isdigit() and "://" not in host:  # not "auto", nor a Ray Client ray://host:port
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as exc:
            raise ConfigError(f"no Ray cluster answers at {address} ({exc.strerror or exc})") from None


def _connect(ray, address: str) -> None:
    """Connect to the Ray cluster at ``address``.

    Raises:
        ConfigError: If there is none there (e.g. ``auto`` with no cluster running on this machine).
    """
    try:
        ray.init(address=address, logging_level="WARNING")
    except ConnectionError as exc:
        raise ConfigError(f"cannot connect to a Ray cluster at {address}: {exc}") from None


def _result(ray, ref):
    """A finished task's value; a crux-mj error it raised is raised here as itself, without Ray's wrapping."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        if isinstance(exc.cause, (CruxError, SimulationUnstableError)):
            raise exc.cause from None
        raise


def run_one(study, index: int, world_model):
    """Task ``index`` of ``study``, on ``world_model``.

    Raises:
        SimulationUnstableError: If MuJoCo blew up, naming the task and the seed.
    """
    try:
        return study.run_task(study.cfg, index, world_model)
    except SimulationUnstableError as exc:
        raise SimulationUnstableError(f"task {index} of {study.name} (seed {study.cfg.seed}): {exc}") from None


def _mujoco_timers_off() -> bool:
    """Whether this process stopped MuJoCo's timers (the command line does), which the workers then do too."""
    from ..rollouts.native import mujoco_timers_on

    return not mujoco_timers_on()


def _engine(study, threads: int):
    """The world model ``study`` names, with ``threads`` rollout threads."""
    from ..rollouts.models import make_world_model  # the compiled engine: only where tasks run

    return make_world_model(study.cfg.world_model, nthread=threads)

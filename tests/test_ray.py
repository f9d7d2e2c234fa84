"""The Ray backend: the local backend's files, resume across backends, Ctrl-C, loopback only, bad input.

Ray is started once for the module, on 127.0.0.1, by the backend's own :func:`start_local_ray`.
``ray`` is imported only after that: Ray decides when imported whether it may keep to loopback.
"""

import importlib.util
import ipaddress
import json
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict

import psutil
import pytest

from crux_mj.study.backends import start_local_ray
from crux_mj.study.protocol import ReproduceConfig
from crux_mj.study.reproduce import run_reproduction
from crux_mj.study.runner import CONFIG_FILE, LOCK_FILE, TASKS_FILE, read_tasks

pytestmark = [
    pytest.mark.ray,
    pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason='needs pip install "crux-mj[ray]"'),
]

#: ``crux-mj reproduce --quick --tasks 3``: three tasks, the first one's episodes recorded.
CFG = ReproduceConfig.quick(tasks=3)
QUICK = ["reproduce", "--quick", "--tasks", "3", "--no-progress"]


def _env():
    """This environment without what :func:`start_local_ray` set in it, so a command line sets up Ray itself."""
    return {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}


def crux_mj(*args):
    return subprocess.run(
        [sys.executable, "-m", "crux_mj", *args], capture_output=True, text=True, timeout=300, env=_env()
    )


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance for the module's tests; its address."""
    address = start_local_ray()
    import ray

    yield address
    ray.shutdown()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The reference: :data:`CFG` run by the local backend."""
    out = tmp_path_factory.mktemp("local")
    run_reproduction(CFG, out, workers=1, progress=False)
    return out


def _recording(path):
    """An .rrd's logged values by entity and column, in file order: what two recordings of one episode have in
    common (all but Rerun's row ids and the recording's start time)."""
    from rerun.chunk import RrdReader

    values = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name not in ("rerun.controls.RowId", "RecordingInfo:start_time"):
                values[chunk.entity_path, name] += batch.column(name).to_pylist()
    return dict(values)


def _outputs(folder):
    """Every file of a results folder by its relative path: bytes, but config.json without its timing and .rrd
    files by their logged values."""
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        name = str(path.relative_to(folder))
        if name == CONFIG_FILE:
            files[name] = {k: v for k, v in json.loads(path.read_text()).items() if k != "timing"}
        elif path.suffix == ".rrd":
            files[name] = _recording(path)
        else:
            files[name] = path.read_bytes()
    return files


def _timing(folder):
    return json.loads((folder / CONFIG_FILE).read_text())["timing"]


def _no_engine_here(monkeypatch):
    """Make building an engine in this process fail: the ray backend must build them in its workers only."""

    def refuse(*args, **kwargs):
        raise AssertionError("the ray backend built an engine in the driver")

    monkeypatch.setattr("crux_mj.rollouts.models.make_world_model", refuse)


def test_ray_backend_writes_the_local_files(cluster, local, tmp_path, monkeypatch):
    _no_engine_here(monkeypatch)
    run_reproduction(CFG, tmp_path, backend="ray", progress=False)
    outputs, expected = _outputs(tmp_path), _outputs(local)
    assert "episodes/task000_more_crux.rrd" in expected and LOCK_FILE in expected
    assert outputs == expected
    assert _timing(tmp_path)["backend"] == "ray" and _timing(tmp_path)["tasks_run_now"] == CFG.tasks


def test_ray_resumes_an_interrupted_local_run(cluster, local, tmp_path, monkeypatch):
    run_reproduction(CFG, tmp_path, workers=1, progress=False, stop_after=1)
    assert len(read_tasks(tmp_path / TASKS_FILE)) == 1
    _no_engine_here(monkeypatch)
    run_reproduction(CFG, tmp_path, resume=True, backend="ray", progress=False)
    assert _outputs(tmp_path) == _outputs(local)
    assert _timing(tmp_path)["tasks_run_now"] == CFG.tasks - 1


def test_cli_on_a_running_cluster_leaves_it_running(cluster, local, tmp_path):
    import ray

    r = crux_mj(*QUICK, "--out", str(tmp_path / "out"), "--backend", "ray", "--address", cluster)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / TASKS_FILE).read_bytes() == (local / TASKS_FILE).read_bytes()
    assert ray.cluster_resources()["CPU"] >= 1  # the cluster it used is still up


def test_more_threads_per_worker_than_the_cluster_has_cpus_is_refused(cluster, tmp_path):
    import ray

    cpus = int(ray.cluster_resources()["CPU"])
    r = crux_mj(*QUICK, "--out", str(tmp_path), "--backend", "ray", "--address", cluster, "--workers", str(cpus + 1))
    assert r.returncode == 2 and "more CPUs per Ray worker than the cluster has" in r.stderr, r.stderr
    assert (tmp_path / TASKS_FILE).read_text() == ""  # refused before any task ran (instead of waiting for ever)


def _listening(processes):
    """The addresses the processes listen on for TCP connections (IPv4 and IPv6)."""
    addresses = []
    for proc in processes:
        try:
            addresses += [c.laddr.ip for c in proc.net_connections("inet") if c.status == psutil.CONN_LISTEN]
        except psutil.NoSuchProcess:
            pass
    return addresses


def _loopback(ip):
    address = ipaddress.ip_address(ip)
    return (getattr(address, "ipv4_mapped", None) or address).is_loopback


def test_own_ray_listens_on_loopback_only_and_ctrl_c_stops_it(local, tmp_path):
    """Started like a terminal starts it (own process group), interrupted like Ctrl-C (SIGINT to the group)."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "crux_mj", *QUICK, "--tasks", "400", "--out", str(out), "--backend", "ray"],
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as a shell runs a foreground command
    )
    try:
        deadline = time.monotonic() + 120
        while len(read_tasks(out / TASKS_FILE)) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        ray_processes = psutil.Process(proc.pid).children(recursive=True)
        listening = _listening([psutil.Process(proc.pid), *ray_processes])
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "crux-mj: interrupted"
    assert listening and all(_loopback(ip) for ip in listening), listening
    lines = read_tasks(out / TASKS_FILE)
    assert 2 <= len(lines) < 400 and (out / TASKS_FILE).read_bytes().endswith(b"\n")  # whole lines only
    n = min(len(lines), CFG.tasks)
    assert lines[:n] == read_tasks(local / TASKS_FILE)[:n]  # a task's line does not depend on the task count
    psutil.wait_procs(ray_processes, timeout=30)
    assert not [p for p in ray_processes if p.is_running()], "Ray processes left behind"


@pytest.mark.parametrize(
    "args, words",
    [
        (["--address", "127.0.0.1:6379"], "give --backend ray"),
        (["--backend", "ray", "--address", " "], "--address must be"),
        (["--backend", "ray", "--address", "127.0.0.1:1"], "no Ray cluster answers at 127.0.0.1:1"),
        (["--backend", "spark"], "invalid choice"),
    ],
)
def test_bad_combinations_are_one_line_and_touch_nothing(tmp_path, args, words):
    r = crux_mj(*QUICK, "--out", str(tmp_path / "out"), *args)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_without_ray_installed_the_error_says_how_to_install_it(tmp_path):
    hide_ray = "import sys; sys.modules['ray'] = None; from crux_mj.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run(
        [sys.executable, "-c", hide_ray, "ambiguity", "--quick", "--out", str(tmp_path / "out"), "--backend", "ray"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.rstrip().endswith('pip install "crux-mj[ray]"') and not (tmp_path / "out").exists()

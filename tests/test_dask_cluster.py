"""A batch on a Dask cluster started as users start it (issue 22, item 3): ``dask scheduler``
and two ``dask worker`` commands (one thread each), each a process group of its own (the
worker command, its nanny and its worker process). One worker is SIGKILLed, nanny and all,
while it runs a tile: the batch finishes on the other, every tile written once and whole,
equal to the local run."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio

from cli_support import run_cli
from tiles_support import (
    boxes,
    files_of,
    fringe_points,
    semaphores,
    triangles_of,
    unlink_orphaned_semaphores,
    written,
)

distributed = pytest.importorskip("distributed")

SRC = Path(__file__).resolve().parent.parent / "src"
DASK = Path(sys.executable).parent / "dask"
TMP_TOKEN = ".tinbuild-tmp-"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _group_gone(pgid: int, seconds: float) -> bool:
    """No process of the group ``pgid`` runs any more (zombies left to be reaped aside)."""
    import psutil

    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        alive = []
        for p in psutil.process_iter(["pid", "status"]):
            try:
                if os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                    alive.append(p.pid)
            except (ProcessLookupError, psutil.Error):
                pass
        if not alive:
            return True
        time.sleep(0.05)
    return False


def _start(*args, log: Path):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    with open(log, "wb") as fh:
        return subprocess.Popen([str(DASK), *args], stdout=fh, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)  # fmt: skip


@pytest.fixture(scope="module")
def users_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` commands on this machine."""
    if not DASK.exists():
        pytest.skip(f"no dask command next to {sys.executable}")
    logs = tmp_path_factory.mktemp("dask_logs")
    before = semaphores()
    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    procs = {"scheduler": _start("scheduler", "--host", "127.0.0.1", "--port", port,
                                 "--no-dashboard", log=logs / "scheduler.log")}  # fmt: skip
    try:
        for name in ("w1", "w2"):
            procs[name] = _start("worker", address, "--nthreads", "1", "--nworkers", "1",
                                 "--name", name, "--no-dashboard", "--local-directory",
                                 str(logs / name), log=logs / f"{name}.log")  # fmt: skip
        with distributed.Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, procs, logs
    finally:
        for p in procs.values():
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=30)
        for p in procs.values():
            _group_gone(p.pid, 10.0)
        unlink_orphaned_semaphores(before)  # (the SIGKILL left the nannies' in /dev/shm)


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    """400 x 200 m, 40,000 points in 4 files; its local -j 1 batch in local/."""
    folder = tmp_path_factory.mktemp("dask_collection")
    xyz = fringe_points(np.random.default_rng(22), 400, 200, 40_000)
    files_of(xyz, folder, boxes([0, 200, 400], [0, 100, 200]))
    local = _fresh(folder / "local")
    r = _batch(local, folder)
    assert "0 failed" in r.stderr
    return folder


def _fresh(folder: Path) -> Path:
    shutil.rmtree(folder, ignore_errors=True)
    for name in ("dem", "tin"):
        (folder / name).mkdir(parents=True)
    return folder


def _batch(work: Path, source: Path, *args, code=0):
    inputs = sorted(str(p) for p in source.glob("f*.las"))
    return run_cli(*inputs, "--tile-size", 100, "-o", "dem/{tile}.tif", "-o", "tin/{tile}.shp",
                   "--res", 0.5, "--tap", *args, code=code, cwd=work)  # fmt: skip


def _dems(folder: Path) -> dict:
    out = {}
    for p in written(folder / "dem" / "*.tif"):
        with rasterio.open(p) as f:
            out[os.path.basename(p)] = (f.transform, f.read(1).tobytes())
    return out


def _tins(folder: Path) -> dict:
    return {os.path.basename(p): sorted(triangles_of(p)) for p in written(folder / "tin" / "*.shp")}


def test_users_cluster_equals_the_local_run(users_cluster, collection, tmp_path):
    address, _, _ = users_cluster
    work = _fresh(tmp_path / "work")
    r = _batch(work, collection, "--scheduler", address)
    assert "0 failed" in r.stderr
    local = collection / "local"
    assert _dems(work) == _dems(local) and len(_dems(local)) >= 8
    assert _tins(work) == _tins(local)


def test_a_worker_sigkilled_with_its_nanny_mid_batch_the_other_finishes(
    users_cluster, collection, tmp_path
):
    """The worker running a tile is SIGKILLed with its nanny (its whole process group): the
    scheduler gives its tasks to the other worker; the batch exits 0, every tile written once,
    whole (no temporary file left), equal to the local run."""
    address, procs, logs = users_cluster
    work = _fresh(tmp_path / "work")
    inputs = sorted(str(p) for p in collection.glob("f*.las"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "tinbuild.cli.main", *inputs, "--tile-size", "100", "-o",
           "dem/{tile}.tif", "-o", "tin/{tile}.shp", "--res", "0.5", "--tap", "--scheduler",
           address, "-v"]  # fmt: skip
    batch = subprocess.Popen(cmd, cwd=work, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    killed = None
    try:
        with distributed.Client(address, timeout="30s") as client:
            t0 = time.monotonic()
            while killed is None and batch.poll() is None and time.monotonic() - t0 < 120:
                for addr, keys in client.processing().items():
                    if any("tinbuild-tile-" in str(k) for k in keys):
                        name = client.scheduler_info()["workers"][addr]["name"]
                        killed = name
                        os.killpg(procs[name].pid, signal.SIGKILL)
                        break
                time.sleep(0.02)
        out, err = batch.communicate(timeout=300)
    finally:
        if batch.poll() is None:
            batch.kill()
    assert killed is not None, "no tile was seen running on a worker"
    procs[killed].wait(timeout=10)  # (our child: reaped)
    assert _group_gone(procs[killed].pid, 10.0)
    assert batch.returncode == 0, err
    local = collection / "local"
    n = len(list((local / "dem").glob("*.tif")))
    assert f"tiles: {n} of " in err and " 0 failed" in err, err
    assert _dems(work) == _dems(local)
    assert _tins(work) == _tins(local)
    assert [p for p in work.rglob("*") if TMP_TOKEN in p.name] == []
    # the cluster goes on with one worker: later batches still run
    procs[killed] = _start("worker", address, "--nthreads", "1", "--nworkers", "1", "--name",
                           killed, "--no-dashboard", "--local-directory",
                           str(logs / f"{killed}b"), log=logs / f"{killed}b.log")  # fmt: skip

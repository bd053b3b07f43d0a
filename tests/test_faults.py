"""Regression tests of runs that meet a fault: a scheduler address that is no Dask scheduler, a
Dask cluster whose workers die mid-run, and a run killed with ``SIGKILL`` (docs/reliability.md).

Defects held off (found on the first version): an address that accepts TCP and never answers,
or a cluster whose workers all died, made ``hexcert certify --scheduler`` wait forever without a
word; an HTTP endpoint gave ``MemoryError: Unable to allocate 3.07 EiB`` (``b"HTTP/1.1"`` read as
a frame length); ``SIGKILL`` of a ``--jobs 2`` run left both workers running.

Every server and cluster here listens on 127.0.0.1 only; every run is a subprocess waited for
with a bound.
"""

import contextlib
import os
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pandas as pd
import pytest

from hexcert.runs import PARENT_POLL, DaskOptions
from hexcert.store import read_table, rows_sha256

from . import _processes

ROOT = Path(__file__).resolve().parents[1]
ROWS = 400
"""Chunk rows: the spacing-6 workspace (2618 poses) in 7 chunks."""
WAIT = 90.0
"""Longest wait for a command-line run in a subprocess (seconds)."""
CONNECT = 1.0
"""``--scheduler-timeout`` of these tests (seconds)."""
STARTUP = 6.0
"""Allowance for a subprocess to import hexcert and give up (seconds; 2 shared cores)."""


def finish(proc, timeout=WAIT):
    return _processes.finish(proc, timeout)


def wait_for(predicate, timeout):
    return _processes.wait_for(predicate, timeout, poll=0.05)


RUNNER = """
import os, sys
from hexcert import runs, tables
tables.CHUNK_ROWS = int(sys.argv[1])
if sys.argv[2] == "dying":
    from tests._workers import dying_chunk
    tables._chunk_table = dying_chunk
if sys.argv[2] == "no-prctl":
    runs._pdeathsig = lambda sig: False
from hexcert.cli import main
sys.exit(main(sys.argv[3:]))
"""
"""A ``hexcert`` command in a subprocess: chunks of ``argv[1]`` rows; ``argv[2]`` ``dying``
(chunks from point 40 on kill their worker, :func:`tests._workers.dying_chunk`), ``no-prctl``
(pool workers rely on their parent watcher alone), or ``real``."""

CERTIFY = ["certify", "jelenkovic2004-table1", "--spacing", "6", "--out", "r.parquet",
           "--quiet"]


def spawn(folder, argv, mode="real", rows=ROWS, env=None):
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return subprocess.Popen([sys.executable, "-c", RUNNER, str(rows), mode, *argv], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)






@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A clean local run's table."""
    folder = tmp_path_factory.mktemp("reference")
    code, _, err = finish(spawn(folder, CERTIFY))
    assert code == 0, err
    return read_table(folder / "r.parquet")


def same_table(path, reference):
    """The same rows bit for bit (the row checksum) and the same configuration; only the
    provenance (date, command line) of the file differs between runs."""
    t = read_table(path)
    assert rows_sha256(t) == rows_sha256(reference)
    pd.testing.assert_frame_equal(t, reference, check_exact=True)
    assert t.attrs["config"] == reference.attrs["config"]


def resume_locally(folder, reference):
    """``--resume`` on this machine continues a run a cluster left: the same table and the run
    store removed."""
    code, _, err = finish(spawn(folder, CERTIFY + ["--resume"]))
    assert code == 0, err
    same_table(folder / "r.parquet", reference)
    assert not (folder / "r.parquet.parts").exists()


# --- 1. an address that is no Dask scheduler ---------------------------------------------------

@contextlib.contextmanager
def silent_server():
    """Accepts TCP connections on 127.0.0.1 and never answers."""
    sock = socket.create_server(("127.0.0.1", 0))
    sock.settimeout(0.1)
    stop, held = threading.Event(), []

    def accept():
        while not stop.is_set():
            with contextlib.suppress(OSError):
                held.append(sock.accept()[0])

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        stop.set()
        t.join(5)
        for c in held:
            c.close()
        sock.close()


class _Page(BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200)
        self.end_headers()
        self.wfile.write(b"a web page")

    def log_message(self, *args):
        pass


class _Eager(socketserver.BaseRequestHandler):
    """An HTTP/1.1 server that answers any first byte with 400, as nginx does."""

    def handle(self):
        self.request.recv(1)
        self.request.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n"
                             b"Connection: close\r\n\r\n")


@contextlib.contextmanager
def http_server(kind):
    server = (ThreadingHTTPServer(("127.0.0.1", 0), _Page) if kind == "http" else
              socketserver.ThreadingTCPServer(("127.0.0.1", 0), _Eager))
    server.daemon_threads = True
    t = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                         daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        t.join(5)


@contextlib.contextmanager
def closed_port():
    sock = socket.create_server(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    yield f"tcp://127.0.0.1:{port}"


ENDPOINTS = {
    "silent": (silent_server, "accepted the connection but did not answer within 1 s"),
    "http": (lambda: http_server("http"), "does not speak the Dask protocol"),
    "eager-http": (lambda: http_server("eager"), "does not speak the Dask protocol"),
    "closed": (closed_port, "cannot reach the Dask scheduler"),
}


@pytest.mark.parametrize("endpoint", list(ENDPOINTS))
def test_an_address_that_is_no_dask_scheduler_is_refused_in_time(tmp_path, endpoint):
    """Defect: a silent address hung forever, an HTTP one gave MemoryError (exit 1)."""
    server, expected = ENDPOINTS[endpoint]
    with server() as address:
        t0 = time.monotonic()
        code, out, err = finish(spawn(tmp_path, CERTIFY + [
            "--scheduler", address, "--scheduler-timeout", str(CONNECT)]))
        elapsed = time.monotonic() - t0
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("hexcert: error: "), err
    assert expected in lines[0] and address in lines[0]
    assert "MemoryError: Unable" not in err
    assert elapsed < CONNECT + DaskOptions.http_check + STARTUP
    assert not (tmp_path / "r.parquet").exists()


# --- 2. a cluster whose workers die mid-run ----------------------------------------------------

@pytest.fixture
def kill_flag(tmp_path, monkeypatch):
    """Chunks from point 40 on kill their Dask worker, half a second into the chunk (the
    chunk before has been handed back by then)."""
    flag = tmp_path / "kill"
    flag.write_text("")
    monkeypatch.setenv("HEXCERT_TEST_KILL_FLAG", str(flag))
    monkeypatch.setenv("HEXCERT_TEST_KILL_DELAY", "0.5")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH",
                                                                              "")]))
    return flag


def test_a_killed_dask_worker_fails_the_run_in_time_and_resume_continues(tmp_path, kill_flag,
                                                                         reference):
    """A real cluster (nanny, worker process) whose worker is killed by a chunk: the scheduler
    gives the chunk up (allowed failures 0), the run fails in one line (exit 1) saying the
    finished chunks are kept, or completes with the same table; ``--resume`` on this machine
    then gives the clean run's table."""
    dask = pytest.importorskip("dask")
    distributed = pytest.importorskip("distributed")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                     host="127.0.0.1", dashboard_address=None) as cluster:
        t0 = time.monotonic()
        code, _, err = finish(spawn(tmp_path, CERTIFY + [
            "--scheduler", cluster.scheduler_address, "--worker-timeout", "10"], "dying"))
        elapsed = time.monotonic() - t0
    assert elapsed < WAIT
    if code == 0:  # the cluster recovered
        same_table(tmp_path / "r.parquet", reference)
        return
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert "hexcert: failed: ClusterLostError" in lines[0] and cluster.scheduler_address in lines[0]
    assert "finished chunks are kept" in lines[0] and "--resume" in lines[0]
    assert list((tmp_path / "r.parquet.parts").glob("chunk-*")), "no finished chunk kept"
    resume_locally(tmp_path, reference)


def test_a_cluster_whose_workers_all_die_fails_after_the_worker_timeout(tmp_path, kill_flag,
                                                                        reference):
    """A worker without a nanny dies and nothing restarts it: the run fails once the cluster
    has had no worker for ``--worker-timeout`` seconds, instead of waiting forever."""
    distributed = pytest.importorskip("distributed")
    timeout = 3.0
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
             "--no-nanny", "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            client.wait_for_workers(1, timeout=WAIT / 2)
            code, _, err = finish(spawn(tmp_path, CERTIFY + [
                "--scheduler", cluster.scheduler_address, "--worker-timeout", str(timeout)],
                "dying"))
            assert worker.wait(10) != 0  # the chunk killed it
        finally:
            if worker.poll() is None:
                worker.kill()
                worker.wait(10)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert f"has had no worker for {timeout:.0f} s" in lines[0] or (
        f"has had no worker for {timeout + 1:.0f} s" in lines[0]), lines[0]
    assert "finished chunks are kept" in lines[0] and "--resume" in lines[0]
    assert list((tmp_path / "r.parquet.parts").glob("chunk-*")), "no finished chunk kept"
    resume_locally(tmp_path, reference)


# --- 3. the local pool dies with its run --------------------------------------------------------

def descendants(pid):
    """Every living descendant of ``pid`` (from /proc)."""
    out, todo = [], [pid]
    while todo and len(out) < 1000:
        p = todo.pop()
        for f in Path(f"/proc/{p}/task").glob("*/children"):
            with contextlib.suppress(OSError):
                kids = [int(c) for c in f.read_text().split()]
                out += kids
                todo += kids
    return out


def alive(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("guard", ["prctl", "parent-watcher"])
def test_sigkill_of_a_run_leaves_no_local_worker(tmp_path, guard):
    """Defect: ``SIGKILL`` of ``hexcert certify --jobs 2`` left both workers running. With
    Linux's parent-death signal, and with the portable parent watcher alone."""
    log = (tmp_path / "stderr").open("w")  # not a pipe: a surviving worker would hold it open
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH",
                                                                               "")]))
    proc = subprocess.Popen([sys.executable, "-c", RUNNER, "8192",
                             "no-prctl" if guard == "parent-watcher" else "real", "certify",
                             "jelenkovic2004-table1", "--spacing", "1", "--jobs", "2", "--out",
                             "big.parquet", "--quiet"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=log, env=env)
    workers = []
    try:
        assert wait_for(lambda: len(descendants(proc.pid)) >= 2 or proc.poll() is not None,
                        WAIT), "the workers never started"
        time.sleep(0.5)
        workers = descendants(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, (tmp_path / "stderr").read_text()
        proc.kill()
        proc.wait(WAIT)
        gone = wait_for(lambda: not any(alive(p) for p in workers), 3 * PARENT_POLL + 2)
        assert gone, f"workers still running: {[p for p in workers if alive(p)]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(WAIT)
        for p in workers:  # only the ones this test started, should the defect be back
            if alive(p):
                os.kill(p, signal.SIGKILL)
        log.close()

"""Where the chunks of a run are computed: in this process, a local process pool, or a Dask
``distributed`` cluster; and the progress line on stderr.

Every backend runs the same function on the same chunks, so all of them give the same table.

No backend waits without a bound (``docs/reliability.md``): a Dask scheduler must answer
within :attr:`DaskOptions.connect_timeout`, a cluster with no worker fails after
:attr:`DaskOptions.worker_timeout`, and the workers of a :class:`LocalPool` die with the
process that started them.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import pandas as pd

from .exceptions import ClusterLostError, InputError, SchedulerError
from .store import pid_alive

ChunkTask = Callable[..., pd.DataFrame]
T = TypeVar("T")


@dataclass(frozen=True)
class DaskOptions:
    """How long a run waits on a Dask ``distributed`` cluster before it says what is wrong."""

    connect_timeout: float = 10.0
    """Seconds for the scheduler to accept the connection and answer a first request (an
    address that accepts TCP and never answers, or speaks HTTP, is refused within it, plus
    :attr:`http_check` to tell HTTP from silence); also the bound of every later request to
    the scheduler and of closing the connection."""
    worker_timeout: float = 60.0
    """Seconds the cluster may have no worker (or its scheduler may not answer) while chunks
    are pending before the run fails (:class:`hexcert.exceptions.ClusterLostError`); long
    enough for a nanny to restart a worker, short enough to notice a dead cluster."""
    poll: float = 1.0
    """Seconds between checks of the cluster's workers while chunks are pending."""
    http_check: float = 2.0
    """Seconds for the check, after a silent handshake, whether the address answers HTTP."""

    def __post_init__(self):
        for name in ("connect_timeout", "worker_timeout", "poll", "http_check"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0):
                raise InputError(f"DaskOptions.{name}: expected a positive number of seconds, "
                                 f"got {v!r}")


def run_chunks(task: Callable[..., T], todo: Sequence[int], args: Callable[[int], tuple],
               jobs: int = 1, scheduler: Any = None, shared: tuple = (),
               pool: LocalPool | None = None,
               dask_options: DaskOptions | None = None) -> Iterator[tuple[int, T]]:
    """Yield ``(k, task(*shared, *args(k)))`` for every chunk ``k`` of ``todo`` as it finishes.

    ``task`` is a module-level function (a pool or a cluster finds it by name) returning any
    picklable value: a table's rows (:func:`hexcert.tables.certify_workspace`) or the bounds
    of a batch of cells (:func:`hexcert.region.certify_region`).

    ``scheduler``: a Dask ``distributed`` scheduler address or ``Client``; else ``jobs`` local
    processes (1: this process). ``shared``: arguments common to every chunk (the design, the
    tolerances), sent to each local worker once rather than with every chunk. ``pool``: a
    :class:`LocalPool` already started (with its own ``shared``), e.g. while the caller was
    computing the chunks' inputs; it is left open. ``dask_options``: the timeouts of a Dask
    run (:class:`DaskOptions`).

    Raises :class:`hexcert.exceptions.SchedulerError` for a scheduler that cannot be used and
    :class:`hexcert.exceptions.ClusterLostError` for a cluster that stops working mid-run (the
    chunks yielded before it are unaffected).
    """
    if not todo:
        return
    if scheduler is not None:
        yield from _run_dask(task, todo, args, scheduler, shared, dask_options or DaskOptions())
    elif pool is not None:
        yield from pool.run(task, todo, args)
    elif jobs == 1:
        for k in todo:
            yield k, task(*shared, *args(k))
    else:
        with LocalPool(jobs, shared) as own:
            yield from own.run(task, todo, args)


def _run_dask(task, todo, args, scheduler, shared, options: DaskOptions):
    """Submit every chunk, yield them as they finish, and check the cluster every
    ``options.poll`` seconds: no worker (or no answer from the scheduler) for
    ``options.worker_timeout`` seconds, a chunk that killed its workers, a chunk the scheduler
    dropped, each raise :class:`ClusterLostError`."""
    import queue
    from asyncio import TimeoutError as AsyncTimeout  # TimeoutError itself from Python 3.11

    from distributed import Client, KilledWorker

    own = not isinstance(scheduler, Client)
    client = _connect(str(scheduler), options) if own else scheduler
    address = str(scheduler) if own else client.scheduler.address
    futures: dict = {}
    finished = 0

    def lost(why: str) -> ClusterLostError:
        return ClusterLostError(f"the Dask cluster at {address} {why}; {finished} of "
                                f"{len(todo)} chunks had finished")

    try:
        futures = {client.submit(task, *shared, *args(k), pure=False): k for k in todo}
        wake: queue.SimpleQueue = queue.SimpleQueue()  # a future finished, erred or was cancelled
        for fut in futures:
            fut.add_done_callback(wake.put)
        pending = set(futures)
        seen = time.monotonic()  # the last time the cluster had a worker
        while pending:
            try:
                wake.get(timeout=options.poll)
            except queue.Empty:
                pass
            done = {f for f in pending if f.status != "pending"}  # "lost" too, no callback
            pending -= done
            for fut in sorted(done, key=futures.__getitem__):
                k = futures[fut]
                if fut.status in ("cancelled", "lost"):
                    raise lost(f"dropped chunk {k} ({fut.status}): its scheduler restarted or "
                               "the connection to it was lost")
                try:
                    df = fut.result(timeout=options.worker_timeout)
                except KilledWorker as exc:
                    raise lost(f"lost every worker that ran chunk {k} (its workers died; the "
                               "scheduler's allowed failures were used up)") from exc
                except (TimeoutError, AsyncTimeout) as exc:
                    raise lost(f"did not send the rows of chunk {k} within "
                               f"{options.worker_timeout:g} s") from exc
                yield k, df
                finished += 1
            if not pending:
                break
            workers = _worker_count(client, options.connect_timeout)
            now = time.monotonic()
            if workers:
                seen = now
            elif now - seen > options.worker_timeout:
                raise lost(f"has had no worker for {now - seen:.0f} s (worker timeout "
                           f"{options.worker_timeout:g} s)" if workers == 0 else
                           f"has not answered for {now - seen:.0f} s (worker timeout "
                           f"{options.worker_timeout:g} s)")
    finally:
        futures.clear()  # released: the scheduler forgets the chunks still pending
        if own:
            close_client(client, options)


def _worker_count(client, timeout: float) -> int | None:
    """The number of workers the scheduler knows, or None if it does not answer in time."""
    from asyncio import TimeoutError as AsyncTimeout

    try:
        return len(client.nthreads(callback_timeout=timeout))
    except (OSError, TimeoutError, AsyncTimeout):
        return None


def dask_client(scheduler: Any, options: DaskOptions | None = None):
    """``scheduler`` itself if it is a ``distributed.Client``, else a new client of the
    scheduler at that address (:func:`_connect`); close it with :func:`close_client`."""
    from distributed import Client

    if isinstance(scheduler, Client):
        return scheduler
    return _connect(str(scheduler), options or DaskOptions())


def close_client(client, options: DaskOptions | None = None) -> None:
    """Close ``client`` within the connect timeout, quietly if its cluster is gone."""
    from asyncio import TimeoutError as AsyncTimeout

    try:
        client.close(timeout=(options or DaskOptions()).connect_timeout)
    except (OSError, TimeoutError, AsyncTimeout):
        pass  # the cluster is gone already; what went wrong was said when it happened


def _connect(address: str, options: DaskOptions):
    """A ``distributed.Client`` of the scheduler at ``address``, after a bounded handshake
    of our own (``Client(timeout=...)`` bounds the TCP connection, not the scheduler's
    answer: an address that accepts and stays silent would hold it forever)."""
    from distributed import Client

    _probe(address, options)
    try:
        return Client(address, timeout=options.connect_timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"scheduler {address}: cannot connect within "
                             f"{options.connect_timeout:g} s ({exc})") from exc


def _probe(address: str, options: DaskOptions) -> None:
    """Ask ``address`` for its identity within ``options.connect_timeout`` seconds (in a
    thread of its own, so that a caller's running event loop does not matter); raise
    :class:`SchedulerError` saying why it cannot be used."""
    import asyncio

    from distributed.comm import connect
    from distributed.comm.core import CommClosedError

    t = options.connect_timeout

    async def identity():
        comm = await connect(address, timeout=t)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        return await asyncio.wait_for(identity(), t)

    box: dict = {}

    def run():
        try:
            box["info"] = asyncio.run(bounded())
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=run, name="hexcert-scheduler-probe", daemon=True)
    worker.start()
    worker.join(t + options.http_check)
    exc = box.get("error")
    no_dask = f"{address} does not speak the Dask protocol"
    if worker.is_alive() or isinstance(exc, (TimeoutError, asyncio.TimeoutError)):
        reply = _http_reply(address, options.http_check)
        if reply is None:
            raise SchedulerError(f"cannot reach the Dask scheduler at {address} within {t:g} s "
                                 "(nothing accepts connections there)")
        if reply.startswith(b"HTTP/"):
            raise SchedulerError(f"{no_dask}: it answers HTTP ({_first_line(reply)}); a "
                                 "scheduler's address is tcp://HOST:PORT, by default port 8786")
        raise SchedulerError(f"{address} accepted the connection but did not answer within "
                             f"{t:g} s: no Dask scheduler there, or one too busy (a longer "
                             "--scheduler-timeout)")
    if isinstance(exc, ValueError):  # a malformed address or an unknown scheme
        raise SchedulerError(f"scheduler {address}: {exc}") from exc
    if isinstance(exc, OSError) and not isinstance(exc, CommClosedError):
        raise SchedulerError(f"cannot reach the Dask scheduler at {address} within {t:g} s "
                             f"({exc})") from exc
    if exc is not None:  # MemoryError of a huge frame, a closed comm, undecodable bytes
        raise SchedulerError(f"{no_dask} ({type(exc).__name__} reading its answer)") from exc
    info = box["info"]
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        raise SchedulerError(f"{no_dask} of a scheduler: it answers as "
                             f"{kind or type(info).__name__!s}" + (
                                 " (a worker's address? give the scheduler's)"
                                 if kind == "Worker" else ""))


def _http_reply(address: str, timeout: float) -> bytes | None:
    """The first bytes ``address`` answers to ``GET /`` (b"" if none within ``timeout``), or
    None if the TCP connection itself fails; None for a scheme other than tcp."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    scheme, loc = parse_address(address)
    if scheme != "tcp":
        return b""
    host, port = parse_host_port(loc)
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError:
        return None
    with sock:
        try:
            sock.sendall(b"GET / HTTP/1.0\r\nHost: " + host.encode() + b"\r\n\r\n")
            return sock.recv(256)
        except OSError:  # a timeout included
            return b""


def _first_line(reply: bytes) -> str:
    return reply.split(b"\r\n", 1)[0][:60].decode("latin-1")


_SHARED: tuple = ()
"""In a worker of a :class:`LocalPool`: the arguments every chunk shares."""


PARENT_POLL = 1.0
"""Seconds between a pool worker's checks that the process that started it is alive (where
the kernel cannot signal its death)."""
PR_SET_PDEATHSIG = 1
"""``prctl`` option (Linux, ``<linux/prctl.h>``): the signal a process gets when its parent
dies."""


def _set_shared(shared: tuple, parent: int | None = None) -> None:
    """A :class:`LocalPool` worker's initializer: keep ``shared``, and die with ``parent``."""
    global _SHARED
    _SHARED = shared
    if parent is not None:
        _die_with_parent(parent)


def _die_with_parent(owner: int) -> None:
    """End this worker when its parent ends, however it ends (``SIGKILL`` too): the process
    ``owner`` that started the pool, or the fork server between them, which ends with it.

    On Linux the kernel sends ``SIGTERM`` (``prctl(PR_SET_PDEATHSIG)``; it follows the thread
    that started the worker, which lives as long as the pool's call); everywhere a daemon
    thread also checks every :data:`PARENT_POLL` seconds that the parent is still the same
    process (an orphan is adopted by another) and exits if not.
    """
    import signal

    parent = os.getppid()
    _pdeathsig(signal.SIGTERM)
    if os.getppid() != parent or not pid_alive(owner):  # gone before the signal was asked for
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="hexcert-parent-watch",
                     daemon=True).start()




def _pdeathsig(sig: int) -> bool:
    """Ask the kernel for ``sig`` when the parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    os._exit(1)


def _call_shared(task: Callable[..., T], args: tuple) -> T:
    return task(*_SHARED, *args)


def _ready() -> None:
    """A no-op task: submitting one per worker starts the workers."""


class LocalPool:
    """Worker processes on this machine, started at once (their start-up overlaps whatever
    the caller does next), each given the ``shared`` arguments once by its initializer (under
    the fork start method they are inherited, not pickled). The workers end when this
    process ends, even by ``SIGKILL`` (:func:`_die_with_parent`)."""

    def __init__(self, jobs: int, shared: tuple = ()):
        from concurrent.futures import ProcessPoolExecutor

        self.executor = ProcessPoolExecutor(max_workers=jobs, initializer=_set_shared,
                                            initargs=(shared, os.getpid()))
        self._warm = [self.executor.submit(_ready) for _ in range(jobs)]

    def run(self, task: Callable[..., T], todo: Sequence[int], args: Callable[[int], tuple]
            ) -> Iterator[tuple[int, T]]:
        """Yield ``(k, task(*shared, *args(k)))`` as the chunks finish."""
        from concurrent.futures import as_completed

        futures = {self.executor.submit(_call_shared, task, args(k)): k for k in todo}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise

    def close(self) -> None:
        """Stop the workers (pending chunks are cancelled)."""
        self.executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Progress:
    """A progress bar on stderr (tqdm): nothing when quiet or when stderr is not a terminal.

    Steps already done before this run (chunks kept by ``--resume``) are ``initial``: the bar
    starts at that count, and its rate and time left (:attr:`rate`, :attr:`eta`, and tqdm's
    own) are measured on this run's steps only. ``clock``: seconds, for tests.
    """

    def __init__(self, total: int, label: str, quiet: bool = False, initial: int = 0,
                 unit: str = "chunk", clock: Callable[[], float] = time.perf_counter):
        self.total, self.label, self.quiet, self.unit = total, label, quiet, unit
        self.initial = self.done = initial
        self.clock = clock
        self.start = clock()
        self._bar: Any = None
        if not quiet:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=label, unit=unit,
                             file=sys.stderr, disable=None, leave=True, dynamic_ncols=True)
            self._close_when_done()

    def update(self, n: int = 1) -> None:
        """``n`` more steps done in this run."""
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
            self._close_when_done()

    @property
    def rate(self) -> float | None:
        """Steps per second of this run (the kept steps not counted); None before any."""
        elapsed = self.clock() - self.start
        work = self.done - self.initial
        return work / elapsed if elapsed > 0 and work > 0 else None

    @property
    def eta(self) -> float | None:
        """Seconds left at this run's rate; None before any step."""
        rate = self.rate
        return None if rate is None else max(self.total - self.done, 0) / rate

    def _close_when_done(self) -> None:
        if self.done >= self.total and self._bar is not None:
            self._bar.close()
            self._bar = None

"""Where the chunks of a run are computed: in this process, a local process pool, or a Dask
``distributed`` cluster; and the progress line on stderr.

Every backend runs the same function on the same chunks, so all of them give the same table.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import pandas as pd

ChunkTask = Callable[..., pd.DataFrame]


def run_chunks(task: ChunkTask, todo: Sequence[int], args: Callable[[int], tuple], jobs: int = 1,
               scheduler: Any = None, shared: tuple = (), pool: LocalPool | None = None
               ) -> Iterator[tuple[int, pd.DataFrame]]:
    """Yield ``(k, task(*shared, *args(k)))`` for every chunk ``k`` of ``todo`` as it finishes.

    ``scheduler``: a Dask ``distributed`` scheduler address or ``Client``; else ``jobs`` local
    processes (1: this process). ``shared``: arguments common to every chunk (the design, the
    tolerances), sent to each local worker once rather than with every chunk. ``pool``: a
    :class:`LocalPool` already started (with its own ``shared``), e.g. while the caller was
    computing the chunks' inputs; it is left open.
    """
    if not todo:
        return
    if scheduler is not None:
        yield from _run_dask(task, todo, args, scheduler, shared)
    elif pool is not None:
        yield from pool.run(task, todo, args)
    elif jobs == 1:
        for k in todo:
            yield k, task(*shared, *args(k))
    else:
        with LocalPool(jobs, shared) as own:
            yield from own.run(task, todo, args)


def _run_dask(task, todo, args, scheduler, shared=()):
    from distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = {client.submit(task, *shared, *args(k), pure=False): k for k in todo}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        if client is not scheduler:
            client.close()


_SHARED: tuple = ()
"""In a worker of a :class:`LocalPool`: the arguments every chunk shares."""


def _set_shared(shared: tuple) -> None:
    global _SHARED
    _SHARED = shared


def _call_shared(task: ChunkTask, args: tuple) -> pd.DataFrame:
    return task(*_SHARED, *args)


def _ready() -> None:
    """A no-op task: submitting one per worker starts the workers."""


class LocalPool:
    """Worker processes on this machine, started at once (their start-up overlaps whatever
    the caller does next), each given the ``shared`` arguments once by its initializer (under
    the fork start method they are inherited, not pickled)."""

    def __init__(self, jobs: int, shared: tuple = ()):
        from concurrent.futures import ProcessPoolExecutor

        self.executor = ProcessPoolExecutor(max_workers=jobs, initializer=_set_shared,
                                            initargs=(shared,))
        self._warm = [self.executor.submit(_ready) for _ in range(jobs)]

    def run(self, task: ChunkTask, todo: Sequence[int], args: Callable[[int], tuple]
            ) -> Iterator[tuple[int, pd.DataFrame]]:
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

    Steps already done before this run (chunks kept by ``--resume``) are the bar's
    ``initial`` count: its rate and time left are measured on this run's steps only.
    """

    def __init__(self, total: int, label: str, quiet: bool = False):
        self.total, self.label, self.quiet = total, label, quiet
        self.done, self.start = 0, time.perf_counter()
        self._bar: Any = None

    def update(self, n: int = 1) -> None:
        """``n`` more steps done (the first call before any work: the steps kept)."""
        self.done += n
        if self.quiet:
            return
        if self._bar is None:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, initial=self.done, desc=self.label,
                             unit="chunk", file=sys.stderr, disable=None, leave=True,
                             dynamic_ncols=True)
        else:
            self._bar.update(n)
        if self.done >= self.total:
            self._bar.close()

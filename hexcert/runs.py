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
               scheduler: Any = None) -> Iterator[tuple[int, pd.DataFrame]]:
    """Yield ``(k, task(*args(k)))`` for every chunk ``k`` of ``todo`` as it finishes.

    ``scheduler``: a Dask ``distributed`` scheduler address or ``Client``; else ``jobs`` local
    processes (1: this process).
    """
    if not todo:
        return
    if scheduler is not None:
        yield from _run_dask(task, todo, args, scheduler)
    elif jobs == 1:
        for k in todo:
            yield k, task(*args(k))
    else:
        yield from _run_pool(task, todo, args, jobs)


def _run_dask(task, todo, args, scheduler):
    from distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = {client.submit(task, *args(k), pure=False): k for k in todo}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        if client is not scheduler:
            client.close()


def _run_pool(task, todo, args, jobs):
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(task, *args(k)): k for k in todo}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


class Progress:
    """A one-line progress bar on stderr (nothing when quiet)."""

    def __init__(self, total: int, label: str, quiet: bool = False):
        self.total, self.label, self.quiet = total, label, quiet
        self.done, self.start = 0, time.perf_counter()

    def update(self, n: int = 1) -> None:
        """``n`` more steps done."""
        self.done += n
        if self.quiet:
            return
        frac = self.done / max(self.total, 1)
        el = time.perf_counter() - self.start
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} "
                         f"{el:5.1f}s elapsed, {eta:5.1f}s left")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()

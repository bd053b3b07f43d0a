"""Module-level chunk functions for process-pool tests (a pool pickles them by name)."""

import os
import time

from hexcert import tables

REAL_CHUNK = tables._chunk_table


def dying_chunk(*args):
    """Kill the worker process on chunks from point 40 on while the flag file exists, after
    ``HEXCERT_TEST_KILL_DELAY`` seconds (default 0: at once)."""
    flag = os.environ.get("HEXCERT_TEST_KILL_FLAG", "")
    # args: design, tolerances, target, method, statistics, model, pose boxes, points, R,
    # point index, ...
    if flag and os.path.exists(flag) and int(args[9][0]) >= 40:
        time.sleep(float(os.environ.get("HEXCERT_TEST_KILL_DELAY", "0")))
        os._exit(1)
    return REAL_CHUNK(*args)


def interrupt_on_call(n):
    """A chunk function raising KeyboardInterrupt (Ctrl-C) on its n-th call, and a switch to
    stop interrupting: ``chunk, calls = interrupt_on_call(3)``; ``calls["off"] = True``."""
    calls = {"n": 0, "off": False}

    def chunk(*args):
        calls["n"] += 1
        if calls["n"] == n and not calls["off"]:
            raise KeyboardInterrupt
        return REAL_CHUNK(*args)

    return chunk, calls


def dying_region_task(*args):
    """A task of :func:`hexcert.region.certify_region` that kills its worker process."""
    os._exit(1)

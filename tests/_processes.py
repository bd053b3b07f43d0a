"""Helpers for tests that run hexcert in a subprocess: every wait bounded in time."""

import subprocess
import time


def finish(proc, timeout):
    """``(returncode, stdout, stderr)`` of ``proc``, killed (and the timeout raised) if it has
    not ended within ``timeout`` seconds."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, out, err


def wait_for(predicate, timeout, poll=0.02):
    """Whether ``predicate()`` became true within ``timeout`` seconds, polled every ``poll``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll)
    return False

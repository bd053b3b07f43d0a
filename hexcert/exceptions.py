"""The exceptions hexcert raises beyond ``TypeError`` / ``ValueError`` for bad arguments."""

from __future__ import annotations


class UnassembledPoseError(ValueError):
    """The robot cannot be assembled at the pose (a leg has no real solution, e.g. a slider
    whose quadratic has no real root): there is nothing to certify there.

    A subclass of ``ValueError``, so that code which treats it as bad input keeps working; code
    that certifies many poses catches exactly this class and marks the pose ``unreachable``,
    and lets every other ``ValueError`` (a misspelt option, a bad array) reach the caller.
    """


class InputError(ValueError):
    """Input a user can fix: a bad argument value, design file, tolerance file or command-line
    option. The command line reports it as one line on stderr with exit code 2 (every other
    exception is a failure, exit code 1).

    A subclass of ``ValueError``, so that the Python API keeps its contract: wrong values raise
    ``ValueError`` (this class), wrong types ``TypeError`` (:class:`InputTypeError`).
    """


class InputTypeError(InputError, TypeError):
    """Input of the wrong type (a string or a boolean where a number is expected): both a
    ``TypeError``, as the Python API promises for wrong types, and an :class:`InputError`."""


class SchedulerError(InputError):
    """The Dask scheduler given cannot be used: it cannot be reached, does not answer within
    the connect timeout, or does not speak the Dask protocol (an HTTP server, a dashboard
    address). An :class:`InputError`: the address is the user's input (exit code 2)."""


class ClusterLostError(RuntimeError):
    """A Dask cluster stopped working mid-run: it has had no worker (or its scheduler has not
    answered) for longer than the worker timeout, a chunk killed its workers, or the scheduler
    dropped a chunk. A failure (exit code 1); the chunks finished before it are kept in the
    run store, so ``--resume`` continues, on any backend. :func:`hexcert.certify_region` also
    raises it when a worker of its local pool ends abruptly; a region keeps no partial
    result (rerun it)."""

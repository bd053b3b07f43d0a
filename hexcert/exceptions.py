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

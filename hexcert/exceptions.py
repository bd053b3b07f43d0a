"""The exceptions hexcert raises beyond ``TypeError`` / ``ValueError`` for bad arguments."""

from __future__ import annotations


class UnassembledPoseError(ValueError):
    """The robot cannot be assembled at the pose (a leg has no real solution, e.g. a slider
    whose quadratic has no real root): there is nothing to certify there.

    A subclass of ``ValueError``, so that code which treats it as bad input keeps working; code
    that certifies many poses catches exactly this class and marks the pose ``unreachable``,
    and lets every other ``ValueError`` (a misspelt option, a bad array) reach the caller.
    """

"""Why a pose is not reachable: every reason bit flag of hexcert, in one registry.

Inverse kinematics (:class:`hexcert.kinematics.IKResult`) and the workspace's constraints
(:func:`hexcert.workspace.pose_flags`) report their reasons as bits of one integer per pose;
:data:`REASONS` spells each bit out and :func:`spell` a whole flag word.

>>> spell(LENGTH_RANGE | PLATFORM_JOINT_CONE)
'length outside [l_min, l_max]; platform joint cone'
"""

from __future__ import annotations

NO_REAL_ROOT = 1
"""A leg has no real solution (a slider's quadratic has no real root): the robot cannot be
assembled at the pose."""
SLIDER_RANGE = 2
"""A slider parameter outside ``[0, 1]``."""
LENGTH_RANGE = 4
"""A strut length outside ``[l_min, l_max]``."""
BASE_JOINT_CONE = 8
"""A strut outside its base joint's cone γ."""
PLATFORM_JOINT_CONE = 16
"""A strut outside its platform joint's cone γ."""
BELOW_BASE = 32
"""A platform joint below the base plane z = 0."""
COLLISION = 64
"""Two struts closer than the strut diameter."""
SINGULAR = 128
"""cond(J) above the workspace's ``max_cond``."""

REASONS: dict[int, str] = {
    NO_REAL_ROOT: "no real root",
    SLIDER_RANGE: "s outside [0, 1]",
    LENGTH_RANGE: "length outside [l_min, l_max]",
    BASE_JOINT_CONE: "base joint cone",
    PLATFORM_JOINT_CONE: "platform joint cone",
    BELOW_BASE: "platform joint below the base plane",
    COLLISION: "strut collision",
    SINGULAR: "singular (cond(J) too large)",
}
"""Every reason bit and its words, in the order they are spelt."""

#: The bits inverse kinematics itself reports (the rest are workspace constraints).
IK_BITS = NO_REAL_ROOT | SLIDER_RANGE | LENGTH_RANGE | BASE_JOINT_CONE | PLATFORM_JOINT_CONE


def spell(flags: int) -> str:
    """The reasons of one flag word joined by ``"; "`` (``""`` for a reachable pose)."""
    return "; ".join(text for bit, text in REASONS.items() if int(flags) & bit)

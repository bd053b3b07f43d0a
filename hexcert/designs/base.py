"""What every hexapod design shares: platform joints, joint cones, the home pose, kinematics.

A design is a frozen dataclass validated on construction. Its subclasses say how the base side
of strut *i* is found for a given platform joint ``A_i`` (``_solve_legs``) and how the actuator
responds to a motion of ``A_i`` along the strut (``_actuator_scale``); the batched kinematics in
:mod:`hexcert.kinematics` is written once on top of these two hooks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .._checks import as_array

#: Joints closer than this fraction of the design's size are one physical joint.
COINCIDENT_REL_TOL = 1e-9

# Reasons a pose is not reachable, as bit flags of ``IKResult.flags``.
NO_REAL_ROOT = 1
SLIDER_RANGE = 2
LENGTH_RANGE = 4
BASE_JOINT_CONE = 8
PLATFORM_JOINT_CONE = 16
REASONS = {
    NO_REAL_ROOT: "no real root",
    SLIDER_RANGE: "s outside [0, 1]",
    LENGTH_RANGE: "length outside [l_min, l_max]",
    BASE_JOINT_CONE: "base joint cone",
    PLATFORM_JOINT_CONE: "platform joint cone",
}


JOINT_AXES = ("vertical", "home")


def joints_array(value, name: str) -> np.ndarray:
    """A read-only ``(6, 3)`` float array of joint coordinates."""
    arr = as_array(value, name, (6, 3)).copy()
    arr.setflags(write=False)
    return arr


def coincident_groups(points: np.ndarray, tol: float) -> list[list[int]]:
    """Indices of ``points`` grouped by coincidence (distance ≤ ``tol``), in first-seen order."""
    groups: list[list[int]] = []
    for i, p in enumerate(points):
        for g in groups:
            if np.linalg.norm(points[g[0]] - p) <= tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


@dataclass(frozen=True, eq=False)
class Design:
    """Common part of a design: platform joints ``a_i`` (platform frame, origin at the tool point).

    Platform joints that coincide are one physical joint (a 6-3 design); ``platform_joint_groups``
    lists them. ``joint_cone_deg`` is the joint cone γ: the largest angle between a strut and its
    joint's axis; ``None`` is unlimited. ``joint_axes`` says where the axes point:
    ``"vertical"`` (base z at the base joints, platform z at the platform joints) or ``"home"``
    (along each strut at the home pose, as joints mounted to be centred at mid-stroke).
    ``home_position`` is the tool point of the nominal pose (rotation I); ``None`` places it on
    the z axis where the actuators are mid-range.
    """

    def _check_common(self) -> None:
        object.__setattr__(self, "platform_joints", joints_array(self.platform_joints,
                                                                 "platform_joints"))
        if self.joint_cone_deg is not None:
            g = float(self.joint_cone_deg)
            if not (np.isfinite(g) and 0 < g <= 180):
                raise ValueError(
                    f"joint_cone_deg: expected an angle in (0, 180] degrees or None, got {g}")
            object.__setattr__(self, "joint_cone_deg", g)
        if self.home_position is not None:
            hp = as_array(self.home_position, "home_position", (3,)).copy()
            hp.setflags(write=False)
            object.__setattr__(self, "home_position", hp)
        if self.joint_axes not in JOINT_AXES:
            raise ValueError(f"joint_axes: expected one of {JOINT_AXES}, got {self.joint_axes!r}")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")

    # -- geometry -------------------------------------------------------------------------
    @cached_property
    def size(self) -> float:
        """A characteristic length: the largest distance of a base-side point from the origin."""
        return float(np.max(np.linalg.norm(self._base_points_for_size(), axis=1)))

    @cached_property
    def platform_joint_groups(self) -> list[list[int]]:
        """Struts sharing a physical platform joint, e.g. ``[[0, 1], [2, 3], [4, 5]]`` for 6-3."""
        return coincident_groups(self.platform_joints, COINCIDENT_REL_TOL * self.size)

    @cached_property
    def joint_axis_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit joint axes: base joints in the base frame, platform joints in the platform frame,
        each ``(6, 3)``, both pointing from the base side towards the platform."""
        if self.joint_axes == "vertical":
            z = np.tile([0.0, 0.0, 1.0], (6, 1))
            return z, z.copy()
        p, R = self.nominal_pose()
        A = (p + self.platform_joints @ R.T)[None]
        from ..kinematics import struts

        _, w = struts(A, self._solve_legs(A)[0])
        return w[0], w[0] @ R

    def nominal_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The home pose ``(p, I)``: ``home_position``, or the mid-range height on the z axis."""
        return self._home_position.copy(), np.eye(3)

    @cached_property
    def _home_position(self) -> np.ndarray:
        if self.home_position is not None:
            return np.array(self.home_position)
        z = np.linspace(1e-3, 3.0, 3001) * self.size
        p = np.zeros((z.size, 3))
        p[:, 2] = z
        A = p[:, None, :] + self.platform_joints[None]
        _, _, actuators, _ = self._solve_legs(A)  # actuators only: no joint cones here
        lo, hi = self._actuator_range()
        mid = 0.5 * (lo + hi)
        with np.errstate(invalid="ignore"):
            miss = np.abs(actuators - mid).max(axis=1)
        miss = np.where(np.isfinite(miss), miss, np.inf)
        if not np.any(np.isfinite(miss)):
            raise ValueError(f"design {self.name!r}: no pose on the z axis can be assembled")
        return p[int(np.argmin(miss))]

    # -- kinematics (batched; see hexcert.kinematics) ----------------------------------------
    def inverse_kinematics(self, positions, rotations):
        """Actuators for poses ``(N, 3)``, ``(N, 3, 3)``; see :func:`hexcert.inverse_kinematics`."""
        from ..kinematics import inverse_kinematics

        return inverse_kinematics(self, positions, rotations)

    def forward_kinematics(self, actuators, initial=None, method="newton", **options):
        """Pose for actuators ``(N, 6)``; see :func:`hexcert.kinematics.forward_kinematics`."""
        from ..kinematics import forward_kinematics

        return forward_kinematics(self, actuators, initial=initial, method=method, **options)

    def jacobian(self, positions, rotations) -> np.ndarray:
        """Rows ``[w_iᵀ, (R a_i × w_i)ᵀ]`` (first paper, eq. 10 / 17), shape ``(N, 6, 6)``."""
        from ..kinematics import jacobian

        return jacobian(self, positions, rotations)

    def to_toml(self, path) -> None:
        """Write this design as a TOML file that :func:`hexcert.designs.load` reads back."""
        from .files import write_toml

        write_toml(self, path)

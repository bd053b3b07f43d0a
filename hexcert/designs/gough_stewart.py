"""Gough-Stewart platform: six extensible struts between fixed base joints and platform joints.

Symbols (first paper, eq. 1 and 3): ``b_i`` base joint (base frame), ``a_i`` platform joint
(platform frame, origin at the tool point), ``A_i = p + R a_i``, strut length ``q_i = ‖A_i - b_i‖``.

Layout of :meth:`GoughStewart.from_radii` (first paper, Table 1 and Fig. 1): base joints in
three pairs centred at 0°, 120°, 240° on radius r1, α apart within a pair; platform joints in
three pairs centred half-way between, at 60°, 180°, 300° on radius r2, β apart; each strut joins
a base joint to the nearest joint of the neighbouring platform pair. Azimuths of strut *i*::

    strut i       0          1          2           3           4           5
    base b_i     -α/2       +α/2      120-α/2     120+α/2     240-α/2     240+α/2
    platform a_i -60+β/2    60-β/2     60+β/2     180-β/2     180+β/2     300-β/2

Top view for α = β = 30° (base radius 50, platform radius 25, to scale; x to the right)::

                         b2
              b3
                                   a2
                                        a1
                                                        b1
                   a3
                                +
                   a4
                                                        b0
                                        a0
                                   a5
              b4
                         b5

Strut i joins b_i to a_i: b0-a0 and b1-a1 leave the base pair at 0° for the platform pairs at
-60° and +60°. Platform
joints lie ``l_tool`` below the tool point (platform frame z = -l_tool).

>>> d = GoughStewart.from_radii(50, 25, 30, 30, 50, 90, 45, 10)
>>> [round(float(v), 4) for v in d.base_joints[1]]
[48.2963, 12.941, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .._checks import as_scalar
from ..flags import LENGTH_RANGE
from ..geometry import coincident_groups
from ..sources import (
    BASE_JOINT,
    BASE_JOINT_CENTRE,
    PLATFORM_JOINT,
    PLATFORM_JOINT_CENTRE,
    STRUT_LENGTH,
    SourceKind,
)
from .base import COINCIDENT_REL_TOL, Design, LegSolution, joints_array


def paired_circle(radius: float, centres_deg, spread_deg: float, z: float = 0.0) -> np.ndarray:
    """Six joints: for each centre angle, two joints at ``centre ∓ spread/2`` on a circle."""
    ang = np.radians([c + s * spread_deg / 2 for c in centres_deg for s in (-1, 1)])
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(6, z)], axis=1)


def neighbour_platform_joints(radius: float, beta_deg: float, z: float) -> np.ndarray:
    """Platform joints of Fig. 1: strut 2k+1 to 120°k + 60° - β/2, strut 2k to 120°k - 60° + β/2."""
    deg = []
    for k in range(3):
        deg += [120 * k - 60 + beta_deg / 2, 120 * k + 60 - beta_deg / 2]
    ang = np.radians(deg)
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(6, z)], axis=1)


@dataclass(frozen=True, eq=False)
class GoughStewart(Design):
    """Extensible struts of length ``l_min ≤ q_i ≤ l_max`` from ``base_joints`` to ``platform_joints``."""

    base_joints: np.ndarray
    platform_joints: np.ndarray
    l_min: float
    l_max: float
    joint_cone_deg: float | None = None
    name: str = "gough-stewart"
    home_position: np.ndarray | None = field(default=None)
    joint_axes: str = "vertical"
    units: str = "mm"

    file_type: ClassVar[str] = "gough-stewart"
    file_fields: ClassVar[tuple[tuple[str, ...], tuple[str, ...]]] = (
        ("base_joints", "platform_joints", "l_min", "l_max"),
        ("joint_cone_deg", "home_position", "joint_axes", "units"))
    file_constructor: ClassVar[tuple[str, tuple[str, ...], tuple[str, ...]]] = (
        "from_radii", ("r_base", "r_platform", "alpha_deg", "beta_deg", "l_min", "l_max"),
        ("joint_cone_deg", "l_tool", "joint_axes", "units"))
    actuator_label: ClassVar[str] = "strut lengths"
    source_kinds: ClassVar[tuple[SourceKind, ...]] = (
        STRUT_LENGTH, BASE_JOINT, BASE_JOINT_CENTRE, PLATFORM_JOINT, PLATFORM_JOINT_CENTRE)

    def __post_init__(self):
        object.__setattr__(self, "base_joints", joints_array(self.base_joints, "base_joints"))
        self._check_common()
        lo = as_scalar(self.l_min, "l_min", positive=True)
        hi = as_scalar(self.l_max, "l_max", positive=True)
        if lo >= hi:
            raise ValueError(f"l_min, l_max: expected l_min < l_max, got {lo} >= {hi}")
        object.__setattr__(self, "l_min", lo)
        object.__setattr__(self, "l_max", hi)
        tol = COINCIDENT_REL_TOL * max(1.0, float(np.abs(self.base_joints).max()))
        for g in coincident_groups(self.base_joints, tol):
            if len(g) > 1:
                raise ValueError(
                    f"base_joints: joints {g[0]} and {g[1]} coincide; expected 6 distinct base joints")

    @classmethod
    def from_radii(cls, r_base, r_platform, alpha_deg, beta_deg, l_min, l_max,
                   joint_cone_deg=None, l_tool=0.0, name="gough-stewart", joint_axes="vertical",
                   units="mm"):
        """The first paper's Table 1 parameterisation (see the module docstring for the layout)."""
        r1 = as_scalar(r_base, "r_base", positive=True)
        r2 = as_scalar(r_platform, "r_platform", positive=True)
        alpha = as_scalar(alpha_deg, "alpha_deg")
        beta = as_scalar(beta_deg, "beta_deg")
        if not 0 < alpha < 120:
            raise ValueError(f"alpha_deg: expected an angle in (0, 120) degrees, got {alpha}")
        if not 0 <= beta < 120:
            raise ValueError(f"beta_deg: expected an angle in [0, 120) degrees, got {beta}")
        tool = as_scalar(l_tool, "l_tool", nonnegative=True)
        return cls(base_joints=paired_circle(r1, (0, 120, 240), alpha),
                   platform_joints=neighbour_platform_joints(r2, beta, -tool),
                   l_min=l_min, l_max=l_max, joint_cone_deg=joint_cone_deg, name=name,
                   joint_axes=joint_axes, units=units)

    # -- the design contract (hexcert.designs.base) --------------------------------------------
    def base_points(self) -> np.ndarray:
        """The base joints."""
        return self.base_joints

    def reach(self) -> float:
        """Base radius + longest strut + platform radius."""
        base = np.linalg.norm(self.base_points(), axis=1).max()
        return float(base + self.l_max + self.platform_radius())

    def actuator_range(self) -> tuple[float, float]:
        """``(l_min, l_max)``."""
        return self.l_min, self.l_max

    def solve_legs(self, A: np.ndarray, branch: str | None = None) -> LegSolution:
        """Base joints, actuators (strut lengths) and reason flags for platform joints ``A``."""
        B = np.broadcast_to(self.base_joints, A.shape)
        q = np.linalg.norm(A - B, axis=-1)
        out = (q < self.l_min) | (q > self.l_max)
        flags = np.where(out.any(axis=1), LENGTH_RANGE, 0)
        return LegSolution(B, q, q, flags)

    def base_from_actuators(self, actuators: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base joints and strut lengths for given actuators (the lengths themselves)."""
        return np.broadcast_to(self.base_joints, actuators.shape + (3,)), actuators

    def actuator_scale(self, w: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``∂actuator_i / ∂(w_i·δA_i)``: 1 for a strut length."""
        return np.ones(w.shape[:-1])

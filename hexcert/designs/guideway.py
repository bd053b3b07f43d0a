"""Guideway hexapod: six struts of fixed length whose base joints slide on straight rails.

Symbols (first paper, eq. 2 and 12): rail *i* runs from ``B_p,i`` (``rail_start``) to ``B_k,i``
(``rail_end``), ``L_i = B_k,i - B_p,i``; the slider sits at ``B_i = B_p,i + s_i L_i`` with
``s_i ∈ [0, 1]``; the strut of length ``l`` joins ``B_i`` to ``A_i = p + R a_i``.

Inverse kinematics solves ``‖A_i - B_p,i - s L_i‖² = l²``, a quadratic in ``s`` with two roots.
``branch="low"`` (the default) takes the smaller root, the slider nearer ``rail_start``;
``branch="high"`` the other one. For :meth:`Guideway.from_params` the low root is the assembly
in which struts lean inwards from the outer part of the rails to the platform.

Reading of the first paper's Fig. 2 (the figure is not in the text) used by ``from_params``:
three pairs of parallel rails; the pair *k* lies symmetric about the vertical plane at azimuth
120°k, its two rails ``d`` apart (each ``d/2`` off that plane). Each rail starts on the circle of
radius ``r11`` in the base plane z = 0 and ends on the circle of radius ``r12`` at height ``h``;
both rails of a pair have the same direction, so they are parallel, and their ends lie exactly
on the circles. "Parameters which describe this model differ only for base platform", so the
platform joints and the strut-to-pair connection are those of the Table 1 model: platform
pairs at 60°, 180°, 300° with spread β, each strut joining neighbouring pairs.

>>> g = Guideway.from_params(75, 10, 45, 10, 10, 70, 30, 45, 10)
>>> [round(float(v), 4) for v in g.rail_start[1]]
[74.8331, 5.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from .._checks import as_scalar, check_option
from ..flags import NO_REAL_ROOT, SLIDER_RANGE
from ..sources import (
    BASE_JOINT_CENTRE,
    PLATFORM_JOINT,
    PLATFORM_JOINT_CENTRE,
    SLIDER,
    STRUT_LENGTH,
    SourceKind,
)
from .base import Design, LegSolution, joints_array
from .gough_stewart import neighbour_platform_joints

BRANCHES = ("low", "high")


def parallel_rail_pairs(radius: float, offset: float, z: float) -> np.ndarray:
    """Six rail ends: pair *k* at azimuth 120°k, ``∓offset`` off the radial plane, on ``radius``."""
    if offset >= radius:
        raise ValueError(f"d: expected d/2 = {offset} below the rail radius {radius}")
    along = np.sqrt(radius**2 - offset**2)
    pts = []
    for k in range(3):
        phi = np.radians(120 * k)
        u = np.array([np.cos(phi), np.sin(phi), 0.0])
        v = np.array([-np.sin(phi), np.cos(phi), 0.0])
        for s in (-1, 1):
            pts.append(along * u + s * offset * v + [0.0, 0.0, z])
    return np.array(pts)


@dataclass(frozen=True, eq=False)
class Guideway(Design):
    """Struts of fixed ``strut_length`` from sliders on rails ``rail_start → rail_end``."""

    rail_start: np.ndarray
    rail_end: np.ndarray
    strut_length: float
    platform_joints: np.ndarray
    joint_cone_deg: float | None = None
    name: str = "guideway"
    home_position: np.ndarray | None = field(default=None)
    joint_axes: str = "vertical"
    branch: str = "low"
    units: str = "mm"

    file_type: ClassVar[str] = "guideway"
    file_fields: ClassVar[tuple[tuple[str, ...], tuple[str, ...]]] = (
        ("rail_start", "rail_end", "strut_length", "platform_joints"),
        ("joint_cone_deg", "home_position", "branch", "joint_axes", "units"))
    file_constructor: ClassVar[tuple[str, tuple[str, ...], tuple[str, ...]]] = (
        "from_params", ("r11", "r12", "h", "d", "r_platform", "strut_length", "beta_deg"),
        ("joint_cone_deg", "l_tool", "joint_axes", "units"))
    actuator_label: ClassVar[str] = "rail parameters s"
    source_kinds: ClassVar[tuple[SourceKind, ...]] = (
        STRUT_LENGTH, SLIDER, BASE_JOINT_CENTRE, PLATFORM_JOINT, PLATFORM_JOINT_CENTRE)

    def __post_init__(self):
        object.__setattr__(self, "rail_start", joints_array(self.rail_start, "rail_start"))
        object.__setattr__(self, "rail_end", joints_array(self.rail_end, "rail_end"))
        self._check_common()
        object.__setattr__(self, "strut_length",
                           as_scalar(self.strut_length, "strut_length", positive=True))
        length = np.linalg.norm(self.rail_end - self.rail_start, axis=1)
        short = np.flatnonzero(length <= 1e-9 * max(1.0, float(np.abs(self.rail_start).max())))
        if short.size:
            raise ValueError(f"rail_end: rail {int(short[0])} has zero length; expected "
                             "rail_end different from rail_start")
        check_option(self.branch, "branch", BRANCHES)

    @classmethod
    def from_params(cls, r11, r12, h, d, r_platform, strut_length, beta_deg,
                    joint_cone_deg=None, l_tool=0.0, name="guideway", joint_axes="vertical",
                    units="mm"):
        """The first paper's Table 3 parameterisation (see the module docstring)."""
        r11 = as_scalar(r11, "r11", positive=True)
        r12 = as_scalar(r12, "r12", positive=True)
        h = as_scalar(h, "h")
        d = as_scalar(d, "d", positive=True)
        r2 = as_scalar(r_platform, "r_platform", positive=True)
        beta = as_scalar(beta_deg, "beta_deg")
        if not 0 <= beta < 120:
            raise ValueError(f"beta_deg: expected an angle in [0, 120) degrees, got {beta}")
        tool = as_scalar(l_tool, "l_tool", nonnegative=True)
        return cls(rail_start=parallel_rail_pairs(r11, d / 2, 0.0),
                   rail_end=parallel_rail_pairs(r12, d / 2, h),
                   strut_length=strut_length,
                   platform_joints=neighbour_platform_joints(r2, beta, -tool),
                   joint_cone_deg=joint_cone_deg, name=name, joint_axes=joint_axes,
                   units=units)

    @property
    def rails(self) -> np.ndarray:
        """``L_i = rail_end_i - rail_start_i``, shape ``(6, 3)``."""
        return self.rail_end - self.rail_start

    @cached_property
    def unit_rails(self) -> np.ndarray:
        """``l̂_i = L_i / ‖L_i‖``, shape ``(6, 3)``: the direction of the slider error ``ds``."""
        return self.rails / np.linalg.norm(self.rails, axis=1, keepdims=True)

    # -- the design contract (hexcert.designs.base) --------------------------------------------
    def base_points(self) -> np.ndarray:
        """Both ends of every rail."""
        return np.concatenate([self.rail_start, self.rail_end])

    def reach(self) -> float:
        """Farthest rail end + strut length + platform radius."""
        base = np.linalg.norm(self.base_points(), axis=1).max()
        return float(base + self.strut_length + self.platform_radius())

    def actuator_range(self) -> tuple[float, float]:
        """``s ∈ [0, 1]``."""
        return 0.0, 1.0

    def solve_legs(self, A: np.ndarray, branch: str | None = None) -> LegSolution:
        """Sliders ``B_i``, strut lengths, rail parameters ``s`` and reason flags (eq. 2)."""
        branch = check_option(self.branch if branch is None else branch, "branch", BRANCHES)
        L = self.rails
        e = A - self.rail_start
        LL = np.einsum("ij,ij->i", L, L)
        eL = np.einsum("nij,ij->ni", e, L)
        c = np.einsum("nij,nij->ni", e, e) - self.strut_length**2
        disc = eL**2 - LL * c
        real = disc >= 0
        root = np.sqrt(np.where(real, disc, 0.0))
        # Numerically stable roots of LL s² - 2 eL s + c = 0: s = (eL ± root) / LL.
        big = eL + np.where(eL >= 0, root, -root)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_big = big / LL
            s_small = np.where(big != 0, c / big, eL / LL)
        s_lo, s_hi = np.minimum(s_big, s_small), np.maximum(s_big, s_small)
        s = np.where(real, s_lo if branch == "low" else s_hi, np.nan)
        flags = np.where((~real).any(axis=1), NO_REAL_ROOT, 0)
        with np.errstate(invalid="ignore"):
            outside = real & ((s < 0) | (s > 1))
        flags = flags | np.where(outside.any(axis=1), SLIDER_RANGE, 0)
        B = self.rail_start + s[..., None] * L
        q = np.full(s.shape, self.strut_length)
        return LegSolution(B, q, s, flags)

    def base_from_actuators(self, actuators: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slider positions and (fixed) strut lengths for rail parameters ``s``."""
        B = self.rail_start + actuators[..., None] * self.rails
        return B, np.full(actuators.shape, self.strut_length)

    def actuator_scale(self, w: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``∂s_i / ∂(w_i·δA_i) = 1 / (w_i·L_i)`` (first paper, eq. 15 with δq = 0)."""
        return 1.0 / np.einsum("nij,ij->ni", w, self.rails)

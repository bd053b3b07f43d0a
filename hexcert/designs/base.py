"""The design contract: what every hexapod design provides, declared in one place.

A design is a frozen dataclass validated on construction, a subclass of :class:`Design`, which
declares every hook as an abstract method or a class constant. On these hooks the batched
kinematics (:mod:`hexcert.kinematics`), the error model (:mod:`hexcert.errors`, through the
source table of :mod:`hexcert.sources`), the perturbed robot (:mod:`hexcert.perturb`), the
workspace and the CLI are written once. A new design type is one module with a subclass, and
its registration in :mod:`hexcert.designs.files`:

- :meth:`Design.solve_legs`: the base side of every strut for given platform joints, as a
  :class:`LegSolution` (base joints, strut lengths, actuators, reason flags);
- :meth:`Design.base_from_actuators`, :meth:`Design.actuator_scale`: the inverse map used by
  forward kinematics, and how the actuator responds to a motion along its strut;
- :meth:`Design.actuator_range`, :attr:`Design.actuator_label`: the stroke and its words;
- :attr:`Design.source_kinds`: which error-source kinds the design has;
- :meth:`Design.base_points`, :meth:`Design.reach`: its size and how far it can reach;
- :attr:`Design.file_type`, :attr:`Design.file_fields`, :attr:`Design.file_constructor`: how
  it reads and writes its design file.
"""

from __future__ import annotations

import abc
import re
from functools import cached_property
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._checks import as_array, as_scalar, check_option
from ..geometry import coincident_groups, struts
from ..sources import ErrorSource, SourceKind, build_sources

#: Joints closer than this fraction of the design's size are one physical joint.
COINCIDENT_REL_TOL = 1e-9

JOINT_AXES = ("vertical", "home")
"""Where joint axes point: base / platform z, or along each strut at the home pose."""

FloatArray = NDArray[np.float64]


class LegSolution(NamedTuple):
    """The legs of a batch for given platform joints ``A`` ``(N, 6, 3)``."""

    base: FloatArray
    """``(N, 6, 3)`` base-side joints ``B_i`` (NaN where the leg has no solution)."""
    lengths: FloatArray
    """``(N, 6)`` strut lengths."""
    actuators: FloatArray
    """``(N, 6)`` actuator values (strut lengths, rail parameters s, ...)."""
    flags: NDArray[Any]
    """``(N,)`` reason bits of :mod:`hexcert.flags` (actuator range, no real root)."""


def joints_array(value, name: str) -> FloatArray:
    """A read-only ``(6, 3)`` float array of joint coordinates."""
    arr = as_array(value, name, (6, 3)).copy()
    arr.setflags(write=False)
    return arr


UNIT_NAME = re.compile(r"[^\W\d][\w.µ/-]{0,15}")
"""What a unit name may be: a word of at most 16 characters starting with a letter."""


class Design(abc.ABC):
    """Common part of a design: platform joints ``a_i`` (platform frame, origin at the tool point).

    Platform joints that coincide are one physical joint (a 6-3 design); ``platform_joint_groups``
    lists them. ``joint_cone_deg`` is the joint cone γ: the largest angle between a strut and its
    joint's axis; ``None`` is unlimited. ``joint_axes`` says where the axes point:
    ``"vertical"`` (base z at the base joints, platform z at the platform joints) or ``"home"``
    (along each strut at the home pose, as joints mounted to be centred at mid-stroke).
    ``home_position`` is the tool point of the nominal pose (rotation I); ``None`` places it on
    the z axis where the actuators are mid-range.

    Subclasses are frozen dataclasses that hold these attributes as fields.
    """

    platform_joints: FloatArray
    joint_cone_deg: float | None
    name: str
    home_position: FloatArray | None
    joint_axes: str
    units: str
    """The length unit of every length of the design and of its results (``"mm"``, ``"in"``,
    any name); angles are in degrees in files and on the command line, radians in code."""

    file_type: ClassVar[str]
    """The ``type`` of the design file (``"gough-stewart"``)."""
    file_fields: ClassVar[tuple[tuple[str, ...], tuple[str, ...]]]
    """Required and optional keys of a design file with the explicit geometry."""
    file_constructor: ClassVar[tuple[str, tuple[str, ...], tuple[str, ...]]]
    """The paper's constructor a design file may name instead (``"from_radii"``), with its
    required and optional keys."""
    actuator_label: ClassVar[str]
    """What the actuators are, in words (``"strut lengths"``)."""
    source_kinds: ClassVar[tuple[SourceKind, ...]]
    """The error-source kinds the design has (:mod:`hexcert.sources`)."""

    # -- hooks ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def solve_legs(self, A: FloatArray, branch: str | None = None) -> LegSolution:
        """The legs for platform joints ``A`` ``(N, 6, 3)`` in the base frame (batched; never
        raises for an unreachable pose: its flags say why)."""

    @abc.abstractmethod
    def base_from_actuators(self, actuators: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Base-side joints ``(N, 6, 3)`` and strut lengths ``(N, 6)`` for actuators ``(N, 6)``
        (the closure forward kinematics solves)."""

    @abc.abstractmethod
    def actuator_scale(self, w: FloatArray, B: FloatArray) -> FloatArray:
        """``∂actuator_i / ∂(w_i·δA_i)``, ``(N, 6)``: how the actuator moves when the platform
        joint moves along the strut (1 for a strut length)."""

    @abc.abstractmethod
    def actuator_range(self) -> tuple[float, float]:
        """The actuators' range ``(lo, hi)`` (the stroke)."""

    @abc.abstractmethod
    def base_points(self) -> FloatArray:
        """Base-side points that set the design's size (base joints, rail ends), ``(M, 3)``."""

    @abc.abstractmethod
    def reach(self) -> float:
        """Radius of a ball about the origin that holds every reachable tool point."""

    def _check_common(self) -> None:
        object.__setattr__(self, "platform_joints", joints_array(self.platform_joints,
                                                                 "platform_joints"))
        if self.joint_cone_deg is not None:
            g = as_scalar(self.joint_cone_deg, "joint_cone_deg")
            if not 0 < g <= 180:
                raise ValueError(
                    f"joint_cone_deg: expected an angle in (0, 180] degrees or None, got {g}")
            object.__setattr__(self, "joint_cone_deg", g)
        if self.home_position is not None:
            hp = as_array(self.home_position, "home_position", (3,)).copy()
            hp.setflags(write=False)
            object.__setattr__(self, "home_position", hp)
        check_option(self.joint_axes, "joint_axes", JOINT_AXES)
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.units, str) or not UNIT_NAME.fullmatch(self.units):
            raise ValueError(f"units: expected the name of a length unit (such as 'mm', 'in', "
                             f"'m'), got {self.units!r}")

    # -- geometry -------------------------------------------------------------------------
    @cached_property
    def size(self) -> float:
        """A characteristic length: the largest distance of a base-side point from the origin."""
        return float(np.max(np.linalg.norm(self.base_points(), axis=1)))

    @cached_property
    def error_sources(self) -> tuple[ErrorSource, ...]:
        """The error variables, in order (:func:`hexcert.sources.error_sources`)."""
        return build_sources(self.source_kinds, self.platform_joint_groups)

    def platform_radius(self) -> float:
        """Largest distance of a platform joint from the tool point."""
        return float(np.linalg.norm(self.platform_joints, axis=1).max())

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
        _, w = struts(A, self.solve_legs(A).base)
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
        actuators = self.solve_legs(A).actuators  # actuators only: no joint cones here
        lo, hi = self.actuator_range()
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

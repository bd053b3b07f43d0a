"""The error sources of a design, as one typed table.

Every error variable ``x_j`` is an :class:`ErrorSource`: a *kind* (which part moves, and how),
the strut or physical platform joint it belongs to, and the coordinate axis. A kind carries
the two rules everything else is built from:

- its **first-order column rule** (first paper, eq. 6-7 and 15-16): the coefficient of ``x_j``
  in strut *i*'s row of ``J δΠ = K x``, from the strut direction ``w_i`` (base frame) and
  ``ŵ_i = Rᵀ w_i`` (platform frame);
- its **perturbation rule**: how ``x_j`` moves the real robot's parts (base joints ``B``,
  platform joints ``a``, strut lengths ``q``) in :mod:`hexcert.perturb`.

====================== ====== ============================= ==============================
kind (Tolerances field) symbol coefficient on strut *i*       perturbation
====================== ====== ============================= ==============================
strut_length            dq     1                             ``q_i += x``
slider                  ds     ``w_i·l̂_i`` (unit rail)       ``B_i += x l̂_i``
base_joint              db     ``w_i,k``                     ``B_i,k += x``
base_joint_centre       c      ``w_i,k``                     ``B_i,k += x``
platform_joint          da     ``-ŵ_s,k`` on each strut s    ``a_s,k += x`` on each strut s
platform_joint_centre   d      ``-ŵ_s,k`` on each strut s    ``a_s,k += x`` on each strut s
====================== ====== ============================= ==============================

A design lists the kinds it has (``Design.source_kinds``): a Gough-Stewart platform has no
``ds``, the guideway design no ``db`` (a slider's displacement along its rail is ``ds``,
across it the joint centre ``c``).

**The merged layout** (:func:`merged_layout`, used by the batched certification): a source
that acts on one strut only enters ``J δΠ = K x`` through column *i* of ``J⁻¹``, so every such
source of strut *i* merges into merged variable *i* (``0 ≤ i < 6``) of half-width
``Σ_j |K_ij| t_j``; kinds with the same column rule are summed first (``t_db + t_c``,
``t_da + t_d``). A platform joint shared by several struts (a 6-3 design) keeps one merged
variable per coordinate, ``6 + 3·s + k`` for the s-th shared joint, whose sources (``da``,
``d``) have identical columns and add their half-widths.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .designs.base import Design

AXES = "xyz"

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RobotParts:
    """The parts an error vector moves: base-side joints ``B`` ``(6, 3)``, platform joints
    ``a`` ``(6, 3)`` (platform frame), strut lengths ``q`` ``(6,)``; arrays edited in place."""

    B: FloatArray
    a: FloatArray
    q: FloatArray


@dataclass(frozen=True)
class ColumnRule:
    """How the sources of one rule enter ``K``: ``coefficient(design, w, wh)`` gives the
    coefficient on each strut, ``(N, 6)`` for scalar sources or ``(N, 6, 3)`` per coordinate;
    ``move(parts, design, i, k, x)`` moves the real robot's parts by ``x`` for the source of
    strut or joint ``i``, axis ``k``."""

    name: str
    per_coordinate: bool
    side: str
    """``"strut"`` (one source per strut) or ``"platform"`` (one per physical platform joint,
    acting on every strut that shares it)."""
    coefficient: Callable[[Any, FloatArray, FloatArray], FloatArray]
    move: Callable[[RobotParts, Any, int, int, float], None]


def _coef_length(design: Any, w: FloatArray, wh: FloatArray) -> FloatArray:
    return np.ones(w.shape[:-1])


def _coef_rail(design: Any, w: FloatArray, wh: FloatArray) -> FloatArray:
    return np.einsum("nik,ik->ni", w, design.unit_rails)


def _coef_base(design: Any, w: FloatArray, wh: FloatArray) -> FloatArray:
    return w


def _coef_platform(design: Any, w: FloatArray, wh: FloatArray) -> FloatArray:
    return -wh


def _move_length(parts: RobotParts, design: Any, i: int, k: int, x: float) -> None:
    parts.q[i] += x


def _move_slider(parts: RobotParts, design: Any, i: int, k: int, x: float) -> None:
    parts.B[i] += x * design.unit_rails[i]


def _move_base(parts: RobotParts, design: Any, i: int, k: int, x: float) -> None:
    parts.B[i, k] += x


def _move_platform(parts: RobotParts, design: Any, j: int, k: int, x: float) -> None:
    for s in design.platform_joint_groups[j]:
        parts.a[s, k] += x


LENGTH = ColumnRule("length", False, "strut", _coef_length, _move_length)
"""``δq``: the strut is longer by x."""
RAIL = ColumnRule("rail", False, "strut", _coef_rail, _move_slider)
"""``δs``: the slider sits x further along its unit rail ``l̂_i`` (needs ``design.unit_rails``)."""
BASE_AXIS = ColumnRule("base-axis", True, "strut", _coef_base, _move_base)
"""``δb``, ``c``: the base-side joint moved along a base-frame axis."""
PLATFORM_AXIS = ColumnRule("platform-axis", True, "platform", _coef_platform, _move_platform)
"""``δa``, ``d``: the platform joint moved along a platform-frame axis."""

RULES = (LENGTH, BASE_AXIS, RAIL, PLATFORM_AXIS)
"""Every column rule, in the order merged half-widths are summed."""


@dataclass(frozen=True)
class SourceKind:
    """One kind of error source: its :class:`hexcert.Tolerances` field, label symbol and rule."""

    field: str
    symbol: str
    rule: ColumnRule
    meaning: str


STRUT_LENGTH = SourceKind("strut_length", "dq", LENGTH, "strut i longer by x")
SLIDER = SourceKind("slider", "ds", RAIL, "slider i x further towards rail_end")
BASE_JOINT = SourceKind("base_joint", "db", BASE_AXIS,
                        "base joint i moved by x along a base-frame axis")
BASE_JOINT_CENTRE = SourceKind("base_joint_centre", "c", BASE_AXIS,
                               "base joint centre i moved by x along a base-frame axis")
PLATFORM_JOINT = SourceKind("platform_joint", "da", PLATFORM_AXIS,
                            "platform joint j moved by x along a platform-frame axis")
PLATFORM_JOINT_CENTRE = SourceKind("platform_joint_centre", "d", PLATFORM_AXIS,
                                   "platform joint centre j moved by x along a "
                                   "platform-frame axis")
KINDS = (STRUT_LENGTH, SLIDER, BASE_JOINT, BASE_JOINT_CENTRE, PLATFORM_JOINT,
         PLATFORM_JOINT_CENTRE)
"""Every kind, in the order sources are stacked (dq, ds, db, c, da, d) and in the order of the
fields of :class:`hexcert.Tolerances`."""
FIELDS = tuple(k.field for k in KINDS)


@dataclass(frozen=True)
class ErrorSource:
    """One error variable: ``label`` (e.g. ``db[2].y``), its ``kind``, the strut (or, for a
    platform kind, the physical platform joint) ``index``, ``axis`` 0-2 (-1 for a scalar)
    and the ``struts`` it acts on."""

    label: str
    kind: SourceKind
    index: int
    axis: int
    struts: tuple[int, ...]

    def move(self, parts: RobotParts, design: Any, x: float) -> None:
        """Move the real robot's parts by ``x`` (the kind's perturbation rule)."""
        self.kind.rule.move(parts, design, self.index, self.axis, x)


def error_sources(design: Design) -> tuple[ErrorSource, ...]:
    """The error variables of ``design`` in order: by kind (dq, ds, db, c, da, d), then by strut
    or joint, then by coordinate, as the paper stacks them."""
    return design.error_sources


def build_sources(kinds, groups: list[list[int]]) -> tuple[ErrorSource, ...]:
    """The sources of a design with ``kinds`` and platform joint ``groups`` (see
    :func:`error_sources`)."""
    out: list[ErrorSource] = []
    for kind in KINDS:
        if kind not in kinds:
            continue
        rule = kind.rule
        owners = groups if rule.side == "platform" else [[i] for i in range(6)]
        axes = range(3) if rule.per_coordinate else [-1]
        for i, struts in enumerate(owners):
            for k in axes:
                label = f"{kind.symbol}[{i}]" + (f".{AXES[k]}" if k >= 0 else "")
                out.append(ErrorSource(label, kind, i, k, tuple(struts)))
    return tuple(out)


@dataclass(frozen=True)
class MergedLayout:
    """Where each source goes in the merged problem (see the module docstring).

    ``merged`` ``(n,)`` is the merged variable of each source; ``shared`` the shared platform
    joints (their struts), in order; ``planes`` groups of merged columns known to span a plane
    (the two struts of a shared joint and its three coordinates), for the zonotope path.
    """

    merged: NDArray[np.int_]
    shared: tuple[tuple[int, ...], ...]
    single: tuple[int, ...]
    """The struts whose platform joint is not shared."""
    planes: tuple[tuple[int, ...], ...]
    n_merged: int


def merged_layout(design: Design) -> MergedLayout:
    """The merged layout of ``design``'s sources."""
    groups = design.platform_joint_groups
    shared = [j for j, g in enumerate(groups) if len(g) > 1]
    merged = []
    for s in design.error_sources:
        if len(s.struts) == 1:
            merged.append(s.struts[0])
        else:
            merged.append(6 + 3 * shared.index(s.index) + s.axis)
    planes = tuple(tuple(groups[j]) + tuple(6 + 3 * n + k for k in range(3))
                   for n, j in enumerate(shared) if len(groups[j]) == 2)
    single = tuple(g[0] for g in groups if len(g) == 1)
    return MergedLayout(np.array(merged), tuple(tuple(groups[j]) for j in shared), single,
                        planes, 6 + 3 * len(shared))

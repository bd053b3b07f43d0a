r"""Certified over the continuous workspace: the worst case anywhere, and the volume as a bracket.

The grid map certifies grid nodes and 17 sampled tool axes. :func:`certify_region` certifies
*cells*: boxes in position × orientation, bounded over every pose they contain, refined by
branch and bound. The full derivation, with every constant, is in ``docs/continuous.md``; this
docstring states it in short, in the order the code runs.

Cells
-----
A *position cell* is a box ``P = c ± h`` (``h`` the half-widths, ``(3,)``). An *orientation
cell* is a box of tool-axis tilt and azimuth ``[θa, θb] × [φa, φb]`` inside the cone
``0 ≤ θ ≤ θ_cone``, with spin 0 (the workspace's ``spin_policy="zero"``; the rotation of an
axis is :func:`hexcert.rotations.tilt_azimuth`, ``R(θ, φ) = Rz(φ) Ry(θ) Rz(-φ)``). A *cell* is a
pair; its centre pose is ``Π0 = (c, R0)``, ``R0 = R(θc, φc)`` at the midpoints.

**Lemma 1 (orientation radius).** Every rotation of the orientation cell is ``R = exp([ω]×) R0``
with ``‖ω‖ ≤ ρ_R = Δθ + 2 sin(θb/2) Δφ`` (``Δθ, Δφ`` the half-widths). *Proof*: go from
``(θc, φc)`` along the meridian to ``(θ, φc)`` — a rotation about one fixed axis, angular
speed 1, length ``≤ Δθ`` — then along the parallel to ``(θ, φ)``: there
``(∂R/∂φ) Rᵀ = [e_z − R e_z]×``, of norm ``2 sin(θ/2) ≤ 2 sin(θb/2)``, length ``≤ Δφ``. The
rotation angle of ``R R0ᵀ`` (the geodesic distance on SO(3)) is at most the path's length. ∎
Hence ``‖R a − R0 a‖ ≤ 2 sin(ρ_R/2) ‖a‖ ≤ ρ_R ‖a‖ =: ρ_i`` for a platform joint ``a_i``, and a
platform-frame axis ``u`` turns by at most ``ρ_R``.

**Joint sets.** Over the cell the platform joint ``A_i = p + R a_i`` lies in
``S_i = box(c + R0 a_i, h) ⊕ ball(ρ_i)``, inside the ball of radius ``r_i = ‖h‖ + ρ_i`` about
the centre's ``A0_i``.

Reachability of a cell (every constraint of :mod:`hexcert.workspace` that is on by default)
-------------------------------------------------------------------------------------------
Each constraint is bounded over ``S_i`` by a *range*: an interval that holds every value.

- Strut length (Gough-Stewart), ``q_i = ‖A_i − b_i‖``: over the box the distance to ``b_i``
  lies in ``[‖max(|c'−b| − h, 0)‖, ‖ |c'−b| + h ‖]`` (``c' = c + R0 a_i``, exact for a box),
  widened by ``ρ_i`` (distance is 1-Lipschitz).
- Slider (guideway), with ``e = A_i − B_p,i``, unit rail ``l̂``, rail length ``|L|``: the low
  root of :meth:`hexcert.Guideway.solve_legs` is ``s = τ − √(l² − d⊥²) / |L|`` with
  ``τ = e·l̂/|L|`` (linear in ``A``: over the box its range is ``c_e·l̂ ± (|l̂|·h + ρ_i)``)
  and ``d⊥`` the distance of ``A`` from the rail's line (1-Lipschitz: ``d⊥(c') ± r_i``). A real
  root exists wherever ``d⊥ ≤ l``; ``√(l² − d⊥²)`` decreases in ``d⊥``, so
  ``s ∈ [τ_lo − √(l² − d_lo²)/|L|, τ_hi − √(l² − min(d_hi, l)²)/|L|]`` (the high root:
  ``+`` and the ends swapped).
- Above the base: ``A_z ∈ c'_z ± (h_z + ρ_i)``.
- Joint cones γ: the strut vector ``v_i = A_i − B_i`` lies in a ball of radius ``r`` about the
  centre's ``v0`` (``r = r_i`` for a fixed base joint; ``r_i + max|s − s0| |L|`` on a rail),
  so its angle to ``v0`` is at most ``δ = asin(r/‖v0‖)`` (π when ``r ≥ ‖v0‖``), and its angle
  to a base axis ``u`` lies in ``∠(v0, u) ± δ``. A platform axis ``R u'`` is within ``ρ_R`` of
  ``R0 u'``: the platform angle lies in ``∠(v0, R0 u') ± (δ + ρ_R)``.

- Conditioning (only with ``WorkspaceOptions.max_cond``; **Lemma 6**): rows of ``J − J0``
  are at most ``(Δw_i, Δm_i)`` (Lemma 2 below), so ``‖J − J0‖₂ ≤ δ = (Σ dw² + dm²)^½`` and by
  Weyl's inequality ``(σ₁ − δ)/(σ₆ + δ) ≤ cond(J) ≤ (σ₁ + δ)/(σ₆ − δ)`` (``σ_k`` of the
  centre's ``J0``, :func:`cond_bounds`); in the centred form ``δ = min(Σ_k width_k ‖∂_k J‖₂,
  max_corners ‖Σ_k δ_k ∂_k J‖_F) + ½ (Σ W2² + M2²)^½`` (:func:`centred_cond`). Inside needs
  the upper bound ``≤ max_cond``; at one tool axis a lower bound above it makes a position
  cell outside.

A cell is **inside** when every range of every strut meets its constraint. A position cell is
**outside** when one orientation of the cone violates a constraint at every position of the
box: the ranges are computed with ``ρ_R = 0`` at the centre orientation ``R0`` of some
orientation cell, and one of them lies wholly outside its constraint. A position cell is
**inside** when every orientation cell covering the cone is inside for it. Every comparison
keeps a margin :data:`REACH_MARGIN` (relative to the design's size) on the safe side, which
covers the floating-point rounding of these few operations.

Error of a cell
---------------
At a pose, ``J δΠ = K x`` (:mod:`hexcert.errors`), ``y = K x`` has ``|y_i| ≤ T_i`` with
``T_i = Σ_j |K_ij| t_j``. Write ``D = J(Π) − J0`` (``J0`` computed at the centre) and ``M`` the
computed inverse of ``J0``, ``M J0 = I + E0``. From ``J δΠ = y``:

    δΠ = M y − M D δΠ − E0 δΠ.                                          (1)

**Lemma 2 (row bounds).** With ``w0, m0`` the centre's rows ``[w_i, R a_i × w_i]``:
``|w_i − w0_i| ≤ Δw_i := 2 sin(δ_i/2)`` (δ_i as above, from the ball about ``v0``);
``|m_i − m0_i| ≤ Δm_i := ρ_i + ‖a_i‖ Δw_i`` (``Ra×w − R0a×w0 = (Ra − R0a)×w + R0a×(w − w0)``);
the platform-frame direction ``ŵ = Rᵀ w`` moves by ``Δŵ_i ≤ Δw_i + ρ_R``. So
``|(D δΠ)_i| ≤ Δw_i ‖δr‖ + Δm_i ‖δΩ‖``, and every entry of ``K`` moves by at most ``Δw_i``
(base-frame and rail coefficients ``w_k``, ``w·l̂``) or ``Δŵ_i`` (platform-frame ``−ŵ_k``):
``|(K − K0) x|_i ≤ ΔT_i := Δw_i (‖τ^b_i‖ + τ^s_i) + Δŵ_i ‖τ^p_i‖`` (Cauchy-Schwarz over the
three axes; ``τ^b_i``, ``τ^p_i``, ``τ^s_i`` the summed half-widths per axis of the base-frame,
platform-frame and rail sources on strut i).

Let ``β(M_rows, d) = max_{|u| ≤ d} ‖M_rows u‖`` (a convex function over a box of six
variables: the largest of its 32 sign vectors, computed exactly). Take norms of the position
rows ``P_r`` and orientation rows ``P_Ω`` of (1), with ``F_r = sup‖δr‖``, ``F_Ω = sup‖δΩ‖``
over the cell and the tolerance box:

    F ≤ a + N F,    N_k = [β(P_k M, Δw) + e0,  β(P_k M, Δm) + e0]   (k = r, Ω),

``e0 = ‖E0‖_F`` plus its rounding, and ``a_k ≥ sup ‖P_k M y‖`` over the cell and the box:
``β(P_k M, T0 + ΔT)`` (``|y_i| ≤ T_i(Π) ≤ T0_i + ΔT_i``). Where a platform joint is shared
(6-3), ``y`` does not fill that box and the target's ``a`` also takes
``u0 + ε0 + β(P M, ΔT)``, with ``u0`` the certified bound at the centre
(:func:`hexcert.poses.certify_poses`) and ``ε0`` :func:`hexcert.errors.solve_error` of ``M``.

**Theorem.** If the spectral radius of the non-negative 2×2 matrix ``N`` is below 1
(``N_rr < 1``, ``N_ΩΩ < 1``, ``det(I − N) > 0``), then ``J`` is regular at every pose of the
cell and ``F ≤ (I − N)⁻¹ a``. *Proof*: a singular ``J`` has ``J δΠ = 0`` for some
``δΠ ≠ 0``, and (1) with ``y = 0`` gives ``v ≤ N v`` for ``v = (‖δr‖, ‖δΩ‖) ≥ 0``, ``v ≠ 0``,
so ``ρ(N) ≥ 1`` (Collatz-Wielandt). Otherwise ``J`` is regular on the compact cell, ``F`` is
finite, ``(I − N) F ≤ a``, and ``(I − N)⁻¹ = Σ Nᵏ ≥ 0``. ∎ Where the test fails, the cell *may
contain a singularity*: its upper bound is ``inf``, it is refined, never averaged.
``upper(cell)`` is the target's component of ``(I − N)⁻¹ a`` times ``1 +`` :data:`SLOP_PAD`,
and the row bounds carry an absolute pad :data:`ROW_PAD` (×‖a_i‖ for ``Δm``): together they
cover the rounding of the centre's ``J0``, ``K0`` and of the few hundred operations above.

The centred form (second order)
-------------------------------
On a segment ``Π(τ) = x0 + τδ`` from the centre ``x0 = (c, θc, φc)`` to a pose of the cell
(``|δ_k| ≤ width_k``, ``width = (h, Δθ, Δφ)``), **Lemma 3** bounds the derivatives:
``‖ω‖ ≤ ρ``, ``‖ω̇‖ ≤ Ω2 = 2ΔθΔφ + Δφ² sin θb``, ``‖Ȧ_i‖ ≤ r_i``,
``‖Ä_i‖ ≤ A2 = (Ω2 + ρ²)‖a_i‖``; for a fixed base joint (``q ≥ v_lo``) ``‖ẇ‖ ≤ r/v_lo``,
``‖ẅ‖ ≤ A2/v_lo + 3r²/v_lo²``; on a rail (``‖v‖ = l``, ``|w·L| ≥ g``) through
``ṡ = (w·Ȧ)/(w·L)``, ``s̈ (v·L) = v·Ä + ‖v̇‖²``; then ``m``, ``ŵ``, ``T̃``
(:func:`segment_bounds`). **Lemma 4**: ``D = Σ δ_k ∂_k J + D2`` with ``|D2 rows| ≤ ½ (W2, M2)``
gives a second ``N`` (the largest Frobenius norm of ``P_k M D1_l`` over the 32 corners, plus
``β(P_k M, ½ W2 or ½ M2)``); the smaller entry is kept. **Theorem 2**: with
``T̃ = Σ_j σ_ij K_ij t_j`` at the centre's signs (``0 ≤ T − T̃ ≤ E``) and
``u_s = P J⁻¹ (s ∘ T̃)``, ``f ≤ max_{s, corners} ‖u_s(0) + Σ δ_k ∂_k u_s(0)‖ + ½ Z2 + Φ(E)``,
``Φ(Q) = (I − N)⁻¹ [β(P_r M, Q), β(P_Ω M, Q)]``, ``Z2`` from ``Φ`` of the bounds of
``ÿ − J̈ z − 2 J̇ ż`` (:func:`centred_bound`). **Lemma 5**: a constraint ``g`` lies in
``g(0) ± Σ|∂_k g| width_k`` widened by half the range of ``g̈`` (:func:`centred_inside`).

Branch and bound
----------------
*Phase 1 (reachability)*: position cells, from a cube holding the design's reach ball, each
with its orientation cells still undecided. Each round evaluates those cells; a position cell
with an outside orientation cell is outside; one with none left undecided is inside;
otherwise the undecided orientation cells are halved where the orientation's share
``ρ_R·max‖a_i‖`` exceeds the position's ``‖h‖``, and the position cell is halved along its
longest side otherwise, its children inheriting only what is still undecided; a cell whose
centre pose fails at one of its tool axes (:func:`centre_fails`) cannot be inside and is only
halved in position (the order of refinement, not a test). It stops when
``(V_outside − V_inside)/V_inside ≤ volume_gap`` or the cells reach ``min_cell``.
A position cell is also proved outside at the corners ``(θb, φa)``, ``(θb, φb)`` of its
orientation boxes, and inside by Lemma 5. *Phase 2 (error)*: dyadic boxes holding inside cells
(:func:`dyadic_codes`: the cube's halvings named by their cuts), from the ancestors at the
shallowest depth, halved along the same axes, a box holding none dropped; each bounded as
above. ``L`` is the largest certified lower bound at a centre or a peak corner of a box inside
one inside cell (a reachable pose of the workspace, with its witness), raised from each new
worst pose by a pattern search over position and tool axis that stays in the inside cells
(:func:`polish_lower`); every box whose
upper bound exceeds ``L / (1 − rel_gap)`` is halved along its widest dimension (position sides
against ``max‖a_i‖ ×`` orientation half-widths), highest bound first, until
``(U − L)/U ≤ rel_gap`` or the cell budget is spent, which gives a stated partial result.

>>> import hexcert as hc
>>> d = hc.designs.load("jelenkovic2004-table1")
>>> r = certify_region(d, hc.Tolerances.uniform(0.01), cone_deg=20, rel_gap=0.9,
...                    options=RegionOptions(volume_gap=3.0, min_cell=4.0))
>>> r.status, r.lower <= r.upper, r.volume_inside <= r.volume_outside
('converged', True, True)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from itertools import product
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ._checks import as_scalar, check_instance, check_option
from .bounds.core import METHODS
from .designs.gough_stewart import GoughStewart
from .designs.guideway import Guideway
from .errors import (
    TARGETS,
    Tolerances,
    _loop_matrix,
    check_target,
    inverse_jacobian,
    solve_error,
    source_widths,
)
from .exceptions import ClusterLostError, InputError
from .geometry import cross, in_platform_frame
from .kinematics import legs
from .nonlinear import PartsMap
from .poses import certify_poses
from .rotations import skew, tilt_azimuth
from .runs import DaskOptions, LocalPool, close_client, dask_client, run_chunks
from .sources import merged_layout
from .workspace import WorkspaceOptions

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]

REGION_MODELS = ("first-order", "nonlinear")
"""Models :func:`certify_region` knows: the first-order model, or the real robot
(Theorem R, :func:`cell_closure`)."""
STATUSES = ("inside", "outside", "undecided")
"""Status of a position cell."""
REACH_MARGIN = 1e-9
"""Safety margin of every reachability comparison, relative to the design's size (lengths)
or in radians (angles); far above the rounding of the range arithmetic (~1e-15 relative)."""
ROW_PAD = 1e-12
"""Absolute pad on the row bounds ``Δw`` (and ``ROW_PAD·‖a_i‖`` on ``Δm``): covers the
rounding of the centre's Jacobian (entries of order 1 and ‖a‖, rounded to ~1e-16)."""
SLOP_PAD = 1e-9
"""Relative pad on a cell's upper bound, covering the rounding of its few hundred operations."""
DET_MIN = 1e-12
"""Least ``det(I − N)`` accepted (below it the cell is treated as possibly singular)."""
OUTSIDE_CORNERS = ((1, 2), (1, 3), (0, 2), (0, 3))
"""Corners ``(tilt index, azimuth index)`` of an orientation box ``[θa, θb, φa, φb]`` at which a
position cell's outside test is also tried (each is a tool axis of the cone)."""
CERTIFY_BEST = 16
"""Centres certified per round of phase 2 (the highest ``β`` first) for the lower bound ``L``."""
"""Relative pad on a cell's upper bound, covering the rounding of its few hundred operations."""
_SIGNS = np.array([(1.0,) + s for s in product((1.0, -1.0), repeat=5)])
"""The 32 sign vectors of six variables up to a global sign (``β`` is even)."""


@dataclass(frozen=True)
class RegionOptions:
    """Settings of :func:`certify_region`, each with its default."""

    max_cells: int = 20_000_000
    """Budget: most cells (position × orientation) evaluated, both phases together; when it is
    spent the result is partial (``status="budget"``) and says what holds."""
    volume_gap: float = 0.1
    """Phase 1 stops once ``(V_outside − V_inside) / V_inside`` is at most this."""
    min_cell: float | None = None
    """Smallest half-width of a position cell refined for reachability (length units);
    default ``reach · 2⁻¹²``."""
    tilt_cells: int = 2
    """Orientation cells across the tilt range at the start."""
    azimuth_cells: int = 8
    """Orientation cells around the azimuth at the start."""
    chunk: int = 32_768
    """Leaves of phase 2 refined in one round (its largest round: twice as many cells)."""
    task_cells: int = 4096
    """Cells of one task: a round's cells are cut into pieces of this size, evaluated one by
    one in this process or spread over the workers (``jobs``, ``scheduler``); the same pieces
    on every backend, so the bounds do not depend on it (memory: about 10 kB a cell in
    phase 2)."""
    method: str = "auto"
    """Method of the certificates at the cells' centres (:data:`hexcert.bounds.core.METHODS`)."""
    max_seconds: float | None = None
    """Optional wall-clock budget; like ``max_cells``, spending it gives a partial result."""
    reach_share: float = 0.5
    """Share of both budgets that phase 1 (reachability) may use; phase 2 has the rest."""
    crossing_split: bool = True
    """Phase 1 halves only the position box of a cell whose centre pose fails a constraint at
    one of its tool axes (it cannot be inside; only a smaller box can separate its parts),
    never its orientation boxes (the order of refinement only: every bound holds either
    way)."""


@dataclass(frozen=True, eq=False)
class RegionCertificate:
    """The worst-case error over a continuous workspace, and its volume as a bracket.

    ``lower ≤ max error ≤ upper`` where the maximum is over every pose of the proved-inside
    position cells and every orientation of the cone (``upper``: proved; ``lower``: reached at
    ``worst_position``, ``worst_rotation`` by the corner ``witness``). ``volume_inside ≤
    volume of the workspace ≤ volume_outside``.
    """

    lower: float
    """The largest certified lower bound at a pose of a proved-inside cell."""
    upper: float
    """Proved bound over every pose of the proved-inside cells (inf if one may be singular)."""
    worst_position: FloatArray
    """``(3,)`` the pose reaching ``lower``."""
    worst_rotation: FloatArray
    """``(3, 3)``."""
    witness: FloatArray
    """``(n,)`` the corner of the tolerance box reaching ``lower`` (original sources)."""
    labels: tuple
    """Names of the error sources of ``witness``."""
    volume_inside: float
    """Volume of the proved-inside position cells."""
    volume_outside: float
    """Volume of everything not proved outside (an upper bound on the workspace's volume)."""
    cells: pd.DataFrame
    """One row per position cell: ``x_lo … z_hi``, ``status``, ``upper`` (NaN unless inside)."""
    status: str
    """``"converged"`` (both gaps met), ``"budget"`` (cells or time spent: partial), or
    ``"empty"`` (no proved-inside cell)."""
    rel_gap: float
    """The requested ``(U − L)/U``."""
    target: str
    model: str
    cone_deg: float
    cells_evaluated: int
    """Cells (position × orientation) evaluated, both phases."""
    seconds: float
    singular_cells: int
    """Cells of phase 2 that may contain a singularity (upper ``inf``) when it stopped; for
    the real robot (``model="nonlinear"``) also those without the closure's proof."""
    timings: dict = field(default_factory=dict)
    max_cond: float | None = None
    """The conditioning constraint in force (``WorkspaceOptions.max_cond``): only poses whose
    ``cond(J)`` is proved at most this count as inside, and ``upper`` holds over them; None:
    no such constraint (the default)."""

    @property
    def gap(self) -> float:
        """``(U − L) / U`` (1 when ``U`` is inf or nothing is inside)."""
        if not np.isfinite(self.upper) or self.upper <= 0:
            return 0.0 if self.upper == 0 else 1.0
        return float((self.upper - self.lower) / self.upper)

    @property
    def volume_gap(self) -> float:
        """``(V_outside − V_inside) / V_inside`` (inf when nothing is proved inside)."""
        if self.volume_inside <= 0:
            return float("inf")
        return float((self.volume_outside - self.volume_inside) / self.volume_inside)

    def section(self, axis: str = "x", value: float = 0.0) -> pd.DataFrame:
        """The position cells cut by the plane ``axis = value``: their boxes in the two
        other coordinates and their status (the figure of the report)."""
        k = "xyz".index(axis)
        a, b = [c for c in "xyz" if c != axis]
        t = self.cells
        cut = t[(t[f"{axis}_lo"] <= value) & (t[f"{axis}_hi"] >= value)]
        out = cut[[f"{a}_lo", f"{a}_hi", f"{b}_lo", f"{b}_hi", "status"]].copy()
        out.attrs["axis"], out.attrs["value"] = "xyz"[k], float(value)
        return out

    def summary(self, axis: str = "x", value: float = 0.0) -> dict:
        """The result as JSON values (for a table's metadata and ``--json``), with the cells
        of the section ``axis = value``."""
        sec = self.section(axis, value)
        tilt = float(np.degrees(np.arccos(np.clip(self.worst_rotation[2, 2], -1.0, 1.0))))

        def fl(v):
            return float(v) if np.isfinite(v) else None

        return {"lower": fl(self.lower), "upper": fl(self.upper), "gap": fl(self.gap),
                "rel_gap": self.rel_gap, "status": self.status, "target": self.target,
                "model": self.model, "cone_deg": self.cone_deg,
                "volume_inside": self.volume_inside, "volume_outside": self.volume_outside,
                "volume_gap": fl(self.volume_gap), "cells_evaluated": self.cells_evaluated,
                "seconds": self.seconds, "singular_cells": self.singular_cells,
                "max_cond": self.max_cond,
                "worst_position": [float(v) for v in self.worst_position],
                "worst_tilt_deg": tilt,
                "counts": {k: int(v) for k, v in
                           self.cells["status"].value_counts().to_dict().items()},
                "section": {"axis": axis, "value": float(value),
                            "columns": list(sec.columns[:4]),
                            "boxes": np.round(sec.iloc[:, :4].to_numpy(), 9).tolist(),
                            "status": [str(v) for v in sec["status"]]}}

    def statement(self, unit: str = "", factor: float = 1.0) -> str:
        """The global statement in words (values times ``factor``, in ``unit``)."""
        u = f" {unit}" if unit else ""
        who = " of the real robot" if self.model == "nonlinear" else ""
        head = (f"anywhere in the proved workspace, at every tool axis of the "
                f"{self.cone_deg:g}° cone: {self.target} error{who} ≤ {self.upper * factor:.4g}{u} "
                f"(reached: {self.lower * factor:.4g}{u}, gap {100 * self.gap:.2g} %)")
        if self.max_cond is not None:
            head += (f"; the workspace is restricted to poses with cond(J) ≤ {self.max_cond:g} "
                     "(max_cond)")
        if self.status == "budget":
            head += "; partial: the cell budget was spent before the requested gap"
        return head


# -- orientation cells ---------------------------------------------------------------------

def orientation_radius(ob: FloatArray) -> FloatArray:
    """``ρ_R = Δθ + 2 sin(θb/2) Δφ`` of orientation boxes ``(K, 4)`` rows ``[θa, θb, φa, φb]``
    (Lemma 1): every rotation of the box is within angle ``ρ_R`` of the centre's."""
    dth = 0.5 * (ob[:, 1] - ob[:, 0])
    dph = 0.5 * (ob[:, 3] - ob[:, 2])
    return dth + 2.0 * np.sin(0.5 * ob[:, 1]) * dph


def orientation_centres(ob: FloatArray) -> FloatArray:
    """Rotations ``(K, 3, 3)`` at the midpoints of orientation boxes (spin 0)."""
    return tilt_azimuth(0.5 * (ob[:, 0] + ob[:, 1]), 0.5 * (ob[:, 2] + ob[:, 3]), 0.0)


def initial_orientations(cone: float, tilt_cells: int, azimuth_cells: int) -> FloatArray:
    """The cone ``[0, cone] × [0, 2π]`` cut into ``tilt_cells × azimuth_cells`` boxes."""
    th = np.linspace(0.0, cone, tilt_cells + 1)
    ph = np.linspace(0.0, 2 * np.pi, azimuth_cells + 1)
    return np.array([[th[i], th[i + 1], ph[j], ph[j + 1]]
                     for i in range(tilt_cells) for j in range(azimuth_cells)])


# -- reachability of cells -----------------------------------------------------------------

def _angle(v: FloatArray, u: FloatArray) -> FloatArray:
    """Angle between vectors ``v`` and ``u`` (broadcast, last axis 3), accurate near 0 and π."""
    cr = np.linalg.norm(np.cross(v, u), axis=-1)
    return np.arctan2(cr, np.einsum("...k,...k->...", v, u))


def _spread(r: FloatArray, norm: FloatArray) -> FloatArray:
    """``asin(r/‖v0‖)``: the largest angle between ``v0`` and a vector within ``r`` of it
    (π when ``r ≥ ‖v0‖``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = r / norm
    return np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)


@dataclass(frozen=True)
class CellReach:
    """Reachability of N cells (arrays ``(N,)`` unless noted)."""

    inside: NDArray[np.bool_]
    """Every pose of the cell satisfies every constraint."""
    outside: NDArray[np.bool_]
    """At the centre orientation, every position of the box violates a constraint."""
    dw: FloatArray
    """``(N, 6)`` Lemma 2's ``Δw_i``: bound on ``|w_i − w0_i|`` over the cell."""
    s_range: FloatArray | None
    """``(N, 6, 2)`` the rail parameters' range over the cell (guideway), else None."""
    v_lo: FloatArray | None = None
    """``(N, 6)`` lower bound on the strut length ``‖v_i‖`` over the cell (fixed base joints:
    ``‖max(|c'−b| − h, 0)‖ − ρ_i``; a rail: the fixed length ``l``)."""
    wl_lo: FloatArray | None = None
    """``(N, 6)`` lower bound on ``|w_i·l̂_i|`` over the cell (rails:
    ``√(l² − min(d⊥,hi, l)²)/l``), else None."""
    cond_hi: FloatArray | None = None
    """``(N,)`` with ``max_cond``: upper bound on ``cond(J)`` over every pose of the cell
    (:func:`cond_bounds`; inf where it cannot be bounded), else None."""

    def take(self, m) -> CellReach:
        def t(x):
            return None if x is None else x[m]
        return CellReach(self.inside[m], self.outside[m], self.dw[m], t(self.s_range),
                         t(self.v_lo), t(self.wl_lo), t(self.cond_hi))


def cell_reach(design: Design, c: FloatArray, h: FloatArray, R0: FloatArray, rho: FloatArray,
               opts: WorkspaceOptions | None = None) -> CellReach:
    """Reachability of cells with position boxes ``c ± h`` ``(N, 3)`` and orientations within
    angle ``rho`` ``(N,)`` of ``R0`` ``(N, 3, 3)`` (see the module docstring)."""
    opts = opts or WorkspaceOptions()
    a = design.platform_joints
    na = np.linalg.norm(a, axis=1)
    A0 = c[:, None, :] + np.einsum("nij,kj->nki", R0, a)          # (N, 6, 3)
    rho_i = rho[:, None] * na[None, :]                             # (N, 6)
    hn = np.linalg.norm(h, axis=1)[:, None]                        # (N, 1)
    tol = REACH_MARGIN * design.size
    inside = np.ones(c.shape[0], dtype=bool)
    outside = np.zeros(c.shape[0], dtype=bool)
    hb = h[:, None, :]
    s_range = None
    if isinstance(design, GoughStewart):                           # fixed base joints
        B0 = np.broadcast_to(design.base_joints, A0.shape)
        rel = np.abs(A0 - B0)
        dmin = np.linalg.norm(np.maximum(rel - hb, 0.0), axis=-1)
        dmax = np.linalg.norm(rel + hb, axis=-1)
        lo, hi = design.actuator_range()
        inside &= ((dmin - rho_i >= lo + tol) & (dmax + rho_i <= hi - tol)).all(axis=1)
        outside |= ((dmin > hi + tol) | (dmax < lo - tol)).any(axis=1)
        v0 = A0 - B0
        r_in = hn + rho_i
        r_out = np.broadcast_to(hn, rho_i.shape)
        v_lo = dmin - rho_i
        wl_lo = None
    elif isinstance(design, Guideway):                             # sliders on rails
        L = design.rails
        nL = np.linalg.norm(L, axis=1)
        lh = L / nL[:, None]
        ell = design.strut_length
        e0 = A0 - design.rail_start
        along = np.einsum("nik,ik->ni", e0, lh)
        dperp0 = np.linalg.norm(e0 - along[..., None] * lh, axis=-1)
        box_along = np.einsum("nk,ik->ni", h, np.abs(lh))
        high = design.branch == "high"

        def s_bounds(extra):
            t_lo = (along - box_along - extra) / nL
            t_hi = (along + box_along + extra) / nL
            d_lo = np.maximum(dperp0 - hn - extra, 0.0)
            d_hi = dperp0 + hn + extra
            root_lo = np.sqrt(np.maximum(ell**2 - np.minimum(d_lo, ell)**2, 0.0)) / nL
            root_hi = np.sqrt(np.maximum(ell**2 - np.minimum(d_hi, ell)**2, 0.0)) / nL
            if high:
                return t_lo + root_hi, t_hi + root_lo, d_lo, d_hi
            return t_lo - root_lo, t_hi - root_hi, d_lo, d_hi

        s_lo, s_hi, d_lo, d_hi = s_bounds(rho_i)
        st = tol / nL
        inside &= ((d_hi <= ell - tol) & (s_lo >= st) & (s_hi <= 1 - st)).all(axis=1)
        o_lo, o_hi, od_lo, _ = s_bounds(np.zeros_like(rho_i))
        outside |= ((od_lo > ell + tol) | (o_hi < -st) | (o_lo > 1 + st)).any(axis=1)
        s_range = np.stack([s_lo, s_hi], axis=-1)
        # centre's slider: the root at the centre itself
        s_mid = np.clip(0.5 * (s_lo + s_hi), 0.0, 1.0)
        sol = design.solve_legs(A0)
        s0 = np.where(np.isfinite(sol.actuators), sol.actuators, s_mid)
        B0 = design.rail_start + s0[..., None] * L
        v0 = A0 - B0
        ds = np.maximum(s_hi - s0, s0 - s_lo)
        os_ = np.maximum(o_hi - s0, s0 - o_lo)
        r_in = hn + rho_i + np.maximum(ds, 0.0) * nL
        r_out = hn + np.maximum(os_, 0.0) * nL
        v_lo = np.full(rho_i.shape, float(ell))
        wl_lo = np.sqrt(np.maximum(ell**2 - np.minimum(d_hi, ell)**2, 0.0)) / ell
    else:
        raise InputError(f"design: cells are bounded for Gough-Stewart and guideway designs, "
                         f"not {type(design).__name__}")
    if opts.above_base:
        z = A0[..., 2]
        inside &= (z - h[:, 2:3] - rho_i >= tol).all(axis=1)
        outside |= (z + h[:, 2:3] < -tol).any(axis=1)
    nv = np.linalg.norm(v0, axis=-1)
    spread_in = _spread(r_in, nv)
    if opts.joint_cones and design.joint_cone_deg is not None:
        gamma = np.radians(design.joint_cone_deg)
        base_axes, plat_axes = design.joint_axis_vectors
        ang_b = _angle(v0, base_axes[None])
        ang_p = _angle(v0, np.einsum("nij,kj->nki", R0, plat_axes))
        spread_out = _spread(r_out, nv)
        inside &= ((ang_b + spread_in <= gamma - REACH_MARGIN)
                   & (ang_p + spread_in + rho[:, None] <= gamma - REACH_MARGIN)).all(axis=1)
        outside |= ((ang_b - spread_out > gamma + REACH_MARGIN)
                    | (ang_p - spread_out > gamma + REACH_MARGIN)).any(axis=1)
    dw = np.where(spread_in < np.pi, 2.0 * np.sin(0.5 * spread_in), 2.0) + ROW_PAD
    cond_hi = None
    if opts.max_cond is not None:
        # rows of J at the centre: w0 = v0/‖v0‖, m0 = R0 a × w0 (R0 a = A0 − c)
        with np.errstate(divide="ignore", invalid="ignore"):
            w0 = v0 / nv[..., None]
        J0 = np.concatenate([w0, np.cross(A0 - c[:, None, :], w0)], axis=-1)
        dm = rho_i + na * dw + ROW_PAD * (1.0 + na)
        spread_out = _spread(r_out, nv)
        dw_out = np.where(spread_out < np.pi, 2.0 * np.sin(0.5 * spread_out), 2.0) + ROW_PAD
        dm_out = na * dw_out + ROW_PAD * (1.0 + na)
        cond_hi, _ = cond_bounds(J0, dw, dm)
        _, cond_lo = cond_bounds(J0, dw_out, dm_out)
        inside &= cond_hi <= opts.max_cond
        outside |= cond_lo > opts.max_cond
    return CellReach(inside & ~outside, outside, dw, s_range, v_lo, wl_lo, cond_hi)


EPS = float(np.finfo(float).eps)


def inverse_residual(M: FloatArray, J: FloatArray) -> FloatArray:
    """``e0 ≥ ‖M J − I‖₂`` ``(N,)`` for computed inverses ``M`` of ``J`` ``(N, 6, 6)``: the
    computed residual's Frobenius norm plus ``γ ‖|M| |J|‖_F``, ``γ = 48 ε``, its own rounding
    (Theorem 1 and Lemma 6b of ``docs/continuous.md``)."""
    E = M @ J
    E[:, np.arange(6), np.arange(6)] -= 1.0
    n = E.shape[0]
    return (np.linalg.norm(E.reshape(n, -1), axis=1)
            + 8 * 6 * EPS * np.linalg.norm((np.abs(M) @ np.abs(J)).reshape(n, -1), axis=1))

COND_PAD = 1e-12
"""Pad on the singular values of the centre's ``J0`` (relative to ``‖J0‖_F``), covering the
SVD's backward error (of order ``36 u ‖J0‖``) with a wide margin."""


def cond_bounds(J0: FloatArray, dw: FloatArray, dm: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Bounds ``(cond_hi, cond_lo)`` ``(N,)`` on ``cond(J) = σ₁/σ₆`` over every ``J`` whose
    rows differ from the centre's ``J0`` ``(N, 6, 6)`` by at most ``dw`` ``(N, 6)`` in their
    first three entries and ``dm`` in their last three (Lemma 2, and Lemma 6 of
    ``docs/continuous.md``).

    ``‖J − J0‖₂ ≤ ‖J − J0‖_F ≤ δ = (Σ_i dw_i² + dm_i²)^½``, and by Weyl's inequality for
    singular values ``|σ_k(J) − σ_k(J0)| ≤ δ``, so ``(σ₁ − δ)/(σ₆ + δ) ≤ cond(J) ≤
    (σ₁ + δ)/(σ₆ − δ)`` (the upper one where ``σ₆ > δ``, else inf). The computed singular
    values of ``J0`` are taken ± :data:`COND_PAD` ``‖J0‖_F``; NaN rows (no strut direction)
    give ``(inf, 0)``. (In the frame of ``J0⁻¹``, Lemma 6b, row bounds gain little: the
    centred form, :func:`centred_cond`, is where it pays.)"""
    ok = np.isfinite(J0).all(axis=(1, 2)) & np.isfinite(dw).all(axis=1) & \
        np.isfinite(dm).all(axis=1)
    hi = np.full(J0.shape[0], np.inf)
    lo = np.zeros(J0.shape[0])
    if ok.any():
        sv = np.linalg.svd(J0[ok], compute_uv=False)
        pad = COND_PAD * np.sqrt((J0[ok] ** 2).sum(axis=(1, 2)))
        delta = np.sqrt((dw[ok] ** 2 + dm[ok] ** 2).sum(axis=1)) + pad
        s1, s6 = sv[:, 0], sv[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(s6 > delta, (s1 + delta) / (s6 - delta), np.inf) * (1 + 1e-12)
            down = np.maximum(s1 - delta, 0.0) / (s6 + delta) * (1 - 1e-12)
        hi[ok], lo[ok] = up, down
    return hi, lo


@dataclass(frozen=True)
class _InverseFrame:
    """The computed inverse ``M`` of ``J0`` ``(N, 6, 6)`` with what Lemma 6b needs of it: a
    bound ``norm`` on ``‖M‖₂`` and ``e0 ≥ ‖M J0 − I‖₂`` (computed residual plus its rounding);
    inf where ``J0`` is singular in floating point."""

    M: FloatArray
    norm: FloatArray
    e0: FloatArray

    @classmethod
    def of(cls, J0: FloatArray, U: FloatArray, s: FloatArray, Vt: FloatArray) -> _InverseFrame:
        """From the SVD ``J0 ≈ U diag(s) Vt``: ``M = Vtᵀ diag(1/s) Uᵀ``, whose norm is ``1/s₆``
        up to the rounding of the product (of order ``36 u ‖M‖``, covered by
        :data:`COND_PAD` ``‖M‖_F``); ``M`` is not trusted otherwise: ``e0`` is
        :func:`inverse_residual`."""
        n = J0.shape[0]
        M = np.zeros_like(J0)
        norm = np.full(n, np.inf)
        e0 = np.full(n, np.inf)
        good = s[:, -1] > 0
        if good.any():
            Mg = np.matmul(Vt[good].swapaxes(1, 2) / s[good][:, None, :], U[good].swapaxes(1, 2))
            M[good] = Mg
            fro = np.sqrt((Mg ** 2).sum(axis=(1, 2)))
            norm[good] = (1 + 1e-12) / s[good, -1] + COND_PAD * fro
            e0[good] = inverse_residual(Mg, J0[good])
        return cls(M, norm, e0)


def preconditioned_cond(inv: _InverseFrame, s1_hi: FloatArray, eta: FloatArray) -> FloatArray:
    """``cond(J) ≤ s1_hi ‖M‖₂ / (1 − e0 − η)`` ``(N,)`` (inf where ``e0 + η ≥ 1``) for every
    ``J`` with ``σ₁(J) ≤ s1_hi`` and ``‖M (J − J0)‖₂ ≤ η`` (Lemma 6b of
    ``docs/continuous.md``): ``M J = I + E0 + M (J − J0)`` has ``σ₆(M J) ≥ 1 − e0 − η``, and
    ``σ₆(M J) ≤ ‖M‖₂ σ₆(J)``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = 1.0 - inv.e0 - eta * (1 + 1e-12)
        out = np.where(room > 0, s1_hi * inv.norm / room, np.inf) * (1 + 1e-12)
    return np.where(np.isfinite(out), out, np.inf)


def centred_inside(design: Design, c: FloatArray, h: FloatArray, ob: FloatArray,
                   cr: CellReach, opts: WorkspaceOptions | None = None) -> NDArray[np.bool_]:
    """Cells proved inside by the centred form of every constraint (Lemma 5 of
    ``docs/continuous.md``): a constraint's value at the centre, plus ``Σ_k |∂_k g| ·
    width_k`` (its exact derivative at the centre over the cell), plus half a bound on its
    second derivative along every segment of the cell (Lemma 3). ``cr`` is
    :func:`cell_reach` of the same cells (its strut bounds ``v_lo``, ``wl_lo``)."""
    opts = opts or WorkspaceOptions()
    n = c.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    R0 = orientation_centres(ob)
    lg = legs(design, c, R0, jacobian=False)
    na = np.linalg.norm(design.platform_joints, axis=1)
    dth = 0.5 * (ob[:, 1] - ob[:, 0])
    dph = 0.5 * (ob[:, 3] - ob[:, 2])
    width = np.concatenate([h, dth[:, None], dph[:, None]], axis=1)
    _, dw, dwh, dA = centre_derivatives(design, lg.w, lg.Ra, lg.q, R0,
                                        0.5 * (ob[:, 2] + ob[:, 3]), loop=None)
    assert cr.v_lo is not None
    sb = segment_bounds(design, np.zeros(len(design.error_sources)), h, ob, cr.v_lo, cr.wl_lo)
    rho = (dth + 2.0 * np.sin(0.5 * ob[:, 1]) * dph)[:, None]
    om2 = (2.0 * dth * dph + dph**2 * np.sin(ob[:, 1]))[:, None]
    r_i = np.linalg.norm(h, axis=1)[:, None] + rho * na
    A2 = (om2 + rho**2) * na

    def spread(d):                      # Σ_k |∂_k g| width_k, d (n, 5, 6)
        return np.einsum("nki,nk->ni", np.abs(d), width)

    tol = REACH_MARGIN * design.size
    inside = sb.valid.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        if isinstance(design, GoughStewart):
            lo, hi = design.actuator_range()
            lin = spread((dA * lg.w[:, None]).sum(axis=-1))            # q̇ = w·Ȧ
            q_lo = lg.q - lin - 0.5 * A2                                # q̈ ≥ −‖Ä‖
            q_hi = lg.q + lin + 0.5 * (A2 + r_i**2 / cr.v_lo)           # q̈ ≤ ‖Ä‖ + ‖Ȧ‖²/q
            inside &= ((q_lo >= lo + tol) & (q_hi <= hi - tol)).all(axis=1)
        elif isinstance(design, Guideway):
            assert cr.wl_lo is not None
            ell = float(design.strut_length)
            nL = np.linalg.norm(design.rails, axis=1)
            g_lo = nL * cr.wl_lo
            root = cr.wl_lo >= np.sqrt(max(ell**2 - (ell - tol) ** 2, 0.0)) / ell
            sdot = ((dA * lg.w[:, None]).sum(axis=-1)
                    / np.einsum("nij,ij->ni", lg.w, design.rails)[:, None, :])
            V1 = r_i * (1.0 + nL / g_lo)
            s2 = (A2 + V1**2 / ell) / g_lo                              # |s̈|
            half = spread(sdot) + 0.5 * s2
            st = tol / nL
            s0 = lg.actuators
            inside &= (root & (s0 - half >= st) & (s0 + half <= 1 - st)).all(axis=1)
        else:
            raise InputError(f"design: cells are bounded for Gough-Stewart and guideway "
                             f"designs, not {type(design).__name__}")
        if opts.above_base:
            z_lo = lg.A[..., 2] - spread(dA[..., 2]) - 0.5 * A2
            inside &= (z_lo >= tol).all(axis=1)
        if opts.joint_cones and design.joint_cone_deg is not None:
            cos_g = np.cos(np.radians(design.joint_cone_deg) - REACH_MARGIN)
            base_axes, plat_axes = design.joint_axis_vectors
            cb = np.einsum("nij,ij->ni", lg.w, base_axes)               # w·u
            cb_lo = cb - spread((dw * base_axes).sum(axis=-1)) - 0.5 * sb.W2
            cp = np.einsum("nij,ij->ni", in_platform_frame(R0, lg.w), plat_axes)   # ŵ·u'
            cp_lo = cp - spread((dwh * plat_axes).sum(axis=-1)) - 0.5 * sb.Wh2
            inside &= ((cb_lo >= cos_g) & (cp_lo >= cos_g)).all(axis=1)
    inside &= np.isfinite(lg.q).all(axis=1)
    if opts.max_cond is not None:       # cond(J) over the cell: Lemma 6, or its centred form
        if cr.cond_hi is None:
            raise InputError("centred_inside: with max_cond, cr must come from cell_reach "
                             "with the same workspace options")
        ok = cr.cond_hi <= opts.max_cond
        try_ = np.flatnonzero(inside & ~ok)
        if try_.size:
            cc_hi = centred_cond(design, lg.w[try_], lg.Ra[try_], lg.q[try_], R0[try_],
                                 ob[try_], width[try_], sb.W2[try_], sb.M2[try_])
            ok[try_] = cc_hi <= opts.max_cond
        inside &= ok
    return inside


def centred_cond(design: Design, w: FloatArray, Ra: FloatArray, q: FloatArray,
                 R0: FloatArray, ob: FloatArray, width: FloatArray, W2: FloatArray,
                 M2: FloatArray) -> FloatArray:
    """Upper bound ``(N,)`` on ``cond(J)`` over cells from the centre's exact derivative (the
    centred form of Lemma 6, ``docs/continuous.md``): ``J(Π) = J0 + D1(δ) + D2`` along the
    segment from the centre (Lemma 4), ``D1(δ) = Σ_k δ_k ∂_k J``, rows of ``D2`` at most
    ``½ (W2_i, M2_i)`` (Lemma 3), so ``‖J − J0‖₂ ≤ min(Σ_k width_k ‖∂_k J‖₂,
    max_corners ‖D1‖_F) + ½ (Σ_i W2_i² + M2_i²)^½`` (a norm of a linear function of ``δ`` is
    convex: its maximum over the box is at a corner), and Weyl's inequality as in
    :func:`cond_bounds`; and the same in the frame of ``M ≈ J0⁻¹`` (Lemma 6b,
    :func:`preconditioned_cond`): ``‖M (J − J0)‖₂ ≤ max_corners ‖M D1‖_F + ‖M‖₂ ½ (Σ_i W2_i²
    + M2_i²)^½``, the smaller bound kept. ``w``,
    ``Ra``, ``q`` ``(N, 6, ...)`` at the centres ``R0``; ``width`` ``(N, 5)`` the half-widths
    in ``(p, θ, φ)``."""
    n = w.shape[0]
    dJ, _, _, _ = centre_derivatives(design, w, Ra, q, R0, 0.5 * (ob[:, 2] + ob[:, 3]),
                                     loop=False)
    D = _CORNERS[None] * width[:, None, :]                              # (n, 32, 5)

    def corners(dJ):
        """``max_corners ‖Σ_k δ_k dJ_k‖_F`` ``(n,)``."""
        D1 = np.matmul(D, dJ.reshape(n, 5, 36))                         # (n, 32, 36)
        return np.sqrt((D1 * D1).sum(axis=-1)).max(axis=1)

    spec = np.linalg.norm(dJ.reshape(n * 5, 6, 6), ord=2, axis=(1, 2)).reshape(n, 5)

    with np.errstate(invalid="ignore"):
        d2 = 0.5 * np.sqrt((W2**2 + M2**2).sum(axis=1))
    delta = (np.minimum(np.einsum("nk,nk->n", spec, width), corners(dJ)) + d2) * (1 + 1e-9) \
        + 8 * ROW_PAD
    J0 = np.concatenate([w, cross(Ra, w)], axis=-1)
    hi = np.full(n, np.inf)
    ok = np.isfinite(J0).all(axis=(1, 2)) & np.isfinite(delta)
    if ok.any():
        U, sv, Vt = np.linalg.svd(J0[ok])
        d = delta[ok] + COND_PAD * np.sqrt((J0[ok] ** 2).sum(axis=(1, 2)))
        s1, s6 = sv[:, 0], sv[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            hi[ok] = np.where(s6 > d, (s1 + d) / (s6 - d), np.inf) * (1 + 1e-12)
        inv = _InverseFrame.of(J0[ok], U, sv, Vt)
        MdJ = np.zeros_like(dJ)
        MdJ[ok] = np.matmul(inv.M[:, None], dJ[ok])
        with np.errstate(invalid="ignore"):
            eta = (corners(MdJ)[ok] + inv.norm * (d2[ok] + 8 * ROW_PAD)) * (1 + 1e-9)
        hi[ok] = np.minimum(hi[ok], preconditioned_cond(inv, s1 + d, eta))
    return hi


# -- error bound of cells ------------------------------------------------------------------

def box_norm(M: FloatArray, d: FloatArray) -> FloatArray:
    """``β(M, d) = max_{|u| ≤ d} ‖M u‖`` for ``M`` ``(N, r, 6)``, ``d ≥ 0`` ``(N, 6)``: the
    largest over the 32 sign vectors (exact: a convex function peaks at a corner)."""
    V = np.matmul(M * d[:, None, :], _SIGNS.T)                  # (N, r, 32)
    return np.sqrt(np.einsum("nrs,nrs->ns", V, V).max(axis=1))


def _strut_widths(design: Design, t_src: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per strut: ``‖τ^b_i‖ + τ^s_i`` (base-frame and rail sources, moved by ``Δw``) and
    ``‖τ^p_i‖`` (platform-frame sources, moved by ``Δŵ``), from the source table."""
    tb = np.zeros((6, 3))
    tp = np.zeros((6, 3))
    ts = np.zeros(6)
    for j, s in enumerate(design.error_sources):
        rule = s.kind.rule.name
        for i in s.struts:
            if rule == "base-axis":
                tb[i, s.axis] += t_src[j]
            elif rule == "platform-axis":
                tp[i, s.axis] += t_src[j]
            elif rule == "rail":
                ts[i] += t_src[j]
            elif rule != "length":
                raise InputError(f"certify_region: error sources of kind {rule!r} have no "
                                 "cell bound yet")
    return np.linalg.norm(tb, axis=1) + ts, np.linalg.norm(tp, axis=1)


@dataclass(frozen=True)
class CellErrors:
    """Error bounds of N cells (arrays ``(N,)``)."""

    upper: FloatArray
    """Proved bound on the certified worst case over every pose of the cell (inf: may be
    singular)."""
    centre: FloatArray
    """An upper bound at the centre pose: ``β(P M, T0)`` (the exact worst case where every
    source acts on one strut), or the certified bound; ``inf`` where singular."""
    singular: NDArray[np.bool_]
    """The cell may contain a singular pose (the spectral test failed)."""
    corner: FloatArray | None = None
    """``(N, 5)`` the corner ``(p, θ, φ)`` of the cell where the centred form's linear part
    peaks (NaN where it was not computed): a pose of the cell for the lower bound."""
    corner_value: FloatArray | None = None
    """``(N,)`` the linear part's value there (an estimate of the error at that corner)."""
    centred: FloatArray | None = None
    """``(N,)`` the centred form's bound alone (inf where it was not computed or failed);
    ``upper`` is the smaller of it and the first bound."""
    closure: tuple[NDArray[np.int_], CellClosure] | None = None
    """With ``model="nonlinear"``: the cells (indices) where Theorem 1 held and the real
    robot's closure there (:func:`cell_closure`)."""


def cell_errors(design: Design, tolerances: Tolerances, c: FloatArray, h: FloatArray,
                R0: FloatArray, rho: FloatArray, target: str = "position",
                method: str = "auto", dw: FloatArray | None = None,
                ob: FloatArray | None = None, centred_above: float = -np.inf,
                model: str = "first-order") -> CellErrors:
    """Upper bound of the certified worst-case first-order error over whole cells (the
    Theorem of the module docstring); ``dw`` from :func:`cell_reach` when already known.

    Where a platform joint is shared (6-3), ``y = K x`` does not fill the box ``|y| ≤ T`` and
    the target's ``a`` also takes the certified bound at the centre
    (:func:`hexcert.poses.certify_poses` with ``method``).

    With the orientation boxes ``ob`` ``(N, 4)`` (then ``R0`` and ``rho`` must be theirs:
    :func:`orientation_centres`, :func:`orientation_radius`), the bound is also taken in the
    centred form (Theorem 2, :func:`centred_bound`) where the first bound exceeds
    ``centred_above``, and the smaller of the two is returned.

    With ``model="nonlinear"`` the bound holds for the real robot (Theorem R,
    :func:`cell_closure`): the first-order bound plus the closure's proved excess; a cell
    without the closure's proof gets ``inf`` and is flagged in ``singular`` (refined like a
    cell that may hold a singularity)."""
    rows = check_target(target)
    tgt = 0 if rows.start == 0 else 1
    if ob is not None and not (np.asarray(ob)[:, :2] <= 0.5 * np.pi).all():
        raise InputError("ob: orientation boxes must have tilts in [0, 90°] (Lemma 3 bounds "
                         "the axis' turning rate there)")
    cr = None
    if dw is None or ob is not None or model == "nonlinear":
        cr = cell_reach(design, c, h, R0, rho)
        dw = cr.dw
    lg = legs(design, c, R0)
    Jinv, _, singular = inverse_jacobian(lg.J)
    t_src = source_widths(design, tolerances)
    K0, C0 = _loop_matrix(design, lg.w, in_platform_frame(R0, lg.w))
    T0 = np.abs(K0) @ t_src                      # T_i = Σ_j |K_ij| t_j
    na = np.linalg.norm(design.platform_joints, axis=1)
    dm = rho[:, None] * na + na * dw + ROW_PAD * (1.0 + na)
    dwh = dw + rho[:, None]
    tw_b, tw_p = _strut_widths(design, t_src)
    dT = dw * tw_b + dwh * tw_p
    shared = bool(merged_layout(design).shared)
    ok = ~singular & np.isfinite(T0).all(axis=1)
    n_all = c.shape[0]
    up = np.full(n_all, np.inf)
    centre = np.full(n_all, np.inf)
    sing = ~ok
    if not ok.any():
        return CellErrors(up, centre, sing)
    idx = np.flatnonzero(ok)
    M, J = Jinv[ok], lg.J[ok]
    e0 = inverse_residual(M, J)
    Mr, MO = M[:, 0:3], M[:, 3:6]
    dwk, dmk, dTk, Tk = dw[ok], dm[ok], dT[ok], T0[ok]
    # N in the order (position, orientation): rows k, columns ‖δr‖ (Δw) and ‖δΩ‖ (Δm)
    N = np.stack([np.stack([box_norm(Mr, dwk), box_norm(Mr, dmk)], -1),
                  np.stack([box_norm(MO, dwk), box_norm(MO, dmk)], -1)], -2) + e0[:, None, None]
    a_k = np.stack([box_norm(Mr, Tk + dTk), box_norm(MO, Tk + dTk)], -1)
    c_t = box_norm(M[:, rows], Tk)
    if shared:
        cert = certify_poses(design, c[ok], R0[ok], tolerances, target, method)
        eps0 = solve_error(J, M, K0[ok], t_src, rows)
        a_k[:, tgt] = np.minimum(a_k[:, tgt], cert.upper + eps0 + box_norm(M[:, rows], dTk))
        c_t = np.minimum(c_t, cert.upper)
    centre[idx] = c_t
    ct = None
    if ob is not None and cr is not None:
        assert cr.v_lo is not None
        sb = segment_bounds(design, t_src, h[ok], ob[ok], cr.v_lo[ok],
                            None if cr.wl_lo is None else cr.wl_lo[ok])
        ct = _fill_geometry(centre_terms(design, M, lg.w[ok], lg.Ra[ok], lg.q[ok], R0[ok],
                                         ob[ok], K0[ok], t_src), c[ok], h[ok], M)
        # Lemma 4: D = Σ δ_k ∂_k J + D2, |D2 rows| ≤ ½ (W2, M2)
        with np.errstate(invalid="ignore"):      # inf bounds where the strut bound fails
            N2 = ct.N1 + 0.5 * np.stack(
                [np.stack([box_norm(Mr, sb.W2), box_norm(Mr, sb.M2)], -1),
                 np.stack([box_norm(MO, sb.W2), box_norm(MO, sb.M2)], -1)], -2) \
                + e0[:, None, None]
        N2 = np.where(sb.valid[:, None, None] & np.isfinite(N2), N2, np.inf)
        N = np.minimum(N, N2)
    det = (1.0 - N[:, 0, 0]) * (1.0 - N[:, 1, 1]) - N[:, 0, 1] * N[:, 1, 0]
    good = (N[:, 0, 0] < 1.0) & (N[:, 1, 1] < 1.0) & (det > DET_MIN)
    with np.errstate(divide="ignore", invalid="ignore"):
        Ninv = np.stack([np.stack([1.0 - N[:, 1, 1], N[:, 0, 1]], -1),
                         np.stack([N[:, 1, 0], 1.0 - N[:, 0, 0]], -1)], -2) / det[:, None, None]
        F = np.einsum("nj,nj->n", Ninv[:, tgt], a_k) * (1.0 + SLOP_PAD)
    up[idx[good]] = F[good]
    sing[idx[~good]] = True

    closure: list[tuple[NDArray[np.int_], CellClosure]] = []

    def real_robot() -> None:
        """Theorem R on the cells of ``up``'s first-order bound (model nonlinear)."""
        if model != "nonlinear" or not good.any():
            return
        assert cr is not None and cr.v_lo is not None
        g = idx[good]
        Mg, Ng, Ig, ag = M[good], N[good], Ninv[good], a_k[good]
        Ubar = strut_reach(Mg, Ng, Ig, ag, (Tk + dTk)[good], lg.Ra[g], na, rho[g])
        cc = cell_closure(Mg, Ng, Ig, ag, Ubar, na, PartsMap.of(design, t_src).part_radii,
                          cr.v_lo[g])
        with np.errstate(invalid="ignore"):
            up[g] = np.where(cc.proved, (up[g] + cc.excess[:, tgt]) * (1.0 + SLOP_PAD), np.inf)
        sing[g[~cc.proved]] = True
        closure.append((g, cc))

    if ct is None:
        real_robot()
        return CellErrors(up, centre, sing, closure=closure[0] if closure else None)
    corner = np.full((n_all, 5), np.nan)
    corner[idx] = ct.x0
    value = np.full(n_all, np.nan)
    value[idx] = c_t
    centred = np.full(n_all, np.inf)
    run = good & (F > centred_above)
    if run.any() and ob is not None:
        g = idx[run]
        cb = centred_bound(design, t_src, h[g], ob[g], ct.take(run), sb.take(run), M[run],
                           K0[g], T0[g], dT[g], dw[g], dwh[g], Ninv[run], e0[run], rows)
        up[g] = np.minimum(up[g], cb.upper)
        centred[g] = cb.upper
        corner[g] = cb.corner
        value[g] = cb.value
    real_robot()
    return CellErrors(up, centre, sing, corner, value, centred,
                      closure[0] if closure else None)


CLOSURE_ITERATIONS = 12
"""Most steps of the fixed-point iteration of :func:`cell_closure` (it settles in 2–4 at
small tolerances)."""

CLOSURE_WIDEN = 1.01
"""The settled enclosure is widened by this factor before the test (as in
:func:`hexcert.nonlinear.enclose`): the image of a box a little above the fixed point lies
inside it where the map contracts."""


@dataclass(frozen=True)
class CellClosure:
    """The real robot's closure over N cells (Theorem R of ``docs/continuous.md``)."""

    proved: NDArray[np.bool_]
    """``(N,)`` the test holds: at every pose of the cell and every ``z`` of the box the
    perturbed robot has exactly one assembly with ``y − y¹`` in the block ball ``excess``
    about the first-order error ``y¹ = J(Π)⁻¹ K(Π) z``, the one continued from the nominal
    pose along ``s z``, ``s ∈ [0, 1]``, and its Jacobian is regular there."""
    excess: FloatArray
    """``(N, 2)`` bounds on ``‖δr − δr¹‖``, ``‖ω − δΩ¹‖``: the real robot against the
    first-order model at the same pose and ``z`` (inf where not proved)."""
    contraction: FloatArray
    """``(N,)`` the spectral radius of the derivative's block bound (``< 1`` where proved)."""
    Ubar: FloatArray
    """``(N, 6)`` the bounds on ``‖u_i¹‖`` it used (:func:`strut_reach`)."""
    F_w: FloatArray
    """``(N,)`` the bound on ``‖δΩ¹‖`` it used."""


def strut_reach(M: FloatArray, Nb: FloatArray, Ninv: FloatArray, a: FloatArray,
                T: FloatArray, Ra0: FloatArray, na: FloatArray, rho: FloatArray) -> FloatArray:
    """``Ū`` ``(N, 6)``: ``‖u_i¹‖ = ‖δr¹ + δΩ¹ × R a_i‖ ≤ Ū_i`` over the cell and the box
    (Theorem R): with ``N_i = [I, −[R0 a_i]×]`` at the centre and ``F = (I − N)⁻¹ a``,
    ``y¹ = M K z − (M D + E0) y¹`` gives
    ``‖N_i y¹‖ ≤ β(N_i M, T) + (N F)_r + ‖a_i‖ (N F)_Ω``, and ``R a_i`` is within
    ``ρ_R ‖a_i‖`` of ``R0 a_i`` (Lemma 1): ``+ ρ_R ‖a_i‖ F_Ω``. ``T`` ``(N, 6)`` bounds
    ``|K(Π) z|`` (``T0 + ΔT``), ``Ra0`` ``(N, 6, 3)`` the centre's ``R0 a_i``."""
    n = M.shape[0]
    NM = M[:, None, 0:3] - np.matmul(skew(Ra0), M[:, None, 3:6])          # (N, 6, 3, 6)
    first = box_norm(NM.reshape(n * 6, 3, 6), np.repeat(T, 6, axis=0)).reshape(n, 6)
    F = np.einsum("nkl,nl->nk", Ninv, a)
    NF = np.einsum("nkl,nl->nk", Nb, F)
    return (first + NF[:, :1] + na * (NF[:, 1:] + rho[:, None] * F[:, 1:])) * (1.0 + SLOP_PAD)


@dataclass(frozen=True)
class ClosureTerms:
    """Strut by strut, the bounds of Theorem R on ``Y_z(ε)`` (arrays ``(N, 6)``)."""

    phi: FloatArray
    """``φ̄_i ≥ |Φ_i(y, z)|``."""
    ubar: FloatArray
    """``ū_i ≥ ‖u_i‖``."""
    theta: FloatArray
    """``(N, 1)`` ``θ ≥ ‖ω‖``."""
    d_r: FloatArray
    """``|∂Φ_i/∂δr ξ_r| ≤ d_r ‖ξ_r‖``."""
    d_w: FloatArray
    """``|∂Φ_i/∂ω ξ_Ω| ≤ d_w ‖ξ_Ω‖``."""


def closure_terms(eps: FloatArray, Ubar: FloatArray, F_w: FloatArray, na: FloatArray,
                  radii: tuple[FloatArray, FloatArray, FloatArray],
                  v_lo: FloatArray) -> ClosureTerms:
    """:class:`ClosureTerms` for the block radii ``eps`` ``(N, 2)`` about ``y¹``, the strut
    bounds ``Ubar`` (:func:`strut_reach`) and ``F_w`` ``(N,)`` ``≥ ‖δΩ¹‖`` (see
    :func:`cell_closure` for each inequality)."""
    abar, bbar, qbar = radii
    th = F_w[:, None] + eps[:, 1:]
    em1 = np.expm1(th)
    ubar = (Ubar + eps[:, :1] + na * eps[:, 1:] + (em1 - th) * na + em1 * abar + abar + bbar)
    phi = (em1 - th) * na + em1 * abar + np.maximum(ubar**2, qbar**2) / (2.0 * v_lo)
    d_r = ubar / v_lo
    d_w = em1 * na + np.exp(th) * abar + np.exp(th) * ubar * (na + abar) / v_lo
    return ClosureTerms(phi, ubar, th, d_r, d_w)


def cell_closure(M: FloatArray, Nb: FloatArray, Ninv: FloatArray, a: FloatArray,
                 Ubar: FloatArray, na: FloatArray,
                 radii: tuple[FloatArray, FloatArray, FloatArray],
                 v_lo: FloatArray) -> CellClosure:
    """Theorem R: the real robot over whole cells, from the pieces of Theorem 1.

    ``M`` ``(N, 6, 6)`` the centre's computed ``J0⁻¹``, ``Nb`` ``(N, 2, 2)`` the block bound
    ``N`` of ``M (J(Π) − J0) + E0`` and ``Ninv = (I − N)⁻¹``, ``a`` ``(N, 2)`` bounds on
    ``‖P_k M K(Π) z‖`` over the cell and the box, ``Ubar`` ``(N, 6)`` bounds on ``‖u_i¹‖``
    (:func:`strut_reach`), ``na`` ``(6,)`` ``‖a_i‖``, ``radii`` the bounds ``(ā, b̄, q̄)`` on
    ``‖α_i‖``, ``‖β_i‖``, ``|δq_i|`` over the box
    (:attr:`hexcert.nonlinear.PartsMap.part_radii`), ``v_lo`` ``(N, 6)`` lower bounds on the
    nominal strut lengths over the cell.

    The closure is ``J(Π) y = K(Π) z − Φ(y, z)`` exactly (:mod:`hexcert.nonlinear`). On the
    block ball ``Y_z(ε) = {‖(y − y¹)_r‖ ≤ ε_r, ‖(y − y¹)_Ω‖ ≤ ε_Ω}`` about the first-order
    error ``y¹``, with ``θ = F_Ω + ε_Ω ≥ ‖ω‖`` and
    ``ū_i = Ū_i + ε_r + ‖a_i‖ ε_Ω + c₂(θ) ‖a_i‖ + (e^θ − 1) ā_i + ā_i + b̄_i ≥ ‖u_i‖``:

        |Φ_i| ≤ φ̄_i = c₂(θ) ‖a_i‖ + (e^θ − 1) ā_i + max(ū_i², q̄_i²) / (2 q_i),
        |∂Φ_i/∂y ξ| ≤ (ū_i / q_i) ‖ξ_r‖
                      + ((e^θ − 1) ‖a_i‖ + e^θ ā_i + e^θ ū_i (‖a_i‖ + ā_i) / q_i) ‖ξ_Ω‖,

    ``q_i ≥ v_lo``. The map ``T(y) = y¹ − J(Π)⁻¹ Φ(y, z)`` takes ``Y_z(ε)`` into
    ``Y_z(ε')``, ``ε' = (I − N)⁻¹ n(ε)``, ``n_k = β(P_k M, φ̄)``. The iteration from 0,
    widened by :data:`CLOSURE_WIDEN`, is tested for ``ε' < ε`` (Brouwer: a fixed point inside
    ``Y_z``) and for the spectral radius of ``(I − N)⁻¹ Λ`` below 1, ``Λ_kl = β(P_k M, D_l)``
    (a contraction in a weighted block norm: one fixed point in ``Y_z``; for ``s z`` the ball
    moves with ``s y¹`` and the same ``ε`` holds, so the fixed point is continuous in ``s``,
    0 at ``s = 0``: the continued assembly). Every result carries :data:`SLOP_PAD`."""
    blocks = (M[:, 0:3], M[:, 3:6])
    pad = 1.0 + SLOP_PAD
    F_w = np.einsum("nl,nl->n", Ninv[:, 1], a) * pad

    def image(eps):
        """``(I − N)⁻¹ n(ε)`` and the terms it came from."""
        ct = closure_terms(eps, Ubar, F_w, na, radii, v_lo)
        n = np.stack([box_norm(B, ct.phi) for B in blocks], axis=-1) * pad
        return np.einsum("nkl,nl->nk", Ninv, n) * pad, ct

    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        eps = np.zeros((M.shape[0], 2))
        for _ in range(CLOSURE_ITERATIONS):
            new, _ = image(eps)
            settled = np.all(np.abs(new - eps) <= 1e-6 * np.abs(new), axis=1)
            eps = new
            if settled.all() or not np.isfinite(eps).any():
                break
        eps = eps * CLOSURE_WIDEN
        img, ct = image(eps)
        inside = np.all((img < eps) | (img == 0), axis=1)     # 0: no tolerance, Φ ≡ 0
        lam = np.stack([np.stack([box_norm(B, ct.d_r), box_norm(B, ct.d_w)], -1)
                        for B in blocks], axis=-2) * pad
        C = Ninv @ lam * pad
        half = 0.5 * (C[:, 0, 0] + C[:, 1, 1])
        disc = np.sqrt(0.25 * (C[:, 0, 0] - C[:, 1, 1])**2 + C[:, 0, 1] * C[:, 1, 0])
        radius = (half + disc) * pad
        proved = (inside & (radius < 1.0) & np.isfinite(eps).all(axis=1)
                  & (v_lo > 0).all(axis=1) & np.isfinite(C).all(axis=(1, 2)))
    return CellClosure(proved, np.where(proved[:, None], eps, np.inf),
                       np.where(np.isfinite(radius), radius, np.inf), Ubar, F_w)


@dataclass(frozen=True)
class CentredBound:
    """The centred form of N cells (Theorem 2 of ``docs/continuous.md``)."""

    upper: FloatArray
    """``(N,)`` proved bound on ``β(P J⁻¹, T)`` over every pose of the cell (inf where the
    remainder's hypotheses fail)."""
    linear: FloatArray
    """``(N,)`` the linear part: ``max ‖u_s + Σ_k δ_k g_s,k‖`` over signs and corners."""
    remainder: FloatArray
    """``(N,)`` ``½ Z''``: the bound on the second-order remainder."""
    flips: FloatArray
    """``(N,)`` the bound on the change of ``T`` from entries of ``K`` that may change sign."""
    corner: FloatArray
    """``(N, 5)`` the corner ``(p, θ, φ)`` where the linear part peaks."""
    value: FloatArray
    """``(N,)`` the linear part at that corner."""


_CORNERS = np.array(list(product((1.0, -1.0), repeat=5)))
"""The 32 corners of a box in the five coordinates ``(p_x, p_y, p_z, θ, φ)``, as signs."""


def centre_derivatives(design: Design, w: FloatArray, Ra: FloatArray, q: FloatArray,
                       R0: FloatArray, phi: FloatArray, loop: bool | None = True):
    """Derivatives at the centre in the five coordinates ``(p_x, p_y, p_z, θ, φ)``:
    ``dJ`` ``(N, 5, 6, 6)`` and the linear part of the loop matrix ``dK`` ``(N, 5, 6, n)``.

    ``∂A_i/∂p_k = e_k``, ``∂R/∂θ = [ω_θ]× R`` with ``ω_θ = Rz(φ) e_y``, ``∂R/∂φ = [ω_φ]× R``
    with ``ω_φ = e_z − R e_z``; on a rail the slider follows,
    ``ṡ = (w·Ȧ)/(w·L)``, ``v̇ = Ȧ − ṡ L``; ``ẇ = (I − w wᵀ) v̇ / q``,
    ``ṁ = (ω × R a) × w + R a × ẇ``, ``ŵ̇ = Rᵀ(ẇ − ω × w)``; ``K`` is affine in ``(w, ŵ)``.
    With ``loop=False``: ``dJ``, ``ẇ``, ``ŵ̇`` and ``Ȧ`` ``(N, 5, 6, 3)`` instead of ``dK``;
    ``loop=None`` likewise, without ``dJ`` (empty)."""
    N = w.shape[0]
    om = np.zeros((N, 5, 3))
    om[:, 3] = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=-1)
    om[:, 4] = np.array([0.0, 0.0, 1.0]) - R0[:, :, 2]
    rot = cross(om[:, 3:, None, :], Ra[:, None, :, :])           # ω × R a (N, 2, 6, 3)
    dA = np.zeros((N, 5, 6, 3))
    for k in range(3):
        dA[:, k, :, k] = 1.0
    dA[:, 3:] = rot
    wb = w[:, None]
    if isinstance(design, Guideway):
        L = design.rails
        sdot = (dA * wb).sum(axis=-1) / np.einsum("nij,ij->ni", w, L)[:, None, :]
        dv = dA - sdot[..., None] * L
    else:
        dv = dA
    dw = (dv - wb * (dv * wb).sum(axis=-1)[..., None]) / q[:, None, :, None]
    if loop is None:                    # the constraints' derivatives only (no ∂m, no ∂K)
        dJ = np.empty((N, 5, 6, 0))
    else:
        dm = cross(Ra[:, None], dw)
        dm[:, 3:] += cross(rot, wb)
        dJ = np.concatenate([dw, dm], axis=-1)
    x = dw.copy()
    x[:, 3:] -= cross(om[:, 3:, None, :], wb)
    dwh = np.matmul(x.reshape(N, 30, 3), R0).reshape(N, 5, 6, 3)  # Rᵀ(ẇ − ω × w)
    if not loop:
        return dJ, dw, dwh, dA
    flat = (N * 5, 6, 3)
    K1, _ = _loop_matrix(design, dw.reshape(flat), dwh.reshape(flat))
    K00, _ = _loop_matrix(design, np.zeros((1, 6, 3)), np.zeros((1, 6, 3)))
    dK = (K1 - K00).reshape(N, 5, 6, -1)
    return dJ, dK


@dataclass(frozen=True)
class SegmentBounds:
    """Bounds, per cell and strut ``(N, 6)``, on the first and second derivatives along every
    segment ``τ ↦ Π0 + τ δ`` (``τ ∈ [0, 1]``) from the centre to a pose of the cell (Lemma 3 of
    ``docs/continuous.md``): ``‖ẇ_i‖ ≤ W1``, ``‖ẅ_i‖ ≤ W2``, ``‖ṁ_i‖ ≤ M1``, ``‖m̈_i‖ ≤ M2``,
    ``‖ŵ̇_i‖ ≤ Wh1``, ``‖ŵ̈_i‖ ≤ Wh2``, and for any fixed signs ``σ`` the derivatives of
    ``T̃_i = Σ_j σ_ij K_ij t_j``: ``|T̃̇_i| ≤ Y1``, ``|T̃̈_i| ≤ Y2``."""

    W1: FloatArray
    W2: FloatArray
    M1: FloatArray
    M2: FloatArray
    Wh1: FloatArray
    Wh2: FloatArray
    Y1: FloatArray
    Y2: FloatArray
    valid: NDArray[np.bool_]
    """``(N,)`` the lower bounds the derivation divides by are positive."""

    def take(self, m) -> SegmentBounds:
        return SegmentBounds(self.W1[m], self.W2[m], self.M1[m], self.M2[m], self.Wh1[m],
                             self.Wh2[m], self.Y1[m], self.Y2[m], self.valid[m])


def segment_bounds(design: Design, t_src: FloatArray, h: FloatArray, ob: FloatArray,
                   v_lo: FloatArray, wl_lo: FloatArray | None) -> SegmentBounds:
    """Lemma 3: along a segment of the cell, ``‖ω‖ ≤ ρ = Δθ + 2 sin(θb/2) Δφ``,
    ``‖ω̇‖ ≤ Ω2 = 2 Δθ Δφ + Δφ² sin θb``, ``‖Ȧ_i‖ ≤ r_i = ‖h‖ + ρ‖a_i‖``,
    ``‖Ä_i‖ ≤ A2_i = (Ω2 + ρ²)‖a_i‖``. Fixed base joints (``q ≥ v_lo``):
    ``W1 = r/v_lo``, ``W2 = A2/v_lo + 3 r²/v_lo²``. A rail (``‖v‖ = l``, ``|w·L| ≥ g = |L| wl_lo``):
    ``‖v̇‖ ≤ V1 = r (1 + |L|/g)``, ``|s̈| ≤ (A2 + V1²/l)/g``, ``‖v̈‖ ≤ V2 = A2 + |s̈| |L|``,
    ``W1 = V1/l``, ``W2 = V2/l``. Then ``M1 = (ρ + W1)‖a‖``, ``M2 = A2 + (2ρW1 + W2)‖a‖``,
    ``Wh1 = W1 + ρ``, ``Wh2 = W2 + 2ρW1 + ρ² + Ω2``, ``Y1 = W1 τ_b + Wh1 τ_p``,
    ``Y2 = W2 τ_b + Wh2 τ_p`` (``τ_b = ‖τ^b_i‖ + τ^s_i``, ``τ_p = ‖τ^p_i‖``)."""
    na = np.linalg.norm(design.platform_joints, axis=1)
    dth = 0.5 * (ob[:, 1] - ob[:, 0])
    dph = 0.5 * (ob[:, 3] - ob[:, 2])
    thb = ob[:, 1]
    rho = (dth + 2.0 * np.sin(0.5 * thb) * dph)[:, None]
    om2 = (2.0 * dth * dph + dph**2 * np.sin(thb))[:, None]
    r_i = np.linalg.norm(h, axis=1)[:, None] + rho * na
    A2 = (om2 + rho**2) * na
    with np.errstate(divide="ignore", invalid="ignore"):
        if isinstance(design, Guideway):
            ell = float(design.strut_length)
            nL = np.linalg.norm(design.rails, axis=1)
            if wl_lo is None:
                raise InputError("segment_bounds: a rail design needs wl_lo (cell_reach)")
            g_lo = nL * wl_lo
            V1 = r_i * (1.0 + nL / g_lo)
            s2 = (A2 + V1**2 / ell) / g_lo
            W1, W2 = V1 / ell, (A2 + s2 * nL) / ell
            valid = (g_lo > 0).all(axis=1)
        else:
            W1 = r_i / v_lo
            W2 = A2 / v_lo + 3.0 * r_i**2 / v_lo**2
            valid = (v_lo > 0).all(axis=1)
    W1 = np.where(np.isfinite(W1) & (W1 >= 0), W1, np.inf)
    W2 = np.where(np.isfinite(W2) & (W2 >= 0), W2, np.inf)
    M1 = (rho + W1) * na
    M2 = A2 + (2.0 * rho * W1 + W2) * na
    Wh1 = W1 + rho
    Wh2 = W2 + 2.0 * rho * W1 + rho**2 + om2
    tw_b, tw_p = _strut_widths(design, t_src)
    with np.errstate(invalid="ignore"):         # inf · 0 where a strut has no source
        Y1 = np.where(tw_b > 0, W1 * tw_b, 0.0) + np.where(tw_p > 0, Wh1 * tw_p, 0.0)
        Y2 = np.where(tw_b > 0, W2 * tw_b, 0.0) + np.where(tw_p > 0, Wh2 * tw_p, 0.0)
    return SegmentBounds(W1, W2, M1, M2, Wh1, Wh2, Y1, Y2, valid)


@dataclass(frozen=True)
class CentreTerms:
    """The centre's derivatives of N cells in the five coordinates ``(p_x, p_y, p_z, θ, φ)``."""

    x0: FloatArray
    """``(N, 5)`` the centre."""
    width: FloatArray
    """``(N, 5)`` the half-widths ``(h, Δθ, Δφ)``."""
    dJ: FloatArray
    """``(N, 5, 6, 6)`` ``∂_k J``."""
    dTt: FloatArray
    """``(N, 5, 6)`` ``∂_k T̃`` with the centre's signs ``σ = sign K0``."""
    N1: FloatArray
    """``(N, 2, 2)`` ``max_δ ‖P_k M D1(δ)_l‖_F`` over the 32 corners (``D1 = Σ δ_k ∂_k J``,
    ``k, l`` position / orientation)."""

    def take(self, m) -> CentreTerms:
        return CentreTerms(self.x0[m], self.width[m], self.dJ[m], self.dTt[m], self.N1[m])


def centre_terms(design: Design, M: FloatArray, w: FloatArray, Ra: FloatArray, q: FloatArray,
                 R0: FloatArray, ob: FloatArray, K0: FloatArray, t_src: FloatArray,
                 sub: int = 1024) -> CentreTerms:
    """:func:`centre_derivatives` reduced to what the bounds use, a sub-chunk at a time."""
    n = w.shape[0]
    x0 = np.concatenate([np.zeros((n, 3)), 0.5 * (ob[:, [0]] + ob[:, [1]]),
                         0.5 * (ob[:, [2]] + ob[:, [3]])], axis=1)
    width = np.concatenate([np.zeros((n, 3)), 0.5 * (ob[:, [1]] - ob[:, [0]]),
                            0.5 * (ob[:, [3]] - ob[:, [2]])], axis=1)
    dJ = np.empty((n, 5, 6, 6))
    dTt = np.empty((n, 5, 6))
    N1 = np.empty((n, 2, 2))
    sig_t = np.where(K0 < 0, -1.0, 1.0) * t_src                   # σ_ij t_j
    Bb, Br, Bp = _coefficient_maps(design)
    Sb = np.einsum("nij,ikj->nik", sig_t, Bb)                       # per strut and base axis
    Sr = np.einsum("nij,ij->ni", sig_t, Br)
    Sp = np.einsum("nij,ikj->nik", sig_t, Bp)
    for s0 in range(0, n, sub):
        sl = slice(s0, s0 + sub)
        dJ[sl], dw, dwh, _ = centre_derivatives(design, w[sl], Ra[sl], q[sl], R0[sl],
                                                x0[sl, 4], loop=False)
        # ∂_k T̃_i = Σ_j σ_ij t_j ∂_k K_ij, K linear in (w, ŵ): ẇ·Sb + (ẇ·l̂) Sr − ŵ̇·Sp
        dTt[sl] = (np.einsum("nkij,nij->nki", dw, Sb[sl])
                   - np.einsum("nkij,nij->nki", dwh, Sp[sl]))
        if isinstance(design, Guideway):
            dTt[sl] += np.einsum("nkij,ij->nki", dw, design.unit_rails) * Sr[sl, None]
    return CentreTerms(x0, width, dJ, dTt, N1)


def _coefficient_maps(design: Design) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Which source enters which entry of ``K``: ``Bb`` ``(6, 3, n)`` 1 where source j is a
    base-axis source on strut i along axis k (coefficient ``w_ik``), ``Br`` ``(6, n)`` a rail
    source (``w_i·l̂_i``), ``Bp`` ``(6, 3, n)`` a platform-axis source (``−ŵ_ik``)."""
    src = design.error_sources
    Bb = np.zeros((6, 3, len(src)))
    Br = np.zeros((6, len(src)))
    Bp = np.zeros((6, 3, len(src)))
    for j, s in enumerate(src):
        rule = s.kind.rule.name
        for i in s.struts:
            if rule == "base-axis":
                Bb[i, s.axis, j] = 1.0
            elif rule == "platform-axis":
                Bp[i, s.axis, j] = 1.0
            elif rule == "rail":
                Br[i, j] = 1.0
    return Bb, Br, Bp


def _fill_geometry(ct: CentreTerms, c: FloatArray, h: FloatArray, M: FloatArray,
                   sub: int = 1024) -> CentreTerms:
    """The position parts of ``x0`` and ``width``, and ``N1`` (Lemma 4)."""
    ct.x0[:, :3] = c
    ct.width[:, :3] = h
    n = c.shape[0]
    for s0 in range(0, n, sub):
        sl = slice(s0, s0 + sub)
        m = M[sl].shape[0]
        MdJ = np.matmul(M[sl, None], ct.dJ[sl]).reshape(m, 5, 36)       # M ∂_k J
        D = _CORNERS[None] * ct.width[sl, None, :]                       # (m, 32, 5)
        C = np.matmul(D, MdJ).reshape(m, 32, 2, 3, 2, 3)                 # blocks k, l
        ct.N1[sl] = np.sqrt((C * C).sum(axis=(3, 5))).max(axis=1)
    return ct


def centred_bound(design: Design, t_src: FloatArray, h: FloatArray, ob: FloatArray,
                  ct: CentreTerms, sb: SegmentBounds, M: FloatArray, K0: FloatArray,
                  T0: FloatArray, dT: FloatArray, dw: FloatArray, dwh: FloatArray,
                  Ninv: FloatArray, e0: FloatArray, rows: slice,
                  sub: int = 512) -> CentredBound:
    """The centred form of the bound over N cells whose spectral test passed (Theorem 2 of
    ``docs/continuous.md``).

    For a sign vector ``s`` put ``y_s(Π) = s ∘ T̃(Π)``, ``T̃_i = Σ_j σ_ij K_ij(Π) t_j`` with the
    centre's signs ``σ = sign K0``, and ``u_s(Π) = P J(Π)⁻¹ y_s(Π)``. Along the segment from
    the centre to any pose of the cell (offsets ``δ`` in ``(p, θ, φ)``, ``|δ_k| ≤`` the
    half-widths), ``u_s = u_s(0) + Σ_k δ_k ∂_k u_s(0) + R_s`` with ``‖R_s‖ ≤ ½ Z''``; the linear
    part is convex in ``δ`` and peaks at one of the 32 corners. ``T − T̃ ≤ E`` (entries that
    may change sign) adds ``Φ(E)``. ``Ninv`` ``(N, 2, 2)`` is ``(I − N)⁻¹`` in the order
    (position, orientation); ``Φ(Q) = (I − N)⁻¹ [β(P_r M, Q), β(P_Ω M, Q)]`` bounds
    ``(‖(J⁻¹p)_r‖, ‖(J⁻¹p)_Ω‖)`` for every ``|p| ≤ Q`` at every pose of the cell."""
    n = h.shape[0]
    Mr, MO = M[:, 0:3], M[:, 3:6]

    def phi(Q):
        """``Φ(Q)`` ``(n, 2)``: bounds on ``‖(J⁻¹p)_r‖``, ``‖(J⁻¹p)_Ω‖`` for ``|p| ≤ Q``."""
        return np.einsum("nij,nj->ni", Ninv, np.stack([box_norm(Mr, Q), box_norm(MO, Q)], -1))

    tgt = 0 if rows.start == 0 else 1
    # --- second-order remainder (Lemma 3) ------------------------------------------------
    W1, W2, M1, M2, Y1, Y2 = sb.W1, sb.W2, sb.M1, sb.M2, sb.Y1, sb.Y2
    with np.errstate(invalid="ignore"):
        Z = phi(T0 + dT)
        Z1 = phi(Y1 + W1 * Z[:, 0:1] + M1 * Z[:, 1:2])
        Z2 = phi(Y2 + W2 * Z[:, 0:1] + M2 * Z[:, 1:2]
                 + 2.0 * (W1 * Z1[:, 0:1] + M1 * Z1[:, 1:2]))
    rem = 0.5 * Z2[:, tgt]
    # --- entries of K that may change sign over the cell ---------------------------------
    kind, on = _entry_kinds(design)          # 0 length, 1 moves with w, 2 with ŵ; on strut i
    Delta = np.where(kind == 1, dw[:, :, None], np.where(kind == 2, dwh[:, :, None], 0.0)) * on
    E = np.einsum("nij,j->ni", 2.0 * np.maximum(Delta - np.abs(K0), 0.0), t_src)
    flips = phi(E)[:, tgt]
    # --- the linear part, exactly over the corners ----------------------------------------
    width = ct.width
    linear = np.empty(n)
    corner = np.empty((n, 5))
    mag = np.empty(n)
    num = np.empty(n)
    gam = 8 * 6 * np.finfo(float).eps
    kappa = np.where(e0 < 0.5, e0 / (1.0 - e0), np.inf)
    for s0 in range(0, n, sub):
        sl = slice(s0, s0 + sub)
        dJ, dTt = ct.dJ[sl], ct.dTt[sl]
        m = dJ.shape[0]
        ys = _SIGNS[None] * T0[sl, None, :]                              # (m, 32, 6)
        z = np.matmul(ys, np.swapaxes(M[sl], 1, 2))                      # (m, 32, 6)
        dJz = np.matmul(z, dJ.transpose(0, 3, 1, 2).reshape(m, 6, 30)).reshape(m, 32, 5, 6)
        rhs = _SIGNS[None, :, None, :] * dTt[:, None] - dJz              # (m, 32, 5, 6)
        zd = np.matmul(rhs.reshape(m, 160, 6), np.swapaxes(M[sl], 1, 2)).reshape(m, 32, 5, 6)
        u, gk = z[..., rows], zd[..., rows]
        D = _CORNERS[None] * width[sl, None, :]                          # (m, 32c, 5)
        # signs that cannot peak are skipped: ‖u_s + G_s δ‖ ≤ ‖u_s‖ + Σ_k |δ_k| ‖g_s,k‖
        un = np.sqrt((u * u).sum(axis=-1))                               # (m, 32)
        gkn = np.sqrt((gk * gk).sum(axis=-1))                            # (m, 32, 5)
        ub = un + np.einsum("nsk,nk->ns", gkn, width[sl])
        order = np.argsort(-ub, axis=1)
        top = order[:, :_TOP_SIGNS]
        lin, cj = _corner_peak(np.take_along_axis(u, top[..., None], 1),
                               np.take_along_axis(gk, top[..., None, None], 1), D)
        rest = np.take_along_axis(ub, order[:, _TOP_SIGNS:_TOP_SIGNS + 1], 1)[:, 0]
        redo = np.flatnonzero(rest > lin)
        if redo.size:                                # the full 32 signs where needed
            lin[redo], cj[redo] = _corner_peak(u[redo], gk[redo], D[redo])
        linear[sl] = lin
        corner[sl] = ct.x0[sl] + D[np.arange(m), cj]
        # magnitudes: rounding pad, and the inverse's residual (κ = e0 / (1 − e0))
        zn = np.sqrt((z * z).sum(axis=-1)).max(axis=1)                   # max_s ‖z̃_s‖
        dJn = np.sqrt((dJ * dJ).sum(axis=(2, 3)))                        # ‖∂_k J‖_F (m, 5)
        J1 = np.einsum("nk,nk->n", dJn, width[sl])
        Mn = np.sqrt((M[sl] * M[sl]).sum(axis=(1, 2)))
        # Σ_k |δ_k| ‖ż̃_s,k‖ ≤ ‖M‖_F Σ_k |δ_k| (‖∂_k T̃‖ + ‖∂_k J‖_F ‖z̃_s‖)
        zdn = Mn * (np.einsum("nk,nk->n", np.sqrt((dTt * dTt).sum(axis=-1)), width[sl])
                    + J1 * zn)
        kap = kappa[sl] + gam
        num[sl] = kap * (zn * (1.0 + (1.0 + kap) * Mn * J1) + zdn)
        mag[sl] = un.max(axis=1) + np.einsum("nk,nk->n", gkn.max(axis=1), width[sl])
    upper = linear + rem + flips + num
    upper = upper + SLOP_PAD * (mag + rem + flips)
    upper = np.where(sb.valid & np.isfinite(upper), upper, np.inf)
    return CentredBound(upper, linear, rem, flips, corner, linear.copy())


_TOP_SIGNS = 4
"""Sign vectors of largest ``‖u_s‖ + Σ|δ_k|‖g_s,k‖`` whose corners are evaluated first; the
other signs are evaluated too wherever that bound of the next one exceeds the peak found."""


def _corner_peak(u: FloatArray, gk: FloatArray, D: FloatArray
                 ) -> tuple[FloatArray, NDArray[np.int_]]:
    """``max_{s, c} ‖u_s + Σ_k D_ck g_s,k‖`` and the corner ``c`` reaching it, for ``u``
    ``(m, S, 3)``, ``gk`` ``(m, S, 5, 3)``, corners ``D`` ``(m, 32, 5)``."""
    m, S = u.shape[:2]
    G = np.swapaxes(gk, 2, 3).reshape(m, S * 3, 5)
    V = np.matmul(G, np.swapaxes(D, 1, 2)).reshape(m, S, 3, -1) + u[..., None]
    flat = np.sqrt((V * V).sum(axis=2)).reshape(m, -1)
    j = np.argmax(flat, axis=1)
    return flat[np.arange(m), j], j % D.shape[1]


def _entry_kinds(design: Design) -> tuple[NDArray[np.int_], FloatArray]:
    """Per error source: 0 (coefficient 1, strut length), 1 (moves with ``w``: base axes,
    rails), 2 (moves with ``ŵ = Rᵀw``: platform axes); and ``(6, n)`` 1 where source j acts on
    strut i (elsewhere ``K_ij`` is 0 at every pose)."""
    code = {"length": 0, "base-axis": 1, "rail": 1, "platform-axis": 2}
    src = design.error_sources
    on = np.zeros((6, len(src)))
    for j, s in enumerate(src):
        on[list(s.struts), j] = 1.0
    return np.array([code[s.kind.rule.name] for s in src]), on


# -- branch and bound ----------------------------------------------------------------------

def _check(design, tolerances, cone_deg, target, model, rel_gap, options, workspace_options):
    from .designs.base import Design

    check_instance(design, "design", Design)
    check_instance(tolerances, "tolerances", Tolerances)
    cone = as_scalar(cone_deg, "cone_deg", nonnegative=True)
    if cone >= 90:
        raise InputError(f"cone_deg: expected an angle below 90 degrees, got {cone}")
    check_target(target)
    check_option(model, "model", REGION_MODELS)
    gap = as_scalar(rel_gap, "rel_gap")
    if not 0 < gap < 1:
        raise InputError(f"rel_gap: expected a relative gap in (0, 1), got {gap}")
    opts = options or RegionOptions()
    check_instance(opts, "options", RegionOptions)
    check_option(opts.method, "options.method", METHODS)
    for name in ("max_cells", "tilt_cells", "azimuth_cells", "chunk", "task_cells"):
        v = getattr(opts, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"options.{name}: expected a positive integer, got {v!r}")
    vg = as_scalar(opts.volume_gap, "options.volume_gap", nonnegative=True)
    share = as_scalar(opts.reach_share, "options.reach_share", positive=True)
    if share > 1:
        raise InputError(f"options.reach_share: expected a share in (0, 1], got {share}")
    if opts.min_cell is not None:
        as_scalar(opts.min_cell, "options.min_cell", positive=True)
    if opts.max_seconds is not None:
        as_scalar(opts.max_seconds, "options.max_seconds", positive=True)
    wo = workspace_options or WorkspaceOptions()
    check_instance(wo, "workspace_options", WorkspaceOptions)
    if wo.spin_policy != "zero":
        raise InputError("workspace_options.spin_policy: regions support 'zero' only (spin 0 at "
                         f"every tool axis), got {wo.spin_policy!r}")
    if wo.strut_diameter is not None:
        raise InputError("workspace_options.strut_diameter: strut collisions have no cell "
                         "bound yet; leave it at None")
    if wo.max_cond is not None:
        as_scalar(wo.max_cond, "workspace_options.max_cond", positive=True)
        if not wo.max_cond >= 1:
            raise InputError("workspace_options.max_cond: expected a condition number of at "
                             f"least 1, got {wo.max_cond}")
    return np.radians(cone), gap, replace(opts, volume_gap=vg), wo


def _halve(lo: FloatArray, hi: FloatArray, axis: NDArray[np.int_]):
    """Two halves of boxes ``[lo, hi]`` ``(N, k)`` along ``axis`` ``(N,)``: (lo, hi) twice."""
    n = np.arange(lo.shape[0])
    mid = 0.5 * (lo[n, axis] + hi[n, axis])
    hi1, lo2 = hi.copy(), lo.copy()
    hi1[n, axis] = mid
    lo2[n, axis] = mid
    return (lo, hi1), (lo2, hi)


def _split_orientations(ob: FloatArray) -> FloatArray:
    """Each orientation box halved along its wider side (tilt, or azimuth by arc), ``(2K, 4)``."""
    wide_phi = 2 * np.sin(0.5 * ob[:, 1]) * (ob[:, 3] - ob[:, 2]) > ob[:, 1] - ob[:, 0]
    axis = np.where(wide_phi, 1, 0)
    lo = ob[:, [0, 2]]
    hi = ob[:, [1, 3]]
    (l1, h1), (l2, h2) = _halve(lo, hi, axis)
    first = np.stack([l1[:, 0], h1[:, 0], l1[:, 1], h1[:, 1]], axis=1)
    second = np.stack([l2[:, 0], h2[:, 0], l2[:, 1], h2[:, 1]], axis=1)
    return np.concatenate([first, second])


class _Clock:
    def __init__(self, opts: RegionOptions):
        self.t0 = time.perf_counter()
        self.opts = opts
        self.evaluated = 0

    def out_of_time(self, share: float = 1.0) -> bool:
        """The wall-clock budget's ``share`` is spent."""
        return self.opts.max_seconds is not None and \
            time.perf_counter() - self.t0 > share * self.opts.max_seconds

    def left(self, share: float = 1.0) -> int:
        """Cells still allowed, within ``share`` of the budgets (cells and seconds)."""
        if self.out_of_time(share):
            return 0
        return max(int(share * self.opts.max_cells) - self.evaluated, 0)


def reach_items(design: Design, c: FloatArray, h: FloatArray, ob: FloatArray,
                wo: WorkspaceOptions | None = None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Phase 1's tests of cells (position boxes ``c ± h`` ``(N, 3)``, orientation boxes ``ob``
    ``(N, 4)``): ``(inside, outside)``. :func:`cell_reach`; where it decides nothing, the
    outside test at the corner tool axes :data:`OUTSIDE_CORNERS`; then :func:`centred_inside`."""
    cr = cell_reach(design, c, h, orientation_centres(ob), orientation_radius(ob), wo)
    ins, out = cr.inside.copy(), cr.outside.copy()
    und = np.flatnonzero(~ins & ~out)
    if und.size:        # one more tool axis each: the corners of the orientation box
        for ti, pj in OUTSIDE_CORNERS:
            Rc = tilt_azimuth(ob[und, ti], ob[und, pj], 0.0)
            out[und] |= cell_reach(design, c[und], h[und], Rc, np.zeros(und.size), wo).outside
        und = und[~out[und]]
    if und.size:        # and the centred form of the constraints
        ins[und] = centred_inside(design, c[und], h[und], ob[und], cr.take(und), wo)
    return ins, out


def centre_fails(design: Design, c: FloatArray, ob: FloatArray,
                 wo: WorkspaceOptions | None = None) -> NDArray[np.bool_]:
    """``(N,)`` the centre pose of the cell (position ``c``, the orientation box's centre)
    violates a constraint (:func:`cell_reach` of a point: exact at that pose, with the margin
    :data:`REACH_MARGIN` on the outside's side), so no cell holding it can be inside."""
    z = np.zeros(c.shape[0])
    return cell_reach(design, c, np.zeros_like(c), orientation_centres(ob), z, wo).outside


def _reach_task(design, tolerances, target, method, wo, c, h, ob):
    """A task of phase 1 on any backend: :func:`reach_items` of one piece of cells, and
    :func:`centre_fails` where they are undecided (False elsewhere)."""
    ins, out = reach_items(design, c, h, ob, wo)
    fails = np.zeros(ins.shape, dtype=bool)
    und = np.flatnonzero(~ins & ~out)
    if und.size:
        fails[und] = centre_fails(design, c[und], ob[und], wo)
    return ins, out, fails


def _error_task(design, tolerances, target, method, wo, lo, hi, ob, thr,
                model="first-order"):
    """A task of phase 2 on any backend: the bounds of one piece of leaves (position boxes
    ``[lo, hi]``, orientation boxes ``ob``), the centred form where the first exceeds ``thr``,
    for the ``model``'s robot."""
    ce = cell_errors(design, tolerances, 0.5 * (lo + hi), 0.5 * (hi - lo),
                     orientation_centres(ob), orientation_radius(ob), target, method, ob=ob,
                     centred_above=thr, model=model)
    n = lo.shape[0]
    corner = ce.corner if ce.corner is not None else np.full((n, 5), np.nan)
    value = ce.corner_value if ce.corner_value is not None else np.full(n, np.nan)
    return ce.upper, ce.singular, ce.centre, corner, value


class _Backend:
    """Where the pieces of a round are evaluated (:func:`hexcert.runs.run_chunks`): this
    process, a local pool of ``jobs`` processes, or a Dask scheduler. Every backend evaluates
    the same pieces (:attr:`RegionOptions.task_cells` cells each) with the same function, so
    the bounds do not depend on it. The workers receive ``shared`` (the design, the
    tolerances, the target, the method and the workspace options) once (a pool) or with every
    piece (Dask)."""

    def __init__(self, shared: tuple, jobs: int = 1, scheduler: Any = None,
                 dask_options: DaskOptions | None = None):
        self.shared, self.jobs, self.scheduler = shared, jobs, scheduler
        self.dask_options = dask_options or DaskOptions()
        self.pool: LocalPool | None = None
        self.client: Any = None
        if scheduler is not None:
            self.client = dask_client(scheduler, self.dask_options)
        elif jobs > 1:
            self.pool = LocalPool(jobs, shared)

    def map(self, task, pieces: list, phase: str):
        """``(k, task(*shared, *pieces[k]))`` for every piece, in the order of ``k``."""
        from concurrent.futures.process import BrokenProcessPool

        out: list = [None] * len(pieces)
        try:
            for k, res in run_chunks(task, range(len(pieces)), pieces.__getitem__,
                                     scheduler=self.client, shared=self.shared,
                                     pool=self.pool, dask_options=self.dask_options):
                out[k] = res
        except BrokenProcessPool as exc:
            raise ClusterLostError(
                f"a worker process of the local pool (jobs={self.jobs}) ended abruptly in "
                f"the {phase} phase of certify_region (killed, or out of memory); no region "
                "is certified: rerun") from exc
        except ClusterLostError as exc:
            raise ClusterLostError(f"{exc}, in the {phase} phase of certify_region; no "
                                   "region is certified: rerun") from exc
        return enumerate(out)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
        if self.client is not None and self.client is not self.scheduler:
            close_client(self.client, self.dask_options)


REACH_SLICE = 8
"""Pieces of a phase-1 round evaluated between two looks at the clock (fixed, so that a run
under a cell budget does the same rounds on every backend)."""


def _reach_phase(design, cone, opts, wo, clock, backend: _Backend, progress=None):
    """Phase 1: position cells with statuses (0 undecided, 1 inside, 2 outside)."""
    step = opts.task_cells
    rnd = 0
    reach = design.reach()
    r_a = float(np.linalg.norm(design.platform_joints, axis=1).max())
    min_h = opts.min_cell if opts.min_cell is not None else reach * 2.0**-12
    lo = [np.full((1, 3), -reach)]
    hi = [np.full((1, 3), reach)]
    status: list[NDArray[np.int_]] = [np.zeros(1, dtype=int)]
    # work: cells being refined (their index in the lists' concatenation) with items
    ob0 = initial_orientations(cone, opts.tilt_cells, opts.azimuth_cells)
    w_lo, w_hi = lo[0].copy(), hi[0].copy()
    w_id = np.zeros(1, dtype=int)                        # index of each working cell
    it_cell = np.zeros(ob0.shape[0], dtype=int)          # working cell of each item
    it_ob = ob0.copy()
    n_cells = 1
    total = (2 * reach) ** 3
    budget_hit = False
    frozen_ids: list[NDArray[np.int_]] = []
    while w_id.size:
        left = clock.left(opts.reach_share)
        if it_ob.shape[0] > left:
            budget_hit = True
            break
        c = 0.5 * (w_lo + w_hi)
        h = 0.5 * (w_hi - w_lo)
        inside = np.zeros(it_ob.shape[0], dtype=bool)
        outside = np.zeros(it_ob.shape[0], dtype=bool)
        fails = np.zeros(it_ob.shape[0], dtype=bool)
        pieces = [(c[it_cell[a:a + step]], h[it_cell[a:a + step]], it_ob[a:a + step])
                  for a in range(0, it_ob.shape[0], step)]
        # a slice of pieces at a time: where the time share runs out within the round, the
        # items not evaluated stay pending (undecided) and the phase ends with this round
        partial = False
        for s0 in range(0, len(pieces), REACH_SLICE):
            if s0 and clock.out_of_time(opts.reach_share):
                partial = True
                break
            for k, (ins, out, fl) in backend.map(_reach_task, pieces[s0:s0 + REACH_SLICE],
                                                 "reachability"):
                sl = slice((s0 + k) * step, (s0 + k + 1) * step)
                inside[sl], outside[sl], fails[sl] = ins, out, fl
            clock.evaluated += min(it_ob.shape[0], (s0 + REACH_SLICE) * step) - s0 * step
        cell_out = np.zeros(w_id.size, dtype=bool)
        np.logical_or.at(cell_out, it_cell, outside)
        pend = ~inside & ~cell_out[it_cell]
        has_pend = np.zeros(w_id.size, dtype=bool)
        np.logical_or.at(has_pend, it_cell, pend)
        new_status = np.where(cell_out, 2, np.where(has_pend, 0, 1))
        _set_status(status, w_id, new_status)
        # volume bracket so far
        v_in, v_out = _volumes(lo, hi, status, total)
        rnd += 1
        if progress is not None:
            progress("reach", rnd, f"{w_id.size} position cells, {it_ob.shape[0]} cells "
                     f"evaluated, half-width {h.max(initial=0):.4g}, V_inside {v_in:.6g}, "
                     f"V_outside {v_out:.6g}, {time.perf_counter() - clock.t0:.1f} s")
        if v_in > 0 and (v_out - v_in) / v_in <= opts.volume_gap:
            break
        if partial:
            budget_hit = True
            break
        # refine the undecided cells; a cell whose centre fails at a tool axis cannot be
        # inside, and only halving its position box can separate its parts
        crossing = np.zeros(w_id.size, dtype=bool)
        np.logical_or.at(crossing, it_cell, fails)
        keep = new_status == 0
        it_keep = pend & keep[it_cell]
        it_cell, it_ob = it_cell[it_keep], it_ob[it_keep]
        hn = np.linalg.norm(h, axis=1)
        rho_share = orientation_radius(it_ob) * r_a
        small = h.max(axis=1) <= min_h
        want_orient = rho_share > hn[it_cell]
        if opts.crossing_split:
            want_orient &= ~crossing[it_cell]
        want_pos = np.zeros(w_id.size, dtype=bool)
        np.logical_or.at(want_pos, it_cell, ~want_orient & ~small[it_cell])
        # frozen items: position cell at min size and orientation share already small
        frozen_item = ~want_orient & small[it_cell]
        orient = want_orient
        it_cell = np.concatenate([it_cell[~orient & ~frozen_item], np.tile(it_cell[orient], 2)])
        it_ob = np.concatenate([it_ob[~orient & ~frozen_item], _split_orientations(it_ob[orient])])
        live = np.zeros(w_id.size, dtype=bool)
        live[it_cell] = True
        frozen_ids.append(w_id[keep & ~live])
        # position splits: a cell that wants one is replaced by two children
        split = want_pos & live
        stay = live & ~split
        wid = w_hi - w_lo                   # the longest side, the first on (rounded) ties
        axis = np.argmax(wid >= wid.max(axis=1, keepdims=True) * (1 - 1e-9), axis=1)
        (l1, h1), (l2, h2) = _halve(w_lo[split], w_hi[split], axis[split])
        n_split = int(split.sum())
        new_ids = n_cells + np.arange(2 * n_split)
        # the parents give way to their children in the record
        _set_status(status, w_id[split], np.full(n_split, -1))
        lo.append(np.concatenate([l1, l2]))
        hi.append(np.concatenate([h1, h2]))
        status.append(np.zeros(2 * n_split, dtype=int))
        n_cells += 2 * n_split
        # new working set: staying cells, then the children
        stay_idx = np.flatnonzero(stay)
        split_idx = np.flatnonzero(split)
        pos_new = np.full(w_id.size, -1)
        pos_new[stay_idx] = np.arange(stay_idx.size)
        child1 = np.full(w_id.size, -1)
        child1[split_idx] = stay_idx.size + np.arange(n_split)
        w_lo = np.concatenate([w_lo[stay], l1, l2])
        w_hi = np.concatenate([w_hi[stay], h1, h2])
        w_id = np.concatenate([w_id[stay], new_ids])
        in_stay = stay[it_cell]
        in_split = split[it_cell]
        it_new_cell = np.concatenate([pos_new[it_cell[in_stay]], child1[it_cell[in_split]],
                                      child1[it_cell[in_split]] + n_split])
        it_ob = np.concatenate([it_ob[in_stay], it_ob[in_split], it_ob[in_split]])
        it_cell = it_new_cell
    LO, HI, ST = np.concatenate(lo), np.concatenate(hi), np.concatenate(status)
    keep = ST >= 0
    return LO[keep], HI[keep], ST[keep], budget_hit, min_h


MAX_DEPTH = 60
"""Deepest dyadic position cell of phase 2 (its path code, with a leading 1, fits an int64);
below it only orientations are halved."""


def dyadic_codes(lo: FloatArray, hi: FloatArray, reach: float
                 ) -> tuple[NDArray[np.int64], NDArray[np.int_], NDArray[np.int64]]:
    """Path codes of dyadic cells of the cube ``[−reach, reach]³``.

    Phase 1 halves the cube along its longest side, the first on ties, so the j-th cut of a
    cell's history is along axis ``j mod 3``, and a cell of depth ``d`` is named by its ``d``
    cuts: ``code = 1 b_0 b_1 … b_(d−1)`` in binary, ``b_j = 1`` for the upper half. A cell's
    parent is ``code >> 1``, its ancestor at depth ``d'`` is ``code >> (d − d')``; two dyadic
    cells are nested or have disjoint interiors. Returns ``code``, ``depth`` ``(n,)`` and the
    integer coordinates ``(n, 3)`` (``lo = −reach + ix · width``)."""
    side = 2.0 * reach
    halvings = np.rint(np.log2(side / (hi - lo))).astype(int)           # (n, 3)
    depth = halvings.sum(axis=1)
    expect = np.stack([(depth - k + 2) // 3 for k in range(3)], axis=1)
    if not np.array_equal(halvings, np.maximum(expect, 0)):
        raise InputError("dyadic_codes: cells are not the phase-1 halvings of the cube")
    ix = np.rint((lo + reach) / (hi - lo)).astype(np.int64)
    code = np.ones(lo.shape[0], dtype=np.int64)
    for j in range(int(depth.max(initial=0))):
        axis = j % 3
        live = j < depth
        bit = (ix[:, axis] >> np.maximum(halvings[:, axis] - 1 - j // 3, 0)) & 1
        code = np.where(live, code * 2 + bit, code)
    return code, depth, ix


def _member_of(x: NDArray[np.int64], sorted_codes: NDArray[np.int64]) -> NDArray[np.bool_]:
    """``x ∈ sorted_codes`` elementwise."""
    if sorted_codes.size == 0:
        return np.zeros(x.shape, dtype=bool)
    i = np.minimum(np.searchsorted(sorted_codes, x), sorted_codes.size - 1)
    return sorted_codes[i] == x


def _set_status(status: list, ids: NDArray[np.int_], values: NDArray[np.int_]) -> None:
    """Write ``values`` at the global cell ``ids`` of the list of status blocks."""
    sizes = np.cumsum([0] + [s.size for s in status])
    for b, block in enumerate(status):
        m = (ids >= sizes[b]) & (ids < sizes[b + 1])
        if m.any():
            block[ids[m] - sizes[b]] = values[m]


def _volumes(lo: list, hi: list, status: list, total: float) -> tuple[float, float]:
    v_in = v_outside_proved = 0.0
    for l_, h_, s in zip(lo, hi, status):
        vol = np.prod(h_ - l_, axis=1)
        v_in += float(vol[s == 1].sum())
        v_outside_proved += float(vol[s == 2].sum())
    return v_in, total - v_outside_proved


@dataclass(frozen=True)
class _Leaves:
    """Cells of phase 2: position boxes ``[lo, hi]``, orientation boxes ``ob``, the inside
    position cell each came from, and their bounds."""

    lo: FloatArray
    hi: FloatArray
    ob: FloatArray
    owner: NDArray[np.int_]
    upper: FloatArray
    code: NDArray[np.int64]
    """Dyadic path code of the position box (:func:`dyadic_codes`)."""
    depth: NDArray[np.int_]
    within: NDArray[np.bool_]
    """The position box lies in one proved-inside cell (its poses are poses of ``W``)."""
    singular: NDArray[np.bool_] | None = None

    @property
    def size(self) -> int:
        return int(self.owner.size)

    def take(self, idx) -> _Leaves:
        sing = None if self.singular is None else self.singular[idx]
        return _Leaves(self.lo[idx], self.hi[idx], self.ob[idx], self.owner[idx],
                       self.upper[idx], self.code[idx], self.depth[idx], self.within[idx],
                       sing)

    def join(self, other: _Leaves) -> _Leaves:
        def sg(x):
            return np.zeros(x.size, dtype=bool) if x.singular is None else x.singular
        def cat(f):
            return np.concatenate([getattr(self, f), getattr(other, f)])
        return _Leaves(cat("lo"), cat("hi"), cat("ob"), cat("owner"), cat("upper"),
                       cat("code"), cat("depth"), cat("within"),
                       np.concatenate([sg(self), sg(other)]))

    def halved(self, r_a: float) -> _Leaves:
        """Each cell halved along its widest dimension: position sides against ``r_a ×`` the
        orientation half-widths (tilt, and azimuth by arc ``2 sin(θb/2) Δφ``)."""
        ob = self.ob
        ext = np.concatenate([0.5 * (self.hi - self.lo),
                              r_a * 0.5 * (ob[:, 1:2] - ob[:, 0:1]),
                              r_a * np.sin(0.5 * ob[:, 1:2]) * (ob[:, 3:4] - ob[:, 2:3])],
                             axis=1)
        ext[self.depth >= MAX_DEPTH, :3] = -np.inf
        dim = np.argmax(ext, axis=1)
        dim = np.where(dim < 3, self.depth % 3, dim)    # a position cut: the dyadic axis
        box_lo = np.concatenate([self.lo, ob[:, [0, 2]]], axis=1)
        box_hi = np.concatenate([self.hi, ob[:, [1, 3]]], axis=1)
        (l1, h1), (l2, h2) = _halve(box_lo, box_hi, dim)
        L_, H_ = np.concatenate([l1, l2]), np.concatenate([h1, h2])
        obs = np.stack([L_[:, 3], H_[:, 3], L_[:, 4], H_[:, 4]], axis=1)
        pos = dim < 3
        code = np.concatenate([np.where(pos, 2 * self.code, self.code),
                               np.where(pos, 2 * self.code + 1, self.code)])
        depth = np.tile(self.depth + pos, 2)

        def two(x):
            return np.concatenate([x, x])
        return _Leaves(L_[:, :3], H_[:, :3], obs, two(self.owner), two(self.upper), code,
                       depth, two(self.within))


def _evaluate_leaves(backend: _Backend, leaves: _Leaves, opts, thr: float,
                     model: str = "first-order"):
    """``upper``, ``singular``, the centre's value of every leaf, and a pose of each leaf
    (``(p, θ, φ)``, the peak corner of the centred form where it was computed, else NaN)
    with its estimated value, a piece at a time on the backend. The centred form is computed
    where the first bound exceeds ``thr`` (elsewhere the leaf retires without it)."""
    n = leaves.size
    upper, centre, value = np.empty(n), np.empty(n), np.full(n, np.nan)
    corner = np.full((n, 5), np.nan)
    sing = np.zeros(n, dtype=bool)
    step = opts.task_cells
    pieces = [(leaves.lo[a:a + step], leaves.hi[a:a + step], leaves.ob[a:a + step], thr, model)
              for a in range(0, n, step)]
    for k, (up, sg, ce, co, va) in backend.map(_error_task, pieces, "error"):
        sl = slice(k * step, (k + 1) * step)
        upper[sl], sing[sl], centre[sl], corner[sl], value[sl] = up, sg, ce, co, va
    return upper, sing, centre, corner, value


def certify_region(design: Design, tolerances: Tolerances, cone_deg: float = 20.0,
                   target: str = "position", model: str = "first-order",
                   rel_gap: float = 0.01, options: RegionOptions | None = None,
                   workspace_options: WorkspaceOptions | None = None,
                   progress: Any = None, jobs: int = 1, scheduler: Any = None,
                   dask_options: DaskOptions | None = None) -> RegionCertificate:
    """The certified worst-case error over every pose of the continuous workspace.

    Parameters
    ----------
    design : Design
        The hexapod.
    tolerances : Tolerances
        Half-widths of every error source.
    cone_deg : float
        Half-angle of the cone of tool axes, degrees, in [0, 90); spin 0 at every axis.
    target : {"position", "orientation"}
        ``δr`` (length units) or ``δΩ`` (radians).
    model : {"first-order", "nonlinear"}
        The first-order model, or the real robot (Theorem R: every cell's bound adds the
        closure's proved excess over first order, ``lower`` is a true error of the continued
        assembly; a cell without the closure's proof is refined like a possibly singular one).
        The excess does not shrink with the cells, so the gap reachable for the real robot
        is about the excess's share of ``U`` (a few per cent at the paper's tolerances).
    rel_gap : float
        Requested ``(U − L) / U``, in (0, 1).
    options : RegionOptions, optional
        Budget, volume gap, starting cells.
    workspace_options : WorkspaceOptions, optional
        The constraints (joint cones, above the base); ``spin_policy="zero"``, no collision
        or conditioning limits.
    progress : callable, optional
        Called as ``progress(phase, round, message)`` after every round.
    jobs : int
        Local worker processes that evaluate the pieces of every round (1: this process), as
        the grid map's ``jobs``.
    scheduler : str or distributed.Client, optional
        A Dask ``distributed`` scheduler that evaluates them instead.
    dask_options : DaskOptions, optional
        With ``scheduler``: how long to wait for it and for a worker
        (:class:`hexcert.runs.DaskOptions`); a cluster that loses its workers fails the run
        (:class:`hexcert.exceptions.ClusterLostError`), as a local worker that dies does.

    Returns
    -------
    RegionCertificate
        ``[lower, upper]`` over the proved-inside cells, the worst pose with its witness, the
        volume bracket and the table of position cells.

    Raises
    ------
    ValueError
        ``rel_gap`` not in (0, 1), ``cone_deg`` not in [0, 90), a misspelt target or model,
        unsupported workspace options, a bad option, ``jobs`` not a positive integer, a
        scheduler that cannot be used (:class:`hexcert.exceptions.SchedulerError`).
    ClusterLostError
        A worker (local or Dask) ended, or the cluster lost its workers, during a round.
    TypeError
        ``design``, ``tolerances`` or ``options`` of the wrong type.
    """
    cone, gap, opts, wo = _check(design, tolerances, cone_deg, target, model, rel_gap, options,
                                 workspace_options)
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise InputError(f"jobs: expected a positive integer, got {jobs!r}")
    backend = _Backend((design, tolerances, target, opts.method, wo), int(jobs), scheduler,
                       dask_options)
    try:
        return _certify_region(design, tolerances, cone, target, model, gap, opts, wo,
                               progress, backend)
    finally:
        backend.close()


def _certify_region(design, tolerances, cone, target, model, gap, opts, wo, progress,
                    backend: _Backend) -> RegionCertificate:
    clock = _Clock(opts)
    LO, HI, ST, budget_a, _ = _reach_phase(design, cone, opts, wo, clock, backend, progress)
    t_reach = time.perf_counter() - clock.t0
    if progress is not None:
        progress("reach", 0, f"{int((ST == 1).sum())} inside cells")
    vol = np.prod(HI - LO, axis=1)
    total = float((2 * design.reach()) ** 3)
    v_in = float(vol[ST == 1].sum())
    v_out = total - float(vol[ST == 2].sum())
    labels = tuple(s.label for s in design.error_sources)
    n_src = len(labels)
    cell_upper = np.full(ST.size, np.nan)
    inside_ids = np.flatnonzero(ST == 1)
    # phase 2 refines dyadic boxes that hold inside cells, from their ancestors at the
    # shallowest depth; a box holding none is dropped, box_upper maps back to the cells
    reach = design.reach()
    I_code, I_depth, I_ix = dyadic_codes(LO[inside_ids], HI[inside_ids], reach)
    d0 = int(I_depth.min()) if inside_ids.size else 0
    anc = I_code >> (I_depth - d0)
    m_code, member = np.unique(anc, return_inverse=True)
    first = np.unique(member, return_index=True)[1]
    n0 = np.array([max((d0 - k + 2) // 3, 0) for k in range(3)])
    w0 = 2.0 * reach / 2.0**n0
    m_ix = I_ix[first] >> (np.maximum(I_depth[first, None] - np.arange(3) + 2, 0) // 3 - n0)
    m_lo = -reach + m_ix * w0
    m_hi = m_lo + w0
    I_sorted = np.unique(I_code)
    A_sorted = np.unique(np.concatenate(
        [I_code[I_depth - d0 >= t] >> t for t in range(int(I_depth.max(initial=0)) - d0 + 1)]))
    box_upper = np.full(m_lo.shape[0], np.nan)
    r_a = float(np.linalg.norm(design.platform_joints, axis=1).max())
    best = (-np.inf, np.zeros(3), np.eye(3), np.zeros(n_src))
    U_done = -np.inf
    budget_b = False
    singular_cells = 0
    if inside_ids.size:
        ob0 = initial_orientations(cone, opts.tilt_cells, opts.azimuth_cells)
        k = ob0.shape[0]
        p_lo = np.repeat(m_lo, k, axis=0)
        p_hi = np.repeat(m_hi, k, axis=0)
        obs = np.tile(ob0, (m_lo.shape[0], 1))
        owner = np.repeat(np.arange(m_lo.shape[0]), k)
        # leaves of the refinement, each with its bound; the new ones are evaluated first
        pool = _Leaves(p_lo, p_hi, obs, owner, np.full(owner.size, np.inf),
                       np.repeat(m_code, k), np.full(owner.size, d0),
                       np.repeat(_member_of(m_code, I_sorted), k))
        fresh = pool
        pool = pool.take(np.zeros(0, dtype=int))
        rnd = 0
        L_polished = -np.inf
        while fresh.size:
            thr = best[0] / (1.0 - gap) if best[0] > 0 else -np.inf
            up, sing_, centre, corner, cval = _evaluate_leaves(backend, fresh, opts, thr,
                                                               model)
            # a child's bound: its parent's holds too
            fresh = replace(fresh, upper=np.minimum(up, fresh.upper), singular=sing_)
            clock.evaluated += fresh.size
            centre = np.where(fresh.within, centre, np.nan)      # poses of W only
            cval = np.where(fresh.within, cval, np.nan)
            cand = np.flatnonzero(np.isfinite(centre) & (centre > best[0]))
            if cand.size:       # the lower bound L: certify the centres of highest value
                cand = cand[np.argsort(-centre[cand])[:CERTIFY_BEST]]
                best, _ = _best_certified(design, tolerances, target, opts.method, model,
                                          0.5 * (fresh.lo[cand] + fresh.hi[cand]),
                                          orientation_centres(fresh.ob[cand]), best)
            cand = np.flatnonzero(np.isfinite(cval) & (cval > best[0]))
            if cand.size:       # and the peak corners of the centred form (poses of the cell)
                cand = cand[np.argsort(-cval[cand])[:CERTIFY_BEST]]
                best, _ = _best_certified(design, tolerances, target, opts.method, model,
                                          corner[cand, :3],
                                          tilt_azimuth(corner[cand, 3], corner[cand, 4], 0.0),
                                          best)
            if best[0] > L_polished:    # climb from a new worst pose: a higher L retires more
                best = polish_lower(design, tolerances, target, opts.method, model, best,
                                    LO[inside_ids], HI[inside_ids], cone, rounds=8)
                L_polished = best[0]
            pool = pool.join(fresh)
            rnd += 1
            thr = best[0] / (1.0 - gap) if best[0] > 0 else 0.0
            done = pool.upper <= thr
            if done.any():
                U_done = max(U_done, float(pool.upper[done].max()))
                np.fmax.at(box_upper, pool.owner[done], pool.upper[done])
                pool = pool.take(np.flatnonzero(~done))
            singular_cells = int(pool.singular.sum()) if pool.singular is not None else 0
            if progress is not None:
                top = float(pool.upper.max()) if pool.size else U_done
                progress("error", rnd, f"{fresh.size} cells evaluated, L {best[0]:.6g}, "
                         f"U {max(top, U_done):.6g}, pending {pool.size}")
            if not pool.size:
                break
            # refine the leaves of highest bound first, as many as the budget allows
            room = min(opts.chunk, clock.left() // 2)
            if room < 1:
                budget_b = True
                break
            order = np.argsort(-pool.upper, kind="stable")
            pick, rest = order[:room], order[room:]
            fresh = pool.take(pick).halved(r_a)
            inner = fresh.within | _member_of(fresh.code, I_sorted)
            fresh = replace(fresh, within=inner)
            fresh = fresh.take(np.flatnonzero(inner | _member_of(fresh.code, A_sorted)))
            pool = pool.take(rest)
        if pool.size:                       # the budget is spent: the leaves' bounds hold
            U_done = max(U_done, float(pool.upper.max()))
            np.fmax.at(box_upper, pool.owner, pool.upper)
        cell_upper[inside_ids] = box_upper[member]
    if inside_ids.size and np.isfinite(best[0]):   # climb from the worst pose found
        best = polish_lower(design, tolerances, target, opts.method, model, best,
                            LO[inside_ids], HI[inside_ids], cone)
    U = U_done if inside_ids.size else float("nan")
    if budget_a or budget_b:
        status = "budget"
    elif inside_ids.size == 0:
        status = "empty"
    else:
        status = "converged"
    cells = pd.DataFrame({"x_lo": LO[:, 0], "x_hi": HI[:, 0], "y_lo": LO[:, 1],
                          "y_hi": HI[:, 1], "z_lo": LO[:, 2], "z_hi": HI[:, 2],
                          "status": pd.Categorical(np.array(STATUSES)[_status_index(ST)],
                                                   categories=list(STATUSES)),
                          "upper": cell_upper})
    cells.attrs["units"] = design.units
    seconds = time.perf_counter() - clock.t0
    return RegionCertificate(
        lower=float(best[0]) if np.isfinite(best[0]) else float("nan"), upper=float(U),
        worst_position=best[1], worst_rotation=best[2], witness=best[3], labels=labels,
        volume_inside=v_in, volume_outside=v_out, cells=cells, status=status, rel_gap=gap,
        target=target, model=model, cone_deg=float(np.degrees(cone)),
        cells_evaluated=clock.evaluated, seconds=seconds, singular_cells=singular_cells,
        timings={"reach": t_reach, "error": seconds - t_reach},
        max_cond=None if wo.max_cond is None else float(wo.max_cond))


POLISH_ROUNDS = 40
"""Most rounds of :func:`polish_lower`'s pattern search."""


def polish_lower(design: Design, tolerances: Tolerances, target: str, method: str, model: str,
                 best: tuple, lo: FloatArray, hi: FloatArray, cone: float,
                 rounds: int = POLISH_ROUNDS) -> tuple:
    """``L`` raised by a pattern search from the worst pose found: each of ``rounds`` tries the ten
    moves ``± step`` of position ``(x, y, z)`` and tool axis ``(θ, φ)`` (``R(θ, φ)`` of the
    module docstring), keeps the best that raises the certified lower bound, halves the steps
    when none does. A pose counts only inside a proved-inside cell (``lo``, ``hi``) with
    ``θ`` in the cone, so the result stays a reachable pose of the workspace with its witness.
    ``best`` is ``(L, p, R, witness)``; returns the same, raised or not."""
    _, p, R, _ = best
    axis = R[:, 2]
    x = np.array([*p, np.arccos(np.clip(axis[2], -1.0, 1.0)), np.arctan2(axis[1], axis[0])])
    size = float(np.min(hi - lo)) if lo.size else 0.0
    step = np.array([size, size, size, np.radians(1.0), np.radians(2.0)])
    moves = np.concatenate([np.diag(np.ones(5)), -np.diag(np.ones(5))])
    for _ in range(rounds):
        cand = x + moves * step
        cand[:, 3] = np.clip(cand[:, 3], 0.0, cone)
        inside = ((cand[:, None, :3] >= lo[None]) & (cand[:, None, :3] <= hi[None])).all(2).any(1)
        if inside.any():
            c = cand[inside]
            best, j = _best_certified(design, tolerances, target, method, model, c[:, :3],
                                      tilt_azimuth(c[:, 3], c[:, 4], 0.0), best)
            if j is not None:
                x = c[j]
                continue
        step = step / 2
        if step[0] < 1e-4 * size and step[3] < 1e-6:
            break
    return best


def _best_certified(design: Design, tolerances: Tolerances, target: str, method: str,
                    model: str, p: FloatArray, R: FloatArray,
                    best: tuple) -> tuple[tuple, int | None]:
    """Certify the poses ``(p, R)``; ``best`` ``(L, p, R, witness)`` replaced by the one of the
    largest certified lower bound where it is larger, and that pose's index (None if not)."""
    cert = certify_poses(design, p, R, tolerances, target, method, model=model)
    j = int(np.argmax(cert.lower))
    if not cert.lower[j] > best[0]:
        return best, None
    return (float(cert.lower[j]), p[j].copy(), R[j].copy(), cert.witness[j].copy()), j


def _status_index(ST: NDArray[np.int_]) -> NDArray[np.int_]:
    """Phase 1's codes (0 undecided, 1 inside, 2 outside) as indices of :data:`STATUSES`."""
    return np.array([2, 0, 1])[ST]


__all__ = ["CellErrors", "CellReach", "RegionCertificate", "RegionOptions", "box_norm",
           "cell_errors", "cell_reach", "certify_region", "orientation_radius",
           "TARGETS"]

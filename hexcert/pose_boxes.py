"""Proofs for the real robot by a branch and bound over boxes of the pose space.

Where the tolerance box is too large for one enclosure around the nominal pose
(:func:`hexcert.nonlinear.enclose`: on Table 1 from t/size ≈ 2e-3), the perturbed robot's
assemblies can still be located by boxes of the *pose* space, strut by strut. The argument,
with every constant, is ``docs/nonlinear.md`` §4b; in short:

**Coordinates.** ``y = J⁻¹ s`` (``J`` the nominal Jacobian): near the nominal pose strut *i*
closes near ``|s_i| ≤ τ_i``. A box is ``s_c ± h``. Strut *i* closes at ``(y, z)`` when
``F̃_i = ‖L_i(y) + D_i(y) z‖ − q_i − (P_q z)_i = 0``, ``L_i(y) = p + δr + E(ω) R a_i − B_i``,
``D_i(y) z = E(ω) R α_i − β_i``.

**The strut test** (excluded box). With the centre's leg ``L_c``, ``ℓ_c = ‖L_c‖``,
``u = L_c/ℓ_c``, the leg's change ``Δ`` over the box and ``Z``: ``u·Δ − δq_i ∈ [−ρ, ρ]``
(the linear part exactly, the rotation's second-order rest ``½ e^θ̄ d_ω² ‖R a_i‖`` with
``d_ω`` the largest ``‖Δω‖`` at the box's vertices, the joints
by their linear form at the centre plus ``‖Δω‖ ā_i``), ``‖Δ_⊥‖ ≤ π`` (the normal part's
maximum at the box's vertices, the rest, ``ā_i + b̄_i``), so
``ℓ_c − q_i − ρ ≤ F̃_i ≤ ℓ_c − q_i + ρ + π²/(2(ℓ_c − ρ'))``; a box where the interval misses 0
holds no solution for any ``z``. Where only the normal term keeps a box in, the upper end is
taken again with the strut's variables at the vertices of ``Z`` (``‖X + a‖ ≤ ‖X‖ + n_X·a +
‖a‖²/2‖X‖``) and the lower one by duality (``‖x‖ ≥ w·x`` for unit ``w`` near the leg).
Two struts that share variables (a joint of the 6-3 design) must close at one ``z``: the
image of ``Z`` under their joints' linear forms, a zonotope of the plane, must meet the
rectangle of values their ends allow (:func:`shared_pairs`; tested by separating axes).

**The contraction.** The same ends hold at every point with the linear part apart,
``a_i + k_i·Δs ≤ F̃_i ≤ b_i + k_i·Δs``; a solution has ``F̃_i = 0``, so ``k_i·Δs ∈ [−b_i, −a_i]``
and strut ``i`` bounds ``Δs_i`` by the others' ranges (interval Gauss-Seidel, ``k ≈ I``): the
box shrinks to a box holding all its solutions (or none is left: excluded). Every box below
is contracted as it is tested; the part cut off holds no solution.

**The regularity test.** ``∂F̃/∂y = N(y, z) diag(I, J_l(ω))``, ``N``'s rows the perturbed
struts' lines ``(n_i, v''_i × n_i)``. With ``C = N_c⁻¹`` at the centre,
``I − N C = −Σ_j D_j C Δs_j − Σ_m P_m C z_m − rest·C`` (the derivatives at the centre, the
rest of second order along the segment from ``(y_c, 0)``: ``‖n''‖ ≤ (2/√3) ‖L'‖²/ℓ² +
‖L''‖/ℓ``), whose row ``i`` is strut ``i``'s own change, or failing that ``I − C N``; a
weighted row-sum norm below 1 makes ``N`` regular on the box for every ``z``.

**The certificate.** Start box ``[−c⁻ τ, c⁺ τ]`` (:data:`START_BOX`): (1) its 12 faces are
covered by excluded boxes — no solution on its boundary for any ``z``; (2) the box is covered
by boxes that are excluded or regular; then the solutions inside it, ``M = {(y, z): F̃ = 0}``,
project onto ``Z`` as a covering map (a local homeomorphism by the implicit function theorem,
proper since ``M`` is compact and off the boundary), ``Z`` is convex, so the assembly continued
from ``(0, 0)`` along any path in ``Z`` exists, meets no singularity, and stays in the regular
boxes: ``‖e(z)‖ ≤`` the largest ``max ‖(J⁻¹ s)[rows]‖`` over them; (3) that bound is refined
by halving the box of the largest bound until it is within :data:`GAP` of the lower bound (the
witness's true error, first raised by a few ascent steps on the true model:
:func:`hexcert.nonlinear._raise_lower`) or the budget is spent. A pose whose budget runs out in
(1) or (2) keeps no bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .exceptions import InputError

FloatArray = NDArray[np.float64]

START_BOX = (2.5, 1.3)
"""``(c⁻, c⁺)``: the start box ``[−c⁻ τ_i, c⁺ τ_i]`` in each strut coordinate. The leg grows
with the displacement normal to it (``‖Δ_⊥‖²/2ℓ ≥ 0``), so the solutions lie further out on
the shortening side; measured on 40 Table 1 map poses at t/size 3.5e-3 (a first version of
the kernel): (1.6, 1.6) proved 78 %, (2.0, 1.4) 88 %, (2.5, 1.3) 93 % within 20,000 boxes."""

START_FLOOR = 0.1
"""The start box's half-widths are at least this share of the pose's widest strut's: a strut
whose own parts have no tolerance (``τ_i = 0``) still moves in ``s_i`` by the others' second
order, so a start box of width 0 there would hold solutions on its faces."""

GAP = 0.05
"""The refinement (3) stops where the largest bound is within this share above the lower
bound (the true error at the witness). On the Table 1 map at spacing 8 (ad hoc, with the
contraction): at t/size 3.5e-3, 0.05 gave a median gap of 4.7 % in 15.8 s, 0.1 one of 9.0 %
in 9.2 s; at 5e-3, 4.8 % in 55 s against 9.1 % in 44 s."""

MAX_BOXES = 20_000
"""Box tests a pose may take on the faces (1), and as many again for the cover and the
refinement (2, 3); a face's test costs about 4 µs (with its contraction), one with the
regularity test 20 µs, one of the refinement 5-7 µs (measured on the Table 1 map at t/size
3.5e-3 and 5e-3)."""


@dataclass(frozen=True)
class BoxBounds:
    """The branch and bound at N poses (arrays ``(N,)``)."""

    upper: FloatArray
    """Proved ``≥ max ‖e(z)‖`` over the box; ``inf`` where the budget ran out first."""
    boxes: NDArray[np.int_]
    """Box tests taken."""
    code: NDArray[np.int_]
    """0: proved; 1: out of boxes on the faces; 2: out of boxes before the regular cover."""


def check_pose_boxes(pose_boxes, model: str) -> None:
    """``pose_boxes`` is a budget of box tests (a non-negative integer; 0 turns the branch and
    bound off), used only with ``model="nonlinear"``; else ``InputError``."""
    if isinstance(pose_boxes, bool) or not isinstance(pose_boxes, (int, np.integer)) \
            or pose_boxes < 0:
        raise InputError(f"pose_boxes: expected a count of box tests (a non-negative integer; "
                         f"0 turns the branch and bound off), got {pose_boxes!r}")
    if pose_boxes and model != "nonlinear":
        raise InputError(f"pose_boxes: the branch and bound over pose boxes bounds the real "
                         f"robot: it needs model='nonlinear', got model={model!r}")


def strut_columns(Pq: FloatArray, PB: FloatArray, Pa: FloatArray
                  ) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
    """``(cols (6, k), ncol (6,))``: the merged variables that move each strut (``-1`` after
    them)."""
    acts = (Pq != 0) | (PB != 0).any(axis=1) | (Pa != 0).any(axis=1)
    ncol = acts.sum(axis=1)
    cols = np.full((6, max(1, int(ncol.max(initial=0)))), -1)
    for i in range(6):
        cols[i, :ncol[i]] = np.flatnonzero(acts[i])
    return cols, ncol


def shared_pairs(cols: NDArray[np.int_], ncol: NDArray[np.int_]) -> NDArray[np.int_]:
    """The pairs of struts that share a variable (a joint of two struts, as on the 6-3
    design), which the strut test takes together as well (``_pairs_exclude``): ``(P, 1 + K,
    2)``, row 0 of pair ``p`` the struts ``(i, l)``, rows ``1..`` the variables that move
    either, as their columns ``(c_i, c_l)`` among each strut's variables (``-1`` where the
    strut does not move with it; ``(-1, -1)`` after the last)."""
    pos = [{int(m): c for c, m in enumerate(cols[i, :ncol[i]])} for i in range(6)]
    found = []
    for i in range(6):
        for l in range(i + 1, 6):
            if pos[i].keys() & pos[l].keys():
                ms = sorted(pos[i].keys() | pos[l].keys())
                found.append([(i, l)] + [(pos[i].get(m, -1), pos[l].get(m, -1)) for m in ms])
    K = max((len(g) for g in found), default=1)
    out = np.full((len(found), K, 2), -1, dtype=np.int64)
    for p, g in enumerate(found):
        out[p, :len(g)] = g
    return out


def bound_by_boxes(pm, p: FloatArray, R: FloatArray, B: FloatArray, Ra: FloatArray,
                   q: FloatArray, Jinv: FloatArray, tau: FloatArray, rows: slice,
                   lower: FloatArray, max_boxes: int = MAX_BOXES, gap: float = GAP,
                   start: tuple[float, float] = START_BOX) -> BoxBounds:
    """The branch and bound at N poses: ``pm`` the merged variables
    (:class:`hexcert.nonlinear.PartsMap`), the poses ``p`` ``(N, 3)``, ``R`` ``(N, 3, 3)``, their
    base joints ``B``, platform joints in the base frame ``Ra`` ``(N, 6, 3)``, strut lengths
    ``q``, ``J⁻¹`` ``(N, 6, 6)``, the struts' widths ``τ = |K| t`` ``(N, 6)``, the target's
    ``rows`` and the lower bounds the refinement stops at."""
    from ._box_kernels import pose_boxes_kernel

    c = np.ascontiguousarray
    cols, ncol = strut_columns(pm.Pq, pm.PB, pm.Pa)
    abar, bbar, _ = pm.part_radii
    # a strut none of whose parts may vary still moves in these coordinates (by second order):
    # its start box keeps a width
    tau = np.asarray(tau, float)
    tau = np.maximum(tau, START_FLOOR * tau.max(axis=1, keepdims=True, initial=0.0))
    r0, r1, _ = rows.indices(6)
    upper, boxes, code = pose_boxes_kernel(
        c(Jinv, dtype=float), c(p, dtype=float), c(R, dtype=float), c(B, dtype=float),
        c(Ra, dtype=float), c(q, dtype=float), c(pm.Pa, dtype=float), c(pm.PB, dtype=float),
        c(pm.Pq, dtype=float), c(pm.t, dtype=float), cols, ncol, c(abar, dtype=float),
        c(bbar, dtype=float), shared_pairs(cols, ncol), c(-start[0] * tau), c(start[1] * tau),
        r0, r1, c(lower, dtype=float), float(gap), int(max_boxes))
    return BoxBounds(upper, boxes, code)

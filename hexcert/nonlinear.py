"""Certificates for the real robot: a proved bound on the nonlinear pose error.

The first-order model ``δΠ ≈ G x`` (:mod:`hexcert.errors`) is what the other certificates bound.
The real, perturbed robot (:mod:`hexcert.perturb`) has its actuators at the nominal commands
and its parts moved by ``x``; its pose error ``e(x)`` solves the exact closure. This module
bounds ``max ‖e(x)‖`` over the whole tolerance box, for every pose of a batch, and says where
no proof is possible. The argument, with every constant, is in ``docs/nonlinear.md``; in short:

**Variables.** Every source moves the parts linearly (the perturbation rules of
:mod:`hexcert.sources`): strut lengths ``q' = q + δq``, base-side joints ``B' = B + β``
(base frame), platform joints ``a' = a + α`` (platform frame). Sources with the same action
(``db`` and ``c``; ``da`` and ``d``) act only through their sum, so they merge exactly into
one variable whose half-width is the sum (:class:`PartsMap`): ``z ∈ Z = [-t, t]``.

**The closure as a fixed point.** With ``y = (δr, ω)`` the pose error (``p' = p + δr``,
``R' = exp([ω]) R``), ``ρ_i = R a_i``, ``w_i`` the unit strut and ``q_i`` its nominal length,
strut *i* closes when

    F_i(y, z) = (‖p + δr + E(ω) R (a_i + α_i) - B_i - β_i‖² - (q_i + δq_i)²) / (2 q_i) = 0,

and, exactly, ``F(y, z) = J y - K z + Φ(y, z)`` with

    Φ_i = w_i·[(E - I - W) ρ_i + (E - I) R α_i] + (‖u_i‖² - δq_i²) / (2 q_i),
    u_i = δr + (E - I)(ρ_i + R α_i) + R α_i - β_i,

``W = [ω]×``, ``E = exp(W)``. So ``y`` is a fixed point of ``T_z(y) = G z - J⁻¹ Φ(y, z)``.

**Existence, uniqueness, continuation.** ``Δ = y - G z`` is a fixed point of
``T_z(Δ) = -J⁻¹ Φ(G z + Δ, z)``. On the box ``|Δ| ≤ δ`` the image and the derivative of
``T_z`` are bounded for every ``z`` at once (:func:`enclose`: the second-order term by
:func:`second_order_bound`, the linear part of ``∂Φ₂/∂y`` by :func:`linear_parts`, the rest by
the rotation constants below). If the image stays in the box and the derivative is a
contraction, then for every ``z`` the perturbed robot has exactly one assembly with
``|y - G z| ≤ δ``; it is continuous in ``z`` and ``y = 0`` at ``z = 0``, so it is the assembly
continued from the nominal pose, and its Jacobian is regular. Where the test fails, it runs
again with sharper bounds (:func:`enclose_sharp`: the linear part of the derivative as the
linear function of ``z`` it is, maximised exactly over the box, and the rotation's third-order
tail through ``J⁻¹``); where that fails too (tolerances too large for the pose, a singularity
within reach) the status is ``"nonlinear-unbounded"`` and ``upper = inf``.

**The bound.** ``e(z) = (G z)[rows] + h(z) + ε(z)`` with ``h(z) = -J⁻¹[rows] Φ₂(G z, z)``
(``|h_k| ≤ b_k``) and ``|ε| ≤ rest`` from the same pieces, so ``upper_nl`` is the smaller of

    (U₁² + 2 C + ‖b[rows]‖²)^½ + ‖rest[rows]‖      (≤ U₁ + ‖b‖ + ‖rest‖),

``U₁`` the first-order certificate and ``C ≥ max ⟨|G z|, b⟩`` (:func:`with_second_order`), and
the bound along the direction ``u`` of the first-order worst case (:func:`along_bound`):
``‖e‖² = ⟨u, e⟩² + ‖P⊥ e‖²`` with ``⟨u, G z + h⟩`` bounded by a convex function of the strut
variables that is exact at the worst corner (tangent planes of the concave part of ``h``, the
joints' terms tied to their strut by multipliers), so that the second-order term counts at
the first-order worst corner instead of its own; near ties get the frames of their own
corners (:func:`along_split`, :func:`along_orthants`). Every computed term carries a rounding
pad (:func:`rounding_pad`).

**The lower bound** is a true error: the perturbed robot's exact pose (batched Newton on the
closure, :func:`true_errors`) at the better of the first-order witness and its opposite, then a
sign-gradient step on the true model; at proved poses the solution lies in the enclosure, so it
is the continued assembly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache, cached_property
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import ThreadpoolController

from .errors import TARGETS, inverse_jacobian
from .exceptions import InputError
from .kinematics import SINGULAR_COND, Legs, legs
from .pose_boxes import GAP, bound_by_boxes, check_pose_boxes
from .rotations import SMALL_ANGLE, log_so3, skew
from .sources import RobotParts

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]
Index = NDArray[np.int_] | slice

EPS = float(np.finfo(float).eps)


def _kernels():
    """The compiled loops (:mod:`hexcert._kernels`), imported on first use: numba's import
    costs a first-order run nothing."""
    from . import _kernels as kernels
    return kernels


@cache
def _threadpools() -> ThreadpoolController:
    """The process's thread pools (BLAS), found once: a scan of the loaded libraries costs
    about a millisecond."""
    return ThreadpoolController()


def _one_blas_thread():
    """A context in which BLAS runs on one thread (:func:`certify_nonlinear`)."""
    return _threadpools().limit(limits=1, user_api="blas")

MODELS = ("first-order", "nonlinear")
"""The error models a certificate can be for: ``G x`` or the real robot."""

MAX_ROTATION = 0.5
"""Largest ``ω̄`` (radians) the test accepts: beyond it the rotation bounds are not needed by
any design here and the parametrisation ``log(R' Rᵀ) = ω`` stays far from its branch cut π."""

ASCENT_STEPS = 1
"""Rounds of the lower-bound search on the true model: the first-order witness and its
opposite, then ``ASCENT_STEPS - 1`` sign-gradient steps. None by default: measured on the three
built-ins at t/size = 2e-4, a step moves the largest gap by less than 10⁻⁴ and costs a third
of the search (the corners are nearly always fixed points of the step)."""


@dataclass(frozen=True)
class PartsMap:
    """How the merged variables ``z`` ``(m,)`` move the parts (pose independent).

    ``Pq`` ``(6, m)``: ``δq``; ``PB`` ``(6, 3, m)``: ``β`` (base frame); ``Pa`` ``(6, 3, m)``:
    ``α`` (platform frame). ``t`` ``(m,)`` are the merged half-widths and ``merged`` ``(n,)``
    the merged variable of each source (``-1`` for a source of width 0).
    """

    Pq: FloatArray
    PB: FloatArray
    Pa: FloatArray
    t: FloatArray
    merged: NDArray[np.int_]

    @classmethod
    def of(cls, design: Design, t_sources: FloatArray) -> PartsMap:
        """The map of ``design``'s sources with half-widths ``t_sources`` ``(n,)``."""
        columns: dict[bytes, int] = {}
        actions: list[FloatArray] = []
        widths: list[float] = []
        merged = np.full(len(design.error_sources), -1)
        for j, source in enumerate(design.error_sources):
            if t_sources[j] == 0:
                continue
            parts = RobotParts(np.zeros((6, 3)), np.zeros((6, 3)), np.zeros(6))
            source.move(parts, design, 1.0)
            action = np.concatenate([parts.q, parts.B.ravel(), parts.a.ravel()])
            key = action.tobytes()
            if key not in columns:
                columns[key] = len(actions)
                actions.append(action)
                widths.append(0.0)
            merged[j] = columns[key]
            widths[columns[key]] += float(t_sources[j])
        P = np.array(actions).T if actions else np.zeros((42, 0))
        m = P.shape[1]
        return cls(P[:6], P[6:24].reshape(6, 3, m), P[24:].reshape(6, 3, m),
                   np.array(widths), merged)

    @property
    def m(self) -> int:
        """Number of merged variables."""
        return self.t.size

    @cached_property
    def struts(self) -> NDArray[np.int_]:
        """``(m, 6)`` the struts each merged variable moves (where its column of ``Pq``,
        ``PB`` or ``Pa`` is non-zero; a loop matrix's column is 0 in the other rows), in
        increasing order, ``-1`` after them."""
        acts = (self.Pq != 0) | (self.PB != 0).any(axis=1) | (self.Pa != 0).any(axis=1)
        out = np.full((self.m, 6), -1)
        for c in range(self.m):
            rows = np.flatnonzero(acts[:, c])
            out[c, :rows.size] = rows
        return out

    @cached_property
    def part_radii(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(ā, b̄, q̄)`` ``(6,)``: bounds on ``‖α_i‖``, ``‖β_i‖``, ``|δq_i|`` over the box."""
        a = np.linalg.norm(np.abs(self.Pa) @ self.t, axis=1)
        b = np.linalg.norm(np.abs(self.PB) @ self.t, axis=1)
        return a, b, np.abs(self.Pq) @ self.t

    def sources(self, z: FloatArray) -> FloatArray:
        """Corners in the original sources ``(N, n)`` for merged corners ``z`` ``(N, m)`` at
        ``±t``: every source of a merged variable takes its sign (0 for width-0 sources)."""
        sign = np.concatenate([np.sign(z), np.zeros((z.shape[0], 1))], axis=1)
        return np.take(sign, self._columns, axis=1)

    @cached_property
    def _columns(self) -> NDArray[np.int_]:
        """``(n,)`` the merged variable of each source, ``m`` (a column of zeros appended by
        :meth:`sources`) for the sources of width 0."""
        return np.where(self.merged >= 0, self.merged, self.m)

    def merge(self, x: FloatArray) -> FloatArray:
        """``z`` ``(N, m)`` for points ``x`` ``(N, n)`` in the original sources: each merged
        variable is the sum of its sources (exact: they act only through the sum; a sum of
        ±t values, exact for two sources a variable, within rounding otherwise)."""
        return _kernels().merge_kernel(np.ascontiguousarray(x, dtype=float), self.merged,
                                       self.m)

    def move(self, z: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(δq (N, 6), β (N, 6, 3), α (N, 6, 3))`` for ``z`` ``(N, m)``."""
        m = self.t.size
        return z @ self.Pq.T, (z @ self.PB.reshape(18, m).T).reshape(-1, 6, 3), \
            (z @ self.Pa.reshape(18, m).T).reshape(-1, 6, 3)


def loop_matrix(pm: PartsMap, w: FloatArray, R: FloatArray) -> FloatArray:
    """``K`` ``(N, 6, m)`` in the merged variables: ``K_i z = δq_i + w_i·β_i - ŵ_i·α_i``
    (``ŵ_i = Rᵀ w_i``), the first-order closure ``J δΠ = K z``."""
    return _loop(pm.Pq, pm.PB, pm.Pa, w, R)


def _loop(Pq: FloatArray, PB: FloatArray, Pa: FloatArray, w: FloatArray, R: FloatArray
          ) -> FloatArray:
    """``Pq_i + w_i·PB_i - ŵ_i·Pa_i`` ``(N, 6, k)`` for the columns ``Pq`` ``(6, k)``, ``PB``,
    ``Pa`` ``(6, 3, k)`` (:func:`loop_matrix`, :meth:`OwnColumns.loop`)."""
    c = np.ascontiguousarray
    return _kernels().loop_kernel(c(Pq, dtype=float), c(PB, dtype=float), c(Pa, dtype=float),
                                  c(w, dtype=float), c(R, dtype=float))


def sensitivities(Jinv: FloatArray, K: FloatArray, t: FloatArray, struts: NDArray[np.int_]
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``G = J⁻¹ K`` ``(N, 6, m)``, ``|G| t`` and ``τ = |K| t`` ``(N, 6)`` (the first-order
    model, its box widths and the struts' widths; before the rounding pads). ``struts``: the
    rows where each column of ``K`` can be non-zero (:attr:`PartsMap.struts`)."""
    c = np.ascontiguousarray
    return _kernels().sensitivity_kernel(c(Jinv, dtype=float), c(K, dtype=float),
                                         c(t, dtype=float), struts)


# -- rotation constants (series of exp([ω]×) with ‖[ω]×‖ = θ) ---------------------------------

def _c2(theta):
    """``‖E - I - W‖ ≤ Σ_{k≥2} θ^k / k! = e^θ - 1 - θ``."""
    return np.expm1(theta) - theta


def _c3(theta):
    """``‖E - I - W - W²/2‖ ≤ e^θ - 1 - θ - θ²/2``."""
    return np.expm1(theta) - theta - theta**2 / 2


@dataclass(frozen=True)
class Enclosure:
    """The existence test in the first-order frame at N poses (module docstring)."""

    proved: NDArray[np.bool_]
    """``(N,)`` the test holds: for every ``z`` of the box one continued assembly with
    ``|y* - G z| ≤ delta``, and its Jacobian regular."""
    delta: FloatArray
    """``(N, 6)`` the box of ``Δ = y* - G z``."""
    rest: FloatArray
    """``(N, 6)``: ``|J⁻¹ (Φ(y*, z) - Φ₂(G z, z))| ≤ rest``, the error beyond second order."""
    contraction: FloatArray
    """``(N,)`` the contraction constant ``L`` (``< 1`` where proved)."""


def _expm1(theta):
    """``e^θ - 1``: ``‖∂/∂ω [(E - I) v]‖ ≤ Σ_{k≥1} θ^{k-1}/(k-1)! ‖v‖`` (term by term,
    ``‖∂(W^k v)/∂ω‖ ≤ k θ^{k-1} ‖v‖``)."""
    return np.expm1(theta)


def linear_parts(own: OwnColumns, Jinv: FloatArray, w: FloatArray, Ra: FloatArray,
                 q: FloatArray, R: FloatArray, ss: StrutSpace, pad: FloatArray | None = None
                 ) -> tuple[FloatArray, FloatArray]:
    """``(E_z, E_Δ)``: entrywise bounds on ``J⁻¹ ∂Φ₂/∂y`` at ``y = G z + Δ`` (multiplied by
    ``1 + pad`` ``(N,)`` where given).

    ``∂Φ₂,i/∂y = M_i(y, z) = [u_i¹ / q_i ; S_i ω + R α_i × w_i + ρ_i × u_i¹ / q_i]`` is linear
    in ``y`` and the strut's own joint variables: ``M_i = H_i^y y + m_i`` with the constant
    Hessian ``H_i^y = [[I, -[ρ_i]×], [[ρ_i]×, q_i S_i - [ρ_i]×²]] / q_i`` and
    ``m_i = [ζ_i / q_i ; -[w_i]× R α_i + ρ_i × ζ_i / q_i]`` (``ζ_i = R α_i - β_i``). At
    ``y = G z = J⁻¹ s`` over the box (``|s| ≤ τ``, the own variables in theirs):

        |(J⁻¹ M)_jl| ≤ E_z = Σ_a |(J⁻¹ H^y J⁻¹)_jla| τ_a + Σ_i |J⁻¹_ji| Σ_o |m_ilo| t_o,

    and ``|(J⁻¹ H^y Δ)_jl| ≤ Σ_a E_Δ[j, l, a] δ_a`` with ``E_Δ = |Σ_i J⁻¹_ji H_i^y[l, a]|``
    ``(N, 6, 6, 6)``.
    """
    c = np.ascontiguousarray
    return _kernels().linear_parts_kernel(c(Jinv), c(ss.S), c(R), c(w),
                                          c(Ra), c(q), c(ss.tau), c(own.Pa), c(own.PB),
                                          c(own.t), np.zeros(Jinv.shape[0]) if pad is None
                                          else c(pad, dtype=float))


def strut_hessians(Ra: FloatArray, q: FloatArray, S: FloatArray) -> FloatArray:
    """``H_i^y`` ``(N, 6, 6, 6)``: the constant Hessians of ``Φ₂,i`` in ``y``,
    ``[[I, -[ρ_i]×], [[ρ_i]×, q_i S_i - [ρ_i]×²]] / q_i`` (:func:`linear_parts`)."""
    c = np.ascontiguousarray
    return _kernels().strut_hessians_kernel(c(Ra), c(q), c(S))


def linear_coefficients(pm: PartsMap, Jinv: FloatArray, G: FloatArray, w: FloatArray,
                        Ra: FloatArray, q: FloatArray, R: FloatArray, S: FloatArray
                        ) -> FloatArray:
    """``C`` ``(N, 6, 6, m)`` with ``J⁻¹ M(G z, z) = Σ_m C[..., m] z_m`` exactly: the part of
    ``J⁻¹ ∂Φ₂/∂y`` at ``y = G z`` that :func:`linear_parts` bounds entrywise, kept as the
    linear function of ``z`` it is (``M_i = H_i^y G z + m_i(z)``,
    ``m_i = [ζ_i / q_i ; -[w_i]× R α_i + ρ_i × ζ_i / q_i]``, ``ζ_i = R α_i - β_i``)."""
    C = np.einsum("njla,nam->njlm",
                  np.einsum("nji,nila->njla", Jinv, strut_hessians(Ra, q, S)), G)
    RPa = np.einsum("nxy,iym->nixm", R, pm.Pa)                   # (N, 6, 3, m)
    Z = RPa - pm.PB[None]
    qc = q[..., None, None]
    m = np.concatenate([Z / qc, -np.matmul(skew(w), RPa) + np.matmul(skew(Ra), Z) / qc],
                       axis=2)                                   # (N, strut, l, m)
    return C + np.einsum("nji,nilm->njlm", Jinv, m)


def linear_sup(C: FloatArray, t: FloatArray, v: FloatArray) -> FloatArray:
    """``(N, 6)``: ``max_{z ∈ Z} Σ_l |(J⁻¹ M(G z, z))_jl| v_l`` for ``v ≥ 0`` ``(N, 6)``, exact.

    ``Σ_l v_l |A_jl(z)| = max_ε Σ_l ε_l v_l A_jl(z)`` over the sign patterns ε of the six
    columns, and for each ε the maximum over the box of the linear function
    ``Σ_m (Σ_l ε_l v_l C_jlm) z_m`` is ``Σ_m |Σ_l ε_l v_l C_jlm| t_m``; the two maxima commute.
    So the weighted row sums of ``|J⁻¹ M|`` are bounded for all ``z`` at once by the largest
    of 32 patterns (ε and -ε give the same value), never above ``E_z v`` (the triangle
    inequality over ``m`` and ``l``).

    ``t`` may also be ``(N, m)``, widths pose by pose (:func:`enclose_sharp` appends the six
    columns of ``J⁻¹ H^y Δ`` with the widths of ``Δ``)."""
    tt = np.broadcast_to(t, (C.shape[0], C.shape[3])) if t.ndim == 1 else t
    c = np.ascontiguousarray
    return _kernels().linear_sup_kernel(c(C, dtype=float), c(tt, dtype=float),
                                        c(v, dtype=float))


def _higher(delta: FloatArray, omega1: FloatArray, ss: StrutSpace, rho: FloatArray,
            q: FloatArray, a: FloatArray, split: bool = False):
    """:func:`_higher_at` with ``U = ss.U``."""
    return _higher_at(delta, omega1, ss.U, rho, q, a, split)


def _higher_at(delta: FloatArray, omega1: FloatArray, U: FloatArray, rho: FloatArray,
               q: FloatArray, a: FloatArray, split: bool = False):
    """``(A, D_r, D_ω, θ̄)`` on ``{G z + Δ : z ∈ Z, |Δ| ≤ δ}``: ``|Φ_i - Φ₂,i| ≤ A_i`` and
    ``‖∂(Φ_i - Φ₂,i)/∂δr‖ ≤ D_r``, ``‖∂(Φ_i - Φ₂,i)/∂ω‖ ≤ D_ω`` (see :func:`enclose`).

    With ``split``, the same for ``Φ_i - Φ₂,i - T1_i``, ``T1_i = w_i·(E - I - W - W²/2) ρ_i``
    (bounded through ``J⁻¹`` by :func:`rotation_tail`): its terms ``c₃(θ̄)‖ρ_i‖`` of ``A_i``
    and ``c₂(θ̄)‖ρ_i‖`` of ``D_ω`` drop out."""
    c = np.ascontiguousarray
    return _kernels().higher_kernel(c(delta, dtype=float), c(omega1, dtype=float),
                                    c(U, dtype=float), c(rho, dtype=float), c(q, dtype=float),
                                    c(a, dtype=float), split)


def rotation_tail(delta: FloatArray, th: FloatArray, gamma: FloatArray, Jinv: FloatArray,
                  S: FloatArray, sigma: FloatArray | None = None
                  ) -> tuple[FloatArray, FloatArray]:
    """``(v, M)``: ``|J⁻¹ T1| ≤ v`` ``(N, 6)`` and ``|J⁻¹ ∂T1/∂y| ≤ M`` ``(N, 6, 6)`` entrywise on
    ``{G z + Δ : z ∈ Z, |Δ| ≤ δ}`` for the rotation's third-order tail
    ``T1_i = w_i·(E - I - W - W²/2) ρ_i``, kept through ``J⁻¹`` instead of strut by strut.

    Rodrigues: ``E = I + a W + b W²``, ``a = sin θ / θ``, ``b = (1 - cos θ) / θ²``, so
    ``T1_i = (a - 1) w_i·(ω × ρ_i) + (b - ½) ωᵀ S_i ω``, and ``w_i·(ω × ρ_i) = (J (0, ω))_i``
    (the rows of ``J`` are ``[w_i, ρ_i × w_i]``): exactly

        J⁻¹ T1 = (a - 1) (0, ω) + (b - ½) J⁻¹ [ωᵀ S_i ω]_i.

    The alternating series give ``0 ≤ 1 - a ≤ θ²/6``, ``0 ≤ ½ - b ≤ θ²/24``,
    ``|a'| ≤ θ/3``, ``|b'| ≤ θ/12``; with ``|ω_k| ≤ ω̄_k = min(γ_ω,k + δ_ω,k, θ̄)``,
    ``|ωᵀ S_i ω| ≤ ‖S_i‖ θ²``, ``‖S_i ω‖ ≤ ‖S_i‖ θ`` and ``σ_k = Σ_i |J⁻¹_ki| ‖S_i‖``:

        |J⁻¹ T1|_k ≤ θ̄⁴/24 σ_k + [k ∈ ω] θ̄²/6 ω̄_k,

    and, differentiating (``∂θ/∂ω = ω̂ᵀ``, ``|ω̂_l| ≤ 1``), in the ω columns only,

        |J⁻¹ ∂T1/∂ω|_kl ≤ θ̄³/6 σ_k + [k ∈ ω] (θ̄²/6 [k = l] + θ̄ ω̄_k / 3)

    (the four terms ``(a-1) δ_kl``, ``(0, ω)_k a' ω̂_l``, ``2 (b - ½) J⁻¹[S_i ω]``,
    ``J⁻¹[ωᵀ S_i ω] b' ω̂_l``). Entry by entry this is never above ``|J⁻¹|`` times the strut
    terms it replaces (``c₃(θ̄)‖ρ_i‖``, ``c₂(θ̄)‖ρ_i‖``): ``Σ_i |J⁻¹_ki| ‖ρ_i‖ ≥ 1`` for
    ``k ∈ ω`` (``J⁻¹ J = I``) and ``‖S_i‖ ≤ ‖ρ_i‖``. ``sigma``: :func:`tail_weights`, if
    already computed."""
    t = th[:, 0]
    wbar = np.minimum(gamma[:, 3:] + delta[:, 3:], t[:, None])
    if sigma is None:
        sigma = tail_weights(Jinv, S)
    v = (t**4 / 24)[:, None] * sigma
    v[:, 3:] += (t**2 / 6)[:, None] * wbar
    M = np.zeros(Jinv.shape)
    M[:, :, 3:] = ((t**3 / 6)[:, None] * sigma)[:, :, None]
    M[:, 3:, 3:] += (t**2 / 6)[:, None, None] * np.eye(3) + (t[:, None] * wbar / 3)[:, :, None]
    return v, M


def tail_weights(Jinv: FloatArray, S: FloatArray) -> FloatArray:
    """``σ_k = Σ_i |J⁻¹_ki| ‖S_i‖`` ``(N, 6)`` (spectral norms of the symmetric ``S_i``)."""
    return np.einsum("nki,ni->nk", np.abs(Jinv), np.abs(np.linalg.eigvalsh(S)).max(axis=2))


def rotation_radius(gamma: FloatArray, ss: StrutSpace) -> FloatArray:
    """``(N,)`` a bound on ``‖ω‖ = ‖G_ω z‖`` over the box: the smaller of the box norm
    ``‖γ_ω‖`` and ``max ‖J⁻¹_ω s‖`` over the ``s`` box (``|s| ≤ τ`` contains ``K Z``), a convex
    function, so its maximum is at one of the 32 corners (even; :attr:`StrutSpace.omega`) —
    exact where every merged variable moves one strut (the 6-6 designs)."""
    return np.minimum(np.linalg.norm(gamma[:, 3:], axis=1), ss.omega)


def _contraction(E: FloatArray, delta: FloatArray, steps: int = 30) -> FloatArray:
    """``L`` ``(N,)``: the contraction constant of a map whose derivative is entrywise at most
    ``E ≥ 0`` ``(N, 6, 6)``, in the ``v``-weighted max norm ``max_j |x_j| / v_j``, for which
    ``‖∂T‖ ≤ max_j (E v)_j / v_j`` for *any* ``v > 0`` (Collatz–Wielandt). ``v`` is the better
    of ``δ`` and the power iteration of ``E`` from ``δ`` (its Perron vector: ``L`` tends to
    the spectral radius of ``E``, the smallest constant any weights give; at most ``steps``
    steps, fewer once the weights settle)."""
    c = np.ascontiguousarray
    return _kernels().contraction_kernel(c(E, dtype=float), c(delta, dtype=float), steps)


def enclose(b: FloatArray, Jinv: FloatArray, gamma: FloatArray, ss: StrutSpace,
            Ez: FloatArray, Ed: FloatArray, rho: FloatArray, q: FloatArray,
            radii: tuple[FloatArray, FloatArray, FloatArray], iterations: int = 30,
            linear: Callable[[FloatArray, Index, FloatArray, float], FloatArray] | None = None,
            tail: Callable[[FloatArray, FloatArray, Index], tuple[FloatArray, FloatArray]]
            | None = None) -> Enclosure:
    """The existence-and-uniqueness test for ``Δ = y - G z`` at N poses.

    ``Δ`` is a fixed point of ``T_z(Δ) = -J⁻¹ Φ(G z + Δ, z)``. Exactly,
    ``Φ(G z + Δ) = Φ₂(G z) + M(G z) Δ + ½ Δᵀ H^y Δ + [Φ - Φ₂](G z + Δ)``
    (:func:`linear_parts`), so on ``|Δ| ≤ δ``

        |T_z(Δ)| ≤ b + E_z δ + ½ E_Δ(δ) δ + |J⁻¹| A,

    with ``|J⁻¹ Φ₂(G z, z)| ≤ b`` (:func:`second_order_bound`, all six rows) and ``A_i``
    bounding the part of ``Φ_i`` beyond second order: with ``θ̄ = ω₁ + ‖δ_ω‖ ≥ ‖ω‖``
    (:func:`rotation_radius`),
    ``ū_i = U_i + ‖δ_r‖ + ‖ρ_i‖ ‖δ_ω‖ ≥ ‖u_i¹‖`` and ``ē_i = c₂(θ̄)‖ρ_i‖ + θ̄ ā_i ≥
    ‖u_i - u_i¹‖``, ``A_i = c₃(θ̄)‖ρ_i‖ + c₂(θ̄) ā_i + ē_i (2 ū_i + ē_i) / (2 q_i)``.
    The derivative ``∂T_z/∂Δ = -J⁻¹ ∂Φ/∂y`` is entrywise at most
    ``E = E_z + E_Δ(δ) + |J⁻¹| D`` where ``D`` bounds the derivative of ``Φ - Φ₂``:
    ``D_r = ē_i / q_i``, ``D_ω = ē'_i + (ē'_i (ū_i + ē_i) + ‖ρ_i‖ ē_i) / q_i`` with
    ``ē'_i = c₂(θ̄)‖ρ_i‖ + (e^θ̄ - 1) ā_i``.

    The test: the image bound is ``≤ δ`` (``T_z`` maps the box into itself for every ``z``)
    and ``L = max_j (E v)_j / v_j < 1`` for weights ``v > 0`` (a contraction of the box in the
    v-weighted max norm, :func:`_contraction`). ``δ`` starts at ``b`` and follows the image
    bound (until it moves by less than 10⁻⁴, at most ``iterations`` times), then is widened by
    1 %.

    ``linear``, where given, replaces ``(E_z + c E_Δ(δ)) v`` by a sharper bound on
    ``max Σ_l |(J⁻¹ M(G z, z) + c J⁻¹ H^y Δ)_jl| v_l`` over ``z ∈ Z`` and ``|Δ| ≤ δ`` jointly
    (:func:`enclose_sharp`; ``linear(v, k, δ, c)`` at the poses ``k``): the image bound takes
    ``linear(δ, k, δ, ½)`` and the contraction ``max_j (linear(v, k, δ, 1) + F v)_j / v_j``
    with ``F = |J⁻¹| D`` (:func:`_contraction_sharp`); ``tail``, where given, takes the
    rotation's third-order tail out of ``A`` and ``D`` and bounds it through ``J⁻¹``
    (:func:`rotation_tail`: ``tail(δ, θ̄, k)`` gives its image and derivative bounds).
    """
    a, _, _ = radii
    absJi = np.abs(Jinv)
    omega1 = rotation_radius(gamma, ss)
    floor = 1e-9 * np.maximum(b.max(axis=1, keepdims=True), gamma.max(axis=1, keepdims=True))
    floor = floor + np.finfo(float).tiny
    delta = np.maximum(b, floor)
    slack = 1 + 64 * EPS
    sharp = linear is not None
    everything = slice(None)

    def image(delta, k=everything):
        A, D_r, D_w, th = _higher_at(delta, omega1[k], ss.U[k], rho[k], q[k], a,
                                     split=tail is not None)
        if linear is None:
            c = np.ascontiguousarray
            rest, Edd = _kernels().image_kernel(c(Ed[k]), c(Ez[k]), c(absJi[k]), c(delta), c(A))
        else:   # the Δ part inside ``linear``, jointly with the z part
            Edd = np.zeros(delta.shape + (6,))
            rest = linear(delta, k, delta, 0.5) + np.matmul(absJi[k], A[..., None])[..., 0]
        if tail is not None:
            tv, tm = tail(delta, th, k)
            rest, Edd = rest + tv, Edd + tm      # the tail's derivative joins F below
        return rest, Edd, D_r, D_w, th

    with np.errstate(over="ignore", invalid="ignore"):
        # the iterates grow (δ₀ = b ≤ image(b), image increasing in δ): a pose whose δ stops
        # being finite or whose θ̄ passes MAX_ROTATION cannot be proved later, and with a
        # ``linear`` bound (costly) it leaves the iteration
        live = np.arange(b.shape[0])
        hopeless = np.zeros(b.shape[0], dtype=bool)
        if not sharp and tail is None:  # the same rounds, compiled
            c = np.ascontiguousarray
            delta = c(delta)
            _kernels().iterate_kernel(c(b, dtype=float), c(floor), delta, c(omega1), c(ss.U),
                                      c(rho), c(q), a, c(Ed), c(Ez), c(absJi), iterations)
        else:
            for _ in range(iterations):
                k = live if sharp else everything
                rest, _, _, _, th = image(delta[k], k)
                new = np.maximum(b[k] + rest, floor[k])
                change = np.abs(new / delta[k] - 1)
                delta[k] = new
                if sharp:
                    bad = ~np.isfinite(change).all(axis=1) | (th[:, 0] > MAX_ROTATION)
                    hopeless[live[bad]] = True
                    live = live[~bad & (change.max(axis=1, initial=0.0) >= 1e-4)]
                    if not live.size:
                        break
                    continue
                change = change[np.isfinite(change)]
                if not change.size or change.max() < 1e-4:   # settled, or nothing left finite
                    break
        k = np.flatnonzero(~hopeless) if sharp else everything
        delta = delta * 1.01
        delta[hopeless] = np.inf
        rest = np.full(delta.shape, np.inf)
        th = np.full((delta.shape[0], 1), np.inf)
        lip = np.full(delta.shape[0], np.inf)
        rest[k], Edd, D_r, D_w, th[k] = image(delta[k], k)
        D = np.concatenate([np.repeat(D_r[..., None], 3, axis=2),
                            np.repeat(D_w[..., None], 3, axis=2)], axis=2)   # (N, 6, 6)
        F = Edd + absJi[k] @ D
        if linear is None:
            lip[k] = _contraction(Ez + F, delta) * slack
        else:
            dk = delta[k]
            Ek = Ez[k] + np.einsum("njla,na->njl", Ed[k], dk) + F
            lip[k] = _contraction_sharp(lambda v: linear(v, k, dk, 1.0), F, Ek, dk) * slack
        inside = ((b + rest) * slack <= delta).all(axis=1)
        proved = (inside & (lip < 1) & (th[:, 0] <= MAX_ROTATION)
                  & np.isfinite(delta).all(axis=1) & np.isfinite(rest).all(axis=1))
    return Enclosure(proved, delta, rest, np.where(np.isfinite(lip), lip, np.inf))


def _contraction_sharp(linear: Callable[[FloatArray], FloatArray], F: FloatArray, E: FloatArray,
                       delta: FloatArray, steps: int = 6) -> FloatArray:
    """``L`` ``(N,)`` for a derivative ``∂T = A(z) + B`` with ``max_z Σ_l |A_jl(z)| v_l ≤
    linear(v)_j`` and ``|B| ≤ F`` entrywise: for every ``z`` and any ``v > 0``,
    ``‖∂T‖_v = max_j Σ_l |∂T_jl| v_l / v_j ≤ max_j (linear(v) + F v)_j / v_j``. Tried at
    ``v = δ``, the Perron vector of the entrywise bound ``E`` (:func:`_contraction`) and the
    iterates of ``v ← linear(v) + F v`` (a power iteration for the positively homogeneous,
    convex map); the smallest is kept (each is a valid constant)."""
    def ratio(v):
        with np.errstate(divide="ignore", invalid="ignore"):
            r = ((linear(v) + np.einsum("njl,nl->nj", F, v)) / v).max(axis=1)
        return np.where(np.isfinite(r), r, np.inf)

    v = delta / delta.max(axis=1, keepdims=True)
    best = ratio(v)
    for _ in range(30):
        v = np.einsum("njl,nl->nj", E, v) + 1e-12 * v
        v = v / v.max(axis=1, keepdims=True)
    best = np.minimum(best, ratio(v))
    for _ in range(steps):
        v = linear(v) + np.einsum("njl,nl->nj", F, v) + 1e-12 * v
        v = v / v.max(axis=1, keepdims=True)
        best = np.minimum(best, ratio(v))
    return best


def enclose_sharp(enc: Enclosure, todo: NDArray[np.int_], b: FloatArray, Jinv: FloatArray,
                  G: FloatArray, gamma: FloatArray, ss: StrutSpace, Ez: FloatArray,
                  Ed: FloatArray, rho: FloatArray, q: FloatArray, w: FloatArray,
                  Ra: FloatArray, R: FloatArray, pm: PartsMap, pad: FloatArray) -> Enclosure:
    """:func:`enclose` again at the poses ``todo`` with the linear part of ``J⁻¹ ∂Φ₂/∂y`` bounded
    as the linear function of ``z`` it is (:func:`linear_sup`) instead of entrywise; the
    result merged into ``enc`` (a pose proved by either test is proved, with the enclosure of
    the test that proved it; the sharp one is at least as tight, being ``≤ E_z v``).

    Only for the poses the entrywise test leaves unproved (large tolerances): it costs a
    ``32 × 6 × 6 × m`` contraction per call. The computed ``linear_sup`` is padded like the
    other terms, ``(1 + pad)``, plus ``pad · E_z v`` for the cancellation inside the sign
    sums (their rounding is at most ``pad`` times the sum of absolute values, ``≤ E_z v``)."""
    if todo.size == 0:
        return enc
    if todo.size > SHARP_CHUNK:   # pose by pose the same; its (n, 6, 6, m) arrays stay small
        for a in range(0, todo.size, SHARP_CHUNK):
            enc = enclose_sharp(enc, todo[a:a + SHARP_CHUNK], b, Jinv, G, gamma, ss, Ez, Ed,
                                rho, q, w, Ra, R, pm, pad)
        return enc
    C = linear_coefficients(pm, Jinv[todo], G[todo], w[todo], Ra[todo], q[todo], R[todo],
                            ss.S[todo])
    T = np.einsum("nji,nila->njla", Jinv[todo], strut_hessians(Ra[todo], q[todo], ss.S[todo]))
    C = np.concatenate([C, T], axis=3)               # z's columns, then Δ's: (N, 6, 6, m + 6)
    p, Ezt, Edt = pad[todo], Ez[todo], Ed[todo]

    def linear(v, k, delta, factor):
        widths = np.concatenate([np.broadcast_to(pm.t, (delta.shape[0], pm.m)),
                                 factor * delta], axis=1)
        entrywise = Ezt[k] + factor * np.einsum("njla,na->njl", Edt[k], delta)
        return (linear_sup(C[k], widths, v) * (1 + p[k])
                + p[k] * np.einsum("njl,nl->nj", entrywise, v))

    sub = ss.at(todo)
    Jt, gt, St = Jinv[todo], gamma[todo], ss.S[todo]
    sigma = tail_weights(Jt, St)

    def tail(delta, th, k):
        v, M = rotation_tail(delta, th, gt[k], Jt[k], St[k], sigma[k])
        return v * (1 + p[k]), M * (1 + p[k][..., None])

    new = enclose(b[todo], Jt, gt, sub, Ezt, Ed[todo], rho[todo], q[todo], pm.part_radii,
                  linear=linear, tail=tail)
    proved, delta, rest, lip = (enc.proved.copy(), enc.delta.copy(), enc.rest.copy(),
                                enc.contraction.copy())
    take = todo[new.proved]
    proved[take], delta[take], rest[take] = True, new.delta[new.proved], new.rest[new.proved]
    lip[todo] = np.minimum(lip[todo], new.contraction)
    return Enclosure(proved, delta, rest, lip)


# -- the second-order term -------------------------------------------------------------------

def second_order_phi(y: FloatArray, dq: FloatArray, beta: FloatArray, alpha_base: FloatArray,
                     w: FloatArray, rho: FloatArray, q: FloatArray) -> FloatArray:
    """``Φ₂(y, z)`` ``(N, 6)``: the quadratic part of ``Φ`` (``α`` in the base frame,
    ``R α``): ``½ ωᵀ S_i ω - ωᵀ [w_i]× Rα_i + (‖u_i¹‖² - δq_i²) / (2 q_i)`` with
    ``S_i = sym(w_i ρ_iᵀ) - (w_i·ρ_i) I`` and ``u_i¹ = δr + ω × ρ_i + R α_i - β_i``."""
    c = np.ascontiguousarray
    return _kernels().second_order_phi_kernel(*(c(x, dtype=float) for x in (
        y, dq, beta, alpha_base, w, rho, q)))


CORNERS = np.array([[1.0] + [1.0 if (c >> k) & 1 else -1.0 for k in range(5)]
                    for c in range(32)])
"""The 32 corners of ``[-1, 1]⁶`` up to sign (the bounds below are even in ``s``)."""


@dataclass(frozen=True)
class OwnColumns:
    """The merged variables that move strut *i*'s own joints, padded to one width ``k``:
    ``Pa`` ``(6, 3, k)``, ``PB`` ``(6, 3, k)`` their columns of ``α_i``, ``β_i``, ``t``
    ``(6, k)`` their half-widths (0 in the padding), ``Pq`` ``(6, k)`` their columns of
    ``δq_i``."""

    Pa: FloatArray
    PB: FloatArray
    t: FloatArray
    Pq: FloatArray

    @classmethod
    def of(cls, pm: PartsMap) -> OwnColumns:
        cols = [np.flatnonzero((pm.Pa[i] != 0).any(axis=0) | (pm.PB[i] != 0).any(axis=0))
                for i in range(6)]
        k = max(1, max(c.size for c in cols))
        Pa, PB, t, Pq = np.zeros((6, 3, k)), np.zeros((6, 3, k)), np.zeros((6, k)), \
            np.zeros((6, k))
        for i, c in enumerate(cols):
            Pa[i, :, :c.size], PB[i, :, :c.size], t[i, :c.size] = pm.Pa[i][:, c], \
                pm.PB[i][:, c], pm.t[c]
            Pq[i, :c.size] = pm.Pq[i, c]
        return cls(Pa, PB, t, Pq)

    def loop(self, w: FloatArray, R: FloatArray) -> FloatArray:
        """``k_i`` ``(N, 6, k)``: the columns of the loop matrix ``K`` (:func:`loop_matrix`)
        of strut *i*'s own variables, ``s_i = K_i z`` (0 in the padding)."""
        return _loop(self.Pq, self.PB, self.Pa, w, R)


@dataclass(frozen=True)
class StrutSpace:
    """The first-order closure in the strut variables ``s = K z`` (``|s_i| ≤ τ_i``,
    ``y = G z = J⁻¹ s``) at N poses: ``NJ`` ``(N, 6, 3, 6)`` ``N_i J⁻¹`` with
    ``N_i = [I, -[ρ_i]×]`` (so ``u_i¹ = N_i J⁻¹ s + ζ_i``), ``PNJ`` its part normal to the
    strut, and bounds ``U`` ``(N, 6)`` on ``‖u_i¹‖`` and ``Z`` ``(6,)`` on ``‖ζ_i‖``."""

    tau: FloatArray
    NJ: FloatArray
    PNJ: FloatArray
    U: FloatArray
    Z: FloatArray
    S: FloatArray
    """``(N, 6, 3, 3)`` the rotation forms ``S_i = sym(w_i ρ_iᵀ) - (w_i·ρ_i) I``:
    ``w_i·(ω × (ω × ρ_i)) = ωᵀ S_i ω`` (:func:`hexcert._kernels._rotation_form`)."""
    omega: FloatArray
    """``(N,)`` ``max ‖J⁻¹_ω s‖`` over the ``s`` box (:func:`rotation_radius`)."""

    def at(self, idx: NDArray[np.int_]) -> StrutSpace:
        """The strut space at the poses ``idx`` (``Z``, the same at every pose, kept)."""
        return StrutSpace(self.tau[idx], self.NJ[idx], self.PNJ[idx], self.U[idx], self.Z,
                          self.S[idx], self.omega[idx])


def strut_space(Jinv: FloatArray, K: FloatArray, t: FloatArray, w: FloatArray, Ra: FloatArray,
                radii: tuple[FloatArray, FloatArray, FloatArray],
                tau: FloatArray | None = None) -> StrutSpace:
    """:class:`StrutSpace` at N poses (``ζ_i = R α_i - β_i``: ``‖ζ_i‖ ≤ ā_i + b̄_i``;
    ``‖N_i J⁻¹ s‖`` at most the smaller of its box norm and its largest value at the 32
    corners of the ``s`` box, where the convex function peaks; so is ``‖J⁻¹_ω s‖``)."""
    a, b, _ = radii
    if tau is None:   # τ = |K| t, or as :func:`sensitivities` computed it
        tau = np.abs(K) @ t
    c = np.ascontiguousarray
    NJ, PNJ, box, at, omega, S = _kernels().strut_space_kernel(c(Jinv), c(Ra), c(w), c(tau))
    U = np.minimum(box, at * (1 + 16 * EPS)) + a + b
    return StrutSpace(tau, NJ, PNJ, U, a + b, S, omega * (1 + 16 * EPS))


@dataclass(frozen=True)
class QuadraticParts:
    """The pieces of :func:`second_order_bound` for rows ``h_k = μ_k Φ₂(G z, z)`` at N poses,
    in the unit box ``σ = s / τ`` of the strut variables (arrays ``(N, k, ...)``) that the
    bound along a direction (:func:`along_values`) takes up again."""

    const: tuple[FloatArray, FloatArray]
    """``(N, k)`` twice: ``Σ_i [c_ki]₊ (ā_i + b̄_i)²`` and ``Σ_i [-c_ki]₊ (ā_i + b̄_i)²``, the
    bounds on ``±Σ_i c_ki ‖P⊥_i ζ_i‖²``."""
    b: FloatArray
    """``(N, k)`` ``|h_k| ≤ b_k`` over the box (:func:`second_order_bound`)."""
    mu: FloatArray
    """``(N, k, 6)`` the rows ``μ_k``."""
    Y: FloatArray
    """``(N, 6, own, 6)`` the strut forms' :attr:`StrutForms.Y`: ``X'_kij = μ_ki Y_ij`` is the
    coefficient of strut *i*'s own variable ``z_ij`` in ``X_ki`` (the own box of
    :class:`OwnColumns`), linear in ``σ`` (the last axis)."""
    Yc: FloatArray
    """``(N, 6, 32)`` the strut forms' :attr:`StrutForms.Yc` (``Y``, ``Yc``: their rows ``at``
    where that is set)."""
    Q: FloatArray
    """``(N, k, 6, 6)`` the forms ``Q̂_k``."""
    quad: FloatArray
    """``(N, k, 32)`` ``σ_cᵀQ̂_kσ_c`` at the corners of :data:`CORNERS`."""
    qabs: FloatArray
    """``(N, k)`` ``Σ_i |μ_ki| Σ |B̂_i|``, the magnitude of the terms of ``Q̂_k`` (and of
    ``σᵀQ̂_kσ`` on the box) for the rounding pads."""
    shift: tuple[FloatArray, FloatArray]
    """``(N, k, 6)`` twice: Gershgorin's shifts ``D^±_a = [Σ_{b≠a} |Q̂_ab| ∓ Q̂_aa]₊``
    (``±Q̂_k + diag D^± ⪰ 0``)."""
    lam: FloatArray | None = None
    """With ``eigen``: ``(N, k, 6)`` the eigenvalues ``λ_a`` of ``Q̂_k`` (ascending)."""
    V: FloatArray | None = None
    """With ``eigen``: ``(N, k, 6, 6)`` their eigenvectors ``v_a`` (columns)."""
    at: NDArray[np.int_] | None = None
    """The rows of ``Y``, ``Yc`` of the parts' poses (:attr:`StrutForms.at`)."""

    BY_INDEX: ClassVar[tuple[str, ...]] = ("Y", "Yc")

    def rows(self, sl: slice) -> QuadraticParts:
        """The parts of the rows ``sl``."""
        def cut(x):
            return None if x is None else x[:, sl]
        return QuadraticParts((self.const[0][:, sl], self.const[1][:, sl]), self.b[:, sl],
                              self.mu[:, sl], self.Y, self.Yc, self.Q[:, sl], self.quad[:, sl],
                              self.qabs[:, sl], (self.shift[0][:, sl], self.shift[1][:, sl]),
                              cut(self.lam), cut(self.V), self.at)

    def with_eigen(self) -> QuadraticParts:
        """The same parts with the eigen-decompositions of the forms ``Q̂_k`` (``b`` as it
        was: :func:`quadratic_parts` with ``eigen`` also lowers it)."""
        lam, V = np.linalg.eigh(self.Q)
        return replace(self, lam=lam, V=V)


def second_order_bound(mu: FloatArray, ss: StrutSpace, own: OwnColumns, w: FloatArray,
                       Ra: FloatArray, q: FloatArray, R: FloatArray, Jinv: FloatArray) -> FloatArray:
    """``b`` ``(N, k)``: ``|h_k(z)| ≤ b_k`` over the box for ``h = μ Φ₂(G z, z)``
    (``μ = -J⁻¹[rows]`` ``(N, k, 6)``, or any rows of linear combinations of it).

    At ``y = G z`` the first-order closure gives ``w_i·u_i¹ = δq_i``, so
    ``‖u_i¹‖² - δq_i² = ‖P⊥_i u_i¹‖²`` with ``u_i¹ = N_i J⁻¹ s + ζ_i``, and

        h_k = sᵀ Q_k s + Σ_i X_ki(s, own_i) + Σ_i c_ki ‖P⊥_i ζ_i‖²,
        Q_k = J⁻ᵀ [Σ_i c_ki N_iᵀ P⊥_i N_i + ½ diag(0, S̄_k)] J⁻¹,   c_ki = μ_ki / (2 q_i),
        X_ki = 2 c_ki ζ_iᵀ P⊥_i N_i J⁻¹ s + μ_ki R α_i·(w_i × (J⁻¹ s)_ω),

    ``S̄_k = Σ_i μ_ki S_i`` (:func:`second_order_phi`). Over the larger set where ``s`` ranges
    over its box and every strut's own joint variables over theirs independently, in the unit
    box ``σ = s / τ`` (``Q̂ = T Q T``): for a diagonal ``D ≥ 0`` with ``Q̂ + D ⪰ 0``,
    ``σᵀQ̂σ ≤ σᵀ(Q̂ + D)σ``, convex; for each ``s`` the largest ``X_ki`` is the support
    ``Σ_j |coefficient_j(s)| t_j`` of the own box, convex in ``s``; so their sum is at most its
    largest value at the 32 corners of the ``σ`` box (it is even), ``σ_cᵀQ̂σ_c + X_c + tr D``
    (``σ_cᵀDσ_c = tr D`` there). ``D`` is Gershgorin's, ``D^±_i = [Σ_{j≠i} |Q̂_ij| ∓ Q̂_ii]₊``
    (for ``±Q̂``: the matrix plus ``diag D`` is diagonally dominant with a non-negative
    diagonal). The same
    with ``-Q̂`` bounds ``-h_k``; the last term is within ``± [c_ki]_± (ā_i + b̄_i)²``. The
    pieces are :func:`quadratic_parts`.
    """
    return quadratic_bounds(mu, strut_forms(ss, own, w, q, R, Jinv), q, ss.Z)


@dataclass(frozen=True)
class StrutForms:
    """The second-order term strut by strut at N poses, in the unit box ``σ = s / τ``: every
    row is a combination ``h_k = Σ_i μ_ki Φ₂,i`` (:func:`second_order_bound`), so
    ``σᵀQ̂_kσ = Σ_i μ_ki σᵀB̂_iσ`` and ``X_ki = μ_ki Y_i(s, own_i)``."""

    B: FloatArray
    """``(N, 6, 6, 6)`` ``B̂_i = T [P⊥N_iJ⁻¹ᵀ P⊥N_iJ⁻¹ / (2 q_i) + ½ J⁻¹_ωᵀ S_i J⁻¹_ω] T``."""
    Bc: FloatArray
    """``(N, 6, 32)`` ``σ_cᵀB̂_iσ_c`` at the corners."""
    Y: FloatArray
    """``(N, 6, own, 6)`` the coefficient of strut *i*'s own variable ``z_io`` in ``Y_i``,
    linear in ``σ`` (the last axis): ``Y_i = ζ_iᵀ P⊥N_iJ⁻¹ s / q_i + Rα_i·(w_i × J⁻¹_ω s)``."""
    Yc: FloatArray
    """``(N, 6, 32)`` ``max |Y_i|`` over the own box at ``σ_c``: ``Σ_o t_io |Y_io(σ_c)|``."""
    at: NDArray[np.int_] | None = None
    """Where not ``None``, ``(n,)``: the forms of the *n* poses are the rows ``at`` of the
    arrays above (:func:`_take` indexes instead of copying them)."""

    BY_INDEX: ClassVar[tuple[str, ...]] = ("B", "Bc", "Y", "Yc")


def strut_forms(ss: StrutSpace, own: OwnColumns, w: FloatArray, q: FloatArray,
                R: FloatArray, Jinv: FloatArray) -> StrutForms:
    """:class:`StrutForms` at N poses."""
    c = np.ascontiguousarray
    return StrutForms(*_kernels().strut_forms_kernel(
        c(ss.PNJ), c(Jinv[:, 3:]), c(ss.S), c(q), c(ss.tau), c(R), c(w), c(own.Pa), c(own.PB),
        c(own.t)))


def quadratic_parts(mu: FloatArray, forms: StrutForms, q: FloatArray, Z: FloatArray,
                    eigen: bool = False) -> QuadraticParts:
    """:class:`QuadraticParts` of the rows ``μ`` ``(N, k, 6)`` (see :func:`second_order_bound`)
    from the chunk's :func:`strut_forms`, the strut lengths ``q`` ``(N, 6)`` and the joint
    radii ``Z`` ``(6,)`` (:class:`StrutSpace`); with ``eigen`` also the eigen-decompositions
    of ``Q̂_k`` (for :func:`along_direction`)."""
    N = mu.shape[0]
    c = np.ascontiguousarray
    mu = c(mu)
    Qh, qabs, s_up, s_lo, quad, cross, up, lo, c_up, c_lo = _kernels().quadratic_kernel(
        mu, *_form_arrays(forms, N), c(q), Z**2, mu.shape[1])
    lam = V = None
    if eigen:   # also Q̂ = Q̂⁺ - Q̂⁻ by eigenvalues: σᵀQ̂σ ≤ σᵀQ̂⁺σ, convex
        lam, V = np.linalg.eigh(Qh)                                  # (N, k, 6), (N, k, 6, 6)
        up, lo = _kernels().eigen_kernel(lam, c(V), CORNERS, quad, cross, up, lo, c_up, c_lo)
    return QuadraticParts((c_up, c_lo), np.maximum(up, lo), mu, forms.Y, forms.Yc, Qh, quad,
                          qabs, (s_up, s_lo), lam, V, forms.at)


def quadratic_bounds(mu: FloatArray, forms: StrutForms, q: FloatArray, Z: FloatArray
                     ) -> FloatArray:
    """``b`` ``(N, k)`` of :func:`quadratic_parts` (Gershgorin's shifts) alone: its other
    arrays are not kept."""
    N = mu.shape[0]
    c = np.ascontiguousarray
    out = _kernels().quadratic_kernel(c(mu), *_form_arrays(forms, N), c(q), Z**2, 0)
    return np.maximum(out[6], out[7])


def frame_parts(Fr: FloatArray, Jr: FloatArray, forms: StrutForms, q: FloatArray,
                Z: FloatArray, extra: FloatArray | None = None
                ) -> tuple[QuadraticParts, FloatArray, FloatArray]:
    """The rows of a frame ``Fr`` ``(N, 3, 3)`` (``(u, e₁, e₂)``) in one pass over the strut
    forms: the :class:`QuadraticParts` of ``h_u`` (the row ``-uᵀJr``, :func:`quadratic_parts`),
    ``b`` ``(N, 2)`` of the rows ``-e₁ᵀJr``, ``-e₂ᵀJr`` and ``b`` ``(N, k)`` of the rows
    ``extra`` ``(N, k, 6)`` (``(N, 0)`` without; their bounds alone, :func:`quadratic_bounds`)."""
    N = Fr.shape[0]
    c = np.ascontiguousarray
    mu = -Fr @ Jr
    mu = c(mu if extra is None else np.concatenate([mu, extra], axis=1))
    Qh, qabs, s_up, s_lo, quad, _, up, lo, c_up, c_lo = _kernels().quadratic_kernel(
        mu, *_form_arrays(forms, N), c(q), Z**2, 1)
    b = np.maximum(up, lo)
    return (QuadraticParts((c_up[:, :1], c_lo[:, :1]), b[:, :1], mu[:, :1], forms.Y, forms.Yc,
                           Qh, quad, qabs[:, :1], (s_up, s_lo), at=forms.at),
            b[:, 1:3], b[:, 3:])


def _form_arrays(forms: StrutForms, N: int) -> tuple[FloatArray, FloatArray, FloatArray,
                                                      NDArray[np.int_]]:
    """``(B, Bc, Yc, at)`` for :func:`hexcert._kernels.quadratic_kernel` at the N poses of
    ``forms``."""
    c = np.ascontiguousarray
    B = forms.B
    return (c(B.reshape(B.shape[0], 6, 36)), c(forms.Bc), c(forms.Yc), _rows_of(forms.at, N))


def _rows_of(at: NDArray[np.int_] | None, N: int) -> NDArray[np.int_]:
    """The rows of N poses' per-pose arrays: ``at``, or ``0 … N-1``."""
    return np.arange(N) if at is None else np.ascontiguousarray(at)


DUAL_SHARE = 0.02
"""The multipliers of :func:`along_direction` are taken among the breakpoints of the own
variables that carry at least this share of their strut's ``τ_i`` (``|k_ij| t_j ≥ 0.02 τ_i``):
fixing ``s_i`` nearly fixes them; a multiplier from a weakly tied variable is large and
costs more at the other corners than it saves at ``σ*``."""


def along_direction(Fr: FloatArray, Jr: FloatArray, tau: FloatArray, parts: QuadraticParts,
                    b_perp: FloatArray, k_own: FloatArray, t_own: FloatArray, pad: FloatArray
                    ) -> FloatArray:
    """A bound ``(N,)`` on ``max ‖G z + h(z)‖`` over the box (the target's rows), taken along a
    direction: ``Fr`` ``(N, 3, 3)`` an orthonormal frame ``(u, e₁, e₂)`` of the target's space
    (rows), ``Jr = J⁻¹[rows]`` ``(N, 3, 6)``, ``parts`` the :class:`QuadraticParts` of the row
    ``uᵀμ`` (so ``h_u = ⟨u, h⟩``), ``b_perp`` ``(N,)`` a bound on ``‖P⊥ h‖`` (``‖b[rows]‖``
    will do), ``k_own`` ``(N, 6, own)`` the loop coefficients of the own variables
    (:meth:`OwnColumns.loop`), ``t_own`` ``(6, own)`` their half-widths, ``pad`` ``(N,)`` the
    relative rounding pad (:func:`rounding_pad`).

    With ``v = G z + h = J⁻¹ s + h`` (``s = K z``, ``σ = s / τ``), ``‖v‖² = ⟨u, v⟩² + ‖P⊥ v‖²``
    and ``‖P⊥ v‖ ≤ ‖P⊥ J⁻¹ s‖ + β⊥`` (``β⊥ = b_perp``). ``⟨u, v⟩ = ℓᵀσ + h_u`` with
    ``ℓ = τ ⊙ J⁻ᵀu`` and ``h_u = σᵀQ̂σ + Σ_i X_i + Σ_i c_i ‖P⊥_i ζ_i‖²``
    (:func:`second_order_bound`). Two sharper steps than there:

    - for ``N ⪰ 0`` with ``Q̂ + N ⪰ 0``, ``σᵀQ̂σ ≤ σᵀQ̂σ + (σ - σ*)ᵀN(σ - σ*)``, convex,
      equal at ``σ*`` (the excess is paid only as ``σ`` leaves ``σ*``): with the eigenvalue
      split ``Q̂ = Q̂⁺ - Q̂⁻`` (``parts.lam``, ``parts.V``) ``N = Q̂⁻``, the tangent plane of the
      concave ``-σᵀQ̂⁻σ`` at ``σ*``; without it Gershgorin's ``N = diag D⁺``
      (``parts.shift``, ``Q̂ + diag D⁺`` diagonally dominant); for ``-h_u`` the same with
      ``-Q̂`` at ``-σ*`` (``N = Q̂⁺`` or ``diag D⁻``);
    - ``X_i = Σ_j z_ij X'_ij(s)`` is linear in strut *i*'s own variables, which are tied to
      ``s_i = Σ_j k_ij z_ij`` (over all of strut *i*'s variables; the others, ``δq_i``, add
      ``τ_i^rest = τ_i - Σ_j |k_ij| t_j``): for any multiplier ``λ_i`` (weak duality),
      ``X_i = λ_i s_i + Σ_j z_ij (X'_ij - λ_i k_ij) - λ_i (s_i - Σ_j k_ij z_ij)
      ≤ λ_i s_i + Σ_j t_j |X'_ij(s) - λ_i k_ij| + |λ_i| τ_i^rest``, convex in ``s``; ``λ_i``
      minimises it at ``σ*`` among the breakpoints ``X'_ij(s*) / k_ij`` of the variables
      with ``|k_ij| t_j ≥`` :data:`DUAL_SHARE` ``τ_i``, and 0 (``λ = 0`` is the box support
      of :func:`second_order_bound`); ``-X_i`` likewise at ``-σ*``.

    So ``ℓᵀσ + h_u ≤ g⁺(σ)`` and ``-(ℓᵀσ + h_u) ≤ g⁻(σ)``, both convex;
    ``max(g⁺, g⁻) ≥ |⟨u, v⟩| ≥ 0`` is convex, so is its square, and

        ‖v‖² ≤ F(σ) = max(g⁺, g⁻)² + (‖P⊥ J⁻¹ s‖ + β⊥)²,

    convex: its maximum over the ``σ`` box is at one of the 64 corners ``±σ_c``. With ``u`` the
    direction of the first-order worst case and ``σ* = sign ℓ`` (its corner) the tangents are
    exact at ``σ*`` and ``P⊥ J⁻¹ s* = 0``: there ``h`` is counted at the first-order worst
    corner, not at its own. Rounding: every term of ``g^±`` is a sum of products of entries
    of ``J⁻¹``, ``K`` and of the eigen-decomposition (``|ℓᵀσ| ≤ Σ|ℓ|``,
    ``|σᵀQ̂σ| ≤ Σ_i |μ_i| Σ|B̂_i|`` = ``parts.qabs``, the excess ``≤ κ Σ_a w_a`` for its
    weights ``w`` with ``κ = 24`` for the eigenvectors and 4 for the unit vectors), so ``g^±``
    is raised by ``pad`` times ``M = Σ|ℓ| + qabs + κ Σ_a (w⁺_a + w⁻_a) + max |Σ_i λ_i s_i|
    + max Σ_i |λ_i| τ_i^rest + max dev + C⁺ + C⁻`` (``dev`` the own variables' terms, at every
    point evaluated or bounded), and ``‖P⊥ J⁻¹ s‖`` by ``pad Σ|ℓ⊥|`` (docs/nonlinear.md §5).
    """
    F = along_values(Fr, Jr, tau, parts, b_perp, k_own, t_own, pad)
    return np.sqrt(F.max(axis=(1, 2))) * (1 + 8 * EPS)


def along_values(Fr: FloatArray, Jr: FloatArray, tau: FloatArray, parts: QuadraticParts,
                 b_perp: FloatArray, k_own: FloatArray, t_own: FloatArray, pad: FloatArray,
                 pts: FloatArray | None = None, sig: FloatArray | None = None,
                 rest: FloatArray | None = None, mask: NDArray[np.bool_] | None = None,
                 exact: bool = False, floor: FloatArray | None = None,
                 ceiling: FloatArray | None = None) -> FloatArray:
    """``F`` ``(N, 2, n)`` of :func:`along_direction` (rounding pads included, before the
    square root) at the points ``pts`` ``(N, n, 6)`` of the ``σ`` box and at their opposites
    (``[:, 0]``, ``[:, 1]``); ``pts`` defaults to the 32 corners of :data:`CORNERS`; ``sig``
    ``(N, 6)``, the corner ``σ*`` of the tangents and multipliers, to ``sign ℓ``. With
    ``rest`` ``(N, 3)``, a bound ``|ε_k| ≤ rest_k`` on the error beyond second order (§4 of
    docs/nonlinear.md), ``F ≥ ‖v + ε‖²``: ``|⟨u, ε⟩| ≤ Σ_k |u_k| rest_k`` joins ``g^±`` and
    ``‖P⊥ ε‖ ≤ ‖rest‖`` the perpendicular part. With ``mask`` ``(N, 2, n)``, only those
    entries (the others 0). An entry below the largest may be an upper bound of ``F`` there
    instead of ``F`` (the own variables' terms by the triangle inequality,
    :func:`hexcert._kernels.along_values_kernel`); the largest is exact, and with ``exact``
    every entry is. ``floor``, ``ceiling`` ``(N,)``: the caller's maximum is at least
    ``floor`` and it keeps another bound above ``ceiling`` (values of ``F``): the largest entry
    is exact only where it lies between them (the kernel's early stops; every entry is still
    at least ``F``)."""
    return along_values_star(Fr, Jr, tau, parts, b_perp, k_own, t_own, pad, pts, sig, rest,
                             mask, exact, floor, ceiling)[0]


def along_values_star(Fr: FloatArray, Jr: FloatArray, tau: FloatArray, parts: QuadraticParts,
                      b_perp: FloatArray, k_own: FloatArray, t_own: FloatArray, pad: FloatArray,
                      pts: FloatArray | None = None, sig: FloatArray | None = None,
                      rest: FloatArray | None = None, mask: NDArray[np.bool_] | None = None,
                      exact: bool = False, floor: FloatArray | None = None,
                      ceiling: FloatArray | None = None
                      ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`along_values` and ``(N,)`` whether the largest entry is that of a branch exact
    at ``±σ*`` (``g⁺`` at ``σ*``, ``g⁻`` at ``-σ*``: the same for every choice of the excess
    forms, :func:`hexcert._kernels.along_values_kernel`)."""
    N = Fr.shape[0]
    at_corners = pts is None
    if pts is None:
        pts = np.broadcast_to(CORNERS, (N,) + CORNERS.shape)
    ell = (Fr @ Jr) * tau[:, None, :]                                # (N, 3, 6): ℓ_u, ℓ_e in σ
    if sig is None:
        sig = np.where(ell[:, 0] >= 0, 1.0, -1.0)                    # σ* (N, 6)
    if parts.lam is not None and parts.V is not None:   # N⁺ = Q̂⁻, N⁻ = Q̂⁺
        lam = parts.lam[:, 0]
        w_up, w_lo, V, basis = np.maximum(-lam, 0.0), np.maximum(lam, 0.0), parts.V[:, 0], True
    else:                                                 # Gershgorin's diagonal shifts
        w_up, w_lo, V, basis = parts.shift[0][:, 0], parts.shift[1][:, 0], _NO_BASIS, False
    has_rest = rest is not None
    c = np.ascontiguousarray
    return _kernels().along_values_kernel(
        c(ell), c(pts), c(sig), c(parts.Q[:, 0]), c(parts.quad[:, 0]), c(parts.qabs[:, 0]),
        c(w_up), c(w_lo), c(V), basis, c(parts.const[0][:, 0]),
        c(parts.const[1][:, 0]), c(parts.mu[:, 0]), c(parts.Y), c(parts.Yc),
        _rows_of(parts.at, N), c(k_own),
        c(t_own), c(tau), c(pad), c(b_perp), c(Fr[:, 0]),
        c(rest) if has_rest else np.zeros((N, 3)), has_rest, DUAL_SHARE, at_corners,
        np.ones((N, 2, pts.shape[1]), dtype=bool) if mask is None else c(mask), exact,
        np.full(N, -np.inf) if floor is None else c(floor, dtype=float),
        np.full(N, np.inf) if ceiling is None else c(ceiling, dtype=float))


_NO_BASIS = np.zeros((1, 6, 6))
"""The basis :func:`along_values` passes with Gershgorin's shifts (unread: the unit vectors)."""


_G = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 2, *[[-1.0, 1.0]] * 3, indexing="ij")
              ).reshape(5, -1).T
SPLIT_POINTS = np.column_stack([_G[:, :2], np.ones(len(_G)), _G[:, 2:]])
"""``(72, 6)`` one of each pair ``±σ`` of the vertices of the four sub-boxes
``{sign σ_0 = a, sign σ_1 = b}`` of ``[-1, 1]⁶`` (``σ_0, σ_1 ∈ {-1, 0, 1}``, the others
``±1``; coordinate 2 fixed at +1): :func:`along_split`, in its coordinates ``(l, m, ...)``."""


def along_split(sig1: FloatArray, sig2: FloatArray, frames: tuple[tuple, tuple],
                tau: FloatArray, Jr: FloatArray, b_perp: tuple[FloatArray, FloatArray],
                k_own: FloatArray, t_own: FloatArray, pad: FloatArray,
                rest: FloatArray | None = None, above: FloatArray | None = None) -> FloatArray:
    """The bound of :func:`along_direction` with the box split between two directions, where
    the largest value of one frame is at a corner ``σ₂ ≠ ±σ*`` (a near tie of the first-order
    problem along another direction): ``(N,)``.

    With ``l`` a coordinate where ``σ₂`` and ``σ*`` differ and ``m`` one where they agree, the
    four closed sub-boxes ``{σ_l a ≥ 0, σ_m b ≥ 0}`` (``a, b = ±1``) cover the box and each
    holds one of ``±σ*``, ``±σ₂``. On each, the ``F`` of the frame of its point (``frames`` =
    ``((Fr₁, parts₁), (Fr₂, parts₂))``, :func:`along_values`) is convex and ``≥ ‖v‖²``, so its
    maximum there is at the sub-box's vertices: ``σ_l ∈ {0, a}``, ``σ_m ∈ {0, b}``, the others
    ``±1`` (:data:`SPLIT_POINTS` and their opposites). The bound is the largest of the four.
    With ``above`` ``(N,)``, a bound the caller keeps where this one is not below it: the
    points are evaluated exactly only as far as it decides that (:func:`along_values`'s
    ``ceiling``; the second frame's from the first's ``floor``)."""
    N = sig1.shape[0]
    differ = sig1 != sig2
    l = differ.argmax(axis=1)
    m = (~differ).argmax(axis=1)
    others = np.argsort(np.where((np.arange(6) == l[:, None]) | (np.arange(6) == m[:, None]),
                                 -1, np.arange(6)), axis=1, kind="stable")[:, 2:]
    order = np.concatenate([l[:, None], m[:, None], others], axis=1)   # canonical → actual
    # pts[n, k, order[n, j]] = SPLIT_POINTS[k, j]: the canonical coordinates put in place
    pts = np.ascontiguousarray(SPLIT_POINTS[:, np.argsort(order, axis=1)].transpose(1, 0, 2))
    rows = np.arange(N)
    s_l = (sig1[rows, l][:, None] * pts[rows, :, l])[:, None] * np.array([1.0, -1.0])[:, None]
    s_m = (sig1[rows, m][:, None] * pts[rows, :, m])[:, None] * np.array([1.0, -1.0])[:, None]
    first = ((s_l >= 0) & (s_m >= 0)) | ((s_l <= 0) & (s_m <= 0))   # the quadrants of ±σ*
    second = ((s_l <= 0) & (s_m >= 0)) | ((s_l >= 0) & (s_m <= 0))  # those of ±σ₂
    best = np.zeros(N)
    ceiling = None if above is None else above**2
    for (Fr, parts), mask, bp in zip(frames, (first, second), b_perp):
        F, star = along_values_star(Fr, Jr, tau, parts, bp, k_own, t_own, pad, pts, rest=rest,
                                    mask=mask, floor=best, ceiling=ceiling)
        top = F.max(axis=(1, 2))
        # a frame given with Gershgorin's shifts: the eigenvalue split where their largest
        # value is not that of a branch exact at the frame's own corner (and can matter)
        redo = np.flatnonzero(~star & (top > best)) if parts.lam is None else np.zeros(0, int)
        if redo.size:
            r = redo
            F2 = along_values(Fr[r], Jr[r], tau[r], _take(parts, r).with_eigen(), bp[r],
                              k_own[r], t_own, pad[r], pts[r],
                              rest=None if rest is None else rest[r], mask=mask[r],
                              floor=best[r], ceiling=None if ceiling is None else ceiling[r])
            top[r] = np.minimum(top[r], F2.max(axis=(1, 2)))
        best = np.maximum(best, top)
    return np.sqrt(best) * (1 + 8 * EPS)


def along_bound(Fr: FloatArray, Jr: FloatArray, ss: StrutSpace, own: OwnColumns,
                forms: StrutForms, q: FloatArray, pad: FloatArray, k_own: FloatArray,
                rest: FloatArray | None = None,
                frame: tuple[QuadraticParts, FloatArray, FloatArray] | None = None
                ) -> FloatArray:
    """``(N,)`` ``≥ max ‖G z + h(z)‖`` over the box (the target's rows ``Jr = J⁻¹[rows]``): the
    bound along the frame ``Fr`` of the first-order worst case (:func:`along_direction`, with
    Gershgorin's shifts, then the eigenvalue split where their largest value is not that of
    a branch exact at ``±σ*`` or above the orthant mark: there it is the same for both and
    final) and,
    where its largest value is at another corner ``σ₂``, the smaller of it and the split
    between ``Fr`` and the frame of ``σ₂`` (:func:`along_split`), and where that is still
    above the first-order value by :data:`ORTHANT_ABOVE`, the split into orthants
    (:func:`along_orthants`). ``pad`` ``(N,)``; with ``rest`` ``(N, 3)`` (``|ε_k| ≤ rest_k``)
    the bound is on ``max ‖G z + h(z) + ε‖`` (:func:`along_values`). ``frame``:
    :func:`frame_parts` of ``Fr`` where already computed."""
    if rest is None:
        rest = np.zeros((Fr.shape[0], 3))
    N = Fr.shape[0]
    parts, b_e, _ = frame_parts(Fr, Jr, forms, q, ss.Z) if frame is None else frame
    b_perp = np.hypot(b_e[:, 0], b_e[:, 1]) * (1 + pad)
    sig1 = np.where(np.einsum("nk,nkj->nj", Fr[:, 0], Jr) * ss.tau >= 0, 1.0, -1.0)   # σ*
    first = np.linalg.norm(np.einsum("nkj,nj->nk", Jr, ss.tau * sig1), axis=1)
    # Gershgorin's shifts first: where their largest value is that of a branch exact at ±σ*
    # (and below the orthant mark) it is the same for the eigenvalue split, and no split
    # below goes under it (the sub-box of σ* keeps the frame)
    F, star = along_values_star(Fr, Jr, ss.tau, parts, b_perp, k_own, own.t, pad, rest=rest)
    bound = np.sqrt(F.max(axis=(1, 2))) * (1 + 8 * EPS)
    k = np.flatnonzero(~star | (bound > (1 + ORTHANT_ABOVE) * first))
    if not k.size:
        return bound
    # elsewhere the eigenvalue split, the smaller bound kept, and the splits below from it
    parts = _take(parts, k).with_eigen()
    Fr, Jr, tau, q, pad, k_own, rest, b_perp, first, sig1 = (
        Fr[k], Jr[k], ss.tau[k], q[k], pad[k], k_own[k], rest[k], b_perp[k], first[k], sig1[k])
    out, N = bound, k.size
    F = along_values(Fr, Jr, tau, parts, b_perp, k_own, own.t, pad, rest=rest)
    bound = np.minimum(out[k], np.sqrt(F.max(axis=(1, 2))) * (1 + 8 * EPS))
    sig2 = np.vstack([CORNERS, -CORNERS])[F.reshape(N, -1).argmax(axis=1)]
    tied = np.flatnonzero(~((sig2 == sig1).all(axis=1) | (sig2 == -sig1).all(axis=1))
                          & (bound > (1 + SPLIT_ABOVE) * first))
    if tied.size:
        sub = _take(forms, k[tied])
        Fr2 = frame_of(np.einsum("nkj,nj->nk", Jr[tied], tau[tied] * sig2[tied]))
        qp2, b_e2, _ = frame_parts(Fr2, Jr[tied], sub, q[tied], ss.Z)
        split = along_split(sig1[tied], sig2[tied],
                            ((Fr[tied], _take(parts, tied)),
                             (Fr2, qp2)),
                            tau[tied], Jr[tied],
                            (b_perp[tied], np.hypot(b_e2[:, 0], b_e2[:, 1]) * (1 + pad[tied])),
                            k_own[tied], own.t, pad[tied], rest[tied], above=bound[tied])
        bound[tied] = np.minimum(bound[tied], split)
    # still above the first-order value at σ* by ORTHANT_ABOVE: every corner its own frame
    hard = np.flatnonzero(bound > (1 + ORTHANT_ABOVE) * first)
    if hard.size:
        bound[hard] = np.minimum(bound[hard], along_orthants(
            Jr[hard], tau[hard], _take(forms, k[hard]), q[hard], ss.Z, k_own[hard], own.t,
            pad[hard], rest[hard], (Fr[hard], _take(parts, hard), b_perp[hard])))
    out[k] = bound
    return out


SPLIT_ABOVE = 0.005
"""The two-frame split of :func:`along_bound` is taken where the single frame's bound is more
than this fraction above the first-order value ``‖J⁻¹ τ σ*‖`` (and its largest value is at
another corner)."""

ORTHANT_ABOVE = 0.015
"""Where the bound of :func:`along_bound` is still more than this fraction above the
first-order value at ``σ*``, the box is split into its 64 orthants (:func:`along_orthants`)."""

ORTHANTS = np.array(np.meshgrid(*[[0.0, 1.0]] * 6, indexing="ij")).reshape(6, -1).T
"""``(64, 6)`` the vertices of the orthant ``[0, 1]⁶``: those of the orthant of a corner
``σ_c`` are ``σ_c ⊙`` these."""


def _orthant_vertices() -> tuple[FloatArray, NDArray[np.int_]]:
    """The points of ``{-1, 0, 1}⁶`` up to sign (those whose first non-zero coordinate is +1,
    and 0: ``(365, 6)``), and for each of the 32 orthant pairs ``±σ_c`` (``σ_c`` of
    :data:`CORNERS`) the indices ``(32, 64)`` of its vertices ``σ_c ⊙ {0, 1}⁶`` among them
    (up to sign: :func:`along_values` evaluates at a point and at its opposite)."""
    grid = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 6, indexing="ij")).reshape(6, -1).T
    lead = np.take_along_axis(grid, (grid != 0).argmax(axis=1)[:, None], axis=1)[:, 0]
    pts = grid[lead >= 0]
    index = {tuple(p): i for i, p in enumerate(pts)}
    verts = CORNERS[:, None, :] * ORTHANTS[None]                     # (32, 64, 6)
    lead_v = np.take_along_axis(verts, (verts != 0).argmax(axis=2)[..., None], axis=2)
    reps = np.where(lead_v < 0, -verts, verts) + 0.0                 # + 0.0: no -0.0 keys
    return pts, np.array([[index[tuple(v)] for v in row] for row in reps])


ORTHANT_GRID, ORTHANT_VERTICES = _orthant_vertices()
""":func:`_orthant_vertices`."""


def along_orthants(Jr: FloatArray, tau: FloatArray, forms: StrutForms, q: FloatArray,
                   Z: FloatArray, k_own: FloatArray, t_own: FloatArray,
                   pad: FloatArray, rest: FloatArray | None = None,
                   main: tuple[FloatArray, QuadraticParts, FloatArray] | None = None
                   ) -> FloatArray:
    """:func:`along_direction` with every orthant of the ``σ`` box in the frame of its own
    corner: ``(N,)``. The 64 closed orthants ``{σ : σ_i σ_ci ≥ 0}`` cover the box; on the
    orthants of ``±σ_c`` the ``F`` of the frame of ``G s_c`` (``σ* = σ_c``) is convex and
    ``≥ ‖v‖²``, so its maximum there is at the orthant's vertices ``±σ_c ⊙ {0, 1}⁶``
    (:data:`ORTHANTS`; :func:`along_values` evaluates at ``pts`` and ``-pts``). Robust against
    any number of near ties, at up to 32 frames a pose.

    With ``main`` ``(Fr, parts, b_perp)``, the frame of the first-order worst case
    (:func:`along_bound`): its ``F`` is convex and ``≥ ‖v‖²`` on the whole box, so its largest
    value ``m_c`` at the vertices of the orthants ``±σ_c`` (all of ``{-1, 0, 1}⁶``, evaluated
    once, :data:`ORTHANT_GRID`) bounds them too, and the bound is ``max_c min(m_c, o_c)``
    with ``o_c`` the own frame's. The own frames are taken in decreasing order of ``m_c``,
    until ``m_c`` falls to the largest ``min(m_c, o_c)`` found: the orthants left are below
    it. Never above the bound without ``main``."""
    N, n_c = Jr.shape[0], CORNERS.shape[0]
    if main is None:
        rep = np.repeat(np.arange(N), n_c)
        own = _orthant_frames(Jr, tau, forms, q, Z, k_own, t_own, pad, rest, rep,
                              np.tile(np.arange(n_c), N))
        return np.sqrt(own.reshape(N, n_c).max(axis=1)) * (1 + 8 * EPS)
    Fr, parts, b_perp = main
    grid = np.broadcast_to(ORTHANT_GRID, (N,) + ORTHANT_GRID.shape)
    F = along_values(Fr, Jr, tau, parts, b_perp, k_own, t_own, pad, grid, rest=rest, exact=True)
    m = np.maximum(F[:, 0], F[:, 1])[:, ORTHANT_VERTICES].max(axis=2)   # (N, 32)
    order = np.argsort(-m, axis=1, kind="stable")
    best = np.zeros(N)
    rows = np.arange(N)
    for r in range(n_c):
        c = order[:, r]
        mc = m[rows, c]
        need = np.flatnonzero(mc > best)
        if not need.size:
            break
        own = _orthant_frames(Jr, tau, forms, q, Z, k_own, t_own, pad, rest, need, c[need],
                              floor=best[need], ceiling=mc[need])
        best[need] = np.maximum(best[need], np.minimum(mc[need], own))
    return np.sqrt(best) * (1 + 8 * EPS)


def _orthant_frames(Jr, tau, forms, q, Z, k_own, t_own, pad, rest, rep, corner, floor=None,
                    ceiling=None):
    """The largest ``F`` over the orthants ``±σ_c`` in their own frame, for the poses ``rep``
    and the corners ``corner`` (indices into :data:`CORNERS`): ``(len(rep),)`` (exact between
    ``floor`` and ``ceiling``, :func:`along_values`)."""
    sig = CORNERS[corner]                                            # (n, 6)
    Jr, tau, q, k_own, pad = Jr[rep], tau[rep], q[rep], k_own[rep], pad[rep]
    forms = _take(forms, rep)
    Fr = frame_of(np.einsum("nkj,nj->nk", Jr, tau * sig))
    parts, b_e, _ = frame_parts(Fr, Jr, forms, q, Z)
    parts = parts.with_eigen()
    pts = ORTHANTS[None] * sig[:, None, :]                           # (n, 64, 6)
    F = along_values(Fr, Jr, tau, parts, np.hypot(b_e[:, 0], b_e[:, 1]) * (1 + pad),
                     k_own, t_own, pad, pts, sig=sig, rest=None if rest is None else rest[rep],
                     floor=floor, ceiling=ceiling)
    return F.max(axis=(1, 2))


def _put(a: NDArray, idx: NDArray[np.int_], v: NDArray) -> NDArray:
    """``a`` with ``a[idx] = v`` (a copy)."""
    a = a.copy()
    a[idx] = v
    return a


def _take(obj, idx):
    """A dataclass of per-pose arrays (and tuples of them) at the poses ``idx``; the arrays
    its class lists in ``BY_INDEX`` are kept whole and its ``at`` indexes them."""
    from dataclasses import fields, replace
    by_index = getattr(obj, "BY_INDEX", ())
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name in by_index:
            continue
        if f.name == "at":
            out["at"] = np.asarray(idx) if v is None else v[idx]
        elif isinstance(v, tuple):
            out[f.name] = tuple(x[idx] for x in v)
        elif v is not None:
            out[f.name] = v[idx]
    return replace(obj, **out)


def frame_of(v: FloatArray) -> FloatArray:
    """``(N, 3, 3)`` orthonormal frames ``(u, e₁, e₂)`` (rows) with ``u`` along ``v`` ``(N, 3)``
    (the x axis where ``v = 0``)."""
    return _kernels().frame_kernel(np.ascontiguousarray(v, dtype=float))


# -- the true robot ----------------------------------------------------------------------------

@dataclass(frozen=True)
class TruePoses:
    """Exact poses of N perturbed robots: errors ``y = (δr, ω)`` ``(N, 6)``."""

    y: FloatArray
    converged: NDArray[np.bool_]
    residual: FloatArray
    """``(N,)`` largest ``|‖A_i' - B_i'‖ - q_i'|`` at the solution."""
    Jinv: FloatArray
    """``(N, 6, 6)`` the inverse of the perturbed robot's Jacobian at the solution."""
    u: FloatArray
    """``(N, 6, 3)`` the perturbed robot's unit struts at the solution."""
    rotation: FloatArray
    """``(N, 3, 3)`` its platform rotation."""

    def ascent(self, pm: PartsMap, rows: slice) -> FloatArray:
        """``(N, m)`` the gradient direction ``G'ᵀ e`` of ``½‖e[rows]‖²`` in ``z``, with
        ``G' = J'⁻¹ K'`` the perturbed robot's sensitivity (``K'`` the loop matrix of its
        struts): ``K'ᵀ v`` for ``v = J'⁻ᵀ[:, rows] e[rows]``, never formed."""
        e = np.nan_to_num(self.y[:, rows])
        v = np.einsum("nri,nr->ni", np.nan_to_num(self.Jinv[:, rows]), e)
        vu = v[..., None] * self.u
        vh = np.einsum("nji,nkj->nki", self.rotation, vu)      # Rᵀ (v_i u_i)
        return (v @ pm.Pq + np.einsum("nik,ikm->nm", vu, pm.PB)
                - np.einsum("nik,ikm->nm", vh, pm.Pa))

    def ascent_corner(self, pm: PartsMap, rows: slice) -> FloatArray:
        """``(N, m)`` the next merged corner of a sign-gradient step: the sign of
        :meth:`ascent` (``+`` where it is 0) at the half-widths."""
        return np.where(self.ascent(pm, rows) >= 0, 1.0, -1.0) * pm.t


def true_errors(design: Design, p: FloatArray, R: FloatArray, B: FloatArray, q: FloatArray,
                pm: PartsMap, z: FloatArray, y0: FloatArray | None = None,
                max_iter: int = 20, moved: tuple | None = None) -> TruePoses:
    """Exact FK of the perturbed robots (parts moved by ``z`` ``(N, m)``) by Newton from
    ``y0`` (the nominal pose when ``None``): batched, the closure ``‖A_i' - B_i'‖ = q_i'``
    with ``R' = exp([ω]) R``; ``converged`` where the closure holds to ``1e-12 × size`` and
    the perturbed Jacobian is regular there. ``moved``: ``pm.move(z)`` where already
    computed."""
    N = p.shape[0]
    dq, beta, alpha = pm.move(z) if moved is None else moved
    Bp, qp = B + beta, q + dq
    ap = np.asarray(design.platform_joints, float)[None] + alpha
    c = np.ascontiguousarray
    p, R = c(p, dtype=float), c(R, dtype=float)
    pp, Rp = _kernels().start_kernel(p, R, np.zeros((N, 6)) if y0 is None else c(y0, dtype=float))
    tol = 1e-13 * max(1.0, float(design.size))
    res, u, Jinv = _kernels().newton_kernel(pp, Rp, c(ap, dtype=float), c(Bp, dtype=float),
                                 c(qp, dtype=float), tol, float(design.size), max_iter)
    with np.errstate(all="ignore"):
        ok = (res <= 10 * tol) & np.isfinite(Jinv).all(axis=(1, 2))
        y, near_pi = _kernels().pose_error_kernel(p, R, pp, Rp, SMALL_ANGLE)
        if near_pi.any():   # the rotation's axis from its symmetric part
            y[near_pi, 3:] = log_so3(Rp[near_pi] @ np.swapaxes(R[near_pi], 1, 2))
    y[~ok] = np.nan
    return TruePoses(y, ok, res, Jinv, u, Rp)


CONTINUATION = (0.25, 0.5, 0.75, 1.0)
"""The steps ``s`` at which :func:`continuation` solves the robot moved by ``s z``."""


def continuation(design: Design, p: FloatArray, R: FloatArray, B: FloatArray, q: FloatArray,
                 pm: PartsMap, z: FloatArray) -> tuple[FloatArray, NDArray[np.bool_], TruePoses]:
    """The assembly continued from the nominal pose: exact FK at ``s z`` for the steps of
    :data:`CONTINUATION`, each started at the previous solution. Returns ``(y, good, last)``:
    the errors (0 where a step failed), where every step converged, the last step's poses."""
    y = np.zeros((p.shape[0], 6))
    good = np.ones(p.shape[0], dtype=bool)
    for s in CONTINUATION:
        tp = true_errors(design, p, R, B, q, pm, s * z, y0=y)
        good &= tp.converged
        y = np.where(good[:, None], tp.y, 0.0)
    return y, good, tp


def continued_errors(design: Design, p: FloatArray, R: FloatArray, x: FloatArray,
                     target: str = "position") -> FloatArray:
    """``‖e‖`` ``(N,)`` of the continued assembly at points ``x`` ``(N, n)`` of the original
    sources, one a pose (NaN where the continuation fails): the truth the tests and the study
    attack the certificate with."""
    pm = PartsMap.of(design, np.abs(x).max(axis=0))
    lg = legs(design, p, R)
    y, good, _ = continuation(design, p, R, lg.B, lg.q, pm, pm.merge(x))
    return np.where(good, np.linalg.norm(y[:, TARGETS[target].rows], axis=1), np.nan)


@dataclass(frozen=True)
class ContinuationLimit:
    """How far the assembly continued from the nominal pose follows ``s x``, ``s ∈ [0, 1]``
    (arrays ``(N,)``): :func:`continuation_limit`."""

    reached: FloatArray
    """The largest ``s`` reached (1 where the whole path is followed)."""
    sigma_min: FloatArray
    """The smallest singular value of the perturbed robot's Jacobian met on the way."""
    sigma_nominal: FloatArray
    """The same at the nominal pose (``s = 0``)."""

    @property
    def meets_singularity(self) -> NDArray[np.bool_]:
        """The path stops short of ``x`` where the Jacobian becomes singular (a fold: its
        smallest singular value falls below 10⁻³ of the nominal one, and the assembly ends)."""
        return (self.reached < 1.0) & (self.sigma_min < 1e-3 * self.sigma_nominal)


def continuation_limit(design: Design, p: FloatArray, R: FloatArray, x: FloatArray,
                       steps: int = 40, min_step: float = 1e-9) -> ContinuationLimit:
    """Follow the perturbed robot's assembly along ``s x`` (``x`` ``(N, n)`` points of the
    original sources, one a pose) from the nominal pose, ``steps`` equal steps, each halved
    where Newton fails or jumps (a move above 5 % of the design's size) until it is below
    ``min_step``: where the path ends before ``s = 1`` with the Jacobian's smallest singular
    value going to 0, the perturbed robot passes through a singularity on the way and the
    continued assembly does not exist at ``x`` — no sound certificate can bound its error
    there (``"nonlinear-unbounded"`` is the right answer)."""
    pm = PartsMap.of(design, np.abs(x).max(axis=0))
    lg = legs(design, p, R)
    z = pm.merge(x)
    N = p.shape[0]
    s = np.zeros(N)
    ds = np.full(N, 1.0 / steps)
    y = np.zeros((N, 6))
    sig0: FloatArray = np.asarray(np.linalg.svd(lg.J, compute_uv=False)[:, -1], float)
    sig: FloatArray = sig0.copy()
    live = np.ones(N, dtype=bool)
    for _ in range(100 * steps):
        k = np.flatnonzero(live)
        if not k.size:
            break
        nxt = np.minimum(s[k] + ds[k], 1.0)
        tp = true_errors(design, p[k], R[k], lg.B[k], lg.q[k], pm, nxt[:, None] * z[k],
                         y0=y[k])
        ok: NDArray[np.bool_] = tp.converged & (
            np.abs(np.nan_to_num(tp.y - y[k], nan=np.inf)).max(axis=1) <= 0.05 * design.size)
        fin = np.asarray(np.isfinite(tp.Jinv).all(axis=(1, 2)), dtype=bool)
        ok &= fin
        with np.errstate(divide="ignore"):
            sv = 1.0 / np.linalg.norm(np.where(fin[:, None, None], tp.Jinv, 0.0), ord=2,
                                      axis=(1, 2))
        good, bad = k[ok], k[~ok]
        s[good], y[good] = nxt[ok], tp.y[ok]
        sig[good] = np.minimum(sig[good], sv[ok])
        ds[bad] /= 2
        live[good[s[good] >= 1.0]] = False
        live[bad[ds[bad] < min_step]] = False
    return ContinuationLimit(s, sig, sig0)


# -- the certificate ---------------------------------------------------------------------------

SMALLEST_TOLERANCE = 1e-120
"""Half-widths below this fraction of the design's size (all of them) are refused: squares of
the errors would leave the normal float range (the first-order model has no such limit)."""

CHUNK = 2048
"""Poses bounded together: the compiled loops keep no large temporaries, so a larger chunk
only spreads the numpy calls between them over more poses (measured on the main job's map:
256 → 512 poses 15 % less time, no change from 512 to 8192; with BLAS on one thread,
:func:`certify_nonlinear`)."""

SHARP_CHUNK = 256
"""Poses :func:`enclose_sharp` takes together (its ``(n, 6, 6, m + 6)`` coefficients; at the
chunk's 2048 they leave the cache: measured at t/size 1e-2 on the main job's map, 15 % more
time)."""

SHARP_REST_RATIO = 1.015
"""Above this ratio of the bound to the first-order one at a proved pose, its rest beyond second
order is bounded again by the sharper existence test (:func:`enclose_sharp`), the smaller kept:
near the 2 % the paper's tolerance asks for, the entrywise rest (up to ten times the true third
order there) decides."""

REST_SHARE = 2e-3
"""Where the existence test fails, its rest beyond second order exceeds this share of the
first-order bound, or the box combination (:func:`with_second_order`) is below the bound
along the worst direction, the six rows of ``h`` are bounded again with the eigenvalue splits
as well as Gershgorin's shifts (:func:`quadratic_parts`) and the test rerun: a smaller ``b``, a
smaller box. At the paper's tolerance on Table 1 the rest is a few 10⁻⁴ of the bound and the
shifts suffice at most poses."""

UNBOUNDED = "nonlinear-unbounded"
"""The status of a pose where the existence test fails: ``upper = inf``."""


@dataclass(frozen=True)
class NonlinearBounds:
    """The nonlinear interval at N poses (arrays ``(N,)`` unless noted)."""

    lower: FloatArray
    """The true error at ``witness`` (0 where no continued assembly was found for it; where
    the closure's rounding hides the error, the proof's own lower bound at the witness)."""
    upper: FloatArray
    """Proved ``≥ max ‖e(x)‖`` over the box; ``inf`` where not proved."""
    proved: NDArray[np.bool_]
    witness: FloatArray
    """``(N, n)`` the corner of ``lower`` in the original sources."""
    excess: FloatArray
    """``upper - U₁`` (before the last rounding): what the real robot may add to the
    first-order bound (the second-order join and the rest; negative where the branch and bound
    over pose boxes proved a bound below ``U₁``)."""
    contraction: FloatArray
    """The contraction constant of the existence test (``< 1`` where proved)."""
    boxes: NDArray[np.int_]
    """Box tests the branch and bound over pose boxes took (:mod:`hexcert.pose_boxes`; 0 where
    it did not run)."""


def rounding_pad(m: int, cond: FloatArray) -> FloatArray:
    """Relative pad on every computed term of the nonlinear bound: the terms are sums of
    ``O(m)`` products of entries of ``J⁻¹`` and ``K`` computed in floating point, whose
    relative error is at most ``cond(J)·u`` for ``J⁻¹`` and ``u`` per operation; ``256 (m + 6)
    cond(J) u + 10⁻⁹`` covers them with a wide margin (at cond(J) ≤ 10⁶, below 10⁻⁶)."""
    return 1e-9 + 256 * (m + 6) * cond * EPS


def certify_nonlinear(design: Design, p: FloatArray, R: FloatArray, t_sources: FloatArray,
                      rows: slice, upper_first_order: FloatArray, witness: FloatArray,
                      regular: NDArray[np.bool_],
                      lower_first_order: FloatArray | None = None,
                      cond: FloatArray | None = None,
                      geometry: tuple[Legs, FloatArray] | None = None,
                      boxes: int = 0) -> NonlinearBounds:
    """The nonlinear interval at N poses from their first-order certificates
    (``upper_first_order``, ``lower_first_order``, the first-order ``witness`` in the original
    sources, and ``cond`` = cond(J) as :func:`hexcert.errors.inverse_jacobian` computed it
    there, recomputed when ``None``); poses not ``regular`` (singular, unreachable) are left
    unbounded. ``geometry``: the legs and ``J⁻¹`` (NaN where singular) of the N poses as the
    first-order pass computed them, recomputed when ``None``. ``boxes``: where positive, the
    poses the enclosure leaves unproved, or proved with a relative gap above
    :data:`hexcert.pose_boxes.GAP`, are bounded again by the branch and bound over pose boxes
    with this budget of box tests a pose (:func:`hexcert.pose_boxes.bound_by_boxes`; the
    smaller bound kept).

    Raises ``InputError`` for tolerances below :data:`SMALLEST_TOLERANCE` of the design's size
    (all of them): the certificate is computed at the design's scale, and squares of such
    errors leave the float range."""
    if 0 < float(np.max(t_sources, initial=0.0)) < SMALLEST_TOLERANCE * float(design.size):
        raise InputError(f"tolerances: the nonlinear model is certified for half-widths above "
                         f"{SMALLEST_TOLERANCE:g} of the design's size (here "
                         f"{SMALLEST_TOLERANCE * float(design.size):.3g}), got at most "
                         f"{float(np.max(t_sources)):.3g}; the first-order model covers them "
                         "(the real robot's difference is below the last digit there)")
    if lower_first_order is None:
        lower_first_order = np.zeros(p.shape[0])
    N, n = p.shape[0], t_sources.size
    pm = PartsMap.of(design, t_sources)
    own = OwnColumns.of(pm)
    check_pose_boxes(boxes, "nonlinear")
    out = NonlinearBounds(np.zeros(N), np.full(N, np.inf), np.zeros(N, dtype=bool),
                          np.zeros((N, n)), np.full(N, np.inf), np.full(N, np.inf),
                          np.zeros(N, dtype=np.int64))
    idx_all = np.flatnonzero(regular & np.isfinite(upper_first_order))
    if pm.m == 0:   # no tolerance: the robot is exact
        out.upper[idx_all] = 0.0
        out.proved[idx_all] = True
        out.excess[idx_all] = 0.0
        return out
    # one BLAS thread: the products here are small, and at a chunk's size OpenBLAS would
    # start its threads, which then spin on the other cores for no gain in time (measured on
    # the main job's map: the same wall time, twice the CPU time)
    with _one_blas_thread():
        for a in range(0, idx_all.size, CHUNK):
            idx = _as_slice(idx_all[a:a + CHUNK])
            _chunk(design, pm, own, p[idx], R[idx], rows, upper_first_order[idx], witness[idx],
                   out, idx, lower_first_order[idx], None if cond is None else cond[idx],
                   None if geometry is None else (geometry[0].take(idx), geometry[1][idx]))
        if boxes:
            _by_boxes(design, pm, p, R, rows, idx_all, out, int(boxes), upper_first_order)
    return out


def _by_boxes(design: Design, pm: PartsMap, p: FloatArray, R: FloatArray, rows: slice,
              idx_all: NDArray[np.int_], out: NonlinearBounds, budget: int,
              U1: FloatArray) -> None:
    """The branch and bound over pose boxes (:func:`hexcert.pose_boxes.bound_by_boxes`) at the
    poses of ``idx_all`` the enclosure leaves unproved or with a relative gap above
    :data:`hexcert.pose_boxes.GAP`; where it proves a bound, the smaller one is kept."""
    with np.errstate(invalid="ignore", divide="ignore"):
        wide = ~out.proved[idx_all] | (out.upper[idx_all] - out.lower[idx_all]
                                       > GAP * out.upper[idx_all])
    todo = idx_all[wide]
    if not todo.size:
        return
    lg = legs(design, p[todo], R[todo])
    Jinv, _, singular = inverse_jacobian(lg.J)
    todo, keep = todo[~singular], ~singular
    if not todo.size:
        return
    _raise_lower(design, pm, p[todo], R[todo], lg.B[keep], lg.q[keep], rows, out, todo)
    K = loop_matrix(pm, lg.w[keep], R[todo])
    tau = np.abs(K) @ pm.t
    bb = bound_by_boxes(pm, p[todo], R[todo], lg.B[keep], lg.Ra[keep], lg.q[keep],
                        Jinv[keep], tau, rows, out.lower[todo], budget)
    out.boxes[todo] = bb.boxes
    took = np.isfinite(bb.upper) & (bb.upper < out.upper[todo])
    at = todo[took]
    if at.size:
        out.upper[at] = np.maximum(bb.upper[took], out.lower[at])
        out.proved[at] = True
        out.excess[at] = out.upper[at] - U1[at]     # may be negative: not raised to U₁


BOX_ASCENT_STEPS = 4
"""Sign-gradient steps on the true model from the witness at the poses the boxes bound
(:func:`_raise_lower`): their refinement stops against ``lower``, which the first-order witness
can leave well below the true maximum at large tolerances (on Table 1 at t/size 5e-3 by up to
18 %, measured by an adversarial search)."""


def _raise_lower(design: Design, pm: PartsMap, p: FloatArray, R: FloatArray, B: FloatArray,
                 q: FloatArray, rows: slice, out: NonlinearBounds, idx: NDArray[np.int_]) -> None:
    """``lower`` and ``witness`` at the poses ``idx`` raised by :data:`BOX_ASCENT_STEPS`
    sign-gradient steps on the true model from the witness (the next corner is the sign of
    ``G'ᵀ e``, as in :func:`_true_lower`); a corner counts where its assembly is followed from
    the nominal pose (:func:`continuation`) and its true error is larger."""
    z = _merged_corner(pm, out.witness[idx])
    best = out.lower[idx].copy()
    best_z = z.copy()
    for _ in range(BOX_ASCENT_STEPS):
        y, good, tp = continuation(design, p, R, B, q, pm, z)
        val = np.where(good, np.linalg.norm(np.nan_to_num(y[:, rows]), axis=1), 0.0)
        better = val > best
        best[better], best_z[better] = val[better], z[better]
        nz = tp.ascent_corner(pm, rows)
        if np.array_equal(nz, z):
            break
        z = nz
    up = best > out.lower[idx]
    out.lower[idx[up]] = best[up]
    out.witness[idx[up]] = _source_corner(pm, best_z[up], out.witness[idx[up]])


def _as_slice(idx: NDArray[np.int_]) -> NDArray[np.int_] | slice:
    """Increasing indices ``idx`` as a slice where they are a run (the arrays taken at them
    are then views, not copies)."""
    if idx.size and int(idx[-1]) - int(idx[0]) + 1 == idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def _chunk(design, pm, own, p, R, rows, U1, witness_fo, out, idx, L1, cond=None,
           geometry=None):
    """The nonlinear interval at one chunk of regular poses, written into ``out[idx]``.

    Where the true FK cannot resolve the error (tolerances so small that the closure's
    rounding exceeds it), ``lower`` falls back on the proof itself: at the first-order witness
    ``‖e‖ ≥ ‖G z‖ - ‖h‖ - ‖ε‖ ≥ L₁ - ‖b‖ - ‖rest‖``, ``L₁`` the first-order lower bound."""
    if geometry is not None and cond is not None:    # the first-order pass's legs and J⁻¹
        lg, Jinv = geometry
        singular = ~(cond < SINGULAR_COND)
    elif cond is None:
        lg = legs(design, p, R)
        Jinv, cond, singular = inverse_jacobian(lg.J)
    else:   # the first-order pass's cond(J): only the inverse is left to compute
        lg = legs(design, p, R)
        singular = ~(cond < SINGULAR_COND)
        Jinv = np.linalg.inv(np.where(singular[:, None, None], np.eye(6), lg.J))
    ok = ~singular
    if not ok.all():   # first-order regular poses have a regular J; keep the guard
        Jinv = np.where(ok[:, None, None], Jinv, np.eye(6))
    rho = np.linalg.norm(lg.Ra, axis=2)
    pad = rounding_pad(pm.m, cond)[:, None]
    K = loop_matrix(pm, lg.w, R)
    G, gamma, tau = sensitivities(Jinv, K, pm.t, pm.struts)
    with np.errstate(all="ignore"):
        gamma = gamma * (1 + pad)
        ss = strut_space(Jinv, K, pm.t, lg.w, lg.Ra, pm.part_radii, tau)
        # the six rows of h for the existence test, and the target's rows in the frame of the
        # first-order worst case for the bound along it
        z_fo = _merged_corner(pm, witness_fo)      # the first-order witness, merged
        Fr = frame_of(np.matmul(G[:, rows], z_fo[..., None])[..., 0])
        forms = strut_forms(ss, own, lg.w, lg.q, R, Jinv)
        k_own = own.loop(lg.w, R)
        # the frame's rows and the six rows of h in one pass over the strut forms
        frame = frame_parts(Fr, Jinv[:, rows], forms, lg.q, ss.Z, extra=-Jinv)
        b = frame[2] * (1 + pad)
        Ez, Ed = linear_parts(own, Jinv, lg.w, lg.Ra, lg.q, R, ss, pad[:, 0])
        enc = enclose(b, Jinv, gamma, ss, Ez, Ed, rho, lg.q, pm.part_radii)
        rest = enc.rest[:, rows] * (1 + pad)
        along = along_bound(Fr, Jinv[:, rows], ss, own, forms, lg.q, pad[:, 0], k_own, rest,
                            frame)
        box = with_second_order(U1, b[:, rows], G[:, rows], pm.t) * (1 + pad[:, 0]) \
            + np.linalg.norm(rest, axis=1)

        def rebound(k, along_too=None):
            """Both bounds again at the poses ``k`` from their ``rest`` and ``b`` (the bound along
            the worst direction only where ``along_too``, all of ``k`` by default)."""
            if k.size == 0:
                return
            a = k if along_too is None else k[along_too]
            if a.size:
                along[a] = along_bound(Fr[a], Jinv[a][:, rows], ss.at(a), own, _take(forms, a),
                                       lg.q[a], pad[a, 0], k_own[a], rest[a])
            box[k] = with_second_order(U1[k], b[k][:, rows], G[k][:, rows], pm.t) \
                * (1 + pad[k, 0]) + np.linalg.norm(rest[k], axis=1)

        # where the existence test fails, its rest is not negligible or the box combination
        # is the smaller bound, again with the eigenvalue splits of the six rows as well (a
        # smaller b, a smaller box δ)
        redo = np.flatnonzero(~enc.proved | (box < along)
                              | (np.linalg.norm(rest, axis=1) > REST_SHARE * U1))
        if redo.size:
            b_e = quadratic_parts(-Jinv[redo], _take(forms, redo), lg.q[redo], ss.Z,
                                  eigen=True).b * (1 + pad[redo])
            b[redo] = np.minimum(b[redo], b_e)
            sub = ss.at(redo)
            again = enclose(b[redo], Jinv[redo], gamma[redo], sub, Ez[redo], Ed[redo],
                            rho[redo], lg.q[redo], pm.part_radii)
            # the bound along the worst direction again where the first test failed (its rest
            # held nothing there) or its rest was not negligible; elsewhere the first rest
            # bounds ε and the bound stands
            newly = redo[~enc.proved[redo]
                         | (np.linalg.norm(rest[redo], axis=1) > REST_SHARE * U1[redo])]
            enc = Enclosure(*(_put(getattr(enc, f), redo, getattr(again, f))
                              for f in ("proved", "delta", "rest", "contraction")))
            rest[redo] = again.rest[:, rows] * (1 + pad[redo])
            rebound(redo, along_too=np.isin(redo, newly))
        # where the test still fails, the sharper existence test (§4a), with the smaller b; the
        # bounds again where it proves
        failed = np.flatnonzero(~enc.proved & ok)
        if failed.size:
            enc = enclose_sharp(enc, failed, b, Jinv, G, gamma, ss, Ez, Ed, rho, lg.q, lg.w,
                                lg.Ra, R, pm, pad)
            newly = failed[enc.proved[failed]]
            rest[newly] = enc.rest[newly][:, rows] * (1 + pad[newly])
            rebound(newly)
        # near the mark, the sharper test's rest as well: both enclosures hold the continued
        # assembly (unique in the larger box), so the smaller of their rests bounds its ε
        near = np.flatnonzero(enc.proved & ok & (np.minimum(box, along) > SHARP_REST_RATIO * U1))
        if near.size:
            blank = Enclosure(np.zeros_like(enc.proved), enc.delta, enc.rest, enc.contraction)
            sharp = enclose_sharp(blank, near, b, Jinv, G, gamma, ss, Ez, Ed, rho, lg.q, lg.w,
                                  lg.Ra, R, pm, pad)
            took = near[sharp.proved[near]]
            enc.rest[took] = np.minimum(enc.rest[took], sharp.rest[took])
            rest[took] = np.minimum(rest[took], sharp.rest[took][:, rows] * (1 + pad[took]))
            rebound(took)
        # never below U₁ (raising a bound keeps it one): max ‖G z + h‖ ≥ max ‖G z‖ (h is even,
        # ‖G z + h‖² + ‖-G z + h‖² ≥ 2 ‖G z‖²), so this costs at most U₁'s own slack
        excess = np.maximum(np.minimum(box, along) - U1, 0.0)
    proved = enc.proved & ok & np.isfinite(excess)
    upper = np.where(proved, (U1 + excess) * (1 + 4 * EPS), np.inf)
    lower, z = _true_lower(design, pm, lg, p, R, G, Jinv, rows, z_fo, proved, enc.delta)
    with np.errstate(all="ignore"):
        proof = (L1 - (np.linalg.norm(b[:, rows], axis=1) + np.linalg.norm(enc.rest[:, rows],
                                                                             axis=1))
                 * (1 + pad[:, 0])) * (1 - 4 * EPS)
    better = proved & (proof > lower)
    if better.any():
        lower = np.where(better, proof, lower)
        z = np.where(better[:, None], z_fo, z)
    out.lower[idx], out.upper[idx], out.proved[idx] = lower, upper, proved
    out.witness[idx] = _source_corner(pm, z, witness_fo)
    out.excess[idx] = np.where(proved, excess, np.inf)
    out.contraction[idx] = enc.contraction


def with_second_order(U1: FloatArray, b: FloatArray, G: FloatArray, t: FloatArray) -> FloatArray:
    """A bound on ``max ‖G z + h(z)‖`` over the box from ``max ‖G z‖ ≤ U1`` and ``|h_k| ≤ b_k``:

        ‖G z + h‖ ≤ ‖ |G z| + b ‖ = (‖G z‖² + 2 ⟨|G z|, b⟩ + ‖b‖²)^½ ≤ (U1² + 2 C + ‖b‖²)^½,

    ``C = max_z ⟨|G z|, b⟩ = max_ε Σ_m |Σ_k ε_k b_k G_km| t_m`` over the sign patterns ε
    (exact: a linear function's maximum over a box). ``C ≤ ‖b‖ U1``, so this is never above the
    triangle inequality ``U1 + ‖b‖``; it is below it where the worst first-order error and the
    second-order term point along different axes."""
    C = _kernels().sign_sup_kernel(*(np.ascontiguousarray(x, dtype=float) for x in (b, G, t)))
    C = C * (1 + 8 * (G.shape[2] + 3) * EPS)
    nb = np.linalg.norm(b, axis=1)
    # in units of the larger of U1 and ‖b‖, so that no square under- or overflows
    s = np.maximum(U1, nb)
    safe = np.where(s > 0, s, 1.0)
    u, c, r = U1 / safe, C / safe / safe, nb / safe
    bound = safe * np.sqrt(u * u + 2 * c + r * r) * (1 + 8 * EPS)
    bound = np.where(s > 0, bound, 0.0)
    return np.minimum(bound, (U1 + nb) * (1 + 4 * EPS))


def _source_corner(pm: PartsMap, z: FloatArray, witness_fo: FloatArray) -> FloatArray:
    """The corner in the original sources for merged corners ``z``: each source at its
    half-width (``|x_j|`` of the first-order corner) with its merged variable's sign (0 where
    ``z`` is 0, the nominal robot)."""
    return pm.sources(z) * np.abs(witness_fo)


def _merged_corner(pm: PartsMap, x: FloatArray) -> FloatArray:
    """The merged corner ``z`` ``(N, m)`` of corners ``x`` in the original sources (a merged
    variable takes the sign of the sum of its sources)."""
    return np.where(pm.merge(x) >= 0, 1.0, -1.0) * pm.t


STRONG = 0.02
"""Above this ratio ``‖h‖ / ‖G z‖`` at the witness a chunk's lower-bound search solves the true
model at both ``z`` and ``-z`` instead of the one the second-order model prefers."""


def _true_lower(design, pm, lg, p, R, G, Jinv, rows, z_fo, proved, delta):
    """The best true error found and its merged corner. Of the first-order witness ``z``
    (``z_fo``, merged) and
    ``-z`` (the same first-order value; the second-order term ``h`` is even, so either may be
    larger on the real robot), the one the second-order model ``‖G z + h‖`` prefers — the sign
    of ``⟨G z, h(z)⟩``, and both where the second-order term is large (:data:`STRONG`) — then
    :data:`ASCENT_STEPS` − 1 sign-gradient steps on the true model (the next corner is the sign
    of ``G'ᵀ e``, ``G'`` the perturbed robot's sensitivity). A solution counts only where it is
    the continued assembly: inside the proved enclosure ``|y - G z| ≤ δ``, or, where the test
    failed, reached by continuation ``z/4, z/2, 3z/4, z``."""
    z = z_fo
    N = z.shape[0]
    best = np.zeros(N)
    best_z = np.zeros_like(z)
    keep: dict[str, TruePoses] = {}

    def take(z_try, name, first=None):
        y, ok, tp, err = _continued(design, pm, lg, p, R, G, Jinv, z_try, proved, delta, first)
        with np.errstate(invalid="ignore"):
            val = np.where(ok, np.maximum(np.linalg.norm(y[:, rows], axis=1) - err, 0.0), 0.0)
        better = val > best
        best[better] = val[better]
        best_z[better] = z_try[better]
        keep[name] = tp

    # the second-order term h is even in z: the witness and its opposite have the same first-
    # order value, and ‖±G z + h‖ is the larger for the sign of ⟨G z, h⟩ — solve that one
    moved = pm.move(z)
    y1 = np.matmul(G, z[..., None])[..., 0]
    h = _second_order_term(y1, moved, Jinv, R, lg)
    side = np.where(np.einsum("nk,nk->n", y1[:, rows], h[:, rows]) >= 0, 1.0, -1.0)
    z = side[:, None] * z
    moved = tuple(side.reshape((-1,) + (1,) * (x.ndim - 1)) * x for x in moved)
    take(z, "z", (side[:, None] * y1, h, moved))     # h is even in z: the same at -z
    tp = keep["z"]
    # where the second-order term is large the model may choose wrong: solve the other too
    strong = np.linalg.norm(h[:, rows], axis=1) >= STRONG * np.linalg.norm(y1[:, rows], axis=1)
    if strong.any():
        take(-z, "-z", (-side[:, None] * y1, h, tuple(-x for x in moved)))
        other = (best_z == -z).all(axis=1) & (best > 0)
        tp = TruePoses(*(np.where(other.reshape((-1,) + (1,) * (getattr(tp, f).ndim - 1)),
                                  getattr(keep["-z"], f), getattr(tp, f))
                         for f in ("y", "converged", "residual", "Jinv", "u", "rotation")))
    z = np.where((best == 0)[:, None], z, best_z)
    for step in range(ASCENT_STEPS - 1):
        nz = tp.ascent_corner(pm, rows)
        if np.array_equal(nz, z):
            break
        z = nz
        take(z, f"ascent{step}")
        tp = keep[f"ascent{step}"]
    return best, best_z


def _second_order_term(y1: FloatArray, moved: tuple, Jinv: FloatArray, R: FloatArray,
                       lg: Legs) -> FloatArray:
    """``h(z) = -J⁻¹ Φ₂(G z, z)`` ``(N, 6)`` from ``y1 = G z`` and ``pm.move(z)`` (the
    start of Newton and the choice of the witness's sign, :func:`_true_lower`)."""
    dq, beta, alpha = moved
    phi = second_order_phi(y1, dq, beta, alpha @ np.swapaxes(R, 1, 2), lg.w, lg.Ra, lg.q)
    return -np.matmul(Jinv, phi[..., None])[..., 0]


def _continued(design, pm, lg, p, R, G, Jinv, z, proved, delta, first=None):
    """True errors at corners ``z`` that are the continued assembly (see :func:`_true_lower`),
    the perturbed robots' sensitivities, and a bound on the error of the computed pose
    (``2 ‖J'⁻¹‖_F`` times the closure residual: the pose of a residual ``r`` is within
    ``‖J'⁻¹‖ ‖r‖`` to first order). ``first``: ``(G z, h(z), pm.move(z))`` where already
    computed."""
    if first is None:
        moved = pm.move(z)
        y1 = np.matmul(G, z[..., None])[..., 0]
        h = _second_order_term(y1, moved, Jinv, R, lg)
    else:
        y1, h, moved = first
    y0 = y1 + h                                        # G z + h(z): Newton starts close
    tp = true_errors(design, p, R, lg.B, lg.q, pm, z, y0=y0, moved=moved)
    with np.errstate(invalid="ignore"):
        inside = (np.abs(tp.y - y1) <= delta * (1 + 1e-9)).all(axis=1)
    ok = tp.converged & proved & inside
    y = tp.y.copy()
    err = 2 * np.linalg.norm(np.nan_to_num(tp.Jinv, nan=np.inf), axis=(1, 2)) * tp.residual
    todo = np.flatnonzero(~proved)
    if todo.size:   # no enclosure: follow the perturbation from 0
        yc, good, tc = continuation(design, p[todo], R[todo], lg.B[todo], lg.q[todo], pm,
                                    z[todo])
        y[todo] = yc
        tp.Jinv[todo], tp.u[todo], tp.rotation[todo] = tc.Jinv, tc.u, tc.rotation
        err[todo] = 2 * np.linalg.norm(np.nan_to_num(tc.Jinv, nan=np.inf), axis=(1, 2)) \
            * tc.residual
        ok[todo] = good
    tp = TruePoses(y, tp.converged, tp.residual, tp.Jinv, tp.u, tp.rotation)
    return y, ok & np.isfinite(err), tp, err

"""Tolerances and the first-order error model ``δΠ = J⁻¹ K x``.

Closing the loop of strut *i* with every part displaced (first paper, eq. 5-7 and 14-16) and
keeping first-order terms gives, with ``J`` the Jacobian (eq. 10 / 17) and ``ŵ_i = Rᵀ w_i``::

    Gough-Stewart:  J δΠ = δq + wᵀ(δb + c) - ŵᵀ(δa + d)              (eq. 6-7)
    guideway:       J δΠ = δq + (w·l̂) δs + wᵀc - ŵᵀ(δa + d)          (eq. 15-16)

one row per strut; ``l̂_i`` is the unit rail direction. Stacking every source into ``x`` gives
``J δΠ = K x`` and ``G = (J⁻¹ K)[rows]`` for the position (rows 0-2) or orientation (rows 3-5)
error (:data:`TARGETS`). The sources, their signs and their column rules are the typed table of
:mod:`hexcert.sources`: ``dq[i]`` strut *i* longer by x; ``ds[i]`` slider *i* moved x towards
``rail_end``; ``db[i].y``, ``c[i].y`` the base joint (position, centre) moved +x along base y;
``da[j].y``, ``d[j].y`` the platform joint moved +x along platform y, one per physical joint.

Variable counts: 78 for a 6-6 Gough-Stewart platform, 66 for the guideway design, 60 for the
6-3 design. Every per-strut source enters through column *i* of ``J⁻¹`` only, so all of them
merge into one variable per strut (:func:`reduced_error_matrices`, in the layout of
:func:`hexcert.sources.merged_layout`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._checks import as_array, as_poses, check_instance, check_option
from .bounds.problem import BoxQP
from .exceptions import UnassembledPoseError
from .flags import NO_REAL_ROOT
from .geometry import in_platform_frame
from .kinematics import SINGULAR_COND, Legs, legs
from .rotations import log_so3
from .sources import KINDS, RULES, merged_layout
from .sources import PLATFORM_AXIS as PLATFORM_RULE

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Target:
    """An error target: the rows of ``δΠ = [δr; δΩ]`` it takes, its unit, and its exact
    counterpart on the perturbed robot (:func:`hexcert.perturb.true_error`)."""

    name: str
    rows: slice
    unit: str
    """``"length"`` (the design's unit) or ``"rad"``."""
    true_error: Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]
    """``(p, R, p', R') -> error``: the exact error of the real pose ``(p', R')``."""


def _position_error(p: FloatArray, R: FloatArray, p2: FloatArray, R2: FloatArray) -> FloatArray:
    return p2 - p


def _orientation_error(p: FloatArray, R: FloatArray, p2: FloatArray,
                       R2: FloatArray) -> FloatArray:
    return log_so3(R2 @ R.T)


TARGETS: dict[str, Target] = {
    "position": Target("position", slice(0, 3), "length", _position_error),
    "orientation": Target("orientation", slice(3, 6), "rad", _orientation_error),
}
"""The error targets by name: ``δr`` (tool-point position) and ``δΩ`` (orientation)."""


def check_target(target: Any) -> slice:
    """The rows of a target name; ``TypeError`` / ``ValueError`` for anything else."""
    return TARGETS[check_option(target, "target", TARGETS)].rows


def _tolerance_array(value, name: str, per_coordinate: bool) -> np.ndarray:
    """A tolerance as a ``(6,)`` or ``(6, 3)`` array of non-negative half-widths."""
    arr = as_array(value, f"Tolerances.{name}")
    if np.any(arr < 0):
        raise ValueError(f"Tolerances.{name}: expected non-negative half-widths, got a negative one")
    if not per_coordinate:
        if arr.shape not in ((), (6,)):
            raise ValueError(f"Tolerances.{name}: expected a scalar or shape (6,), got {arr.shape}")
        return np.broadcast_to(arr, (6,)).copy()
    if arr.shape in ((), (3,), (6, 3)):
        return np.broadcast_to(arr, (6, 3)).copy()
    if arr.shape == (6,):
        return np.repeat(arr[:, None], 3, axis=1)
    raise ValueError(f"Tolerances.{name}: expected a scalar, shape (6,), (3,) or (6, 3), "
                     f"got {arr.shape}")


@dataclass(frozen=True, eq=False)
class Tolerances:
    """Half-widths of the tolerance box of every error source (``|x_j| ≤ t_j``).

    Parameters
    ----------
    strut_length : float or array_like (6,)
        δq: strut i longer by x (for a Gough-Stewart platform, the actuator's error).
    slider : float or array_like (6,)
        δs: a guideway design's slider x further along its rail, as a length.
    base_joint, base_joint_centre : float or array_like (3,), (6,) or (6, 3)
        δb and c: the base joint and its centre moved along base-frame axes.
    platform_joint, platform_joint_centre : float or array_like (3,), (6,) or (6, 3)
        δa and d: the platform joint and its centre moved along platform-frame axes. For a
        physical joint shared by two struts (6-3) the larger of the two struts' tolerances is
        used.

    A field that is not an error source of a design (``slider`` of a Gough-Stewart platform,
    ``base_joint`` of the guideway design) is ignored by it
    (:attr:`hexcert.Design.source_kinds`).

    Raises
    ------
    ValueError
        A negative or non-finite half-width, or an array of another shape.

    **Supported range.** Any finite non-negative half-widths; strings and booleans are not
    numbers (``TypeError``). Certificates are homogeneous in the tolerances and are computed
    at unit scale (:mod:`hexcert.bounds.core`, *Scaling*), so every magnitude gives the same
    relative accuracy, as long as the bounds themselves are normal floats (about ``2.2e-308``
    to ``1.8e308``): beyond that, certification refuses with ``ValueError``.
    """

    strut_length: object = 0.0
    """Per strut, ``(6,)``."""
    slider: object = 0.0
    """Per strut, ``(6,)``."""
    base_joint: object = 0.0
    """Per strut and base-frame coordinate, ``(6, 3)``."""
    base_joint_centre: object = 0.0
    """Per strut and base-frame coordinate, ``(6, 3)``."""
    platform_joint: object = 0.0
    """Per strut and platform-frame coordinate, ``(6, 3)``."""
    platform_joint_centre: object = 0.0
    """Per strut and platform-frame coordinate, ``(6, 3)``."""

    def __post_init__(self):
        per_coordinate = {k.field: k.rule.per_coordinate for k in KINDS}
        for f in fields(self):
            arr = _tolerance_array(getattr(self, f.name), f.name, per_coordinate[f.name])
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)

    @classmethod
    def uniform(cls, t) -> Tolerances:
        """Every error source within ``±t`` (the first paper's "all errors t")."""
        return cls(*([t] * 6))

    def scaled(self, factor: float) -> Tolerances:
        """Every half-width multiplied by ``factor``."""
        return Tolerances(*(getattr(self, f.name) * factor for f in fields(self)))

    def to_dict(self) -> dict:
        """Field name → list of half-widths, for reports and files."""
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}


def source_widths(design: Design, tolerances: Tolerances) -> FloatArray:
    """Half-widths ``t`` in the order of :func:`hexcert.sources.error_sources`; a physical
    joint shared by several struts takes the largest of their tolerances."""
    check_instance(tolerances, "tolerances", Tolerances)
    t = []
    for s in design.error_sources:
        arr = getattr(tolerances, s.kind.field)
        if s.kind.rule.side == "platform":
            t.append(max(arr[i, s.axis] for i in s.struts))
        else:
            t.append(arr[s.index] if s.axis < 0 else arr[s.index, s.axis])
    return np.array(t, dtype=float)


def loop_matrix(design: Design, w: FloatArray, R: FloatArray) -> FloatArray:
    """``K`` of ``J δΠ = K x`` for strut directions ``w`` ``(N, 6, 3)``, shape ``(N, 6, n)``:
    column j holds source j's coefficient (its kind's column rule) on the struts it acts on."""
    return _loop_matrix(design, w, in_platform_frame(R, w))[0]


def _per_sources(build: Callable[..., Any]) -> Callable[..., Any]:
    """``build(sources, *key)`` cached by the identity of the design's ``sources`` tuple (and
    the small hashable ``key``): :func:`functools.cache` would hash the 60-78 sources field by
    field on every call, about 0.1 ms per batch. The cache keeps each tuple alive, so that its
    id is not reused; it is cleared beyond :data:`LAYOUT_CACHE_SIZE` entries."""
    store: dict[tuple, tuple] = {}

    def cached(sources: tuple, *key):
        hit = store.get((id(sources),) + key)
        if hit is None or hit[0] is not sources:
            if len(store) >= LAYOUT_CACHE_SIZE:
                store.clear()
            hit = (sources, build(sources, *key))
            store[(id(sources),) + key] = hit
        return hit[1]

    cached.__doc__ = build.__doc__
    return cached


LAYOUT_CACHE_SIZE = 256
"""Most designs whose layouts (:func:`_loop_layout` and the others) are kept at once."""


@_per_sources
def _loop_layout(sources: tuple) -> tuple[tuple, NDArray[np.int_], NDArray[np.int_]]:
    """Where each coefficient goes in ``K``: the column rules in order, and for every nonzero
    entry its flat index in ``K[n]`` (``6 × n``) and in the stacked coefficients ``(6, Q)``
    (each rule's ``(6,)`` or ``(6, 3)`` block side by side)."""
    rules = tuple(dict.fromkeys(s.kind.rule for s in sources))
    offset, q = {}, 0
    for rule in rules:
        offset[rule.name] = q
        q += 3 if rule.per_coordinate else 1
    n = len(sources)
    k_idx, c_idx = [], []
    for col, s in enumerate(sources):
        c = offset[s.kind.rule.name] + max(s.axis, 0)
        for i in s.struts:
            k_idx.append(i * n + col)
            c_idx.append(i * q + c)
    return rules, np.array(k_idx, dtype=np.intp), np.array(c_idx, dtype=np.intp)


def _loop_matrix(design: Design, w: FloatArray, wh: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`loop_matrix` with ``ŵ`` already computed (one scatter of the stacked
    coefficients), and the stacked coefficients ``C`` ``(N, 6, Q)``."""
    sources = design.error_sources
    rules, k_idx, c_idx = _loop_layout(sources)
    N = w.shape[0]
    coef = [rule.coefficient(design, w, wh) for rule in rules]
    C = np.concatenate([np.broadcast_to(c, (N, 6)).reshape(N, 6, 1) if c.ndim == 2
                        else c.reshape(N, 6, 3) for c in coef], axis=2)
    K = np.zeros((N, 6 * len(sources)))
    K[:, k_idx] = C.reshape(N, -1)[:, c_idx]
    return K.reshape(N, 6, len(sources)), C


@dataclass(frozen=True)
class ErrorMatrices:
    """``G`` for a batch of poses, with the conditioning of ``J``."""

    G: FloatArray
    """``(N, 3, n)``; NaN where singular."""
    t: FloatArray
    """``(n,)`` half-widths."""
    labels: tuple
    """Names of the n sources."""
    cond: FloatArray
    """``(N,)`` cond(J)."""
    singular: NDArray[np.bool_]
    """``(N,)`` cond(J) above ``SINGULAR_COND``."""
    unassembled: NDArray[np.bool_]
    """``(N,)`` poses the robot cannot be assembled in (a leg with no real solution)."""
    model_error: FloatArray
    """``(N,)`` bound on the error of G from solving with J (:func:`solve_error`)."""


def inverse_jacobian(J: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """``J⁻¹`` batched, with cond(J); singular rows (cond > SINGULAR_COND) come back NaN.

    cond(J) is ``σ₁/σ₆`` (:func:`_cond`; no copy of the batch where every J is finite and
    regular)."""
    finite = np.isfinite(J).all(axis=(1, 2))
    if finite.all():
        cond = _cond(J)
    else:
        cond = np.full(J.shape[0], np.inf)
        if finite.any():
            cond[finite] = _cond(J[finite])
    singular = ~(cond < SINGULAR_COND)
    if not singular.any():
        return np.linalg.inv(J).astype(float, copy=False), cond, singular
    Jinv = np.full(J.shape, np.nan)
    if (~singular).any():
        Jinv[~singular] = np.linalg.inv(J[~singular])
    return Jinv, cond, singular


GRAM_COND = 1e3
"""Below this cond(J) the Gram matrix's eigenvalues give it to 1e-8 relative (:func:`_cond`)."""


def _cond(J: FloatArray) -> FloatArray:
    """``σ₁/σ₆`` of finite ``J`` ``(N, 6, 6)`` (inf where σ₆ = 0), as ``np.linalg.cond`` to 1e-8
    relative.

    ``(λ₆/λ₁)^½`` from the eigenvalues of the Gram matrix ``A = JᵀJ`` (a third cheaper than
    the SVD), where that is below :data:`GRAM_COND`; the SVD elsewhere. The computed ``A`` is
    within ``γ₆ |J|ᵀ|J|`` of ``JᵀJ``, so ``‖ΔA‖₂ ≤ γ₆ ‖J‖_F² ≤ 6 γ₆ σ₁²``; ``eigvalsh`` is
    backward stable (exact for ``A + E``, ``‖E‖₂ ≤ c u ‖A‖₂`` with ``c`` a modest multiple of
    6, say 100). By Weyl each eigenvalue is within ``(6 γ₆ + 100 u) σ₁² ≤ 140 u σ₁²`` of
    ``σ_k²``: relative to ``σ₆² = σ₁²/cond²`` that is ``140 u cond² < 3·10⁻⁸`` at cond < 10³,
    and the square root halves it (``test_cond_from_the_gram_matrix``)."""
    lam = np.linalg.eigvalsh(np.swapaxes(J, 1, 2) @ J)
    with np.errstate(all="ignore"):
        c = np.sqrt(lam[:, -1] / lam[:, 0])
    svd = ~(c < GRAM_COND)   # also NaN: λ₆ ≤ 0 from rounding, or a singular J
    if svd.any():
        s = np.linalg.svd(J[svd], compute_uv=False)
        with np.errstate(all="ignore"):
            cs = s[:, 0] / s[:, -1]
        c[svd] = np.where(np.isnan(cs), np.inf, cs)
    return c


def solve_error(J: FloatArray, Jinv: FloatArray, K: FloatArray, t: FloatArray,
                rows: slice = slice(0, 6)) -> FloatArray:
    """Bound on ``|‖G x‖ - ‖G* x‖|`` over the box for ``G = Jinv[rows] K`` as computed, against
    ``G* = J⁻¹[rows] K`` with the exact inverse, ``(N,)`` (inf where it cannot be bounded).

    With ``J Jinv = I + E``, ``J⁻¹ - Jinv = -Jinv E (I + E)⁻¹``, so
    ``‖J⁻¹ - Jinv‖ ≤ ‖Jinv‖ ‖E‖ / (1 - ‖E‖)``; ``‖E‖`` is the computed residual plus its own
    rounding ``γ₆ ‖|J||Jinv|‖``. Over the box ``|(K x)_i| ≤ T_i = Σ_j |K_ij| t_j``, and the
    product ``Jinv[rows] (K x)`` rounds by at most ``γ₆ ‖|Jinv[rows]| T‖``.
    """
    return _solve_error(J, Jinv, np.abs(K) @ t, rows)


def _solve_error(J: FloatArray, Jinv: FloatArray, T: FloatArray, rows: slice) -> FloatArray:
    """:func:`solve_error` from the box bounds ``T`` ``(N, 6)`` on ``|K x|`` (any computed
    ``T ≥ Σ_j |K_ij| t_j`` up to its own rounding, which the final ``(1 + γ)`` covers)."""
    eps = np.finfo(float).eps
    gamma = 8 * J.shape[-1] * eps
    E = J @ Jinv
    E[:, np.arange(J.shape[-1]), np.arange(J.shape[-1])] -= 1.0
    e = _frobenius(E) + gamma * _frobenius(np.abs(J) @ np.abs(Jinv))
    nJi = _frobenius(Jinv)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(e < 0.5, nJi * e / (1 - e), np.inf)
    rounding = gamma * np.linalg.norm(np.matmul(np.abs(Jinv[:, rows]), T[:, :, None])[..., 0],
                                      axis=1)
    return (delta * np.linalg.norm(T, axis=1) + rounding) * (1 + gamma)


def _frobenius(A: FloatArray) -> FloatArray:
    """Frobenius norms of ``(N, a, b)`` matrices."""
    A = A.reshape(A.shape[0], -1)
    return np.sqrt(np.einsum("nk,nk->n", A, A))


def _box_bounds(width: FloatArray, wh: FloatArray, shared, shared_t) -> FloatArray:
    """``T_i = Σ_j |K_ij| t_j`` ``(N, 6)`` without forming ``K``: the merged half-width of
    strut i (``width``: every source acting on strut i alone, ``Σ |coefficient| t``) plus, for
    a strut of a shared platform joint, ``Σ_k |ŵ_ik| t_k`` of the joint's sources (their
    half-widths ``shared_t``, one ``(3,)`` per joint of ``shared``). The terms are those of
    ``Σ_j |K_ij| t_j`` grouped differently, so the two agree up to rounding, which
    :func:`_solve_error`'s final factor covers."""
    T = np.array(np.broadcast_to(width, wh.shape[:2]), dtype=float)
    for g, tj in zip(shared, shared_t):
        T[:, list(g)] += np.abs(wh[:, list(g), :]) @ tj
    return T


def _source_signs(design: Design, C: FloatArray, merged: NDArray[np.int_]) -> FloatArray:
    """``(N, n)`` sign of each per-strut source's coefficient (``K[merged_j, j]``) read from the
    stacked coefficients ``C``; +1 where zero and for the sources of a shared joint (the signs
    are taken on ``C``, 7-10 coefficients a strut, before they are spread over the sources)."""
    cols, c_idx = _sign_layout(design.error_sources, merged.tobytes())
    sC = np.sign(C.reshape(C.shape[0], -1))
    sC[sC == 0] = 1.0
    if cols.size == merged.size:  # every source acts on one strut (no shared joint)
        return np.take(sC, c_idx, axis=1)
    sign = np.ones((C.shape[0], merged.size))
    sign[:, cols] = np.take(sC, c_idx, axis=1)
    return sign


@_per_sources
def _sign_layout(sources: tuple, merged_bytes: bytes):
    """The per-strut sources and, for each, its entry in the stacked coefficients."""
    merged = np.frombuffer(merged_bytes, dtype=np.intp)
    _, k_idx, c_idx = _loop_layout(sources)
    n = len(sources)
    where = {int(k): int(c) for k, c in zip(k_idx, c_idx)}
    cols = [j for j in range(n) if merged[j] < 6]
    return np.array(cols, dtype=np.intp), np.array([where[merged[j] * n + j] for j in cols],
                                                   dtype=np.intp)


def error_matrices(design: Design, positions, rotations, tolerances: Tolerances,
                   target: str = "position") -> ErrorMatrices:
    """``G = (J⁻¹ K)[rows]`` for a batch of poses (eq. 21), every source its own column."""
    rows = check_target(target)
    t = source_widths(design, tolerances)
    p, R, _ = as_poses(positions, rotations)
    lg = legs(design, p, R)
    Jinv, cond, singular = inverse_jacobian(lg.J)
    K = loop_matrix(design, lg.w, R)
    G = Jinv[:, rows] @ K
    labels = tuple(s.label for s in design.error_sources)
    return ErrorMatrices(G, t, labels, cond, singular, (lg.solved_flags & NO_REAL_ROOT) != 0,
                         solve_error(lg.J, Jinv, K, t, rows))


def error_problem(design: Design, position, rotation, tolerances: Tolerances,
                  target: str = "position") -> BoxQP:
    """The worst-case problem ``max ‖G x‖ s.t. |x| ≤ t`` at one pose (eq. 21-22).

    Parameters
    ----------
    design : Design
        A built-in or user design.
    position : array_like, shape (3,)
        Tool point in the base frame.
    rotation : array_like, shape (3, 3)
        Platform-to-base rotation (orthonormal, det +1).
    tolerances : Tolerances
        Half-widths of every error source.
    target : {"position", "orientation"}
        Which part of ``δΠ`` is bounded: ``δr`` (length units) or ``δΩ`` (radians).

    Returns
    -------
    BoxQP
        ``G`` (3 × n), ``t``, the labels of the sources, ``cond`` (cond(J)) and
        ``model_error`` (bound on the effect of computing G with a numerical J⁻¹,
        :func:`solve_error`), so that certificates hold for the exact first-order model. At a
        singular pose the problem says so (``singular``). Actuator ranges and joint cones are
        not checked: the first-order model holds at any assembled pose.

    Raises
    ------
    UnassembledPoseError
        The robot cannot be assembled at the pose (a slider with no real root).
    TypeError, ValueError
        Bad arguments: a tolerances object of the wrong type, a misspelt target, arrays of the
        wrong shape or not finite, a rotation that is not one.
    """
    p = as_array(position, "position", (3,))
    R = as_array(rotation, "rotation", (3, 3))
    em = error_matrices(design, p, R, tolerances, target)
    if em.unassembled[0]:
        raise UnassembledPoseError("position, rotation: the robot cannot be assembled at this "
                                   "pose (a slider has no real root)")
    if em.singular[0]:
        return BoxQP.singular_pose(em.t, em.labels, float(em.cond[0]), em.G.shape[1])
    return BoxQP(em.G[0], em.t, em.labels, cond=float(em.cond[0]),
                 model_error=float(em.model_error[0]))


@dataclass(frozen=True)
class ReducedErrors:
    """The error model at N poses in the merged layout (one variable per strut, and per
    coordinate of a shared platform joint), with the map back to the original sources.

    ``G`` ``(N, 3, m)`` has unit-free columns of ``J⁻¹`` (and, for shared joints, their
    combinations); ``t`` ``(N, m)`` are the merged half-widths ``Σ |coefficient| t_j``.
    """

    G: FloatArray
    t: FloatArray
    cond: FloatArray
    singular: NDArray[np.bool_]
    """``(N,)`` singular J, or a pose that cannot be assembled."""
    unassembled: NDArray[np.bool_]
    n_variables: int
    """Number of original sources."""
    planes: tuple[tuple[int, ...], ...] = ()
    """Groups of merged columns known to span a plane (:class:`hexcert.sources.MergedLayout`)."""
    merged: NDArray[np.int_] | None = None
    """``(n,)`` merged variable of each original source."""
    K: FloatArray | None = None
    """``(N, 6, n)`` the loop matrix: the coefficient of every source on every strut."""
    Jinv_rows: FloatArray | None = None
    """``(N, 3, 6)`` the target's rows of ``J⁻¹``."""
    t_sources: FloatArray | None = None
    """``(n,)`` the original half-widths."""
    model_error: FloatArray | None = None
    """``(N,)`` :func:`solve_error` of the poses."""
    source_signs: FloatArray | None = None
    """``(N, n)`` the sign of each per-strut source's coefficient on its strut (+1 where it is
    zero, and for a shared joint's sources), as :meth:`expand` applies it."""

    def expand(self, sigma: FloatArray, rows: slice | NDArray[np.bool_] = slice(None)
               ) -> FloatArray:
        """Corners ``x`` ``(N', n)`` of the original box for merged corners ``sigma``
        ``(N', m)`` at the poses ``rows``: ``x_j = σ_merged(j) · sign(K_ij) · t_j`` for a
        source on strut i (+1 for a shared joint's, whose merged column is its own)."""
        assert self.merged is not None and self.K is not None and self.t_sources is not None
        if self.source_signs is not None:
            return sigma[:, self.merged] * self.source_signs[rows] * self.t_sources
        K = self.K[rows]
        n = self.merged.size
        per_strut = self.merged < 6
        sign = np.ones((K.shape[0], n))
        cols = np.flatnonzero(per_strut)
        flat = K.reshape(K.shape[0], -1)
        sign[:, cols] = np.sign(np.take(flat, self.merged[cols] * n + cols, axis=1))
        sign[sign == 0] = 1.0
        return sigma[:, self.merged] * sign * self.t_sources

    def value(self, x: FloatArray, rows: slice | NDArray[np.bool_] = slice(None)
              ) -> tuple[FloatArray, FloatArray]:
        """``‖G x‖`` with every original source (``G = J⁻¹[rows] K``, never formed) at the poses
        ``rows``, and the contribution ``(g_j x_j)·e`` of each source along the error direction
        ``e = Gx/‖Gx‖``."""
        assert self.K is not None and self.Jinv_rows is not None
        K, Ji = self.K[rows], self.Jinv_rows[rows]
        v = (Ji @ (K @ x[:, :, None]))[:, :, 0]
        nv = np.linalg.norm(v, axis=1, keepdims=True)
        e = v / np.where(nv > 0, nv, 1.0)
        return nv[:, 0], x * ((e[:, None, :] @ Ji) @ K)[:, 0, :]


def reduced_error_matrices(design: Design, positions, rotations, tolerances: Tolerances,
                           target: str = "position") -> ReducedErrors:
    """The exact structural presolve of :func:`error_matrices`, batched over poses.

    Every per-strut source of strut *i* is a multiple of column *i* of ``J⁻¹``: they merge into
    one variable of half-width ``t_q + Σ_k |w_ik| (t_b + t_c) + |w·l̂| t_s`` (+ the platform
    joint terms ``Σ_k |ŵ_ik| (t_a + t_d)`` when the joint is not shared). A platform joint
    shared by several struts keeps one merged variable per coordinate (``δa + d``).
    """
    rows = check_target(target)
    check_instance(tolerances, "tolerances", Tolerances)
    p, R, _ = as_poses(positions, rotations)
    lg = legs(design, p, R)
    return reduced_from_legs(design, lg, R, inverse_jacobian(lg.J), tolerances, rows)


def _widths(rule, tol: Tolerances, kinds, groups=None) -> FloatArray:
    """Summed half-widths of the design's ``kinds`` that follow ``rule`` (per strut, or per
    shared joint ``groups``: the largest over its struts)."""
    t: Any = 0.0
    for kind in kinds:
        if kind.rule is rule:
            arr = getattr(tol, kind.field)
            t = t + (arr if groups is None else arr[groups].max(axis=0))
    return t


def reduced_from_legs(design: Design, lg: Legs, R: FloatArray, inverse, tolerances: Tolerances,
                      rows: slice, with_sources: bool = False) -> ReducedErrors:
    """:func:`reduced_error_matrices` from legs already computed, with ``inverse`` the result
    of ``inverse_jacobian(lg.J)``; ``with_sources`` also keeps what :meth:`ReducedErrors.expand`
    and :meth:`ReducedErrors.value` need (K, the rows of J⁻¹, the model error)."""
    Jinv, cond, singular = inverse
    w = lg.w
    wh = in_platform_frame(R, w)
    kinds = design.source_kinds
    layout = merged_layout(design)
    width: Any = 0.0
    cols = [Jinv[:, rows, :]]
    for rule in RULES:
        t = _widths(rule, tolerances, kinds)
        if isinstance(t, float):
            continue
        c = np.abs(rule.coefficient(design, w, wh))
        if rule.side == "strut":
            width = width + (np.einsum("nik,ik->ni", c, t) if rule.per_coordinate else c * t)
        elif layout.single:
            idx = np.array(layout.single)
            width = np.array(width, copy=True)
            width[:, idx] += np.einsum("nik,ik->ni", c[:, idx], t[idx])
    widths = [width]
    shared_t = []
    for g in layout.shared:
        # each source of the shared joint takes the larger of its struts' tolerances
        tj = _widths(PLATFORM_RULE, tolerances, kinds, list(g))
        shared_t.append(tj)
        Jg = Jinv[:, rows][:, :, list(g)]
        for k in range(3):
            col = np.einsum("nrs,ns->nr", Jg, -wh[:, list(g), k])
            cols.append(col[..., None])
            widths.append(np.full((w.shape[0], 1), tj[k]))
    G = np.concatenate(cols, axis=-1)
    t = np.concatenate(widths, axis=-1)
    unassembled = (lg.solved_flags & NO_REAL_ROOT) != 0
    extra: dict[str, Any] = {}
    if with_sources:
        K, C = _loop_matrix(design, w, wh)
        extra = dict(merged=layout.merged, K=K, Jinv_rows=Jinv[:, rows],
                     t_sources=source_widths(design, tolerances),
                     model_error=_solve_error(lg.J, Jinv, _box_bounds(width, wh, layout.shared,
                                                                      shared_t), rows),
                     source_signs=_source_signs(design, C, layout.merged))
    return ReducedErrors(G, t, cond, singular | unassembled, unassembled,
                         len(design.error_sources), layout.planes, **extra)

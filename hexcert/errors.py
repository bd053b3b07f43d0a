"""Error sources, tolerances, and the first-order error model ``δΠ = J⁻¹ K x``.

Closing the loop of strut *i* with every part displaced (first paper, eq. 5-7 and 14-16) and
keeping first-order terms gives, with ``J`` the Jacobian (eq. 10 / 17) and ``ŵ_i = Rᵀ w_i``::

    Gough-Stewart:  J δΠ = δq + wᵀ(δb + c) - ŵᵀ(δa + d)              (eq. 6-7)
    guideway:       J δΠ = δq + (w·l̂) δs + wᵀc - ŵᵀ(δa + d)          (eq. 15-16)

one row per strut; ``l̂_i`` is the unit rail direction. Stacking every source into ``x`` gives
``J δΠ = K x`` and ``G = (J⁻¹ K)[rows]`` for the position (rows 0-2) or orientation (rows 3-5)
error. Signs follow the physical displacements of ``design.md``: ``dq[i]`` strut *i* longer by
x; ``ds[i]`` slider *i* moved x towards ``rail_end``; ``db[i].y``, ``c[i].y`` the base joint
(position, centre) moved +x along base y; ``da[j].y``, ``d[j].y`` the platform joint moved +x
along platform y. Coincident platform joints (a 6-3 design) carry one ``da[j]``, ``d[j]`` per
physical joint *j*, feeding each strut that shares it. A guideway design has no ``db`` (the
slider's displacement along its rail is ``ds``, across it the joint centre ``c``), a
Gough-Stewart platform no ``ds``: those tolerance fields are not sources of that design.

Variable counts: 78 for a 6-6 Gough-Stewart platform, 66 for the guideway design, 60 for the
6-3 design. Every per-strut source enters through column *i* of ``J⁻¹`` only, so all of them
merge into one variable per strut (:func:`reduced_error_matrices`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ._checks import as_array, as_poses
from .bounds.problem import BoxQP
from .designs.base import NO_REAL_ROOT
from .kinematics import SINGULAR_COND, legs

TARGETS = {"position": slice(0, 3), "orientation": slice(3, 6)}
AXES = "xyz"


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

    Each field is a scalar, a per-strut ``(6,)`` array, or (joints) a per-coordinate ``(3,)`` or
    ``(6, 3)`` array. Base joint tolerances are in the base frame, platform joint tolerances in
    the platform frame; ``strut_length`` (δq) and ``slider`` (δs) are lengths. For a physical
    joint shared by two struts (6-3) the larger of the two struts' tolerances is used.
    """

    strut_length: object = 0.0
    slider: object = 0.0
    base_joint: object = 0.0
    base_joint_centre: object = 0.0
    platform_joint: object = 0.0
    platform_joint_centre: object = 0.0

    def __post_init__(self):
        for f in fields(self):
            per_coord = f.name not in ("strut_length", "slider")
            arr = _tolerance_array(getattr(self, f.name), f.name, per_coord)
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


def error_sources(design) -> list[tuple[str, str, int, int]]:
    """The error variables of ``design``: ``(label, field, strut or joint, axis)``, in order.

    ``axis`` is -1 for a scalar source. Order: dq, ds, db, c, da, d (each by strut / joint and
    coordinate), as the paper stacks them.
    """
    out = [(f"dq[{i}]", "strut_length", i, -1) for i in range(6)]
    slider = design.actuator_kind == "slider"
    if slider:
        out += [(f"ds[{i}]", "slider", i, -1) for i in range(6)]
    base = [("c", "base_joint_centre")] if slider else [("db", "base_joint"),
                                                        ("c", "base_joint_centre")]
    for sym, field in base:
        out += [(f"{sym}[{i}].{AXES[k]}", field, i, k) for i in range(6) for k in range(3)]
    groups = design.platform_joint_groups
    for sym, field in (("da", "platform_joint"), ("d", "platform_joint_centre")):
        out += [(f"{sym}[{j}].{AXES[k]}", field, j, k) for j in range(len(groups))
                for k in range(3)]
    return out


def source_widths(design, tolerances: Tolerances) -> np.ndarray:
    """Half-widths ``t`` in the order of :func:`error_sources`."""
    if not isinstance(tolerances, Tolerances):
        raise ValueError(f"tolerances: expected a Tolerances, got {type(tolerances).__name__}")
    groups = design.platform_joint_groups
    t = []
    for _, field, i, k in error_sources(design):
        arr = getattr(tolerances, field)
        if field.startswith("platform"):
            t.append(max(arr[s, k] for s in groups[i]))
        else:
            t.append(arr[i] if k < 0 else arr[i, k])
    return np.array(t, dtype=float)


def loop_matrix(design, w: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``K`` of ``J δΠ = K x`` for strut directions ``w`` ``(N, 6, 3)``, shape ``(N, 6, n)``."""
    wh = np.einsum("nji,nkj->nki", R, w)  # ŵ_i = Rᵀ w_i, the strut in the platform frame
    groups = design.platform_joint_groups
    if design.actuator_kind == "slider":
        rails = design.rails / np.linalg.norm(design.rails, axis=1, keepdims=True)
    sources = error_sources(design)
    K = np.zeros((w.shape[0], 6, len(sources)))
    for col, (_, field, i, k) in enumerate(sources):
        if field == "strut_length":
            K[:, i, col] = 1.0
        elif field == "slider":
            K[:, i, col] = w[:, i] @ rails[i]
        elif field in ("base_joint", "base_joint_centre"):
            K[:, i, col] = w[:, i, k]
        else:
            for s in groups[i]:
                K[:, s, col] = -wh[:, s, k]
    return K


@dataclass(frozen=True)
class ErrorMatrices:
    """``G`` for a batch of poses, with the conditioning of ``J``."""

    G: np.ndarray  # (N, 3, n); NaN where singular
    t: np.ndarray  # (n,)
    labels: tuple
    cond: np.ndarray  # (N,)
    singular: np.ndarray  # (N,)
    unassembled: np.ndarray  # (N,) poses the robot cannot be assembled in (no slider root)
    model_error: np.ndarray  # (N,) bound on the error of G from solving with J (solve_error)


def check_target(target: str) -> slice:
    if target not in TARGETS:
        raise ValueError(f"target: expected 'position' or 'orientation', got {target!r}")
    return TARGETS[target]


def inverse_jacobian(J: np.ndarray):
    """``J⁻¹`` batched, with cond(J); singular rows (cond > SINGULAR_COND) come back NaN."""
    finite = np.isfinite(J).all(axis=(1, 2))
    cond = np.full(J.shape[0], np.inf)
    if finite.any():
        cond[finite] = np.linalg.cond(J[finite])
    singular = ~(cond < SINGULAR_COND)
    Jinv = np.full(J.shape, np.nan)
    if (~singular).any():
        Jinv[~singular] = np.linalg.inv(J[~singular])
    return Jinv, cond, singular


def solve_error(J: np.ndarray, Jinv: np.ndarray, K: np.ndarray, t: np.ndarray,
                rows=slice(0, 6)) -> np.ndarray:
    """Bound on ``|‖G x‖ - ‖G* x‖|`` over the box for ``G = Jinv[rows] K`` as computed, against
    ``G* = J⁻¹[rows] K`` with the exact inverse, ``(N,)`` (inf where it cannot be bounded).

    With ``J Jinv = I + E``, ``J⁻¹ - Jinv = -Jinv E (I + E)⁻¹``, so
    ``‖J⁻¹ - Jinv‖ ≤ ‖Jinv‖ ‖E‖ / (1 - ‖E‖)``; ``‖E‖`` is the computed residual plus its own
    rounding ``γ₆ ‖|J||Jinv|‖``. Over the box ``|(K x)_i| ≤ T_i = Σ_j |K_ij| t_j``, and the
    product ``Jinv[rows] (K x)`` rounds by at most ``γ₆ ‖|Jinv[rows]| T‖``.
    """
    eps = np.finfo(float).eps
    gamma = 8 * J.shape[-1] * eps
    E = J @ Jinv - np.eye(J.shape[-1])
    e = np.linalg.norm(E, axis=(1, 2)) + gamma * np.linalg.norm(np.abs(J) @ np.abs(Jinv),
                                                                axis=(1, 2))
    nJi = np.linalg.norm(Jinv, axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(e < 0.5, nJi * e / (1 - e), np.inf)
    T = np.einsum("nik,k->ni", np.abs(K), t)
    rounding = gamma * np.linalg.norm(np.einsum("nri,ni->nr", np.abs(Jinv[:, rows]), T), axis=1)
    return (delta * np.linalg.norm(T, axis=1) + rounding) * (1 + gamma)


def error_matrices(design, positions, rotations, tolerances, target="position") -> ErrorMatrices:
    """``G = (J⁻¹ K)[rows]`` for a batch of poses (eq. 21), every source its own column."""
    rows = check_target(target)
    p, R, _ = as_poses(positions, rotations)
    lg = legs(design, p, R)
    Jinv, cond, singular = inverse_jacobian(lg.J)
    K = loop_matrix(design, lg.w, R)
    G = np.einsum("nij,njk->nik", Jinv[:, rows], K)
    labels = tuple(s[0] for s in error_sources(design))
    t = source_widths(design, tolerances)
    return ErrorMatrices(G, t, labels, cond, singular, (lg.flags & NO_REAL_ROOT) != 0,
                         solve_error(lg.J, Jinv, K, t, rows))


def error_problem(design, position, rotation, tolerances, target="position") -> BoxQP:
    """The worst-case problem ``max ‖G x‖ s.t. |x| ≤ t`` at one pose (eq. 21-22).

    ``G`` is computed to about ``cond(J)·eps`` relative accuracy; ``.cond`` reports cond(J) and
    ``.model_error`` bounds the effect on ``‖G x‖`` (:func:`solve_error`), so that certificates
    hold for the exact first-order model.
    At a singular pose the problem says so (``singular``); a pose in which the robot cannot be
    assembled at all (a slider with no real root) raises ``ValueError``. Actuator ranges and
    joint cones are not checked here: the first-order model holds at any assembled pose.
    """
    p = as_array(position, "position", (3,))
    R = as_array(rotation, "rotation", (3, 3))
    em = error_matrices(design, p, R, tolerances, target)
    if em.unassembled[0]:
        raise ValueError("position, rotation: the robot cannot be assembled at this pose "
                         "(a slider has no real root)")
    if em.singular[0]:
        return BoxQP.singular_pose(em.t, em.labels, float(em.cond[0]), em.G.shape[1])
    return BoxQP(em.G[0], em.t, em.labels, cond=float(em.cond[0]),
                 model_error=float(em.model_error[0]))


@dataclass(frozen=True)
class ReducedErrors:
    """One merged variable per strut (and per shared platform joint coordinate), batched.

    ``G`` ``(N, 3, m)`` has unit-free columns of ``J⁻¹`` (and, for shared joints, their
    combinations); ``t`` ``(N, m)`` are the merged half-widths ``Σ |coefficient| t_j``.
    """

    G: np.ndarray
    t: np.ndarray
    cond: np.ndarray
    singular: np.ndarray
    unassembled: np.ndarray
    n_variables: int


def reduced_error_matrices(design, positions, rotations, tolerances,
                           target="position") -> ReducedErrors:
    """The exact structural presolve of :func:`error_matrices`, batched over poses.

    Every per-strut source of strut *i* is a multiple of column *i* of ``J⁻¹``: they merge into
    one variable of half-width ``t_q + Σ_k |w_ik| (t_b + t_c) + |w·l̂| t_s`` (+ the platform
    joint terms ``Σ_k |ŵ_ik| (t_a + t_d)`` when the joint is not shared). A platform joint
    shared by several struts keeps one merged variable per coordinate (``δa + d``).
    """
    rows = check_target(target)
    p, R, _ = as_poses(positions, rotations)
    lg = legs(design, p, R)
    return reduced_from_legs(design, lg, R, inverse_jacobian(lg.J), tolerances, rows)


def reduced_from_legs(design, lg, R, inverse, tolerances, rows) -> ReducedErrors:
    """:func:`reduced_error_matrices` from legs already computed, with ``inverse`` the result
    of ``inverse_jacobian(lg.J)``."""
    Jinv, cond, singular = inverse
    w = lg.w
    wh = np.einsum("nji,nkj->nki", R, w)  # ŵ_i = Rᵀ w_i
    tol = tolerances
    groups = design.platform_joint_groups
    width = tol.strut_length + np.einsum("nik,ik->ni", np.abs(w), _base_widths(design, tol))
    if design.actuator_kind == "slider":
        rails = design.rails / np.linalg.norm(design.rails, axis=1, keepdims=True)
        width = width + np.abs(np.einsum("nik,ik->ni", w, rails)) * tol.slider
    plat = tol.platform_joint + tol.platform_joint_centre  # (6, 3)
    cols, widths = [Jinv[:, rows, :]], [width]
    shared = [g for g in groups if len(g) > 1]
    single = [g[0] for g in groups if len(g) == 1]
    if single:
        idx = np.array(single)
        widths[0] = widths[0].copy()
        widths[0][:, idx] += np.einsum("nik,ik->ni", np.abs(wh[:, idx]), plat[idx])
    for g in shared:
        # each source of the shared joint takes the larger of its struts' tolerances
        tj = tol.platform_joint[g].max(axis=0) + tol.platform_joint_centre[g].max(axis=0)
        for k in range(3):
            col = -np.einsum("nrs,ns->nr", Jinv[:, rows][:, :, g], wh[:, g, k])
            cols.append(col[..., None])
            widths.append(np.full((w.shape[0], 1), tj[k]))
    G = np.concatenate(cols, axis=-1)
    t = np.concatenate(widths, axis=-1)
    return ReducedErrors(G, t, cond, singular | ((lg.flags & NO_REAL_ROOT) != 0),
                         (lg.flags & NO_REAL_ROOT) != 0, len(error_sources(design)))


def _base_widths(design, tol: Tolerances) -> np.ndarray:
    if design.actuator_kind == "slider":
        return tol.base_joint_centre
    return tol.base_joint + tol.base_joint_centre

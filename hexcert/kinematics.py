"""Batched inverse kinematics, Jacobian and forward kinematics of every design.

Symbols (first paper, eq. 1-3, 10, 17): ``A_i = p + R a_i``; ``B_i`` the base-side joint; strut
``q_i w_i = A_i - B_i`` with ``‖w_i‖ = 1``; Jacobian rows ``J_i = [w_iᵀ, (R a_i × w_i)ᵀ]``, so that a
pose change ``δΠ = [δr; δΩ]`` (``R ← exp([δΩ]×) R``) moves strut *i* along itself by ``J_i δΠ``.
The actuator (strut length, or rail parameter s) changes by ``S_i J_i δΠ`` with ``S_i = 1`` for a
strut and ``1 / (w_i·L_i)`` for a slider (eq. 15).

Forward kinematics is Newton's method on SE(3): solve ``J δΠ = q - q(g)`` for the struts' closure
error and update ``p ← p + δr``, ``R ← exp([δΩ]×) R``, with step halving when the residual grows.
``method="incremental"`` is the second paper's rod-increment scheme (eq. 13): the rods are driven
open-loop towards their targets in steps of at most ``τ``, each step solving the linearised
equations once; its error is of the order of ``τ``.

>>> from hexcert import designs
>>> d = designs.load("wang-xu-6-3")
>>> round(float(d.inverse_kinematics([0, 0, 2], np.eye(3)).actuators[0]), 5)
2.35285
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._checks import as_array, as_poses, as_scalar, check_option, unbatch
from .flags import BASE_JOINT_CONE, PLATFORM_JOINT_CONE, spell
from .geometry import jacobian_rows, platform_in_base, struts
from .rotations import exp_so3

if TYPE_CHECKING:
    from .designs.base import Design

__all__ = ["FKResult", "IKResult", "Legs", "SINGULAR_COND", "forward_kinematics",
           "inverse_kinematics", "jacobian", "jacobian_rows", "legs", "struts"]

FloatArray = NDArray[np.float64]

#: Jacobians with a condition number above this are treated as singular.
SINGULAR_COND = 1e12

FK_METHODS = ("newton", "incremental")
"""Forward kinematics: Newton on SE(3), or the second paper's rod-increment scheme."""


@dataclass(frozen=True)
class Legs:
    """Geometry of the six legs for a batch of poses (all arrays with a leading N)."""

    A: FloatArray
    """``(N, 6, 3)`` platform joints in the base frame."""
    B: FloatArray
    """``(N, 6, 3)`` base-side joints."""
    Ra: FloatArray
    """``(N, 6, 3)`` ``R a_i``."""
    q: FloatArray
    """``(N, 6)`` strut lengths ``‖A_i - B_i‖``."""
    w: FloatArray
    """``(N, 6, 3)`` unit strut directions from ``B_i`` to ``A_i``."""
    actuators: FloatArray
    """``(N, 6)`` actuator values."""
    solved_flags: NDArray[np.int_]
    """``(N,)`` the design's own reason bits (``design.solve_legs``: actuator range, no real
    root), without the joint cones."""
    J: FloatArray
    """``(N, 6, 6)`` the Jacobian; ``(N, 0, 0)`` when not asked for."""
    design: Design | None = field(default=None, repr=False, compare=False)
    """The design, for the joint-cone test of :attr:`flags`."""
    R: FloatArray | None = field(default=None, repr=False, compare=False)
    """``(N, 3, 3)`` the rotations, for the joint-cone test of :attr:`flags`."""

    @cached_property
    def flags(self) -> NDArray[np.int_]:
        """``(N,)`` every reason bit (:mod:`hexcert.flags`): :attr:`solved_flags` and the joint
        cones (:func:`joint_cone_flags`), computed on first use: certification needs only
        ``NO_REAL_ROOT`` of :attr:`solved_flags`, and the cone test is about 5% of the
        exact Gough-Stewart path's time."""
        if self.design is None or self.R is None:
            return self.solved_flags
        return self.solved_flags | joint_cone_flags(self.design, self.w, self.R)

    def take(self, idx: NDArray[np.int_] | slice) -> Legs:
        """The legs of the poses ``idx`` (views where it is a slice)."""
        return Legs(self.A[idx], self.B[idx], self.Ra[idx], self.q[idx], self.w[idx],
                    self.actuators[idx], self.solved_flags[idx], self.J[idx], self.design,
                    None if self.R is None else self.R[idx])

    @classmethod
    def join(cls, parts: list[Legs]) -> Legs:
        """The legs of consecutive batches as one."""
        if len(parts) == 1:
            return parts[0]

        def cat(name):
            return np.concatenate([getattr(x, name) for x in parts])
        Rs = [x.R for x in parts if x.R is not None]
        return cls(cat("A"), cat("B"), cat("Ra"), cat("q"), cat("w"), cat("actuators"),
                   cat("solved_flags"), cat("J"), parts[0].design,
                   np.concatenate(Rs) if len(Rs) == len(parts) else None)


def legs(design: Design, p: FloatArray, R: FloatArray, branch: str | None = None,
         jacobian: bool = True) -> Legs:
    """Leg geometry of ``design`` at checked, batched poses ``p`` ``(N, 3)``, ``R`` ``(N, 3, 3)``;
    ``J`` is empty unless ``jacobian``; the joint cones are tested when ``flags`` is first read."""
    Ra = platform_in_base(R, design.platform_joints)
    A = p[:, None, :] + Ra
    sol = design.solve_legs(A, branch)
    q, w = struts(A, sol.base)
    J = jacobian_rows(Ra, w) if jacobian else np.empty((p.shape[0], 0, 0))
    return Legs(A, sol.base, Ra, q, w, sol.actuators, sol.flags, J, design, R)


def joint_cone_flags(design: Design, w: FloatArray, R: FloatArray) -> NDArray[Any]:
    """Flags of poses where a strut leaves its joint cone γ about the joint axes
    (``design.joint_axis_vectors``: base axes in the base frame, platform axes in the platform
    frame)."""
    if design.joint_cone_deg is None:
        return np.zeros(w.shape[0], dtype=int)
    cos_g = np.cos(np.radians(design.joint_cone_deg))
    base_axes, plat_axes = design.joint_axis_vectors
    with np.errstate(invalid="ignore"):
        base = ~(np.einsum("nki,ki->nk", w, base_axes) >= cos_g - 1e-12)
        plat_world = np.einsum("nij,kj->nki", R, plat_axes)
        plat = ~(np.einsum("nki,nki->nk", w, plat_world) >= cos_g - 1e-12)
    return (np.where(base.any(axis=1), BASE_JOINT_CONE, 0)
            | np.where(plat.any(axis=1), PLATFORM_JOINT_CONE, 0))


@dataclass(frozen=True)
class IKResult:
    """Inverse kinematics of a batch: ``actuators`` ``(N, 6)``, ``reachable`` ``(N,)``.

    ``flags`` holds the reasons a pose is not reachable as bits of :mod:`hexcert.flags`
    (``LENGTH_RANGE``, ``SLIDER_RANGE``, ``NO_REAL_ROOT``, joint cones); ``reasons`` spells them
    out. Actuators are NaN where no real root exists.
    """

    actuators: np.ndarray
    reachable: np.ndarray
    flags: np.ndarray

    @property
    def reasons(self):
        """Why each pose is unreachable: ``""`` or reasons joined by ``"; "``."""
        if np.ndim(self.flags) == 0:
            return spell(self.flags)
        return np.array([spell(f) for f in self.flags], dtype=object)


def inverse_kinematics(design: Design, positions, rotations,
                       branch: str | None = None) -> IKResult:
    """Actuators of ``design`` for tool poses; never raises for an unreachable pose (eq. 1-2)."""
    p, R, single = as_poses(positions, rotations)
    lg = legs(design, p, R, branch, jacobian=False)
    return IKResult(unbatch(lg.actuators, single), unbatch(lg.flags == 0, single),
                    unbatch(lg.flags, single))


def jacobian(design: Design, positions, rotations) -> FloatArray:
    """``J`` with rows ``[w_iᵀ, (R a_i × w_i)ᵀ]`` (eq. 10 / 17), ``(N, 6, 6)`` or ``(6, 6)``."""
    p, R, single = as_poses(positions, rotations)
    return unbatch(legs(design, p, R).J, single)


@dataclass(frozen=True)
class FKResult:
    """Forward kinematics of a batch.

    ``residual`` is the largest strut closure error ``|‖A_i - B_i‖ - q_i|`` (length units) at the
    returned pose; ``converged`` says it is below the tolerance.
    """

    position: np.ndarray
    rotation: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


@dataclass(frozen=True)
class NewtonOptions:
    """Options of Newton's method; ``tol=None`` is ``1e-13 × max(1, design.size)``."""

    tol: float | None = None
    max_iter: int = 50
    max_halvings: int = 12


def _closure(design, p, R, B, q):
    """Closure error ``‖A_i - B_i‖ - q_i`` and the Jacobian at poses ``(p, R)``."""
    Ra = platform_in_base(R, design.platform_joints)
    length, w = struts(p[:, None, :] + Ra, B)
    return length - q, jacobian_rows(Ra, w)


def _solve(J: np.ndarray, rhs: np.ndarray):
    """Batched ``J x = rhs``; rows whose ``J`` is singular or non-finite come back NaN."""
    x = np.full(rhs.shape, np.nan)
    finite = np.isfinite(J).all(axis=(1, 2)) & np.isfinite(rhs).all(axis=1)
    ok = np.zeros(J.shape[0], dtype=bool)
    if finite.any():
        ok[finite] = np.linalg.cond(J[finite]) < SINGULAR_COND
    if ok.any():
        x[ok] = np.linalg.solve(J[ok], rhs[ok][..., None])[..., 0]
    return x


def _initial(design, initial, n: int):
    if initial is None:
        p0, R0 = design.nominal_pose()
    else:
        try:
            p0, R0 = initial
        except (TypeError, ValueError) as exc:
            raise ValueError("initial: expected a pair (position, rotation)") from exc
    p0, R0, _ = as_poses(p0, R0)
    if p0.shape[0] == 1:
        p0, R0 = np.repeat(p0, n, 0), np.repeat(R0, n, 0)
    if p0.shape[0] != n:
        raise ValueError(f"initial: expected 1 or {n} poses, got {p0.shape[0]}")
    return p0.copy(), R0.copy()


def forward_kinematics(design: Design, actuators, initial=None, method: str = "newton",
                       tol: float | None = None, max_iter: int | None = None,
                       tau: float = 0.01) -> FKResult:
    """Pose of ``design`` for ``actuators``, from ``initial = (p0, R0)``.

    Parameters
    ----------
    design : Design
        The hexapod.
    actuators : array_like, shape (N, 6) or (6,)
        Strut lengths, or rail parameters s of a guideway design.
    initial : (position, rotation), optional
        Start pose, one or N of them; the design's nominal pose when omitted.
    method : {"newton", "incremental"}
        Newton on SE(3) (default), or the second paper's rod-increment scheme (eq. 13), kept as
        a baseline: open-loop steps of at most ``tau``, stopping when the rods reach their
        targets; its error is of the order of ``tau``.
    tol : float, optional
        Closure residual accepted (length units); default ``1e-13·max(1, design.size)``.
    max_iter : int, optional
        Newton iterations (default 50), or increments.
    tau : float
        Rod increment of ``"incremental"``.

    Returns
    -------
    FKResult
        ``position``, ``rotation``, ``converged``, ``iterations``, ``residual``, unbatched for
        a single ``(6,)`` input. Lengths no pose can have do not raise: such rows come back with
        ``converged=False``.

    Raises
    ------
    ValueError
        Actuators of the wrong shape or not finite, a bad ``initial``, ``tol`` or ``tau``.
    TypeError, ValueError
        ``method`` not a string, or not one of the two.
    """
    act = as_array(actuators, "actuators")
    single = act.ndim == 1
    act = np.atleast_2d(act)
    if act.ndim != 2 or act.shape[1] != 6:
        raise ValueError(f"actuators: expected shape (N, 6) or (6,), got {np.shape(actuators)}")
    opts = NewtonOptions()
    tol = opts.tol if tol is None else as_scalar(tol, "tol", positive=True)
    tol = 1e-13 * max(1.0, design.size) if tol is None else tol
    p, R = _initial(design, initial, act.shape[0])
    B, q = design.base_from_actuators(act)
    B = np.broadcast_to(B, act.shape + (3,))
    check_option(method, "method", FK_METHODS)
    if method == "newton":
        max_iter = opts.max_iter if max_iter is None else int(max_iter)
        res = _newton(design, p, R, B, q, tol, max_iter, opts.max_halvings)
    else:
        tau = as_scalar(tau, "tau", positive=True)
        res = _incremental(design, p, R, B, q, act, tau, tol, max_iter)
    return FKResult(*(unbatch(v, single) for v in res))


def _newton(design, p, R, B, q, tol, max_iter, max_halvings):
    n = p.shape[0]
    f, J = _closure(design, p, R, B, q)
    err = np.abs(f).max(axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    iters = np.zeros(n, dtype=int)
    active = err > tol
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        step = _solve(J[idx], -f[idx])
        failed = ~np.isfinite(step).all(axis=1)
        active[idx[failed]] = False
        idx, step = idx[~failed], step[~failed]
        iters[idx] += 1
        scale = np.ones(idx.size)
        pending = np.ones(idx.size, dtype=bool)
        new_p, new_R = p[idx].copy(), R[idx].copy()
        new_f, new_J = f[idx].copy(), J[idx].copy()
        for _ in range(max_halvings + 1):
            k = np.flatnonzero(pending)
            if k.size == 0:
                break
            s = scale[k, None] * step[k]
            tp = p[idx[k]] + s[:, :3]
            tR = exp_so3(s[:, 3:]) @ R[idx[k]]
            tf, tJ = _closure(design, tp, tR, B[idx[k]], q[idx[k]])
            terr = np.abs(tf).max(axis=1)
            better = np.isfinite(terr) & (terr < err[idx[k]])
            accept = k[better]
            new_p[accept], new_R[accept] = tp[better], tR[better]
            new_f[accept], new_J[accept] = tf[better], tJ[better]
            pending[accept] = False
            scale[k[~better]] *= 0.5
        stuck = pending  # no step size reduced the residual: a local minimum or a singularity
        p[idx], R[idx], f[idx], J[idx] = new_p, new_R, new_f, new_J
        err[idx] = np.where(stuck, err[idx], np.abs(new_f).max(axis=1))
        active[idx[stuck]] = False
        active[idx] &= err[idx] > tol
    return p, R, err <= tol, iters, err


def _incremental(design, p, R, B, q, act, tau, tol, max_iter):
    """Second paper, eq. (13): open-loop rod increments ``τ_i = clip(l*_i - l_i, ±τ)``."""
    n = p.shape[0]
    # The rods' planned path starts at the initial pose's actuators and ends at the targets.
    start = legs(design, p, R, jacobian=False).actuators
    planned = np.where(np.isfinite(start), start, act)
    steps = int(np.ceil(np.nanmax(np.abs(act - planned)) / tau)) if n else 0
    if max_iter is not None:
        steps = min(steps, int(max_iter))
    iters = np.zeros(n, dtype=int)
    for _ in range(steps):
        inc = np.clip(act - planned, -tau, tau)
        moving = np.abs(inc).max(axis=1) > 0
        if not moving.any():
            break
        lg = legs(design, p, R)
        S = design.actuator_scale(lg.w, lg.B)
        dpi = _solve(S[..., None] * lg.J, inc)
        ok = moving & np.isfinite(dpi).all(axis=1)
        p[ok] += dpi[ok, :3]
        R[ok] = exp_so3(dpi[ok, 3:]) @ R[ok]
        planned[ok] += inc[ok]
        iters[ok] += 1
    f, _ = _closure(design, p, R, B, q)
    err = np.abs(f).max(axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    return p, R, err <= tol, iters, err

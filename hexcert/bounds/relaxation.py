"""Upper bound: the Shor SDP relaxation, solved in a small form, verified in numpy.

The Shor relaxation of ``max ‖Ĝσ‖²`` (``Ĝ = G diag(t)``, σ in the unit box) is
``max ⟨ĜᵀĜ, X⟩, X ⪰ 0, X_jj ≤ 1``; its dual is ``min Σ μ_j s.t. Diag(μ) ⪰ ĜᵀĜ``. Since ĜᵀĜ has
rank r ≤ 6, by a Schur complement ``Diag(μ) ⪰ ĜᵀĜ ⇔ Ĝ Diag(ν) Ĝᵀ ⪯ I`` with ``ν_j = 1/μ_j``, so
the same optimal value is

    min Σ_j 1/ν_j   s.t.   I - Σ_j ν_j ĝ_j ĝ_jᵀ ⪰ 0,   ν ≥ 0,

whose only PSD cone is r × r. The data ``vec(ĝ_j ĝ_jᵀ)`` enter affinely, as one cvxpy Parameter:
the problem is compiled once per size (DPP) and re-solved with new data by Clarabel.

**Certificate.** For any ``u > 0`` and any σ in the box, by Cauchy-Schwarz

    ‖Ĝσ‖² = ‖Σ (√u_j ĝ_j)(σ_j/√u_j)‖² ≤ λ_max(Ĝ Diag(u) Ĝᵀ) · Σ_j 1/u_j,

so the solver's ν (whatever its accuracy) yields a bound computed in numpy, padded for rounding.
It is the optimal SDP value when ν is optimal. Columns below ``tiny_rtol`` of the largest are
left out of the solve and added back by the triangle inequality.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

EPS = np.finfo(float).eps


@dataclass(frozen=True)
class RelaxationOptions:
    """Solver settings of the SDP bound."""

    tiny_rtol: float = 1e-9
    max_iter: int = 200
    tol_gap: float = 1e-9


@dataclass(frozen=True)
class RelaxationResult:
    """``upper`` bounds ``max ‖Ĝσ‖`` (not squared); ``Y`` (r × r) is the relaxation's
    ``Ĝ X Ĝᵀ`` for rounding; ``solver_status`` is Clarabel's word, ``status`` ours:
    ``"certified"`` (verified from the solver's answer) or ``"fallback"`` (cheap bound only)."""

    upper: float
    status: str
    solver_status: str
    solver_value: float
    Y: np.ndarray | None


_CACHE: dict = {}


def _compiled(r: int, n: int):
    """The parametrised problem for size (r, n), built once (cvxpy DPP)."""
    key = (r, n)
    if key not in _CACHE:
        import cvxpy as cp

        W = cp.Parameter((r * r, n))
        nu = cp.Variable(n, nonneg=True)
        S = cp.Variable((r, r), PSD=True)
        eq = S == np.eye(r) - cp.reshape(W @ nu, (r, r), order="F")
        prob = cp.Problem(cp.Minimize(cp.sum(cp.inv_pos(nu))), [eq])
        _CACHE[key] = (prob, W, nu, eq)
    return _CACHE[key]


def cheap_bound(Gh: np.ndarray) -> float:
    """A valid bound on ``max ‖Ĝσ‖`` without a solver: ``min(Σ‖ĝ_j‖, √(m·λ_max(ĜĜᵀ)))``."""
    m = Gh.shape[1]
    tri = np.linalg.norm(Gh, axis=0).sum() * (1 + 4 * (m + 3) * EPS)
    M = Gh @ Gh.T
    lam = np.linalg.eigvalsh(M).max() + 4 * (m + 3) * EPS * np.trace(M)
    return float(min(tri, np.sqrt(max(lam, 0.0) * m) * (1 + 4 * EPS)))


def certified_bound(Gh: np.ndarray, u: np.ndarray) -> float:
    """``sqrt(λ_max(Ĝ Diag(u) Ĝᵀ) Σ 1/u_j)``, padded for floating-point rounding (u > 0)."""
    m = Gh.shape[1]
    M = (Gh * u) @ Gh.T
    M = (M + M.T) / 2
    lam = np.linalg.eigvalsh(M).max() + 8 * (m + 3) * EPS * np.trace(M)
    s = np.sum(1.0 / u) * (1 + 4 * (m + 2) * EPS)
    return float(np.sqrt(max(lam, 0.0) * s) * (1 + 4 * EPS))


def sdp_bound(Gh: np.ndarray, options: RelaxationOptions = RelaxationOptions()) -> RelaxationResult:
    """Certified upper bound on ``max ‖Ĝσ‖`` over σ ∈ [-1, 1]ᵐ from the SDP relaxation."""
    r, m = Gh.shape
    norms = np.linalg.norm(Gh, axis=0)
    if m == 0 or norms.max() == 0:
        return RelaxationResult(0.0, "certified", "trivial", 0.0, np.zeros((r, r)))
    big = norms > options.tiny_rtol * norms.max()
    tiny = float(norms[~big].sum()) * (1 + 4 * m * EPS)
    H = Gh[:, big]
    scale = float(norms.max())
    Hs = H / scale
    fallback = cheap_bound(Gh)
    prob, W, nu, eq = _compiled(r, H.shape[1])
    W.value = np.einsum("ik,jk->ijk", Hs, Hs).reshape(r * r, -1, order="F")
    try:
        import cvxpy as cp

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL, max_iter=options.max_iter,
                       tol_gap_abs=options.tol_gap, tol_gap_rel=options.tol_gap)
        solver_status = str(prob.status)
        value = nu.value
    except Exception as exc:  # any solver failure leaves the cheap bound
        return RelaxationResult(fallback, "fallback", f"error: {type(exc).__name__}",
                                float("nan"), None)
    if value is None or not np.all(np.isfinite(value)):
        return RelaxationResult(fallback, "fallback", solver_status, float("nan"), None)
    u = np.maximum(np.asarray(value, dtype=float), 1e-12 * max(float(np.max(value)), 1e-300))
    if not np.any(value > 0):
        return RelaxationResult(fallback, "fallback", solver_status, float("nan"), None)
    upper = certified_bound(Hs, u) * scale + tiny
    Y = None
    if eq.dual_value is not None:
        Y = np.asarray(eq.dual_value, dtype=float).reshape(r, r)
        Y = (Y + Y.T) / 2
        if np.trace(Y) < 0:
            Y = -Y
    # The cheap bound is valid too; it wins on near rank-1 problems.
    return RelaxationResult(float(min(upper, fallback)), "certified", solver_status,
                            float(np.sqrt(max(prob.value, 0.0))) * scale, Y)


def naive_shor(A: np.ndarray, t: np.ndarray) -> float:
    """Baseline: a new cvxpy problem ``max trace(A X), X ⪰ 0, X_jj ≤ t_j²`` (n × n PSD), solved
    by Clarabel; returns the solver's value (not certified). For benchmarks only."""
    import cvxpy as cp

    n = A.shape[0]
    X = cp.Variable((n, n), PSD=True)
    prob = cp.Problem(cp.Maximize(cp.trace(A @ X)), [cp.diag(X) <= t**2])
    prob.solve(solver=cp.CLARABEL)
    return float(np.sqrt(max(prob.value, 0.0)))

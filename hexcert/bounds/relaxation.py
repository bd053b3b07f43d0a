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
from dataclasses import dataclass, field, replace

import numpy as np

EPS = np.finfo(float).eps
SOLVERS = ("auto", "clarabel", "interior-point")


@dataclass(frozen=True)
class PrimalDualOptions:
    """Settings of the batched primal-dual method of :func:`sdp_bound_batch`."""

    max_iter: int = 40
    """Iterations at most in the first pass (each a predictor and a corrector step)."""
    tol_gap: float = 1e-10
    """A pose stops once ``(Σ 1/ν_j - lower) / Σ 1/ν_j ≤ tol_gap``, ``lower`` the dual value
    of its Y: the squared bound is then within ``tol_gap`` relative of the SDP optimum."""
    step_fraction: float = 0.99
    """Fraction of the step to the boundary of ``ν > 0, S ≻ 0, Y ≻ 0`` taken."""
    centering_power: float = 3.0
    """Mehrotra's centring ``σ = (μ_aff / μ)^centering_power``."""
    start_margin: float = 0.5
    """The start ``ν_j = c/‖ĥ_j‖`` has ``λ_max(Σ ν_j ĥ_j ĥ_jᵀ) = start_margin``."""
    min_step: float = 1e-12
    """A pose whose step falls below this stops (stalled); its best u so far is kept."""
    retry_step_fractions: tuple = (0.9, 0.7)
    """Poses not converged are solved again from the start with these shorter steps, in turn
    (long steps can jam a pose near the boundary: 0.3 % of the 6-3 map at 0.99)."""
    retry_max_iter: int = 80
    """Iterations at most in each retry."""


@dataclass(frozen=True)
class RelaxationOptions:
    """Solver settings of the SDP bound."""

    tiny_rtol: float = 1e-9
    """Columns with ``‖ĝ_j‖ ≤ tiny_rtol·max_k ‖ĝ_k‖`` leave the solve (triangle inequality)."""
    max_iter: int = 200
    """Clarabel's iteration limit (:func:`sdp_bound`)."""
    tol_gap: float = 1e-9
    """Clarabel's absolute and relative gap tolerances (:func:`sdp_bound`)."""
    batch: PrimalDualOptions = field(default_factory=PrimalDualOptions)
    """The batched method's settings (:func:`sdp_bound_batch`)."""
    solver: str = "auto"
    """Who finds the certificate's weights u: ``"clarabel"`` (cvxpy + Clarabel, one problem at
    a time, :func:`sdp_bound`), ``"interior-point"`` (the batched numpy method,
    :func:`sdp_bound_batch`), or ``"auto"``: Clarabel for a single problem, the batched method
    for a batch. Either way the bound is the numpy certificate, whatever the solver did."""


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


# --- Batched over poses ---------------------------------------------------------------------
#
# ``sdp_bound_batch`` solves the same small dual for N poses at once, in numpy, by a
# primal-dual interior-point method whose linear algebra is r(r+1)/2 × r(r+1)/2 per pose.


@dataclass(frozen=True)
class BatchRelaxationResult:
    """The batched SDP bound of ``N`` poses (see :func:`sdp_bound_batch`)."""

    upper: np.ndarray
    """``(N,)`` certified bounds on ``max ‖Ĝσ‖`` (not squared)."""
    u: np.ndarray
    """``(N, m)`` the weights of the certificate; 0 on the columns left out (``tiny_rtol``),
    whose norms are added to ``upper``; NaN where ``status`` is ``"fallback"``."""
    Y: np.ndarray
    """``(N, r, r)`` PSD, the relaxation's ``Ĝ X Ĝᵀ`` (in Ĝ's own scale: ``tr Y ≈ upper²``)."""
    status: np.ndarray
    """``(N,)`` ``"certified"`` (bound verified from u) or ``"fallback"`` (cheap bound only)."""
    iterations: np.ndarray
    """``(N,)`` interior-point iterations taken."""
    relative_gap: np.ndarray
    """``(N,)`` ``(upper² - lower) / upper²`` with ``lower`` the dual value of ``Y``: how far,
    at most, the squared bound is from the SDP optimum (not from the box maximum)."""
    converged: np.ndarray
    """``(N,)`` the pose reached ``PrimalDualOptions.tol_gap``."""


def _as_batch(Gh) -> np.ndarray:
    """Check a batch of problems ``(N, r, m)`` at the public boundary."""
    from .._checks import as_array

    return as_array(Gh, "Gh", (None, None, None))


def cheap_bound_batch(Gh: np.ndarray) -> np.ndarray:
    """:func:`cheap_bound` for each of ``Gh`` ``(N, r, m)``: ``(N,)``."""
    Gh = _as_batch(Gh)
    m = Gh.shape[2]
    tri = np.linalg.norm(Gh, axis=1).sum(axis=1) * (1 + 4 * (m + 3) * EPS)
    M = Gh @ Gh.transpose(0, 2, 1)
    if Gh.shape[1] == 0:
        return np.zeros(Gh.shape[0])
    lam = np.linalg.eigvalsh(M)[:, -1] + 4 * (m + 3) * EPS * np.trace(M, axis1=1, axis2=2)
    return np.minimum(tri, np.sqrt(np.maximum(lam, 0.0) * m) * (1 + 4 * EPS))


def _certificate(H: np.ndarray, u: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``sqrt(λ_max(H Diag(u) Hᵀ) Σ 1/u_j)`` over the columns ``keep``, padded (see
    :func:`certified_bound_batch`)."""
    N, r, m = H.shape
    uk = np.where(keep, u, 0.0)
    M = (H * uk[:, None, :]) @ H.transpose(0, 2, 1)
    M = (M + M.transpose(0, 2, 1)) / 2
    lam = np.linalg.eigvalsh(M)[:, -1] + 8 * (m + 3) * EPS * np.trace(M, axis1=1, axis2=2)
    with np.errstate(divide="ignore"):
        s = np.sum(np.where(keep, 1.0 / np.where(keep, u, 1.0), 0.0), axis=1)
    s = s * (1 + 4 * (m + 2) * EPS)
    return np.sqrt(np.maximum(lam, 0.0) * s) * (1 + 4 * EPS)


def certified_bound_batch(Gh: np.ndarray, u: np.ndarray) -> np.ndarray:
    """:func:`certified_bound` for each pose: ``Gh`` ``(N, r, m)``, ``u`` ``(N, m)`` > 0 → ``(N,)``.

    For any ``u > 0``, ``‖Ĝσ‖² ≤ λ_max(Ĝ Diag(u) Ĝᵀ) Σ_j 1/u_j`` on the box (Cauchy-Schwarz,
    module docstring). **Rounding pad** (γ_k = k·eps/(1 - k·eps), eps the machine epsilon):

    - ``M = Ĝ Diag(u) Ĝᵀ``: each entry is one product ``ĝ_ij u_j`` and a dot product of length
      m, so ``|fl(M) - M|_ik ≤ γ_{m+1} Σ_j |ĝ_ij| u_j |ĝ_kj| ≤ γ_{m+1} √(M_ii M_kk)``
      (Cauchy-Schwarz, u > 0); the error matrix has spectral norm ``≤ γ_{m+1} tr M``.
      Symmetrising adds at most ``eps·‖M‖``; the symmetric eigensolver's backward error is a
      small multiple ``c_r·eps·‖M‖`` (``‖M‖ ≤ tr M``, M ⪰ 0); the computed trace is itself within
      ``γ_r`` of the true one. All of it is below ``8 (m + 3) eps tr M`` for r ≤ 6, added to λ.
    - ``Σ 1/u_j``: m reciprocals and m - 1 additions of positive terms, within
      ``γ_{2m} ≤ 4 (m + 2) eps`` relative.
    - the product and the square root: two more roundings, covered by ``(1 + 4 eps)``.

    These are the pads of :func:`certified_bound`, which this function equals pose by pose (up
    to the order of summation in the matrix product).
    """
    Gh = _as_batch(Gh)
    from .._checks import as_array

    u = as_array(u, "u", Gh.shape[:1] + Gh.shape[2:])
    if np.any(u <= 0):
        raise ValueError("u: expected positive weights")
    return _certificate(Gh, u, np.ones(u.shape, dtype=bool))


def _svec_basis(r: int) -> np.ndarray:
    """An orthonormal basis ``E`` ``(r(r+1)/2, r, r)`` of the symmetric r × r matrices:
    ``svec(X)_k = ⟨E_k, X⟩``, ``X = Σ_k svec(X)_k E_k``."""
    pairs = [(a, a) for a in range(r)] + [(a, b) for a in range(r) for b in range(a + 1, r)]
    E = np.zeros((len(pairs), r, r))
    for k, (a, b) in enumerate(pairs):
        E[k, a, b] = E[k, b, a] = 1.0 if a == b else np.sqrt(0.5)
    return E


def _cholesky(X: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a batch ``(n, r, r)``; NaN on the poses not positive definite
    (``np.linalg.cholesky`` raises for the whole batch instead)."""
    n, r, _ = X.shape
    L = np.zeros_like(X)
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(r):
            d = X[:, k, k] - np.einsum("nj,nj->n", L[:, k, :k], L[:, k, :k])
            L[:, k, k] = np.sqrt(np.where(d > 0, d, np.nan))
            for i in range(k + 1, r):
                L[:, i, k] = (X[:, i, k] - np.einsum("nj,nj->n", L[:, i, :k], L[:, k, :k])) \
                    / L[:, k, k]
    return L


def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """Inverses of lower-triangular ``(n, r, r)`` by forward substitution."""
    n, r, _ = L.shape
    X = np.zeros_like(L)
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in range(r):
            rhs = -np.einsum("nj,njc->nc", L[:, i, :i], X[:, :i, :])
            rhs[:, i] += 1.0
            X[:, i, :] = rhs / L[:, i, i, None]
    return X


def _eig_extremes(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest eigenvalues of symmetric ``(n, r, r)``: closed form for r = 3
    (the trigonometric solution of the characteristic cubic, accurate to a few ``eps·‖T‖``,
    which is all a step length needs), LAPACK otherwise. NaN where T is not finite."""
    n, r, _ = T.shape
    ok = np.all(np.isfinite(T), axis=(1, 2))
    T = np.where(ok[:, None, None], T, 0.0)
    if r != 3:
        w = np.linalg.eigvalsh(T) if r else np.zeros((n, 1))
        return np.where(ok, w[:, 0], np.nan), np.where(ok, w[:, -1], np.nan)
    q = (T[:, 0, 0] + T[:, 1, 1] + T[:, 2, 2]) / 3
    p1 = T[:, 0, 1] ** 2 + T[:, 0, 2] ** 2 + T[:, 1, 2] ** 2
    d0, d1, d2 = T[:, 0, 0] - q, T[:, 1, 1] - q, T[:, 2, 2] - q
    p = np.sqrt((d0**2 + d1**2 + d2**2 + 2 * p1) / 6)
    ps = np.where(p > 0, p, 1.0)
    b00, b11, b22 = d0 / ps, d1 / ps, d2 / ps
    b01, b02, b12 = T[:, 0, 1] / ps, T[:, 0, 2] / ps, T[:, 1, 2] / ps
    det = b00 * (b11 * b22 - b12**2) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det / 2, -1.0, 1.0)) / 3
    hi = q + 2 * p * np.cos(phi)
    lo = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    return np.where(ok, lo, np.nan), np.where(ok, hi, np.nan)


def _step_to_boundary(Li: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Largest α with ``X + αD ⪰ 0`` for ``X = LLᵀ`` given ``Li = L⁻¹``: ``1/λ_max(-L⁻¹DL⁻ᵀ)``
    (inf when D does not decrease X), NaN where the input is not finite."""
    T = -(Li @ D @ Li.transpose(0, 2, 1))
    _, lam = _eig_extremes((T + T.transpose(0, 2, 1)) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(lam > 0, 1.0 / np.where(lam > 0, lam, 1.0),
                        np.where(np.isfinite(lam), np.inf, np.nan))


def _gram(h: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Σ_j v_j h_j h_jᵀ`` for ``h`` ``(n, r, m)``, ``v`` ``(n, m)``."""
    return (h * v[:, None, :]) @ h.transpose(0, 2, 1)


def _primal_dual(H: np.ndarray, act: np.ndarray, opts: PrimalDualOptions, fraction: float):
    """The interior-point iteration of :func:`sdp_bound_batch` on normalised ``H`` ``(n, r, m)``
    with active columns ``act`` (the others are zero), taking ``fraction`` of the step to the
    boundary.
    Returns ``ν`` (the best found), ``Y``, the dual lower bound of the squared value,
    iterations and the convergence flags."""
    n, r, m = H.shape
    E = _svec_basis(r)
    K = E.shape[0]
    I_r, I_K = np.eye(r), np.eye(K)
    B = np.einsum("krs,nrj,nsj->njk", E, H, H)  # b_j = svec(ĥ_j ĥ_jᵀ)
    norms = np.linalg.norm(H, axis=1)
    inv_norm = np.where(act, 1.0 / np.where(act, norms, 1.0), 0.0)
    lam0 = _eig_extremes(_gram(H, inv_norm))[1]
    nu = np.where(act, opts.start_margin * inv_norm / lam0[:, None], 1.0)
    # Y₀ = μ₀ S₀⁻¹: on the centre condition SY = μI, with μ₀ fitting ĥ_jᵀYĥ_j ≈ 1/ν_j².
    Si0 = np.linalg.inv(I_r - _gram(H, np.where(act, nu, 0.0)))
    P = np.where(act, np.einsum("nrj,nrj->nj", H, Si0 @ H), 0.0)
    mu0 = np.sum(P / nu**2, axis=1) / np.sum(P**2, axis=1)
    Y = mu0[:, None, None] * Si0
    best_nu, best_f = nu.copy(), np.full(n, np.inf)
    lower = np.zeros(n)
    its = np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    live = np.ones(n, dtype=bool)
    for it in range(opts.max_iter + 1):
        idx = np.flatnonzero(live)
        if idx.size == 0:
            break
        h, a, b, v, Yk = H[idx], act[idx], B[idx], nu[idx], Y[idx]
        S = I_r - _gram(h, np.where(a, v, 0.0))
        Lsi = _lower_inverse(_cholesky(S))
        Lyi = _lower_inverse(_cholesky(Yk))
        y = np.einsum("nrs,krs->nk", Yk, E)
        q = (b @ y[..., None])[..., 0]
        f = np.sum(np.where(a, 1.0 / v, 0.0), axis=1)
        low = np.sum(np.sqrt(np.where(a, np.maximum(q, 0.0), 0.0)), axis=1) ** 2 \
            / np.trace(Yk, axis1=1, axis2=2)
        feasible = np.all(np.isfinite(Lsi), axis=(1, 2)) & np.all(np.isfinite(Lyi), axis=(1, 2))
        better = feasible & (f < best_f[idx])
        best_f[idx[better]] = f[better]
        best_nu[idx[better]] = v[better]
        lower[idx] = np.where(feasible & np.isfinite(low), np.maximum(lower[idx], low),
                              lower[idx])
        gap = (best_f[idx] - lower[idx]) / best_f[idx]
        ok = gap <= opts.tol_gap
        converged[idx[ok]] = True
        go = feasible & ~ok
        live[idx[~go]] = False
        if it == opts.max_iter or not go.any():
            break
        sel = np.flatnonzero(go)
        idx, h, a, b, v, Yk, S, Lsi, Lyi, y, q = (x[sel] for x in
                                                   (idx, h, a, b, v, Yk, S, Lsi, Lyi, y, q))
        Si = Lsi.transpose(0, 2, 1) @ Lsi
        r2 = np.where(a, q - 1.0 / v**2, 0.0)
        w = np.where(a, v**3 / 2, 0.0)
        C = (b * w[..., None]).transpose(0, 2, 1) @ b
        c0 = (b * (w * r2)[..., None]).sum(axis=1)
        SiEY = (Si[:, None] @ E[None]) @ Yk[:, None]  # S⁻¹ E_l Y, (n, K, r, r)
        # 𝒦: X ↦ svec(S⁻¹ X Y) on svec(X), 𝒦_kl = ⟨E_k, S⁻¹ E_l Y⟩
        Kop = (SiEY.reshape(-1, K, r * r) @ E.reshape(K, r * r).T).transpose(0, 2, 1)
        A = I_K + Kop @ C
        A[~np.all(np.isfinite(A), axis=(1, 2))] = I_K
        Ainv = np.linalg.inv(A)
        mu = np.einsum("nrs,nsr->n", S, Yk) / r
        Kc0 = (Kop @ c0[..., None])[..., 0]

        def direction(t, Ainv=Ainv, Kc0=Kc0, w=w, r2=r2, b=b, h=h):
            dy = (Ainv @ (t - Kc0)[..., None])[..., 0]
            dnu = -w * (r2 + (b @ dy[..., None])[..., 0])
            return dnu, -_gram(h, dnu), np.einsum("nk,krs->nrs", dy, E)

        def max_step(dnu, dS, dY, v=v, Lsi=Lsi, Lyi=Lyi):
            with np.errstate(divide="ignore", invalid="ignore"):
                a_nu = np.min(np.where(dnu < 0, -v / dnu, np.inf), axis=1)
            return np.minimum(a_nu, np.minimum(_step_to_boundary(Lsi, dS),
                                               _step_to_boundary(Lyi, dY)))

        # predictor (affine scaling): τ = 0
        dnu, dS, dY = direction(-y)
        alpha = np.minimum(1.0, max_step(dnu, dS, dY))
        mu_aff = np.einsum("nrs,nsr->n", S + alpha[:, None, None] * dS,
                           Yk + alpha[:, None, None] * dY) / r
        sigma = np.clip(mu_aff / mu, 0.0, 1.0) ** opts.centering_power
        # corrector: τ = σμI - ΔS_aff ΔY_aff
        T = (sigma * mu)[:, None, None] * I_r - dS @ dY
        dnu, dS, dY = direction(np.einsum("krs,nrs->nk", E, Si @ T) - y)
        alpha = np.minimum(1.0, fraction * max_step(dnu, dS, dY))
        alpha = np.where(alpha >= opts.min_step, alpha, 0.0)  # also NaN → 0: stalled
        nu[idx] = v + alpha[:, None] * dnu
        Y[idx] = Yk + alpha[:, None, None] * dY
        its[idx] += 1
        live[idx[alpha == 0]] = False
    return best_nu, Y, lower, its, converged


def sdp_bound_batch(Gh: np.ndarray,
                    options: RelaxationOptions = RelaxationOptions()) -> BatchRelaxationResult:
    """Certified upper bounds on ``max ‖Ĝσ‖`` over σ ∈ [-1, 1]ᵐ for a batch ``Gh`` ``(N, r, m)``.

    The same bound as :func:`sdp_bound` (the Shor relaxation's optimum), without cvxpy and with
    no Python loop over poses.

    **Scaling.** Each Ĝ is divided by ``2^e`` with ``2^(e-1) ≤ max_j ‖ĝ_j‖ < 2^e``: an exact
    operation (barring underflow of entries ``2^-1000`` below the largest), so the certificate
    of the scaled problem times ``2^e`` is the certificate of Ĝ, and every constant below is
    scale-free. Columns with ``‖ĝ_j‖ ≤ tiny_rtol·max`` leave the solve; their norms are added
    back (triangle inequality), padded by ``1 + 4(m + r) eps``.

    **The problem.** With ``S = I - Σ_j ν_j ĥ_j ĥ_jᵀ`` (ĥ the scaled columns), the dual is
    ``min Σ_j 1/ν_j s.t. S ⪰ 0``, and its Lagrangian with multiplier ``Y ⪰ 0`` is
    ``Σ 1/ν_j - ⟨Y, S⟩``. Minimising over ν > 0 gives ``ν_j = (ĥ_jᵀYĥ_j)^(-1/2)``, hence for
    any Y ⪰ 0 the lower bound ``2 Σ_j √(ĥ_jᵀYĥ_j) - tr Y``, and, best over the scale of Y,
    ``lower(Y) = (Σ_j √(ĥ_jᵀYĥ_j))² / tr Y ≤ optimum``. Any ν with S ⪰ 0 gives
    ``Σ 1/ν_j ≥ optimum``. The optimality conditions are

        ĥ_jᵀYĥ_j = 1/ν_j²  (all j),     S Y = 0,     S ⪰ 0,  Y ⪰ 0,

    and at the central point ``SY = μI`` the gap ``Σ 1/ν_j - lower`` is at most ``⟨S, Y⟩ = rμ``.

    **The iteration** (Mehrotra predictor-corrector, HKM direction). Linearise the first
    condition: ``Δν_j = -(ν_j³/2)(r_j + b_jᵀΔy)`` with ``r_j = ĥ_jᵀYĥ_j - 1/ν_j²``,
    ``b_j = svec(ĥ_j ĥ_jᵀ)``, ``Δy = svec(ΔY)``; so ``svec(ΔS) = c₀ + C Δy`` with
    ``C = Σ_j (ν_j³/2) b_j b_jᵀ`` and ``c₀ = Σ_j (ν_j³/2) r_j b_j``. Linearise ``SY = τ``
    as ``ΔY = sym(S⁻¹(τ - SY - ΔS Y))``: with 𝒦 the matrix of ``X ↦ svec(S⁻¹XY)``,

        (I + 𝒦 C) Δy = svec(S⁻¹ τ) - y - 𝒦 c₀,

    an r(r+1)/2-square system per pose (6 × 6 for r = 3), whatever m. The predictor takes
    ``τ = 0``; the corrector ``τ = σμI - ΔS_aff ΔY_aff`` with ``σ = (μ_aff/μ)³``. The step keeps
    ``ν > 0``, ``S ≻ 0``, ``Y ≻ 0`` (``step_fraction`` of the way to the boundary), so every
    iterate is feasible and ``Σ 1/ν_j`` is a true upper bound on the optimum.

    Long steps can jam a pose against the boundary (Y losing a small eigenvalue the optimum
    needs, the linearised first condition lagging behind μ): poses not converged are solved
    again from the start with shorter steps (``retry_step_fractions``); the better certificate
    is kept. On the built-in designs' maps the first pass converges on 99.7 % of poses.

    A pose stops when ``(Σ 1/ν_j - lower(Y)) / Σ 1/ν_j ≤ tol_gap`` (both sides known
    rigorously up to rounding), at ``max_iter``, or when its step stalls. Its best ν is the u of
    the certificate (:func:`certified_bound_batch`), which never trusts the iteration: a poor u
    only gives a looser, still valid, bound. The result is also capped by
    :func:`cheap_bound_batch`. ``status`` is ``"fallback"`` only where no finite certificate
    came out.

    The start is ``ν_j ∝ 1/‖ĥ_j‖`` (whose certificate is at most the triangle bound) scaled to
    ``λ_max(I - S) = start_margin``, and ``Y = μ₀ S⁻¹``.

    >>> import numpy as np
    >>> res = sdp_bound_batch(np.array([[[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]]))
    >>> bool(abs(res.upper[0] - 8 ** 0.5) < 1e-8), res.status.tolist()
    (True, ['certified'])
    """
    Gh = _as_batch(Gh)
    opts = options.batch
    N, r, m = Gh.shape
    norms = np.linalg.norm(Gh, axis=1)
    top = norms.max(axis=1) if m else np.zeros(N)
    big = norms > options.tiny_rtol * top[:, None]
    tiny = np.sum(np.where(big, 0.0, norms), axis=1) * (1 + 4 * (m + r) * EPS)
    e = np.frexp(top)[1]
    H = np.where(big[:, None, :], np.ldexp(Gh, -e[:, None, None]), 0.0)
    run = np.flatnonzero(top > 0)
    u = np.zeros((N, m))
    Y = np.zeros((N, r, r))
    lower = np.zeros(N)
    its = np.zeros(N, dtype=int)
    converged = top == 0
    cert = np.zeros(N)
    if run.size:
        nu, Yr, low, it, conv = _primal_dual(H[run], big[run], opts, opts.step_fraction)
        u[run] = np.where(big[run], nu, 0.0)
        Y[run] = np.ldexp(Yr, 2 * e[run, None, None])
        lower[run], its[run], converged[run] = low, it, conv
        cert[run] = np.ldexp(_certificate(H[run], nu, big[run]), e[run]) + tiny[run]
        retry_opts = replace(opts, max_iter=opts.retry_max_iter)
        for fraction in opts.retry_step_fractions:
            k = run[~converged[run]]
            if k.size == 0:
                break
            nu, Yr, low, it, conv = _primal_dual(H[k], big[k], retry_opts, fraction)
            c = np.ldexp(_certificate(H[k], nu, big[k]), e[k]) + tiny[k]
            win = ~(c >= cert[k])  # also where the first certificate was not finite
            kw = k[win]
            u[kw] = np.where(big[kw], nu[win], 0.0)
            Y[kw] = np.ldexp(Yr[win], 2 * e[kw, None, None])
            cert[kw] = c[win]
            lower[k] = np.maximum(lower[k], low)
            its[k] += it
            converged[k] = conv | converged[k]
    fallback = ~np.isfinite(cert)
    cheap = cheap_bound_batch(Gh)
    upper = np.where(fallback, cheap, np.minimum(cert, cheap))
    u[fallback] = np.nan
    scaled = np.ldexp(np.where(fallback, 0.0, cert - tiny), -e)
    with np.errstate(invalid="ignore", divide="ignore"):
        gap = np.where(scaled > 0, (scaled**2 - lower) / scaled**2, 0.0)
    status = np.where(fallback, "fallback", "certified")
    return BatchRelaxationResult(upper, u, Y, status, its, np.where(fallback, np.nan, gap),
                                 converged & ~fallback)

"""Exact maxima of ``‖Ĝ σ‖`` over sign vectors ``σ ∈ {±1}ᵐ`` (``Ĝ = G diag(t)``).

Two exact solvers, both batched over problems ``Ĝ`` of shape ``(N, r, m)``:

- **Enumeration** of all ``2^(m-1)`` sign vectors (``σ`` and ``-σ`` give the same value).
- **Zonotope vertices** for rank ``Ĝ ≤ 3``: the maximum of a convex function over the zonotope
  ``Ĝ·[-1, 1]ᵐ`` sits at a vertex, and the vertices are the sign vectors ``sign(Ĝᵀu)`` of the
  cells of the arrangement of great circles ``{u : ĝ_kᵀ u = 0}`` on the sphere. Every cell has a
  corner where two circles ``i, j`` meet, at ``u₀ = ĝ_i × ĝ_j``; the cells around it are
  ``sign(Ĝᵀu₀)`` with the four sign choices of ``σ_i, σ_j`` — O(m²) candidates in all. Where
  more circles pass through ``u₀`` (ties), the cells around it are those of a planar
  arrangement, enumerated by angle (``planar_cells``). Any superset of the vertices gives the
  exact maximum, so near-ties are treated as ties.

The batched path (:func:`zonotope_max_batch`) uses the same corners, from unit columns ``d_k``:

- *Candidates.* At a corner ``u`` (``d_i × d_j`` for each pair not inside a known plane group,
  and the normal of each group) the columns split into **tied** ones, ``|d_kᵀu| ≤ τ``, and the
  others, fixed at ``sign(d_kᵀu)``; the candidates are the fixed signs with **every** sign choice
  of the tied columns (four at a simple corner, ``2^g`` at a plane group of g columns).
- *Why they cover every vertex.* Take a cell of the exact arrangement of the computed ``Ĝ`` and
  a corner ``u*`` of it. Its computed corner ``u`` differs by rounding only; ``τ`` bounds that
  error on ``d_kᵀu`` (``TIE_RTOL·sin + TIE_EPS·eps`` for a pair whose unit cross product has
  norm ``sin``), so a column outside the tied set has the sign it has at ``u*`` and in the cell,
  and the tied set contains every circle through ``u*``: the cell's σ is among the candidates,
  whatever the tied columns do there. Treating near-ties as ties only adds candidates. A plane
  group is coplanar only up to rounding: its pair corners spread around the normal by at most
  ``(|d_iᵀu| + |d_kᵀu|)/sin_ik``, which is added to ``τ`` for the columns outside the group.
- *Near-parallel pairs* (``sin < SIN_DROP``) give no reliable corner and are dropped. A cell
  with such a corner ``a ∩ b`` has an edge on circle a leading to a next corner ``a ∩ c``;
  while every column has at most one near-parallel partner, ``(a, c)`` is a kept pair, so the
  cell is still covered. Zero columns meet every corner and are left out (σ = +1).
- *Pruning.* A tied corner whose candidates are all provably below the best value already
  found (a bound from its four-cell or plane value and the norms of its other tied columns,
  padded far beyond rounding: :func:`_may_win`) is dropped before its sign choices are
  valued; the maximum over the rest is the maximum over all, with the same winner.
- *Degenerate* problems are flagged (``needs``) for :func:`zonotope_max`: a column with two
  near-parallel partners (three near-coincident circles can bound a cell of their own), more
  than ``TIE_MAX`` tied columns at one corner (e.g. rank below 3), a plane group whose spread
  exceeds ``PLANE_SPREAD_MAX``. The certification core counts them in ``FALLBACKS``.

Values are evaluated on ``Ĝ`` itself; ``rounding_pad`` bounds the floating-point error. The
batched path ranks the candidates by ``‖v₀‖² + ‖ĝ_i‖² + ‖ĝ_j‖² + 2(±v₀ᵀĝ_i ± v₀ᵀĝ_j ± ĝ_iᵀĝ_j)``
(``v₀`` the fixed columns' sum), which differs from ``‖Ĝσ‖²`` by a few ``eps (Σ‖ĝ_k‖)²``; the
winner is re-evaluated as ``‖Ĝσ‖²``, and the ranking error, below ``√m·eps·Σ‖ĝ_k‖`` on
``‖Ĝσ‖``, is within ``rounding_pad``.
"""

from __future__ import annotations

from functools import cache
from itertools import combinations

import numpy as np

EPS = np.finfo(float).eps
ENUMERATION_CAPACITY = 22
"""The most variables :func:`enumerate_max` accepts (its 2^(m-1) sign vectors in memory); how
many the exact path actually enumerates is ``CertifyOptions.enumeration_limit`` (16)."""
#: ``|ĝ_kᵀu₀| ≤ TIE_RTOL‖ĝ_k‖`` counts as a tie at an arrangement corner.
TIE_RTOL = 1e-9
#: Singular values below ``RANK_RTOL·σ₁`` count as zero when projecting onto the range of Ĝ.
RANK_RTOL = 1e-12
#: Problems solved on the batched zonotope path (by :mod:`hexcert.bounds.core`), and how many of them fell
#: back to the per-problem :func:`zonotope_max` (reset it to count a run).
FALLBACKS = {"batched": 0, "per_pose": 0}
#: Rounding allowance, in units of eps, on the tie tests of the batched corners.
TIE_EPS = 64.0
#: Pairs of columns with ``sin`` of their angle below this are near-parallel: their corner is
#: dropped in the batched path (see the module docstring).
SIN_DROP = 1e-7
#: Most tied columns at one corner enumerated in the batched path (``2^TIE_MAX`` sign choices).
TIE_MAX = 10
#: Largest tie threshold at a plane group's normal before the group counts as not coplanar.
PLANE_SPREAD_MAX = 1e-6
#: Entries ``(problem, corner, column)`` per chunk of the batched zonotope path (bounds memory).
CHUNK_ELEMENTS = 2 ** 19
#: Relative pad, on ``Σ_k ‖ĝ_k‖``, of the bound by which a tied corner is dropped
#: (:func:`_may_win`); rounding moves the values compared by a few ``m·eps`` of it.
PRUNE_RTOL = 1e-9
#: Poses per chunk in batched enumeration (bounds memory).
CHUNK = 4096


@cache
def sign_patterns(m: int) -> np.ndarray:
    """All ``2^(m-1)`` sign vectors with ``σ_0 = +1``, shape ``(2^(m-1), m)`` (read-only,
    cached)."""
    if m == 0:
        out = np.ones((1, 0))
        out.setflags(write=False)
        return out
    k = np.arange(2 ** (m - 1))[:, None]
    bits = (k >> np.arange(m - 1)) & 1
    out = np.concatenate([np.ones((k.shape[0], 1)), 1.0 - 2.0 * bits], axis=1)
    out.setflags(write=False)
    return out


def rounding_pad(Gh: np.ndarray) -> np.ndarray:
    """Bound on the rounding error of a computed ``‖Ĝσ‖``: ``4(m + r)·eps·Σ‖ĝ_k‖``."""
    r, m = Gh.shape[-2:]
    return 4.0 * (m + r) * EPS * np.linalg.norm(Gh, axis=-2).sum(axis=-1)


def enumerate_max(Gh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``max ‖Ĝσ‖²`` by enumeration; ``Gh`` ``(N, r, m)`` → values ``(N,)``, σ ``(N, m)``."""
    N, r, m = Gh.shape
    if m > ENUMERATION_CAPACITY:
        raise ValueError(f"enumeration: m = {m} exceeds ENUMERATION_CAPACITY = "
                         f"{ENUMERATION_CAPACITY}")
    S = sign_patterns(m)
    best = np.empty(N)
    arg = np.empty(N, dtype=int)
    per = max(1, CHUNK * 64 // S.shape[0])
    for a in range(0, N, per):
        V = Gh[a:a + per] @ S.T  # (n, r, P)
        val = np.einsum("nrp,nrp->np", V, V)
        arg[a:a + per] = np.argmax(val, axis=1)
        best[a:a + per] = val[np.arange(val.shape[0]), arg[a:a + per]]
    return best, S[arg]


def planar_cells(H: np.ndarray, tol: float = TIE_RTOL) -> np.ndarray:
    """Sign vectors of every cell of the lines ``{δ : h_kᵀδ = 0}`` in the plane, ``H`` ``(2, m)``.

    Zero columns get +1. Near-ties at a cell's midpoint are expanded to both signs (bounded).
    """
    m = H.shape[1]
    norms = np.linalg.norm(H, axis=0)
    nz = norms > 0
    if not nz.any():
        return np.ones((1, m))
    crit = np.arctan2(H[1, nz], H[0, nz]) + np.pi / 2  # directions orthogonal to h_k
    ang = np.sort(np.concatenate([crit, crit + np.pi]) % (2 * np.pi))
    ang = np.concatenate([ang, ang[:1] + 2 * np.pi])
    mids = 0.5 * (ang[:-1] + ang[1:])[np.diff(ang) > 0]
    U = np.stack([np.cos(mids), np.sin(mids)])
    P = H.T @ U  # (m, cells)
    out = []
    for c in range(P.shape[1]):
        s = np.where(P[:, c] >= 0, 1.0, -1.0)
        near = np.flatnonzero(nz & (np.abs(P[:, c]) <= tol * norms))
        if near.size == 0 or near.size > 10:
            out.append(s)
            continue
        for flips in sign_patterns(near.size + 1)[:, 1:]:
            s2 = s.copy()
            s2[near] = flips
            out.append(s2)
    return np.unique(np.array(out), axis=0)


def _range_projection(Gh: np.ndarray):
    """Coordinates of ``Ĝ`` in an orthonormal basis of its range, and the truncation error."""
    U, s, _ = np.linalg.svd(Gh, full_matrices=False)
    if s.size == 0 or s[0] == 0:
        return np.zeros((0, Gh.shape[1])), 0.0
    rank = int(np.sum(s > RANK_RTOL * s[0]))
    H = U[:, :rank].T @ Gh
    dropped = float(s[rank]) if rank < s.size else 0.0
    return H, dropped * np.sqrt(Gh.shape[1])


def zonotope_candidates(Gh: np.ndarray) -> tuple[np.ndarray, float]:
    """Sign vectors covering every vertex of ``Ĝ·[-1,1]ᵐ`` (rank ≤ 3), and the truncation pad.

    Raises ``ValueError`` when the rank of ``Ĝ`` exceeds 3.
    """
    H, pad = _range_projection(Gh)
    rank, m = H.shape
    if rank == 0:
        return np.ones((1, m)), pad
    if rank == 1:
        return np.where(H[0] >= 0, 1.0, -1.0)[None], pad
    if rank == 2:
        return planar_cells(H), pad
    if rank > 3:
        raise ValueError(f"zonotope enumeration needs rank(G) <= 3, got {rank}")
    norms = np.linalg.norm(H, axis=0)
    pairs = np.array(list(combinations(range(m), 2)))
    C = np.cross(H[:, pairs[:, 0]].T, H[:, pairs[:, 1]].T)  # (P, 3)
    cn = np.linalg.norm(C, axis=1)
    rel = cn / np.maximum(norms[pairs[:, 0]] * norms[pairs[:, 1]], np.finfo(float).tiny)
    ok = rel > 1e-14
    pairs, U, sin = pairs[ok], C[ok] / cn[ok, None], rel[ok]
    if pairs.shape[0] == 0:  # every pair parallel: rank 1 after all
        return np.where(H[0] >= 0, 1.0, -1.0)[None], pad
    S = U @ H  # (P, m): ĝ_kᵀu₀ for every corner u₀ of the arrangement
    tie_tol = np.maximum(TIE_RTOL, 16 * EPS / sin)[:, None]
    tied = np.abs(S) <= tie_tol * norms[None, :]
    P = pairs.shape[0]
    tied[np.arange(P), pairs[:, 0]] = True
    tied[np.arange(P), pairs[:, 1]] = True
    base = np.where(S >= 0, 1.0, -1.0)
    simple = tied.sum(axis=1) == 2
    # Two circles through u₀: the four cells around it.
    combos = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
    V = np.repeat(base[simple], 4, axis=0)
    ij = np.repeat(pairs[simple], 4, axis=0)
    cc = np.tile(combos, (int(simple.sum()), 1))
    V[np.arange(V.shape[0]), ij[:, 0]] = cc[:, 0]
    V[np.arange(V.shape[0]), ij[:, 1]] = cc[:, 1]
    cands = [V]
    # Several circles through u₀: the cells around it are those of the tied columns projected
    # onto the plane orthogonal to u₀ (each distinct corner once).
    seen = set()
    for k in np.flatnonzero(~simple):
        idx = np.flatnonzero(tied[k])
        fixed = np.where(tied[k], 0.0, base[k])  # -u₀ gives the negated cells: same values
        first = fixed[np.flatnonzero(fixed)[0]] if fixed.any() else 1.0
        key = (tuple(idx), tuple(fixed * first))
        if key in seen:
            continue
        seen.add(key)
        u = U[k]
        e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        sub = planar_cells(np.stack([e1 @ H[:, idx], e2 @ H[:, idx]]))
        v = np.repeat(base[k][None], sub.shape[0], axis=0)
        v[:, idx] = sub
        cands.append(v)
    return np.unique(np.concatenate(cands), axis=0), pad


def zonotope_max(Gh: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Exact ``max ‖Ĝσ‖²`` for one ``Ĝ`` ``(r, m)`` of rank ≤ 3: ``(value, σ, truncation pad)``."""
    S, pad = zonotope_candidates(Gh)
    V = S @ Gh.T
    val = np.einsum("pr,pr->p", V, V)
    k = int(np.argmax(val))
    return float(val[k]), S[k], pad


def _unit_columns(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column norms ``(n, m)`` and unit columns ``(n, 3, m)``; zero columns come back NaN, so
    that they never tie (``fmin`` skips them) and their sign, which multiplies nothing, is moot."""
    norms = np.linalg.norm(G, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        D = G / norms[:, None, :]
    return norms, D


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` along axis 1 of ``(n, 3, ...)`` arrays (each component ``a_k b_l - a_l b_k``,
    written into one array)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    tmp = np.empty(out[:, 0].shape)
    for k, (x, y) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(a[:, x], b[:, y], out=out[:, k])
        np.multiply(a[:, y], b[:, x], out=tmp)
        np.subtract(out[:, k], tmp, out=out[:, k])
    return out


def _corner_layout(m: int, planes) -> np.ndarray:
    """The pairs ``(i, j)`` whose corner ``d_i × d_j`` is a candidate: all pairs not inside one
    of the ``planes`` (those all meet at the plane's normal, a corner of its own)."""
    return _corner_layout_of(m, tuple(tuple(int(c) for c in g) for g in planes))


@cache
def _corner_layout_of(m: int, planes: tuple) -> np.ndarray:
    """:func:`_corner_layout` for planes given as tuples (cached, read-only)."""
    in_plane = np.full((m, m), False)
    for grp in planes:
        in_plane[np.ix_(grp, grp)] = True
    out = np.array([(i, j) for i, j in combinations(range(m), 2) if not in_plane[i, j]],
                   dtype=int).reshape(-1, 2)
    out.setflags(write=False)
    return out


@cache
def _plane_layout(m: int, grp: tuple) -> tuple[np.ndarray, np.ndarray, list]:
    """The pairs of a plane group (indices into the group, ``(q, 2)``), the columns outside it,
    and the group's pairs as column indices (cached, read-only)."""
    ij = np.array(list(combinations(range(len(grp)), 2)))
    outside = np.array([k for k in range(m) if k not in grp], dtype=np.intp)
    for a in (ij, outside):
        a.setflags(write=False)
    return ij, outside, [(grp[a], grp[b]) for a, b in ij]


class _Best:
    """The best candidate so far per problem: value and σ, updated by ``offer``."""

    def __init__(self, n: int, m: int):
        self.val = np.full(n, -np.inf)
        self.sig = np.ones((n, m))

    def offer(self, rows: np.ndarray, val: np.ndarray, sig: np.ndarray) -> None:
        """Candidates ``val`` ``(k,)`` with sign vectors ``sig`` ``(k, m)`` for problems ``rows``
        (a row may repeat: the largest candidate of a row wins)."""
        if rows.size == 0:
            return
        if rows.size != self.val.size or np.any(rows != np.arange(rows.size)):
            rows, val, sig = _row_maxima(rows, val, sig)
        win = val > self.val[rows]
        self.val[rows[win]] = val[win]
        self.sig[rows[win]] = sig[win]


def _row_maxima(rows: np.ndarray, val: np.ndarray, sig: np.ndarray):
    """Per distinct row, its largest ``val`` (the first of equal ones, in the given order) with
    its σ, rows ascending. Sorted rows (as :func:`_distinct_corners` leaves them) are split into
    runs without a sort; otherwise, or with a NaN, a stable sort by row and value."""
    starts = np.concatenate([[True], rows[1:] != rows[:-1]])
    if np.all(rows[1:] >= rows[:-1]):
        first = np.flatnonzero(starts)
        top = np.maximum.reduceat(val, first)
        if not np.isnan(top).any():
            run = np.cumsum(starts) - 1
            hit = np.flatnonzero(val == top[run])
            pick = hit[np.concatenate([[True], run[hit[1:]] != run[hit[:-1]]])]
            return rows[pick], val[pick], sig[pick]
    order = np.lexsort((-val, rows))
    rows, val, sig = rows[order], val[order], sig[order]
    first = np.concatenate([[True], rows[1:] != rows[:-1]])
    return rows[first], val[first], sig[first]


def _dot3(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``xᵀy`` along axis 1 of ``(n, 3, ...)`` arrays: ``(x₀y₀ + x₁y₁) + x₂y₂``, summed in
    place."""
    out = np.multiply(x[:, 0], y[:, 0])
    tmp = np.multiply(x[:, 1], y[:, 1])
    out += tmp
    np.multiply(x[:, 2], y[:, 2], out=tmp)
    out += tmp
    return out


def _pair_corners(D: np.ndarray, pairs: np.ndarray):
    """The corners ``u = d_i × d_j`` of every pair (unit columns ``d``): ``s = Dᵀu``
    ``(n, m, P)``, ``sin = ‖u‖`` ``(n, P)`` and the tie threshold ``TIE_RTOL·sin + TIE_EPS·eps``
    on ``|s_k|`` (a column with ``|s_k|`` above it has the sign of ``s_k`` at the exact corner)."""
    # np.take keeps the C order (a fancy index on the last axis would give strided columns)
    U = _cross(np.take(D, pairs[:, 0], axis=2), np.take(D, pairs[:, 1], axis=2))  # (n, 3, P)
    sin = np.sqrt(_dot3(U, U))
    s = np.matmul(np.ascontiguousarray(D.transpose(0, 2, 1)), U)  # (n, m, P)
    return s, sin, TIE_RTOL * sin + TIE_EPS * EPS


def _four_cells(G: np.ndarray, A: np.ndarray, s: np.ndarray, pairs: np.ndarray,
                best: _Best) -> np.ndarray:
    """The four cells around each pair corner (every other column at the sign of ``s``): with
    ``v₀`` the sum of the fixed columns, ``‖v₀ + σ_i g_i + σ_j g_j‖²`` is largest at
    ``σ_i = σ_j = sign(b_i + b_j)`` or ``σ_i = -σ_j = sign(b_i - b_j)``, ``b = v₀ᵀg``. The
    signs are written over ``s`` (no second array of its size). Returns that largest value
    of each corner as ranked, ``(n, P)``."""
    n, m, P = s.shape
    i, j = pairs[:, 0], pairs[:, 1]
    S = np.copysign(1.0, s, out=s)
    S[:, i, np.arange(P)] = 0.0
    S[:, j, np.arange(P)] = 0.0
    v0 = np.matmul(G, S)  # (n, 3, P)
    bi, bj = _dot3(v0, np.take(G, i, axis=2)), _dot3(v0, np.take(G, j, axis=2))
    c = A[:, i, j]
    same = np.abs(bi + bj)
    same += c
    opposite = np.abs(bi - bj)
    opposite -= c
    top = np.maximum(same, opposite)
    top *= 2.0
    val = _dot3(v0, v0)  # ((v₀ᵀv₀ + a_ii) + a_jj) + 2·max, summed in place
    val += A[:, i, i]
    val += A[:, j, j]
    val += top
    p = np.argmax(val, axis=1)
    rows = np.arange(n)
    sig = S[rows, :, p]
    use_same = same[rows, p] >= opposite[rows, p]
    b_i, b_j = bi[rows, p], bj[rows, p]
    si = np.copysign(1.0, np.where(use_same, b_i + b_j, b_i - b_j))
    sig[rows, i[p]] = si
    sig[rows, j[p]] = np.where(use_same, si, -si)
    best.offer(rows, val[rows, p], sig)
    return val


def _may_win(best: _Best, norms: np.ndarray, rows: np.ndarray, tied: np.ndarray,
             base: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """Which tied corners can still give the winner, ``(E,)``.

    Each candidate at a tied corner (:func:`_tied_cells`) is one of the cells already valued
    there (the four cells of a pair corner, :func:`_four_cells`, or the cells of a plane
    group at its normal, :func:`_plane_cells`: every other column at its sign there) with some
    of the columns ``flip`` (the other tied columns) flipped, so in exact arithmetic
    ``‖Ĝσ‖ ≤ c + 2 Σ_{k ∈ flip} ‖ĝ_k‖``, ``c²`` the largest value of those cells. With
    ``T = Σ_k ‖ĝ_k‖`` and ``ρ = PRUNE_RTOL``: ``base``, that value as computed or ranked, is
    within a few ``m·eps·T²`` of ``c²`` (module docstring), so ``c ≤ √(base + ρT²)``; the
    slack's rounding, a candidate's computed value against its exact one and the rounding of
    the bound are each a few ``m·eps·T²``, far below the final ``+ ρT²``. A corner whose bound
    ``(√(base + ρT²) + slack)² + ρT²`` is below the best value offered so far can offer
    nothing that :meth:`_Best.offer` takes (it takes only larger values): dropping it leaves
    the winner, and the order of every candidate that can win, as they were. Corners with
    more than ``TIE_MAX`` tied columns are kept (they send their problem to
    :func:`zonotope_max`)."""
    nr = norms[rows]
    slack = 2.0 * np.einsum("ek,ek->e", nr, flip)
    pad = PRUNE_RTOL * np.square(nr.sum(axis=1))
    root = np.sqrt(np.maximum(base, 0.0) + pad) + slack
    with np.errstate(invalid="ignore"):
        below = root * root + pad < best.val[rows]
    return ~below | (tied.sum(axis=1) > TIE_MAX)


def _extra_ties(s: np.ndarray, thr: np.ndarray, pairs: np.ndarray, valid: np.ndarray):
    """Pair corners where a third column ties: ``(problem, corner)`` indices."""
    n, m, P = s.shape
    t = thr[:, None, :]
    tied = (s <= t) & (s >= -t)  # |s| <= thr; NaN (a zero column) compares False
    tied[:, pairs[:, 0], np.arange(P)] = False
    tied[:, pairs[:, 1], np.arange(P)] = False
    return np.nonzero(np.logical_or.reduce(tied, axis=1) & valid)


def _plane_corner(D: np.ndarray, grp: np.ndarray):
    """The normal ``u`` ``(n, 3)`` of a plane group, from its best-conditioned pair, and the tie
    threshold on ``|d_lᵀu|`` for the columns outside it: the rounding of ``u`` plus the spread
    of the group's pair corners around ``u`` (its columns are coplanar only up to rounding),
    ``2(2 max_k |d_kᵀu| + TIE_EPS·eps) / min sin_ik`` over the pairs with ``sin_ik ≥ SIN_DROP``
    (those below are near-parallel: :func:`_near_parallel`). Also the in-group ``sin`` and pairs."""
    ij, _, near = _plane_layout(D.shape[2], tuple(grp.tolist()))
    C = _cross(D[:, :, grp[ij[:, 0]]], D[:, :, grp[ij[:, 1]]])  # (n, 3, q)
    sin = np.linalg.norm(C, axis=1)
    k = np.argmax(np.nan_to_num(sin, nan=-1.0), axis=1)
    top = sin[np.arange(D.shape[0]), k]
    u = C[np.arange(D.shape[0]), :, k] / top[:, None]
    off = np.fmax.reduce(np.abs(np.einsum("nr,nrk->nk", u, D[:, :, grp])), axis=1)
    with np.errstate(invalid="ignore"):
        valid = np.where(sin >= SIN_DROP, sin, np.nan)
    small = np.fmin.reduce(valid, axis=1)
    spread = 2.0 * (2.0 * off + TIE_EPS * EPS) / small
    thr = TIE_RTOL + TIE_EPS * EPS / top + spread
    return u, np.nan_to_num(thr, nan=np.inf), sin, near


def _near_parallel(n: int, m: int, sin: np.ndarray, pairs) -> np.ndarray:
    """Problems with a column nearly parallel (``sin < SIN_DROP``, zero columns aside) to two
    others: there a cluster of three near-coincident circles can bound a cell of its own, whose
    corners are all dropped. With at most one partner per column, every cell keeps a corner."""
    pairs = np.asarray(pairs).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        near = sin < SIN_DROP  # NaN (a zero column) compares False
    r, p = np.nonzero(near)
    deg = np.zeros((n, m), dtype=int)
    np.add.at(deg, (r, pairs[p, 0]), 1)
    np.add.at(deg, (r, pairs[p, 1]), 1)
    return np.asarray((deg >= 2).any(axis=1))


def _tied_cells(G: np.ndarray, rows: np.ndarray, fixed: np.ndarray, tied: np.ndarray,
                best: _Best) -> np.ndarray:
    """Every sign choice of the tied columns around a corner (the others ``fixed``): a superset
    of the cells there. ``rows`` ``(E,)`` the problem of each corner, ``fixed`` ``(E, m)``,
    ``tied`` ``(E, m)``. Returns the problems with more than ``TIE_MAX`` tied columns."""
    rows, fixed, tied = _distinct_corners(rows, np.where(tied, 0.0, fixed), tied)
    count = tied.sum(axis=1)
    too_many = rows[count > TIE_MAX]
    for t in np.unique(count[count <= TIE_MAX]):
        sel = np.flatnonzero(count == t)
        r, F = rows[sel], fixed[sel]
        idx = np.nonzero(tied[sel])[1].reshape(sel.size, t)
        Ge = G[r]
        Gt = np.ascontiguousarray(G[r[:, None], :, idx].transpose(0, 2, 1))  # (e, 3, t)
        combos = _all_signs(int(t))  # (2^t, t)
        V = np.matmul(Ge, F[:, :, None]) + np.matmul(Gt, combos.T)  # (e, 3, 2^t)
        val = _dot3(V, V)
        c = np.argmax(val, axis=1)
        sig = F
        np.put_along_axis(sig, idx, combos[c], axis=1)
        best.offer(r, val[np.arange(sel.size), c], sig)
    return too_many


def _distinct_corners(rows, fixed, tied):
    """Drop repeated tied corners: the pair corners of one cluster of concurrent circles share
    the problem, the tied set and the fixed signs, hence the candidates."""
    if rows.size < 2:
        return rows, fixed, tied
    m = tied.shape[1]
    if 2 * m + int(rows.max()).bit_length() < 62:
        key = (rows.astype(np.int64) << (2 * m)) | (_bit_values(tied) << m) | _bit_values(fixed > 0)
    else:
        key = np.concatenate([rows[:, None].view(np.uint8).reshape(rows.size, -1),
                              np.packbits(tied, axis=1), np.packbits(fixed > 0, axis=1)], axis=1)
        key = np.ascontiguousarray(key).view(np.dtype((np.void, key.shape[1]))).ravel()
    _, first = np.unique(key, return_index=True)
    return rows[first], fixed[first], tied[first]


def _bit_values(flags: np.ndarray) -> np.ndarray:
    """``Σ_k flags[:, k] 2^k`` as int64 ``(E,)`` for at most 52 columns: one floating-point
    product with the powers of two, exact (every partial sum is an integer below ``2^53``)."""
    return (flags @ np.ldexp(1.0, np.arange(flags.shape[1]))).astype(np.int64)


@cache
def _all_signs(t: int) -> np.ndarray:
    """All ``2^t`` sign vectors of length ``t`` (read-only, cached)."""
    out = 1.0 - 2.0 * ((np.arange(2 ** t)[:, None] >> np.arange(t)) & 1)
    out.setflags(write=False)
    return out


def _plane_cells(G, D, grp, best: _Best, ties: list) -> tuple[np.ndarray, list]:
    """All ``2^g`` sign choices of a plane group at its normal, the other columns at their sign
    there; a column outside that ties is added to the tied set (through ``ties``)."""
    n, _, m = G.shape
    u, thr, sin, near = _plane_corner(D, grp)
    so = np.einsum("nr,nrk->nk", u, D)  # (n, m)
    outside = _plane_layout(m, tuple(grp.tolist()))[1]
    fixed = np.copysign(1.0, so)
    fixed[:, grp] = 0.0
    with np.errstate(invalid="ignore"):
        tied_out = np.abs(so[:, outside]) <= thr[:, None]
    extra = tied_out.any(axis=1)
    vo = np.einsum("nrk,nk->nr", G, fixed)
    combos = _all_signs(grp.size)
    V = vo[:, :, None] + np.matmul(G[:, :, grp], combos.T)  # (n, 3, 2^g)
    val = _dot3(V, V)
    c = np.argmax(val, axis=1)
    sig = fixed.copy()
    sig[:, grp] = combos[c]
    best.offer(np.arange(n), val[np.arange(n), c], sig)
    if extra.any():
        tied = np.zeros((int(extra.sum()), m), dtype=bool)
        tied[:, grp] = True
        tied[:, outside] = tied_out[extra]
        flip = tied.copy()
        flip[:, grp] = False
        ties.append((np.flatnonzero(extra), fixed[extra], tied, val[extra, c[extra]], flip))
    bad = thr > PLANE_SPREAD_MAX
    return bad, [sin, near]


def zonotope_max_batch(Gh: np.ndarray, planes=()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched zonotope vertices for ``Gh`` ``(N, 3, m)``: values, σ, and a mask of problems
    that need :func:`zonotope_max` instead (genuinely degenerate: a column nearly parallel to
    two others, more than ``TIE_MAX`` columns through one corner (rank below 3 among them), or a
    plane group that is not coplanar).

    ``planes`` lists groups of columns known to span a plane (e.g. the two struts of a shared
    platform joint and that joint's three coordinates): their circles all meet at the plane's
    normal, where every sign choice of the group is a candidate.
    """
    N, r, m = Gh.shape
    if r != 3:
        raise ValueError(f"zonotope_max_batch: expected 3 rows, got {r}")
    planes = [np.asarray(g, dtype=int) for g in planes]
    pairs = _corner_layout(m, planes)
    best_all = np.zeros(N)
    sig_all = np.ones((N, m))
    needs = np.zeros(N, dtype=bool)
    per = max(1, CHUNK_ELEMENTS // max(pairs.shape[0] * m, 1))
    for a in range(0, N, per):
        G = Gh[a:a + per]
        n = G.shape[0]
        norms, D = _unit_columns(G)
        best = _Best(n, m)
        ties: list[tuple] = []
        s, sin, thr = _pair_corners(D, pairs)
        with np.errstate(invalid="ignore"):
            rr, pp = _extra_ties(s, thr, pairs, sin >= SIN_DROP)
        if rr.size:
            se = s[rr, :, pp]  # (E, m)
            tied = np.abs(se) <= thr[rr, pp][:, None]
            tied[np.arange(rr.size), pairs[pp, 0]] = True
            tied[np.arange(rr.size), pairs[pp, 1]] = True
            fixed = np.copysign(1.0, se)
        four = _four_cells(G, np.matmul(G.transpose(0, 2, 1), G), s, pairs, best)  # overwrites s
        sins, near_pairs = [sin], [pairs]
        bad = np.zeros(n, dtype=bool)
        for grp in planes:
            b, (gsin, gpairs) = _plane_cells(G, D, grp, best, ties)
            bad |= b
            sins.append(gsin)
            near_pairs.append(gpairs)
        if rr.size:  # the pair corners' ties first, as they were found
            flip = tied.copy()
            flip[np.arange(rr.size), pairs[pp, 0]] = False
            flip[np.arange(rr.size), pairs[pp, 1]] = False
            ties.insert(0, (rr, fixed, tied, four[rr, pp], flip))
        for rows, fixed, tied, base, flip in ties:
            keep = _may_win(best, norms, rows, tied, base, flip)
            bad[_tied_cells(G, rows[keep], fixed[keep], tied[keep], best)] = True
        bad |= _near_parallel(n, m, np.concatenate(sins, axis=1), np.concatenate(
            [np.asarray(q).reshape(-1, 2) for q in near_pairs]))
        sig = best.sig
        v = np.einsum("nrk,nk->nr", G, sig)
        best_all[a:a + per], sig_all[a:a + per] = np.einsum("nr,nr->n", v, v), sig
        needs[a:a + per] = bad
    return best_all, sig_all, needs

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

Values are evaluated on ``Ĝ`` itself; ``rounding_pad`` bounds the floating-point error.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

EPS = np.finfo(float).eps
#: Largest number of variables enumerated exhaustively.
MAX_ENUMERATE = 22
#: ``|ĝ_kᵀu₀| ≤ TIE_RTOL‖ĝ_k‖`` counts as a tie at an arrangement corner.
TIE_RTOL = 1e-9
#: Singular values below ``RANK_RTOL·σ₁`` count as zero when projecting onto the range of Ĝ.
RANK_RTOL = 1e-12
#: Poses per chunk in batched enumeration (bounds memory).
CHUNK = 4096


def sign_patterns(m: int) -> np.ndarray:
    """All ``2^(m-1)`` sign vectors with ``σ_0 = +1``, shape ``(2^(m-1), m)``."""
    if m == 0:
        return np.ones((1, 0))
    k = np.arange(2 ** (m - 1))[:, None]
    bits = (k >> np.arange(m - 1)) & 1
    return np.concatenate([np.ones((k.shape[0], 1)), 1.0 - 2.0 * bits], axis=1)


def rounding_pad(Gh: np.ndarray) -> np.ndarray:
    """Bound on the rounding error of a computed ``‖Ĝσ‖``: ``4(m + r)·eps·Σ‖ĝ_k‖``."""
    r, m = Gh.shape[-2:]
    return 4.0 * (m + r) * EPS * np.linalg.norm(Gh, axis=-2).sum(axis=-1)


def enumerate_max(Gh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``max ‖Ĝσ‖²`` by enumeration; ``Gh`` ``(N, r, m)`` → values ``(N,)``, σ ``(N, m)``."""
    N, r, m = Gh.shape
    if m > MAX_ENUMERATE:
        raise ValueError(f"enumeration: m = {m} exceeds MAX_ENUMERATE = {MAX_ENUMERATE}")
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


def _planar_cells_batch(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sign vectors of the cells of ``g`` lines through the origin, batched: ``X`` ``(n, 2, g)``
    → ``(n, 2g, g)`` signs, and a mask of problems with coincident lines (ties)."""
    n, _, g = X.shape
    crit = np.arctan2(X[:, 1], X[:, 0]) + np.pi / 2  # (n, g)
    ang = np.sort(np.concatenate([crit, crit + np.pi], axis=1) % (2 * np.pi), axis=1)
    nxt = np.concatenate([ang[:, 1:], ang[:, :1] + 2 * np.pi], axis=1)
    mids = 0.5 * (ang + nxt)
    D = np.stack([np.cos(mids), np.sin(mids)], axis=1)  # (n, 2, 2g)
    P = np.einsum("nrk,nrc->nck", X, D)  # (n, 2g, g)
    norms = np.linalg.norm(X, axis=1)  # (n, g)
    tie = (np.abs(P) <= TIE_RTOL * norms[:, None, :]).any(axis=(1, 2)) | \
        ((nxt - ang) <= 1e-12).any(axis=1)
    return np.where(P >= 0, 1.0, -1.0), tie


def zonotope_max_batch(Gh: np.ndarray, planes=()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched zonotope vertices for ``Gh`` ``(N, 3, m)``: values, σ, and a mask of problems
    with unexpected ties or rank below 3 that need :func:`zonotope_max` instead.

    ``planes`` lists groups of columns known to span a plane (e.g. the two struts of a shared
    platform joint and that joint's three coordinates): their circles all meet at the plane's
    normal, where the cells are enumerated as a planar arrangement.
    """
    N, r, m = Gh.shape
    if r != 3:
        raise ValueError(f"zonotope_max_batch: expected 3 rows, got {r}")
    in_plane = np.full((m, m), False)
    for grp in planes:
        in_plane[np.ix_(grp, grp)] = True
    pairs = np.array([(i, j) for i, j in combinations(range(m), 2) if not in_plane[i, j]])
    P = pairs.shape[0]
    combos = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
    best = np.zeros(N)
    sig = np.ones((N, m))
    needs = np.zeros(N, dtype=bool)
    per = max(1, CHUNK * 16 // max(P, 1))
    for a in range(0, N, per):
        G = Gh[a:a + per]
        n = G.shape[0]
        norms = np.linalg.norm(G, axis=1)  # (n, m)
        hi, hj = G[:, :, pairs[:, 0]], G[:, :, pairs[:, 1]]  # (n, 3, P)
        U = np.cross(hi, hj, axis=1)
        un = np.linalg.norm(U, axis=1)  # (n, P)
        sin = un / np.maximum(norms[:, pairs[:, 0]] * norms[:, pairs[:, 1]], 1e-300)
        s = np.einsum("nrp,nrk->npk", U, G) / np.maximum(un, 1e-300)[..., None]
        tied = np.abs(s) <= TIE_RTOL * norms[:, None, :]
        tied[:, np.arange(P), pairs[:, 0]] = False
        tied[:, np.arange(P), pairs[:, 1]] = False
        bad = tied.any(axis=(1, 2)) | (sin < 1e-6).any(axis=1)
        S0 = np.where(s >= 0, 1.0, -1.0)
        S0[:, np.arange(P), pairs[:, 0]] = 0.0
        S0[:, np.arange(P), pairs[:, 1]] = 0.0
        v0 = np.einsum("nrk,npk->npr", G, S0)  # (n, P, 3)
        V = (v0[:, :, None, :] + combos[None, None, :, 0, None] * hi.transpose(0, 2, 1)[:, :, None]
             + combos[None, None, :, 1, None] * hj.transpose(0, 2, 1)[:, :, None])
        val = np.einsum("npcr,npcr->npc", V, V).reshape(n, P * 4)
        k = np.argmax(val, axis=1)
        top = val[np.arange(n), k]
        p, c = k // 4, k % 4
        S = S0[np.arange(n), p].copy()
        S[np.arange(n), pairs[p, 0]] = combos[c, 0]
        S[np.arange(n), pairs[p, 1]] = combos[c, 1]
        for grp in planes:
            grp = np.asarray(grp)
            others = np.setdiff1d(np.arange(m), grp)
            u = np.cross(G[:, :, grp[0]], G[:, :, grp[1]])
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
            e1 = np.cross(u, np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(u, e1)
            X = np.stack([np.einsum("nr,nrk->nk", e1, G[:, :, grp]),
                          np.einsum("nr,nrk->nk", e2, G[:, :, grp])], axis=1)
            cells, tie = _planar_cells_batch(X)
            so = np.einsum("nr,nrk->nk", u, G[:, :, others])
            off = np.abs(np.einsum("nr,nrk->nk", u, G[:, :, grp])) > 1e-8 * norms[:, grp]
            bad |= tie | (np.abs(so) <= TIE_RTOL * norms[:, others]).any(axis=1) | off.any(axis=1)
            vo = np.einsum("nrk,nk->nr", G[:, :, others], np.where(so >= 0, 1.0, -1.0))
            Vc = vo[:, None, :] + np.einsum("nrk,nck->ncr", G[:, :, grp], cells)
            vc = np.einsum("ncr,ncr->nc", Vc, Vc)
            kc = np.argmax(vc, axis=1)
            win = vc[np.arange(n), kc] > top
            top = np.where(win, vc[np.arange(n), kc], top)
            S[np.ix_(win, others)] = np.where(so[win] >= 0, 1.0, -1.0)
            S[np.ix_(win, grp)] = cells[win, kc[win]]
        best[a:a + per], sig[a:a + per], needs[a:a + per] = top, S, bad
    return best, sig, needs


def exact_max(Gh: np.ndarray, planes=()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ``max ‖Ĝσ‖²`` for a batch ``(N, r, m)`` by the cheaper exact path.

    Returns values ``(N,)``, maximising σ ``(N, m)`` and an additive pad ``(N,)`` (on ``‖Ĝσ‖``)
    covering rounding and rank truncation. Raises ``ValueError`` when neither path applies
    (rank above 3 and m above ``MAX_ENUMERATE``). ``planes``: see :func:`zonotope_max_batch`.
    """
    N, r, m = Gh.shape
    if m <= 10 or (m <= MAX_ENUMERATE and r > 3):
        val, sig = enumerate_max(Gh)
        return val, sig, rounding_pad(Gh)
    if r == 3:
        val, sig, needs = zonotope_max_batch(Gh, planes)
        pad = rounding_pad(Gh)
        for k in np.flatnonzero(needs):
            val[k], sig[k], tp = zonotope_max(Gh[k])
            pad[k] += tp
        return val, sig, pad
    val = np.empty(N)
    sig = np.empty((N, m))
    pad = rounding_pad(Gh)
    for k in range(N):
        val[k], sig[k], tp = zonotope_max(Gh[k])
        pad[k] += tp
    return val, sig, pad

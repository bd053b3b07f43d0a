"""Lower bounds: corner search for ``max ‖Ĝσ‖`` over ``σ ∈ {±1}ᵐ`` (``Ĝ = G diag(t)``).

Every corner is a witness: its value is a lower bound of the maximum. Strategies:

- ``coordinate_search``: the first paper's baseline, a coordinate-axis search from σ = +1,
  flipping one sign at a time while the error grows.
- ``fixed_point``: σ ← sign(ĜᵀĜσ). At the maximum σ* maximises the linear function
  ``⟨ĜᵀĜσ*, σ⟩`` (else moving along it would grow the convex objective), so the optimum is a
  fixed point; each step never decreases ‖Ĝσ‖.
- ``direction_corners``: σ = sign(Ĝᵀu) for directions u of the range: the eigenvectors of
  ĜĜᵀ, seeded random directions, and samples u ~ N(0, Y) of the relaxation's solution
  (randomised rounding), each improved by ``fixed_point``.
- ``local_search``: best-improvement 1-flip and 2-flip moves until no move improves.

>>> import numpy as np
>>> Gh = np.array([[1.0, 1.0, -1.0]])
>>> value, sigma, _ = corner_search(Gh)
>>> value, sigma.tolist()
(9.0, [1.0, 1.0, -1.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CornerSearchOptions:
    """``n_directions`` random range directions, ``n_rounding`` samples of the relaxation,
    ``n_polish`` best distinct corners improved by local search (2-flip when ``two_flip``)."""

    n_directions: int = 48
    n_rounding: int = 32
    n_polish: int = 4
    two_flip: bool = True
    max_steps: int = 1000
    seed: int = 0


def values(Gh: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``‖Ĝσ‖²`` for each row σ of ``S`` ``(K, m)``."""
    V = S @ Gh.T
    return np.einsum("kr,kr->k", V, V)


def _sign(x: np.ndarray) -> np.ndarray:
    return np.where(x >= 0, 1.0, -1.0)


def coordinate_search(Gh: np.ndarray, sigma=None, max_sweeps: int = 100):
    """The paper's coordinate-axis search: sweep j = 0..m-1, flip σ_j when it grows ‖Ĝσ‖."""
    m = Gh.shape[1]
    s = np.ones(m) if sigma is None else np.array(sigma, dtype=float)
    v = Gh @ s
    sq = np.einsum("rk,rk->k", Gh, Gh)
    for _ in range(max_sweeps):
        improved = False
        for j in range(m):
            gain = -4.0 * s[j] * (Gh[:, j] @ v) + 4.0 * sq[j]
            if gain > 0:
                v -= 2.0 * s[j] * Gh[:, j]
                s[j] = -s[j]
                improved = True
        if not improved:
            break
    return float(v @ v), s


def fixed_point(Gh: np.ndarray, S: np.ndarray, max_steps: int = 100) -> np.ndarray:
    """Iterate σ ← sign(ĜᵀĜσ) on every row of ``S`` until none changes."""
    A = Gh.T @ Gh
    S = S.copy()
    for _ in range(max_steps):
        new = _sign(S @ A)
        if np.array_equal(new, S):
            break
        S = new
    return S


def direction_corners(Gh: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Corners ``sign(Ĝᵀu)`` for the columns u of ``U`` ``(r, K)``, shape ``(K, m)``."""
    return _sign((Gh.T @ U).T)


def local_search(Gh: np.ndarray, sigma: np.ndarray, two_flip: bool = True,
                 max_steps: int = 1000):
    """Best-improvement 1-flip / 2-flip ascent from ``sigma``; returns ``(‖Ĝσ‖², σ)``."""
    s = np.array(sigma, dtype=float)
    A = Gh.T @ Gh
    d = np.diag(A)
    for _ in range(max_steps):
        Av = A @ s
        gain1 = -4.0 * s * Av + 4.0 * d  # flip j
        j = int(np.argmax(gain1))
        if gain1[j] > 1e-15 * max(d.sum(), 1e-300):
            s[j] = -s[j]
            continue
        if not two_flip or s.size < 2:
            break
        gain2 = gain1[:, None] + gain1[None, :] + 8.0 * np.outer(s, s) * A
        np.fill_diagonal(gain2, -np.inf)
        jk = np.unravel_index(int(np.argmax(gain2)), gain2.shape)
        j, k = int(jk[0]), int(jk[1])
        if gain2[j, k] > 1e-15 * max(d.sum(), 1e-300):
            s[j], s[k] = -s[j], -s[k]
            continue
        break
    v = Gh @ s
    return float(v @ v), s


def corner_search(Gh: np.ndarray, options: CornerSearchOptions = CornerSearchOptions(),
                  Y: np.ndarray | None = None):
    """Best corner found by every strategy: ``(‖Ĝσ‖², σ, strategy name)``.

    ``Y`` (r × r, PSD) is the relaxation's solution for randomised rounding.
    """
    r, m = Gh.shape
    if m == 0:
        return 0.0, np.ones(0), "empty"
    rng = np.random.default_rng(options.seed)
    pools = {}
    best_val, best_s = coordinate_search(Gh)
    best_name = "coordinate"
    _, vecs = np.linalg.eigh(Gh @ Gh.T)
    pools["eigen"] = vecs
    pools["direction"] = rng.standard_normal((r, options.n_directions))
    if Y is not None and options.n_rounding > 0:
        w, V = np.linalg.eigh((Y + Y.T) / 2)
        L = V * np.sqrt(np.clip(w, 0, None))
        pools["rounding"] = L @ rng.standard_normal((r, options.n_rounding))
    cand, names = [], []
    for name, U in pools.items():
        S = fixed_point(Gh, direction_corners(Gh, U), options.max_steps)
        cand.append(S)
        names += [name] * S.shape[0]
    S = np.concatenate(cand)
    val = values(Gh, S)
    order = np.argsort(-val)
    k0 = int(order[0])
    if val[k0] > best_val:
        best_val, best_s, best_name = float(val[k0]), S[k0], names[k0]
    seen = set()
    for k in order:
        key = tuple(S[k] * S[k][0])
        if key in seen:
            continue
        seen.add(key)
        v, s = local_search(Gh, S[k], options.two_flip, options.max_steps)
        if v > best_val * (1 + 1e-15):
            best_val, best_s, best_name = v, s, names[k] + "+local"
        if len(seen) >= options.n_polish:
            break
    return best_val, best_s, best_name


# --- Batched over poses ---------------------------------------------------------------------


def _values_batch(Gh: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``‖Ĝσ‖²`` for every σ of ``S`` ``(N, K, m)``, ``Gh`` ``(N, r, m)`` → ``(N, K)``."""
    V = S @ Gh.transpose(0, 2, 1)
    return np.einsum("nkr,nkr->nk", V, V)


def _fixed_point_batch(Gh: np.ndarray, S: np.ndarray, max_steps: int) -> np.ndarray:
    """σ ← sign(ĜᵀĜσ) on every ``(N, K, m)`` start until none changes (never decreases)."""
    S = S.copy()
    live = np.arange(Gh.shape[0])
    for _ in range(max_steps):
        g = Gh[live]
        new = 1.0 - 2.0 * (((S[live] @ g.transpose(0, 2, 1)) @ g) < 0)  # _sign, faster
        changed = np.any(new != S[live], axis=(1, 2))
        if not changed.any():
            break
        S[live[changed]] = new[changed]
        live = live[changed]
    return S


def _coordinate_batch(Gh: np.ndarray, max_sweeps: int) -> np.ndarray:
    """:func:`coordinate_search` from σ = +1 on every pose at once (the loop is over j)."""
    N, r, m = Gh.shape
    s = np.ones((N, m))
    v = Gh.sum(axis=2)
    sq = np.einsum("nrk,nrk->nk", Gh, Gh)
    for _ in range(max_sweeps):
        improved = False
        for j in range(m):
            gain = -4.0 * s[:, j] * np.einsum("nr,nr->n", Gh[:, :, j], v) + 4.0 * sq[:, j]
            flip = gain > 0
            if flip.any():
                v -= np.where(flip, 2.0 * s[:, j], 0.0)[:, None] * Gh[:, :, j]
                s[:, j] = np.where(flip, -s[:, j], s[:, j])
                improved = True
        if not improved:
            break
    return s


def _local_search_batch(Gh: np.ndarray, S: np.ndarray, two_flip: bool, max_steps: int):
    """:func:`local_search` (best-improvement 1-flip, then 2-flip) on ``(N, P, m)`` starts."""
    N, P, m = S.shape
    A = Gh.transpose(0, 2, 1) @ Gh  # (N, m, m)
    d = np.einsum("njj->nj", A)
    thresh = (1e-15 * np.maximum(d.sum(axis=1), 1e-300))[:, None]
    S_all = S.copy()
    live = np.arange(N)
    cols = np.arange(P)[None, :]
    for _ in range(max_steps):
        S, A_, d_, th = S_all[live], A[live], d[live], thresh[live]
        rows = np.arange(live.size)[:, None]
        Av = S @ A_  # A symmetric
        gain1 = -4.0 * S * Av + 4.0 * d_[:, None, :]
        j = np.argmax(gain1, axis=2)
        g1 = np.take_along_axis(gain1, j[..., None], axis=2)[..., 0]
        flip1 = g1 > th
        moved = flip1
        S[rows, cols, j] = np.where(flip1, -S[rows, cols, j], S[rows, cols, j])
        if two_flip and m >= 2:
            stay = ~flip1
            if stay.any():
                gain2 = gain1[..., :, None] + gain1[..., None, :] \
                    + 8.0 * S[..., :, None] * S[..., None, :] * A_[:, None]
                gain2[..., np.arange(m), np.arange(m)] = -np.inf
                flat = gain2.reshape(live.size, P, m * m)
                jk = np.argmax(flat, axis=2)
                g2 = np.take_along_axis(flat, jk[..., None], axis=2)[..., 0]
                flip2 = stay & (g2 > th)
                j2, k2 = jk // m, jk % m
                for jj in (j2, k2):
                    S[rows, cols, jj] = np.where(flip2, -S[rows, cols, jj], S[rows, cols, jj])
                moved = moved | flip2
        S_all[live] = S
        live = live[np.any(moved, axis=1)]
        if live.size == 0:
            break
    return S_all


def corner_search_batch(Gh: np.ndarray, Y: np.ndarray | None = None,
                        options: CornerSearchOptions = CornerSearchOptions(),
                        upper: np.ndarray | None = None, rtol: float = 0.0):
    """:func:`corner_search` for a batch ``Gh`` ``(N, r, m)``: ``(‖Ĝσ‖² (N,), σ (N, m))``.

    The strategies of :func:`corner_search`, each applied to all poses at once: the paper's
    coordinate search from σ = +1; corners ``sign(Ĝᵀu)`` for the eigenvectors of ĜĜᵀ, for
    ``n_directions`` seeded random directions (the same for every pose), and, given ``Y``
    ``(N, r, r)`` (:func:`~hexcert.bounds.relaxation.sdp_bound_batch`), for ``n_rounding``
    samples ``u ~ N(0, Y)``; each improved by the fixed point σ ← sign(ĜᵀĜσ); then the
    ``n_polish`` best distinct corners of each pose (σ and -σ are one) by the 1-flip / 2-flip
    ascent. Every value is ``‖Ĝσ‖²`` of the σ returned, a lower bound of the maximum.

    Given proved bounds ``upper`` ``(N,)`` on ``max ‖Ĝσ‖`` (e.g. the relaxation's), a pose
    whose coordinate-search corner already has ``‖Ĝσ‖ ≥ (1 - rtol)·upper`` is done: no other
    corner can be better by more than ``rtol`` relative, and the remaining strategies run on
    the other poses only (on the 6-3 map the coordinate search meets the SDP bound to 1e-9 on
    about 60 % of the poses, nearly every pose where any strategy does). The seeded
    directions are the same for every pose, so the poses searched further get the corners
    they would get without ``upper``.

    >>> import numpy as np
    >>> vals, S = corner_search_batch(np.array([[[1.0, 1.0, -1.0]], [[2.0, 0.0, 1.0]]]))
    >>> vals.tolist(), S.tolist()
    ([9.0, 9.0], [[1.0, 1.0, -1.0], [1.0, 1.0, 1.0]])
    """
    from .._checks import as_array

    Gh = as_array(Gh, "Gh", (None, None, None))
    N, r, m = Gh.shape
    if N == 0 or m == 0:
        return np.zeros(N), np.ones((N, m))
    if Y is not None:
        Y = as_array(Y, "Y", (N, r, r))
    first = _coordinate_batch(Gh, options.max_steps)
    if upper is not None:
        upper = as_array(upper, "upper", (N,))
        v = np.einsum("nrm,nm->nr", Gh, first)
        val = np.einsum("nr,nr->n", v, v)
        rest = np.flatnonzero(~(np.sqrt(val) >= (1.0 - rtol) * upper))
        if rest.size < N:
            if rest.size:
                vr, sr = _search_rest(Gh[rest], first[rest], None if Y is None else Y[rest],
                                      options)
                val[rest], first[rest] = vr, sr
            return val, first
    return _search_rest(Gh, first, Y, options)


def _search_rest(Gh: np.ndarray, first: np.ndarray, Y: np.ndarray | None,
                 options: CornerSearchOptions):
    """Every strategy of :func:`corner_search_batch` after the coordinate search, whose corners
    ``first`` ``(N, m)`` are given."""
    N, r, m = Gh.shape
    rng = np.random.default_rng(options.seed)
    pools = [first[:, None, :]]
    _, vecs = np.linalg.eigh(Gh @ Gh.transpose(0, 2, 1))
    dirs = [vecs, np.broadcast_to(rng.standard_normal((r, options.n_directions)),
                                  (N, r, options.n_directions))]
    if Y is not None and options.n_rounding > 0:
        w, V = np.linalg.eigh((Y + Y.transpose(0, 2, 1)) / 2)
        L = V * np.sqrt(np.clip(w, 0, None))[:, None, :]
        dirs.append(L @ rng.standard_normal((r, options.n_rounding)))
    U = np.concatenate(dirs, axis=2)  # (N, r, K)
    starts = _sign(Gh.transpose(0, 2, 1) @ U).transpose(0, 2, 1)  # (N, K, m)
    pools.append(_fixed_point_batch(Gh, starts, options.max_steps))
    S = np.concatenate(pools, axis=1)
    val = _values_batch(Gh, S)
    # the n_polish best distinct corners (σ ~ -σ) of each pose
    top = min(S.shape[1], 4 * max(1, options.n_polish))  # look for distinct ones among these
    order = np.argsort(-val, axis=1, kind="stable")[:, :top]
    S = np.take_along_axis(S, order[..., None], axis=1)
    canon = S * S[..., :1]
    same = np.all(canon[:, :, None, :] == canon[:, None, :, :], axis=3)
    dup = np.any(np.tril(same, k=-1), axis=2)  # equal to a better-ranked one
    rank = np.where(dup, np.inf, np.arange(S.shape[1])[None, :])
    pick = np.argsort(rank, axis=1, kind="stable")[:, :max(1, options.n_polish)]
    P = np.take_along_axis(S, pick[..., None], axis=1)
    P = _local_search_batch(Gh, P, options.two_flip, options.max_steps)
    cand = np.concatenate([S[:, :1], P], axis=1)
    cv = _values_batch(Gh, cand)
    k = np.argmax(cv, axis=1)
    best = cand[np.arange(N), k]
    return cv[np.arange(N), k], best

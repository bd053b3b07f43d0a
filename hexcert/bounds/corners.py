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
        j, k = np.unravel_index(int(np.argmax(gain2)), gain2.shape)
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

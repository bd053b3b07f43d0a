"""Compiled loops of the nonlinear certificate (:mod:`hexcert.nonlinear`), one pose at a time.

The bounds are stated and proved in :mod:`hexcert.nonlinear` and ``docs/nonlinear.md``; a
kernel here evaluates the same expressions term by term, without the ``(N, n, ...)``
temporaries the batched numpy form needs. Only the order of the floating-point sums differs,
which the rounding pads of the bounds cover (they are relative to the sums of absolute
values, whatever the order). Compiled by numba on first use and cached beside this file.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _dev(coef, lk, t_own, pts_c, n_own):  # pragma: no cover
    """The own variables' terms of :func:`along_values_kernel` at one point ``σ_c``:
    ``Σ t |X'(σ_c) ∓ λ_± k|`` (at the point and at its opposite, for both multipliers)."""
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    d3 = 0.0
    for i in range(6):
        for o in range(n_own):
            x = 0.0
            for l in range(6):
                x += coef[i, o, l] * pts_c[l]
            t = t_own[i, o]
            # X at σ* with sign +: |X' - λ₊k| at σ_c, |X' + λ₊k| at -σ_c;
            # -X at -σ*: |X' + λ₋k| at σ_c, |X' - λ₋k| at -σ_c
            d0 += t * abs(x - lk[0, i, o])
            d2 += t * abs(x + lk[0, i, o])
            d1 += t * abs(x + lk[1, i, o])
            d3 += t * abs(x - lk[1, i, o])
    return d0, d1, d2, d3


@njit(cache=True)
def _perp_square(side, width, rn):  # pragma: no cover
    """``(‖P⊥ J⁻¹ s‖ + β⊥ + ‖rest‖)²`` of :func:`along_values_kernel` at one point (``rn``
    is 0 without a rest)."""
    t = side + width + rn
    return t * t


@njit(cache=True)
def _entries(out, mask, p, c, e_at, e_op, d0, d1, d2, d3, slack, sd):  # pragma: no cover
    """The entries of :func:`along_values_kernel` at point ``c`` and its opposite from the
    branches ``g^±`` without the own variables' terms (``e_at``, ``e_op``) and those terms
    (``d0``-``d3``, exact or bounded): ``(max(g⁺, g⁻, 0) + slack)² + sd``, 0 where unwanted."""
    ga = max(max(e_at[0, c] + d0, e_at[1, c] + d1), 0.0) + slack
    go = max(max(e_op[0, c] + d2, e_op[1, c] + d3), 0.0) + slack
    out[p, 0, c] = ga * ga + sd if mask[p, 0, c] else 0.0
    out[p, 1, c] = go * go + sd if mask[p, 1, c] else 0.0


@njit(cache=True)
def _keep_bounds(out, p, done):  # pragma: no cover
    """The entries of pose ``p`` not computed exactly keep their bound ``F̄``, raised by
    10⁻¹² for its rounding (:func:`along_values_kernel`'s early stops)."""
    for k in range(done.size):
        if not done[k]:
            out[p, 0, k] *= 1 + 1e-12
            out[p, 1, k] *= 1 + 1e-12


@njit(cache=True)
def _halves(ell, lams, tau, V, basis, w_up, w_lo, ps, p, S, first, H, P, X):  # pragma: no cover
    """The parts of :func:`along_values_kernel`'s linear functions at the corners from the
    coordinates ``first..first+2`` at the sign patterns ``S`` (``(4, 3)`` or ``(8, 3)``,
    :func:`_corner_halves`): ``H`` ``(5, ·)`` of ``ℓ_u·σ``, ``ℓ_e₁·σ``, ``ℓ_e₂·σ``, ``Σ λ_± τ σ``;
    with ``basis`` ``P`` ``(6, ·)`` of ``v_aᵀσ``, otherwise ``X`` ``(4, ·)`` of Gershgorin's
    excesses ``Σ w^± (σ ∓ σ*)²`` (up at ``σ``, up at ``-σ``, low at ``σ``, low at ``-σ``). A
    corner's value is the sum of its two halves'."""
    for j in range(S.shape[0]):
        for h in range(5):
            H[h, j] = 0.0
        for h in range(4):
            X[h, j] = 0.0
        for x in range(3):
            sx = S[j, x]
            a = first + x
            H[0, j] += ell[p, 0, a] * sx
            H[1, j] += ell[p, 1, a] * sx
            H[2, j] += ell[p, 2, a] * sx
            H[3, j] += lams[0, a] * tau[p, a] * sx
            H[4, j] += lams[1, a] * tau[p, a] * sx
            if not basis:
                d = sx - ps[a]
                e = sx + ps[a]
                X[0, j] += w_up[p, a] * d * d
                X[1, j] += w_up[p, a] * e * e
                X[2, j] += w_lo[p, a] * d * d
                X[3, j] += w_lo[p, a] * e * e
        if basis:
            for a in range(6):
                t = 0.0
                for x in range(3):
                    t += V[p, first + x, a] * S[j, x]
                P[a, j] = t


@njit(cache=True)
def along_values_kernel(ell, pts, sig, Q, quad, qabs, w_up, w_lo, V, basis, const_up,
                        const_lo, mu, Y, Yc, at, k_own, t_own, tau, pad, b_perp, fr0, rest,
                        has_rest, dual_share, at_corners, mask, exact, floor,
                        ceiling):  # pragma: no cover
    """``F`` ``(N, 2, n)`` of :func:`hexcert.nonlinear.along_values`, written out per pose:
    ``ell`` ``(N, 3, 6)`` the rows ``ℓ`` in the ``σ`` box, ``pts`` ``(N, n, 6)``, ``sig``
    ``(N, 6)`` the corner ``σ*``, ``Q`` ``(N, 6, 6)`` the form ``Q̂_u``, ``quad`` ``(N, 32)``
    its values at the corners (used where ``at_corners``), ``qabs`` ``(N,)`` the magnitude of
    its computed terms; the excess forms ``N^± = Σ_a w_a v_a v_aᵀ`` of ``g^±`` from their
    weights ``w_up``, ``w_lo`` ``(N, 6)`` and the basis ``V`` ``(N, 6, 6)`` (columns ``v_a``;
    the unit vectors where not ``basis``); ``const_up``/``const_lo`` ``(N,)``, the row ``mu``
    ``(N, 6)`` and the strut forms' ``Y``
    ``(N, 6, own, 6)`` (``X'_ij = μ_i Y_ij``) and ``Yc`` ``(N, 6, 32)``, ``k_own``
    ``(N, 6, own)``, ``t_own`` ``(6, own)``, ``tau`` ``(N, 6)``, ``pad``, ``b_perp``
    ``(N,)``, ``fr0`` ``(N, 3)`` the direction ``u``, ``rest`` ``(N, 3)`` (used where
    ``has_rest``).

    Only the entries where ``mask`` ``(N, 2, n)`` is set are wanted (the others are 0). The own
    variables' terms are first bounded by the triangle inequality,
    ``Σ t |X' ∓ λ k| ≤ Σ_io t_io |μ_i Y_io σ| + Σ_i |λ_i| Σ_o t_io |k_io|``, with
    ``Σ_o t_io |Y_io σ_c| = Yc_ic`` at the 32 corners of :data:`hexcert.nonlinear.CORNERS`
    (``at_corners``) and ``≤ Σ_l |σ_l| Σ_o t_io |Y_iol|`` elsewhere, which gives an upper bound
    ``F̄ ≥ F`` at every point; the exact ``F`` is computed at the points in decreasing order of
    ``F̄`` until ``F̄`` falls below the largest exact value, and the others keep ``F̄`` (raised
    by 10⁻¹² for its rounding): every wanted entry is still at least ``F``, and the largest is
    exact, at the same point. With ``exact``, every wanted entry is computed exactly.

    ``floor``, ``ceiling`` ``(N,)`` (not with ``exact``; ``-inf``, ``inf`` for none): a value the
    caller's maximum already reaches, so that points whose ``F̄`` is below it are left with
    ``F̄``; and one above which the caller keeps another bound, so that once an exact value
    reaches it the others are left with ``F̄``. The largest entry is then exact where it is
    above ``floor`` and below ``ceiling``, and every entry is at least ``F``.

    Also ``star`` ``(N,)``: the largest entry is that of a branch exact at ``±σ*`` (``g⁺`` at
    ``σ*``, ``g⁻`` at ``-σ*``, whose tangent excess vanishes there), so that it is the same
    for every choice of the excess forms ``N^±`` (but for the pad)."""
    N, n = pts.shape[0], pts.shape[1]
    n_own = Y.shape[2]
    out = np.empty((N, 2, n))
    star = np.zeros(N, dtype=np.bool_)
    ps = np.empty(6)
    at_star = np.empty((6, n_own))
    coef = np.empty((6, n_own, 6))
    cand = np.empty((6, n_own + 1))
    common = np.empty((6, n_own + 1))
    tau_rest = np.empty(6)
    kt = np.empty(6)
    lams = np.empty((2, 6))
    lk = np.empty((2, 6, n_own))
    dev = np.empty((4, n))      # dev_at[+], dev_at[-], dev_op[+], dev_op[-]
    e_at = np.empty((2, n))     # g⁺, g⁻ at σ_c without the own variables' terms
    e_op = np.empty((2, n))
    side = np.empty(n)
    done = np.empty(n, dtype=np.bool_)
    W = np.empty(6)
    SA, SB = _corner_halves()
    HA = np.empty((5, 4))
    HB = np.empty((5, 8))
    PA = np.empty((6, 4))
    PB = np.empty((6, 8))
    XA = np.empty((4, 4))
    XB = np.empty((4, 8))
    for p in range(N):
        ap = at[p]
        for a in range(6):
            if basis:
                s = 0.0
                for j in range(6):
                    s += V[p, j, a] * sig[p, j]
                ps[a] = s
            else:
                ps[a] = sig[p, a]
        if not at_corners:      # Σ_i |μ_i| Σ_o t_io |Y_iol|: the own terms' bound off the corners
            for l in range(6):
                W[l] = 0.0
            for i in range(6):
                m_i = abs(mu[p, i])
                for l in range(6):
                    s = 0.0
                    for o in range(n_own):
                        s += t_own[i, o] * abs(Y[ap, i, o, l])
                    W[l] += m_i * s
        for i in range(6):
            for o in range(n_own):
                s = 0.0
                for l in range(6):
                    c = mu[p, i] * Y[ap, i, o, l]
                    coef[i, o, l] = c
                    s += c * sig[p, l]
                at_star[i, o] = s
        # the multipliers: breakpoints of the aligned own variables, and 0
        for i in range(6):
            ks = 0.0
            for o in range(n_own):
                ks += abs(k_own[p, i, o]) * t_own[i, o]
            kt[i] = ks
            tau_rest[i] = max(tau[p, i] - ks, 0.0) + pad[p] * tau[p, i]
            for o in range(n_own):
                # (a strut without tolerance has k = 0 and τ_i = 0: no breakpoint)
                if k_own[p, i, o] != 0.0 and \
                        abs(k_own[p, i, o]) * t_own[i, o] >= dual_share * tau[p, i]:
                    cand[i, o] = at_star[i, o] / k_own[p, i, o]
                else:
                    cand[i, o] = 0.0
            cand[i, n_own] = 0.0
            for c in range(n_own + 1):
                s = 0.0
                for o in range(n_own):
                    s += t_own[i, o] * abs(at_star[i, o] - cand[i, c] * k_own[p, i, o])
                common[i, c] = abs(cand[i, c]) * tau_rest[i] + s
        lam_abs0 = 0.0
        lam_abs1 = 0.0
        for si in range(2):
            sign = 1.0 if si == 0 else -1.0
            for i in range(6):
                ts = tau[p, i] * sig[p, i]
                best = 0
                best_val = sign * cand[i, 0] * ts + common[i, 0]
                if not np.isnan(best_val):
                    for c in range(1, n_own + 1):
                        val = sign * cand[i, c] * ts + common[i, c]
                        if np.isnan(val):
                            best = c
                            break
                        if val < best_val:
                            best, best_val = c, val
                lams[si, i] = cand[i, best]
                for o in range(n_own):
                    lk[si, i, o] = lams[si, i] * k_own[p, i, o]
                if si == 0:
                    lam_abs0 += abs(lams[si, i]) * tau_rest[i]
                else:
                    lam_abs1 += abs(lams[si, i]) * tau_rest[i]
        lam_k0 = 0.0
        lam_k1 = 0.0
        for i in range(6):
            lam_k0 += abs(lams[0, i]) * kt[i]
            lam_k1 += abs(lams[1, i]) * kt[i]
        e_plus0 = const_up[p] + lam_abs0
        e_minus0 = const_lo[p] + lam_abs1
        max_dev = 0.0
        max_lam_lin = 0.0
        if at_corners:      # the linear parts at the corners by halves (c = j + 4 k)
            _halves(ell, lams, tau, V, basis, w_up, w_lo, ps, p, SA, 0, HA, PA, XA)
            _halves(ell, lams, tau, V, basis, w_up, w_lo, ps, p, SB, 3, HB, PB, XB)
        for c in range(n):
            done[c] = not (mask[p, 0, c] or mask[p, 1, c])
            if done[c]:         # neither the point nor its opposite wanted
                continue
            x_up_d = 0.0
            x_up_e = 0.0
            x_lo_d = 0.0
            x_lo_e = 0.0
            if at_corners:
                j, k = c & 3, c >> 2
                lin = HA[0, j] + HB[0, k]
                q1 = HA[1, j] + HB[1, k]
                q2 = HA[2, j] + HB[2, k]
                l0 = HA[3, j] + HB[3, k]
                l1 = HA[4, j] + HB[4, k]
                qs = quad[p, c]
                if basis:
                    for a in range(6):
                        P = PA[a, j] + PB[a, k]
                        d = P - ps[a]
                        e = P + ps[a]
                        x_up_d += w_up[p, a] * d * d
                        x_up_e += w_up[p, a] * e * e
                        x_lo_d += w_lo[p, a] * d * d
                        x_lo_e += w_lo[p, a] * e * e
                else:
                    x_up_d = XA[0, j] + XB[0, k]
                    x_up_e = XA[1, j] + XB[1, k]
                    x_lo_d = XA[2, j] + XB[2, k]
                    x_lo_e = XA[3, j] + XB[3, k]
            else:
                lin = 0.0
                q1 = 0.0
                q2 = 0.0
                for j in range(6):
                    lin += ell[p, 0, j] * pts[p, c, j]
                    q1 += ell[p, 1, j] * pts[p, c, j]
                    q2 += ell[p, 2, j] * pts[p, c, j]
                qs = 0.0
                for j in range(6):
                    r = 0.0
                    for l in range(6):
                        r += Q[p, j, l] * pts[p, c, l]
                    qs += pts[p, c, j] * r
                # the excesses (σ ∓ σ*)ᵀN^±(σ ∓ σ*): at σ and at -σ
                for a in range(6):
                    if basis:
                        P = 0.0
                        for j in range(6):
                            P += V[p, j, a] * pts[p, c, j]
                    else:
                        P = pts[p, c, a]
                    d = P - ps[a]
                    e = P + ps[a]
                    x_up_d += w_up[p, a] * d * d
                    x_up_e += w_up[p, a] * e * e
                    x_lo_d += w_lo[p, a] * d * d
                    x_lo_e += w_lo[p, a] * e * e
                l0 = 0.0
                l1 = 0.0
                for i in range(6):
                    l0 += lams[0, i] * tau[p, i] * pts[p, c, i]
                    l1 += lams[1, i] * tau[p, i] * pts[p, c, i]
            side[c] = np.sqrt(q1 * q1 + q2 * q2)   # |q| ≪ 1e150: no overflow
            max_lam_lin = max(max_lam_lin, abs(l0), abs(l1))
            e_at[0, c] = lin + qs + x_up_d + e_plus0 + l0
            e_at[1, c] = -lin - qs + x_lo_e + e_minus0 + l1
            e_op[0, c] = -lin + qs + x_up_e + e_plus0 - l0
            e_op[1, c] = lin - qs + x_lo_d + e_minus0 - l1
            # the triangle inequality's bounds, made exact below where needed
            x = 0.0
            if at_corners:
                for i in range(6):
                    x += abs(mu[p, i]) * Yc[ap, i, c]
            else:
                for l in range(6):
                    x += abs(pts[p, c, l]) * W[l]
            x *= 1 + 1e-12
            dev[0, c] = dev[2, c] = x + lam_k0
            dev[1, c] = dev[3, c] = x + lam_k1
            max_dev = max(max_dev, dev[0, c], dev[1, c], dev[2, c], dev[3, c])
        ell_abs = 0.0
        perp_abs = 0.0
        w_sum = 0.0
        for j in range(6):
            ell_abs += abs(ell[p, 0, j])
            perp_abs += abs(ell[p, 1, j]) + abs(ell[p, 2, j])
            w_sum += w_lo[p, j] + w_up[p, j]
        # |σᵀQ̂σ| ≤ qabs, each excess ≤ Σ w ‖σ ∓ σ*‖² ≤ (24 or 4) Σ w on the box
        M = (ell_abs + qabs[p] + (24.0 if basis else 4.0) * w_sum + max_lam_lin
             + max(lam_abs0, lam_abs1) + max_dev + const_up[p] + const_lo[p])
        slack = pad[p] * M
        rn = 0.0
        if has_rest:
            ur = 0.0
            for k in range(3):
                ur += abs(fr0[p, k]) * rest[p, k]
                rn += rest[p, k] * rest[p, k]
            slack = slack + ur
            rn = np.sqrt(rn)
        width = b_perp[p] + pad[p] * perp_abs
        c1 = -1             # the point of the largest bound, and the second largest bound
        b1 = -np.inf
        b2 = -np.inf
        for c in range(n):
            if done[c]:
                out[p, 0, c] = out[p, 1, c] = 0.0
                continue
            sd = _perp_square(side[c], width, rn)
            _entries(out, mask, p, c, e_at, e_op, dev[0, c], dev[1, c], dev[2, c], dev[3, c],
                     slack, sd)
            v = max(out[p, 0, c], out[p, 1, c])
            if c1 < 0 or v > b1:
                if c1 >= 0:
                    b2 = b1
                c1, b1 = c, v
            elif v > b2:
                b2 = v
        top = -np.inf if exact else floor[p]
        star_val = -np.inf
        for r in range(n):
            c = -1
            bar = -np.inf
            if exact:
                c = r if not done[r] else -1
                if c < 0:
                    continue
            elif r == 0:    # the largest bound: found above
                c, bar = c1, b1
            elif r == 1 and b2 * (1 + 1e-12) < top:   # the second cannot reach the largest
                _keep_bounds(out, p, done)
                break
            else:
                for k in range(n):
                    if not done[k]:
                        v = max(out[p, 0, k], out[p, 1, k])
                        if c < 0 or v > bar:
                            c, bar = k, v
            if c < 0:
                break
            if not exact and bar * (1 + 1e-12) < top:   # no other point can reach the largest
                _keep_bounds(out, p, done)
                break
            d0, d1, d2, d3 = _dev(coef, lk, t_own, pts[p, c], n_own)
            sd = _perp_square(side[c], width, rn)
            _entries(out, mask, p, c, e_at, e_op, d0, d1, d2, d3, slack, sd)
            done[c] = True
            top = max(top, out[p, 0, c], out[p, 1, c])
            # at ±σ*, the branches whose excess vanishes there: g⁺ at σ*, g⁻ at -σ*
            same = True
            opp = True
            for j in range(6):
                same = same and pts[p, c, j] == sig[p, j]
                opp = opp and pts[p, c, j] == -sig[p, j]
            if same or opp:
                x0 = e_at[0, c] + d0 if same else e_at[1, c] + d1
                x1 = e_op[1, c] + d3 if same else e_op[0, c] + d2
                v0 = (max(x0, 0.0) + slack) ** 2 + sd if mask[p, 0, c] else 0.0
                v1 = (max(x1, 0.0) + slack) ** 2 + sd if mask[p, 1, c] else 0.0
                star_val = max(star_val, v0, v1)
            if not exact and top >= ceiling[p]:   # the caller keeps its other bound
                _keep_bounds(out, p, done)
                break
        star[p] = star_val >= top
    return out, star


@njit(cache=True)
def quadratic_kernel(mu, B, Bc, Yc, at, q, z2, store):  # pragma: no cover
    """The Gershgorin bound of :func:`hexcert.nonlinear.quadratic_parts` for the rows ``mu``
    ``(N, k, 6)``: ``Q̂_k = Σ_i μ_ki B̂_i`` ``(N, k, 6, 6)`` and the magnitude of its terms
    ``Σ_i |μ_ki| Σ |B̂_i|`` ``(N, k)``, Gershgorin's shifts ``D^±`` ``(N, k, 6)`` of ``±Q̂_k``,
    at the 32 corners ``σ_cᵀQ̂_kσ_c`` and ``Σ_i |μ_ki| Yc_i`` ``(N, k, 32)``, the bounds
    ``up``, ``lo`` of ``±h_k`` and the constants ``Σ_i [±c_ki]₊ z2_i`` ``(N, k)``. The arrays
    a pose and row (``Q̂``, the shifts, the corner values) are kept for the first ``store``
    rows only (``(N, store, ...)``; with ``store = 0`` ``(1, 1, ...)``, unread): a caller that
    wants the other rows' bounds alone writes less memory. Pose ``p`` reads its strut forms
    ``B[at[p]]``, ``Bc[at[p]]``, ``Yc[at[p]]``."""
    N, k = mu.shape[0], mu.shape[1]
    M = N if store else 1
    ks = store if store else 1
    Qh = np.zeros((M, ks, 6, 6))
    qabs = np.empty((N, k))
    shift_up = np.zeros((M, ks, 6))
    shift_lo = np.zeros((M, ks, 6))
    babs = np.empty(6)
    Qe = np.empty(36)
    qc = np.empty(32)
    xc = np.empty(32)
    su = np.empty(6)
    sl = np.empty(6)
    quad = np.zeros((M, ks, 32))
    cross = np.zeros((M, ks, 32))
    up = np.empty((N, k))
    lo = np.empty((N, k))
    c_up = np.empty((N, k))
    c_lo = np.empty((N, k))
    for p in range(N):
        f = at[p]
        for i in range(6):
            s = 0.0
            for e in range(36):
                s += abs(B[f, i, e])
            babs[i] = s
        for r in range(k):
            for e in range(36):
                Qe[e] = mu[p, r, 0] * B[f, 0, e]
            for i in range(1, 6):
                a = mu[p, r, i]
                for e in range(36):
                    Qe[e] += a * B[f, i, e]
            s = 0.0
            for i in range(6):
                s += abs(mu[p, r, i]) * babs[i]
            qabs[p, r] = s
            d_up = 0.0
            d_lo = 0.0
            for a in range(6):
                off = 0.0
                for j in range(6):
                    off += abs(Qe[6 * a + j])
                dg = Qe[7 * a]
                off -= abs(dg)
                su[a] = max(off - dg, 0.0)
                sl[a] = max(off + dg, 0.0)
                d_up += su[a]
                d_lo += sl[a]
            best_up = -np.inf
            best_lo = -np.inf
            for c in range(32):
                qc[c] = mu[p, r, 0] * Bc[f, 0, c]
                xc[c] = abs(mu[p, r, 0]) * Yc[f, 0, c]
            for i in range(1, 6):
                a = mu[p, r, i]
                b = abs(a)
                for c in range(32):
                    qc[c] += a * Bc[f, i, c]
                    xc[c] += b * Yc[f, i, c]
            for c in range(32):
                best_up = max(best_up, qc[c] + xc[c])
                best_lo = max(best_lo, xc[c] - qc[c])
            if r < store:
                for e in range(36):
                    Qh[p, r, e // 6, e % 6] = Qe[e]
                for a in range(6):
                    shift_up[p, r, a] = su[a]
                    shift_lo[p, r, a] = sl[a]
                for c in range(32):
                    quad[p, r, c] = qc[c]
                    cross[p, r, c] = xc[c]
            cu = 0.0
            cl = 0.0
            for i in range(6):
                ci = mu[p, r, i] / (2 * q[p, i])
                cu += max(ci, 0.0) * z2[i]
                cl += max(-ci, 0.0) * z2[i]
            c_up[p, r], c_lo[p, r] = cu, cl
            up[p, r] = best_up + d_up + cu
            lo[p, r] = best_lo + d_lo + cl
    return Qh, qabs, shift_up, shift_lo, quad, cross, up, lo, c_up, c_lo


@njit(cache=True)
def eigen_kernel(lam, V, corners, quad, cross, up, lo, c_up, c_lo):  # pragma: no cover
    """The eigenvalue split of :func:`hexcert.nonlinear.quadratic_parts`: ``up``, ``lo``
    ``(N, k)`` lowered to the bounds through ``Q̂ = Q̂⁺ - Q̂⁻`` (``lam`` ``(N, k, 6)``, ``V``
    ``(N, k, 6, 6)`` its eigen-decomposition, ``corners`` ``(32, 6)``)."""
    N, k = lam.shape[0], lam.shape[1]
    up2 = up.copy()
    lo2 = lo.copy()
    for p in range(N):
        for r in range(k):
            best_plus = -np.inf
            best_minus = -np.inf
            best_up = -np.inf
            best_lo = -np.inf
            for c in range(32):
                plus = 0.0
                minus = 0.0
                for a in range(6):
                    P = 0.0
                    for j in range(6):
                        P += V[p, r, j, a] * corners[c, j]
                    plus += max(lam[p, r, a], 0.0) * P * P
                    minus += max(-lam[p, r, a], 0.0) * P * P
                x = cross[p, r, c]
                best_plus = max(best_plus, plus + x)
                best_minus = max(best_minus, minus + x)
                best_up = max(best_up, quad[p, r, c] + x)
                best_lo = max(best_lo, x - quad[p, r, c])
            # the shift D = |λ_min| I (trace 6 |λ_min|), or, term by term,
            # |λ_a| v_a v_aᵀ ⪯ diag(|λ_a| |v_a| ‖v_a‖₁) (Cauchy–Schwarz; trace |λ_a| ‖v_a‖₁²)
            s_up = 0.0
            s_lo = 0.0
            for a in range(6):
                l1 = 0.0
                for j in range(6):
                    l1 += abs(V[p, r, j, a])
                s_up += max(-lam[p, r, a], 0.0) * l1 * l1
                s_lo += max(lam[p, r, a], 0.0) * l1 * l1
            s_up = min(6 * max(-lam[p, r, 0], 0.0), s_up)
            s_lo = min(6 * max(lam[p, r, 5], 0.0), s_lo)
            up2[p, r] = min(up[p, r], min(best_plus, best_up + s_up) + c_up[p, r])
            lo2[p, r] = min(lo[p, r], min(best_minus, best_lo + s_lo) + c_lo[p, r])
    return up2, lo2


@njit(cache=True)
def _rotate_columns(R, Pa, RPa):  # pragma: no cover
    """``R α`` for the columns ``Pa`` ``(3, k)`` of a strut's own joint variables (platform
    frame), written into ``RPa`` ``(3, k)``."""
    for x in range(3):
        for o in range(Pa.shape[1]):
            s = 0.0
            for y in range(3):
                s += R[x, y] * Pa[y, o]
            RPa[x, o] = s


@njit(cache=True)
def _corner_halves():  # pragma: no cover
    """The corners of :data:`hexcert.nonlinear.CORNERS` in two halves: corner ``c = j + 4 k``
    is ``(SA[j], SB[k])``, ``SA`` ``(4, 3)`` the patterns ``(1, σ_1, σ_2)`` (``σ_1`` from bit
    0 of ``j``, ``σ_2`` from bit 1), ``SB`` ``(8, 3)`` the patterns ``(σ_3, σ_4, σ_5)`` (bits
    0–2 of ``k``)."""
    SA = np.empty((4, 3))
    SB = np.empty((8, 3))
    for j in range(4):
        SA[j, 0] = 1.0
        for x in range(2):
            SA[j, 1 + x] = 1.0 if (j >> x) & 1 else -1.0
    for k in range(8):
        for x in range(3):
            SB[k, x] = 1.0 if (k >> x) & 1 else -1.0
    return SA, SB


@njit(cache=True)
def strut_forms_kernel(PNJ, Jw, S, q, tau, R, w, Pa, PB, t_own):  # pragma: no cover
    """The arrays of :class:`hexcert.nonlinear.StrutForms` ``(B, Bc, Y, Yc)`` at N poses from
    the strut space's ``P⊥N_iJ⁻¹`` ``(N, 6, 3, 6)``, ``J⁻¹_ω`` ``(N, 3, 6)``, the rotation
    forms ``S`` ``(N, 6, 3, 3)``, ``q``, ``τ`` ``(N, 6)``, ``R`` ``(N, 3, 3)``, the unit
    struts ``w`` ``(N, 6, 3)`` and the own columns ``Pa``, ``PB`` ``(6, 3, own)``, ``t_own``
    ``(6, own)``."""
    N = PNJ.shape[0]
    n_own = Pa.shape[2]
    B = np.empty((N, 6, 6, 6))
    Bc = np.empty((N, 6, 32))
    Y = np.empty((N, 6, n_own, 6))
    Yc = np.empty((N, 6, 32))
    SJ = np.empty((3, 6))
    RPa = np.empty((3, n_own))
    wx = np.empty((3, 6))
    SA, SB = _corner_halves()
    QA = np.empty(4)
    QB = np.empty(8)
    VA = np.empty((4, 3))
    YA = np.empty(4)
    YB = np.empty(8)
    for p in range(N):
        for i in range(6):
            for x in range(3):
                for b in range(6):
                    s = 0.0
                    for y in range(3):
                        s += S[p, i, x, y] * Jw[p, y, b]
                    SJ[x, b] = s
            for a in range(6):      # symmetric: each pair once
                for b in range(a, 6):
                    s1 = 0.0
                    s2 = 0.0
                    for x in range(3):
                        s1 += PNJ[p, i, x, a] * PNJ[p, i, x, b]
                        s2 += Jw[p, x, a] * SJ[x, b]
                    v = (s1 / (2 * q[p, i]) + 0.5 * s2) * tau[p, a] * tau[p, b]
                    B[p, i, a, b] = v
                    B[p, i, b, a] = v
            # σ_cᵀB̂σ_c with σ = (σ_A, σ_B), σ_A = σ[:3] (4 patterns, σ_0 = 1), σ_B = σ[3:] (8):
            # σ_AᵀB_AAσ_A + σ_BᵀB_BBσ_B + 2 (B_ABᵀσ_A)·σ_B (corner c = j + 4 k)
            for j in range(4):
                s = 0.0
                for x in range(3):
                    for y in range(3):
                        s += SA[j, x] * B[p, i, x, y] * SA[j, y]
                QA[j] = s
                for y in range(3):
                    r = 0.0
                    for x in range(3):
                        r += SA[j, x] * B[p, i, x, 3 + y]
                    VA[j, y] = 2 * r
            for k in range(8):
                s = 0.0
                for x in range(3):
                    for y in range(3):
                        s += SB[k, x] * B[p, i, 3 + x, 3 + y] * SB[k, y]
                QB[k] = s
            for k in range(8):
                for j in range(4):
                    Bc[p, i, j + 4 * k] = (QA[j] + QB[k] + VA[j, 0] * SB[k, 0]
                                           + VA[j, 1] * SB[k, 1] + VA[j, 2] * SB[k, 2])
            # R α_i and w_i × J⁻¹_ω
            _rotate_columns(R[p], Pa[i], RPa)
            w0, w1, w2 = w[p, i, 0], w[p, i, 1], w[p, i, 2]
            for b in range(6):
                j0, j1, j2 = Jw[p, 0, b], Jw[p, 1, b], Jw[p, 2, b]
                wx[0, b] = w1 * j2 - w2 * j1
                wx[1, b] = w2 * j0 - w0 * j2
                wx[2, b] = w0 * j1 - w1 * j0
            for o in range(n_own):
                for b in range(6):
                    s1 = 0.0
                    s2 = 0.0
                    for x in range(3):
                        s1 += (RPa[x, o] - PB[i, x, o]) * PNJ[p, i, x, b]
                        s2 += RPa[x, o] * wx[x, b]
                    Y[p, i, o, b] = (s1 / q[p, i] + s2) * tau[p, b]
            for c in range(32):
                Yc[p, i, c] = 0.0
            for o in range(n_own):   # Y σ_c = Y_A σ_A + Y_B σ_B
                for j in range(4):
                    YA[j] = Y[p, i, o, 0] * SA[j, 0] + Y[p, i, o, 1] * SA[j, 1] \
                        + Y[p, i, o, 2] * SA[j, 2]
                for k in range(8):
                    YB[k] = Y[p, i, o, 3] * SB[k, 0] + Y[p, i, o, 4] * SB[k, 1] \
                        + Y[p, i, o, 5] * SB[k, 2]
                t = t_own[i, o]
                for k in range(8):
                    for j in range(4):
                        Yc[p, i, j + 4 * k] += t * abs(YA[j] + YB[k])
    return B, Bc, Y, Yc


@njit(cache=True)
def _exp_so3(w0, w1, w2, E):  # pragma: no cover
    """Rodrigues' formula into ``E`` (as :func:`hexcert.rotations.exp_so3`)."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = np.sqrt(th2)
    if th < 1e-8:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th2
    identity_plus(w0, w1, w2, th2, a, b, E)


@njit(cache=True)
def identity_plus(w0, w1, w2, th2, a, b, E):  # pragma: no cover
    """``E = I + a W + b W²`` for ``W = [w]×`` (``th2 = ‖w‖²``; ``W² = w wᵀ − θ² I``): the
    form of ``exp`` (Rodrigues) and of its left Jacobian."""
    E[0, 0] = 1.0 + b * (w0 * w0 - th2)
    E[1, 1] = 1.0 + b * (w1 * w1 - th2)
    E[2, 2] = 1.0 + b * (w2 * w2 - th2)
    E[0, 1], E[1, 0] = -a * w2 + b * w0 * w1, a * w2 + b * w0 * w1
    E[0, 2], E[2, 0] = a * w1 + b * w0 * w2, -a * w1 + b * w0 * w2
    E[1, 2], E[2, 1] = -a * w0 + b * w1 * w2, a * w0 + b * w1 * w2


@njit(cache=True)
def _rotate_left(E, R, out):  # pragma: no cover
    """``E R`` of two ``(3, 3)`` matrices, written into ``out`` (not ``R``)."""
    for x in range(3):
        for y in range(3):
            out[x, y] = E[x, 0] * R[0, y] + E[x, 1] * R[1, y] + E[x, 2] * R[2, y]


@njit(cache=True)
def _lu_solve(A, rhs, Aw, X):  # pragma: no cover
    """``A⁻¹ rhs`` (``rhs`` ``(6, k)``) by Gaussian elimination with partial pivoting, written
    into ``X`` ``(6, k)`` (``Aw`` ``(6, 6)`` the work copy of ``A``); NaN where a pivot is 0 or
    the result is not finite."""
    n, k = X.shape
    for r in range(n):
        for j in range(n):
            Aw[r, j] = A[r, j]
        for j in range(k):
            X[r, j] = rhs[r, j]
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(Aw[r, col]) > abs(Aw[piv, col]):
                piv = r
        if not Aw[piv, col] != 0.0:
            X[:, :] = np.nan
            return
        if piv != col:
            for j in range(n):
                Aw[col, j], Aw[piv, j] = Aw[piv, j], Aw[col, j]
            for j in range(k):
                X[col, j], X[piv, j] = X[piv, j], X[col, j]
        for r in range(col + 1, n):
            f = Aw[r, col] / Aw[col, col]
            for j in range(col, n):
                Aw[r, j] -= f * Aw[col, j]
            for j in range(k):
                X[r, j] -= f * X[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(k):
            s = X[col, j]
            for c in range(col + 1, n):
                s -= Aw[col, c] * X[c, j]
            X[col, j] = s / Aw[col, col]
    for r in range(n):
        for j in range(k):
            if not np.isfinite(X[r, j]):
                X[:, :] = np.nan
                return


@njit(cache=True)
def _closure(pp, Rp, ap, Bp, qp, Ra, u, f):  # pragma: no cover
    """The perturbed closure at one pose: ``R' a'_i``, the unit struts, ``‖A'_i − B'_i‖ − q'_i``;
    returns the largest ``|f_i|`` (NaN if any is NaN)."""
    res = 0.0
    for i in range(6):
        for x in range(3):
            Ra[i, x] = Rp[x, 0] * ap[i, 0] + Rp[x, 1] * ap[i, 1] + Rp[x, 2] * ap[i, 2]
        d0 = pp[0] + Ra[i, 0] - Bp[i, 0]
        d1 = pp[1] + Ra[i, 1] - Bp[i, 1]
        d2 = pp[2] + Ra[i, 2] - Bp[i, 2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u[i, 0], u[i, 1], u[i, 2] = d0 / length, d1 / length, d2 / length
        f[i] = length - qp[i]
        a = abs(f[i])
        if np.isnan(a) or np.isnan(res):
            res = np.nan
        elif a > res:
            res = a
    return res


@njit(cache=True)
def _jacobian(Ra, u, Jp):  # pragma: no cover
    for i in range(6):
        for x in range(3):
            Jp[i, x] = u[i, x]
        Jp[i, 3] = Ra[i, 1] * u[i, 2] - Ra[i, 2] * u[i, 1]
        Jp[i, 4] = Ra[i, 2] * u[i, 0] - Ra[i, 0] * u[i, 2]
        Jp[i, 5] = Ra[i, 0] * u[i, 1] - Ra[i, 1] * u[i, 0]


@njit(cache=True)
def newton_kernel(pp, Rp, ap, Bp, qp, tol, size, max_iter):  # pragma: no cover
    """Newton on the perturbed closures of :func:`hexcert.nonlinear.true_errors`, one pose at
    a time, from the poses ``pp`` ``(N, 3)``, ``Rp`` ``(N, 3, 3)`` (updated in place): a pose
    stops where its largest residual is at most ``tol`` (or NaN: a step that failed, was not
    finite or moved more than ``size``). Returns the final residuals ``(N,)``, the unit struts
    ``(N, 6, 3)``, and the inverse Jacobians ``(N, 6, 6)`` where the residual is at most
    ``10 tol`` (NaN elsewhere, and where the Jacobian is singular)."""
    N = pp.shape[0]
    res_out = np.empty(N)
    u_out = np.empty((N, 6, 3))
    Jinv = np.full((N, 6, 6), np.nan)
    Ra = np.empty((6, 3))
    u = np.empty((6, 3))
    f = np.empty(6)
    Jp = np.empty((6, 6))
    rhs = np.empty((6, 1))
    X = np.empty((6, 1))
    Aw = np.empty((6, 6))
    E = np.empty((3, 3))
    Rn = np.empty((3, 3))
    eye = np.eye(6)
    for p in range(N):
        for _ in range(max_iter):
            res = _closure(pp[p], Rp[p], ap[p], Bp[p], qp[p], Ra, u, f)
            if not res > tol:
                break
            _jacobian(Ra, u, Jp)
            for i in range(6):
                rhs[i, 0] = -f[i]
            _lu_solve(Jp, rhs, Aw, X)
            big = 0.0
            for j in range(6):
                big = max(big, abs(X[j, 0]))
            if not big <= size:
                X[:, 0] = np.nan
            for x in range(3):
                pp[p, x] += X[x, 0]
            _exp_so3(X[3, 0], X[4, 0], X[5, 0], E)
            _rotate_left(E, Rp[p], Rn)
            Rp[p] = Rn
        res = _closure(pp[p], Rp[p], ap[p], Bp[p], qp[p], Ra, u, f)
        res_out[p] = res
        u_out[p] = u
        if res <= 10 * tol:
            _jacobian(Ra, u, Jp)
            _lu_solve(Jp, eye, Aw, Jinv[p])
    return res_out, u_out, Jinv


@njit(cache=True)
def _weighted_ratio(E, v):  # pragma: no cover
    """``max_j (E v)_j / v_j``, ``inf`` where it is not finite (``v_j = 0``)."""
    best = -np.inf
    for j in range(6):
        s = 0.0
        for l in range(6):
            s += E[j, l] * v[l]
        r = s / v[j]
        if np.isnan(r):
            return np.inf
        best = max(best, r)
    return best if np.isfinite(best) else np.inf


@njit(cache=True)
def contraction_kernel(E, delta, steps):  # pragma: no cover
    """:func:`hexcert.nonlinear._contraction`, one pose at a time: ``(N,)`` the better of the
    weights ``δ`` and at most ``steps`` power-iteration steps from them (fewer where the
    weights stop moving: by less than 10⁻¹² of their largest, the ratio then moves by about as
    little; any weights give a valid constant)."""
    N = E.shape[0]
    out = np.empty(N)
    v = np.empty(6)
    w = np.empty(6)
    for p in range(N):
        top = -np.inf
        for j in range(6):
            top = max(top, delta[p, j])
        for j in range(6):
            v[j] = delta[p, j] / top
        best = _weighted_ratio(E[p], v)
        for _ in range(steps):
            top = -np.inf
            for j in range(6):
                s = 0.0
                for l in range(6):
                    s += E[p, j, l] * v[l]
                w[j] = s + 1e-12 * v[j]
                top = max(top, w[j])
            moved = 0.0
            for j in range(6):
                x = w[j] / top
                moved = max(moved, abs(x - v[j]))
                v[j] = x
            if moved < 1e-12:
                break
        out[p] = min(best, _weighted_ratio(E[p], v))
    return out


@njit(cache=True)
def strut_space_kernel(Jinv, Ra, w, tau):  # pragma: no cover
    """The arrays of :func:`hexcert.nonlinear.strut_space` at N poses: ``N_i J⁻¹``, its part
    normal to the strut ``(N, 6, 3, 6)``, and the bounds on ``‖N_i J⁻¹ s‖`` over the ``s`` box
    ``(N, 6)``: its box norm and its largest value at the 32 corners (before the pad); the
    largest ``‖J⁻¹_ω s‖`` at the corners ``(N,)`` (before the pad); and the rotation forms
    ``(N, 6, 3, 3)`` (:func:`_rotation_form`)."""
    N = Jinv.shape[0]
    NJ = np.empty((N, 6, 3, 6))
    PNJ = np.empty((N, 6, 3, 6))
    box = np.empty((N, 6))
    at = np.empty((N, 6))
    omega = np.empty(N)
    S = np.empty((N, 6, 3, 3))
    SA, SB = _corner_halves()
    VA = np.empty((4, 3))
    VB = np.empty((8, 3))
    for p in range(N):
        for i in range(6):
            _rotation_form(w[p, i], Ra[p, i], S[p, i])
        omega[p] = np.sqrt(_corner_max(Jinv[p, 3:], tau[p], SA, SB, VA, VB))
        for i in range(6):
            r0, r1, r2 = Ra[p, i, 0], Ra[p, i, 1], Ra[p, i, 2]
            for b in range(6):
                j0, j1, j2 = Jinv[p, 3, b], Jinv[p, 4, b], Jinv[p, 5, b]
                NJ[p, i, 0, b] = Jinv[p, 0, b] - (r1 * j2 - r2 * j1)
                NJ[p, i, 1, b] = Jinv[p, 1, b] - (r2 * j0 - r0 * j2)
                NJ[p, i, 2, b] = Jinv[p, 2, b] - (r0 * j1 - r1 * j0)
                along = (w[p, i, 0] * NJ[p, i, 0, b] + w[p, i, 1] * NJ[p, i, 1, b]
                         + w[p, i, 2] * NJ[p, i, 2, b])
                for x in range(3):
                    PNJ[p, i, x, b] = NJ[p, i, x, b] - w[p, i, x] * along
            s2 = 0.0
            for x in range(3):
                s = 0.0
                for b in range(6):
                    s += abs(NJ[p, i, x, b]) * tau[p, b]
                s2 += s * s
            box[p, i] = np.sqrt(s2)
            at[p, i] = np.sqrt(_corner_max(NJ[p, i], tau[p], SA, SB, VA, VB))
    return NJ, PNJ, box, at, omega, S


@njit(cache=True)
def _corner_max(M, tau, SA, SB, VA, VB):  # pragma: no cover
    """``max_c ‖M (τ ⊙ σ_c)‖²`` over the 32 corners of :func:`_corner_halves` (``M``
    ``(3, 6)``): ``M (τ ⊙ σ) = M_A (τ ⊙ σ)_A + M_B (τ ⊙ σ)_B``, the two halves' 4 + 8
    products formed once (``VA`` ``(4, 3)``, ``VB`` ``(8, 3)`` work arrays)."""
    for j in range(4):
        for x in range(3):
            VA[j, x] = (M[x, 0] * tau[0] * SA[j, 0] + M[x, 1] * tau[1] * SA[j, 1]
                        + M[x, 2] * tau[2] * SA[j, 2])
    for k in range(8):
        for x in range(3):
            VB[k, x] = (M[x, 3] * tau[3] * SB[k, 0] + M[x, 4] * tau[4] * SB[k, 1]
                        + M[x, 5] * tau[5] * SB[k, 2])
    best = 0.0
    for k in range(8):
        for j in range(4):
            a = VA[j, 0] + VB[k, 0]
            b = VA[j, 1] + VB[k, 1]
            c = VA[j, 2] + VB[k, 2]
            best = max(best, a * a + b * b + c * c)
    return best


@njit(cache=True)
def _rotation_form(w, r, S):  # pragma: no cover
    """``S = sym(w rᵀ) - (w·r) I`` ``(3, 3)``, written into ``S``: ``w·(ω × (ω × r)) = ωᵀ S ω``
    (the rotation form of a strut, :class:`hexcert.nonlinear.StrutSpace`)."""
    wr = w[0] * r[0] + w[1] * r[1] + w[2] * r[2]
    for x in range(3):
        for y in range(3):
            S[x, y] = 0.5 * (w[x] * r[y] + r[x] * w[y]) - (wr if x == y else 0.0)


@njit(cache=True)
def _strut_hessian(r, q, S, H):  # pragma: no cover
    """``H^y = [[I, -[r]×], [[r]×, q S - [r]×²]] / q`` ``(6, 6)``, written into ``H``: the
    constant Hessian of ``Φ₂`` in ``y`` of a strut of length ``q``, platform vector ``r`` and
    rotation form ``S`` (:func:`hexcert.nonlinear.linear_parts`; ``[r]×² = r rᵀ - ‖r‖² I``).
    Symmetric entry for entry when ``S`` is (its products and negations are exact mirrors),
    which :func:`linear_parts_kernel` uses."""
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    for x in range(3):
        for y in range(3):
            H[x, y] = (1.0 if x == y else 0.0) / q
            H[3 + x, 3 + y] = (q * S[x, y] - r[x] * r[y] + (rr if x == y else 0.0)) / q
    # [r]× = [[0, -r2, r1], [r2, 0, -r0], [-r1, r0, 0]]
    H[0, 3], H[0, 4], H[0, 5] = 0.0, r[2] / q, -r[1] / q
    H[1, 3], H[1, 4], H[1, 5] = -r[2] / q, 0.0, r[0] / q
    H[2, 3], H[2, 4], H[2, 5] = r[1] / q, -r[0] / q, 0.0
    for x in range(3):
        for y in range(3):
            H[3 + x, y] = -H[x, 3 + y]


@njit(cache=True)
def strut_hessians_kernel(Ra, q, S):  # pragma: no cover
    """:func:`_strut_hessian` of every strut at N poses: ``(N, 6, 6, 6)``."""
    N = Ra.shape[0]
    Hy = np.empty((N, 6, 6, 6))
    for p in range(N):
        for i in range(6):
            _strut_hessian(Ra[p, i], q[p, i], S[p, i], Hy[p, i])
    return Hy


@njit(cache=True)
def linear_parts_kernel(Jinv, S, R, w, Ra, q, tau, Pa, PB, t_own, pad):  # pragma: no cover
    """``(E_z, E_Δ)`` of :func:`hexcert.nonlinear.linear_parts` at N poses, with the strut
    Hessians of :func:`_strut_hessian` from the rotation forms ``S`` ``(N, 6, 3, 3)``, both
    multiplied by ``1 + pad`` ``(N,)``."""
    N = Jinv.shape[0]
    n_own = Pa.shape[2]
    Ez = np.zeros((N, 6, 6))
    Ed = np.empty((N, 6, 6, 6))
    T = np.empty((6, 6, 6))
    Hy = np.empty((6, 6, 6))
    acc = np.empty(6)
    own_part = np.empty((6, 6))
    RPa = np.empty((3, n_own))
    C = np.empty((3, n_own))
    m = np.empty((6, n_own))
    for p in range(N):
        for i in range(6):
            _strut_hessian(Ra[p, i], q[p, i], S[p, i], Hy[i])
        # T = J⁻¹ H^y and T J⁻¹, accumulated along contiguous rows (the same sums in order);
        # H^y is symmetric entry for entry (_strut_hessian), so is T: each pair once
        T[:, :, :] = 0.0
        for j in range(6):
            for i in range(6):
                a_ji = Jinv[p, j, i]
                for l in range(6):
                    for a in range(l, 6):
                        T[j, l, a] += a_ji * Hy[i, l, a]
            for l in range(6):
                for a in range(l + 1, 6):
                    T[j, a, l] = T[j, l, a]
            for l in range(6):
                for a in range(6):
                    Ed[p, j, l, a] = abs(T[j, l, a])
        for j in range(6):
            for l in range(6):
                acc[:] = 0.0
                for b in range(6):
                    t_b = T[j, l, b]
                    for a in range(6):
                        acc[a] += t_b * Jinv[p, b, a]
                e = 0.0
                for a in range(6):
                    e += abs(acc[a]) * tau[p, a]
                Ez[p, j, l] = e
        for i in range(6):
            qi = q[p, i]
            _rotate_columns(R[p], Pa[i], RPa)
            for x in range(3):
                for o in range(n_own):
                    C[x, o] = RPa[x, o] - PB[i, x, o]
            w0, w1, w2 = w[p, i, 0], w[p, i, 1], w[p, i, 2]
            r0, r1, r2 = Ra[p, i, 0], Ra[p, i, 1], Ra[p, i, 2]
            for o in range(n_own):
                for x in range(3):
                    m[x, o] = C[x, o] / qi
                a0, a1, a2 = RPa[0, o], RPa[1, o], RPa[2, o]
                c0, c1, c2 = C[0, o], C[1, o], C[2, o]
                m[3, o] = -(w1 * a2 - w2 * a1) + (r1 * c2 - r2 * c1) / qi
                m[4, o] = -(w2 * a0 - w0 * a2) + (r2 * c0 - r0 * c2) / qi
                m[5, o] = -(w0 * a1 - w1 * a0) + (r0 * c1 - r1 * c0) / qi
            for l in range(6):
                s = 0.0
                for o in range(n_own):
                    s += abs(m[l, o]) * t_own[i, o]
                own_part[i, l] = s
        for j in range(6):
            for l in range(6):
                s = 0.0
                for i in range(6):
                    s += abs(Jinv[p, j, i]) * own_part[i, l]
                Ez[p, j, l] += s
    for p in range(N):
        f = 1 + pad[p]
        for j in range(6):
            for l in range(6):
                Ez[p, j, l] = Ez[p, j, l] * f
                for a in range(6):
                    Ed[p, j, l, a] = Ed[p, j, l, a] * f
    return Ez, Ed


@njit(cache=True)
def _higher_pose(delta, omega1, U, rho, q, a, split, A, D_r, D_w):  # pragma: no cover
    """:func:`higher_kernel` at one pose (rows written into ``A``, ``D_r``, ``D_w``): ``θ̄``."""
    dr = np.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
    dw = np.sqrt(delta[3] ** 2 + delta[4] ** 2 + delta[5] ** 2)
    th = omega1 + dw
    em1 = np.expm1(th)              # the rotation constants of hexcert.nonlinear:
    c2 = em1 - th                   # _expm1, _c2 (‖E − I − W‖) and
    c3 = em1 - th - th * th / 2     # _c3 (‖E − I − W − W²/2‖)
    for i in range(6):
        u = U[i] + dr + rho[i] * dw
        e = c2 * rho[i] + th * a[i]
        e1 = c2 * rho[i] + em1 * a[i]
        Ai = c2 * a[i] + e * (2 * u + e) / (2 * q[i])
        Dw = em1 * a[i] + (e1 * (u + e) + rho[i] * e) / q[i]
        if not split:
            Ai = Ai + c3 * rho[i]
            Dw = Dw + c2 * rho[i]
        A[i] = Ai
        D_r[i] = e / q[i]
        D_w[i] = Dw
    return th


@njit(cache=True)
def higher_kernel(delta, omega1, U, rho, q, a, split):  # pragma: no cover
    """``(A, D_r, D_ω, θ̄)`` of :func:`hexcert.nonlinear._higher_at`, term by term (``N``
    poses, six struts)."""
    N = delta.shape[0]
    A = np.empty((N, 6))
    D_r = np.empty((N, 6))
    D_w = np.empty((N, 6))
    th_out = np.empty((N, 1))
    for p in range(N):
        th_out[p, 0] = _higher_pose(delta[p], omega1[p], U[p], rho[p], q[p], a, split, A[p],
                                    D_r[p], D_w[p])
    return A, D_r, D_w, th_out


@njit(cache=True)
def _image_pose(Ed, Ez, absJi, delta, A, Edd, rest):  # pragma: no cover
    """:func:`image_kernel` at one pose (written into ``Edd`` ``(6, 6)``, ``rest`` ``(6,)``)."""
    for j in range(6):
        r = 0.0
        for l in range(6):
            s = 0.0
            for a in range(6):
                s += Ed[j, l, a] * delta[a]
            Edd[j, l] = s
            r += (Ez[j, l] + 0.5 * s) * delta[l]
        x = 0.0
        for i in range(6):
            x += absJi[j, i] * A[i]
        rest[j] = r + x


@njit(cache=True)
def image_kernel(Ed, Ez, absJi, delta, A):  # pragma: no cover
    """The image bound of :func:`hexcert.nonlinear.enclose` without a sharper linear part:
    ``E_Δ(δ) = Σ_a E_Δ[..., a] δ_a`` ``(N, 6, 6)`` and
    ``(E_z + ½ E_Δ(δ)) δ + |J⁻¹| A`` ``(N, 6)``."""
    N = delta.shape[0]
    Edd = np.empty((N, 6, 6))
    rest = np.empty((N, 6))
    for p in range(N):
        _image_pose(Ed[p], Ez[p], absJi[p], delta[p], A[p], Edd[p], rest[p])
    return rest, Edd


@njit(cache=True, error_model="numpy")
def iterate_kernel(b, floor, delta, omega1, U, rho, q, a, Ed, Ez, absJi,
                   iterations):  # pragma: no cover
    """The iteration of :func:`hexcert.nonlinear.enclose` without a sharper linear part or a
    rotation tail, all poses a round (``delta`` ``(N, 6)`` updated in place): ``δ ←
    max(b + image(δ), floor)`` until no finite relative change reaches 10⁻⁴ (or none is
    finite), at most ``iterations`` rounds; IEEE arithmetic (a division by 0 gives inf/NaN,
    as numpy's)."""
    N = delta.shape[0]
    A = np.empty(6)
    D_r = np.empty(6)
    D_w = np.empty(6)
    Edd = np.empty((6, 6))
    rest = np.empty(6)
    for _ in range(iterations):
        top = -np.inf
        finite = False
        for p in range(N):
            _higher_pose(delta[p], omega1[p], U[p], rho[p], q[p], a, False, A, D_r, D_w)
            _image_pose(Ed[p], Ez[p], absJi[p], delta[p], A, Edd, rest)
            f = floor[p, 0]
            for j in range(6):
                x = b[p, j] + rest[j]
                new = x if (np.isnan(x) or x >= f) else f   # np.maximum (NaN wins)
                if np.isnan(f):
                    new = f
                change = abs(new / delta[p, j] - 1)
                delta[p, j] = new
                if np.isfinite(change):
                    finite = True
                    top = max(top, change)
        if not finite or top < 1e-4:   # settled, or nothing left finite
            break


@njit(cache=True)
def linear_sup_kernel(C, t, v):  # pragma: no cover
    """:func:`hexcert.nonlinear.linear_sup`: ``max_ε Σ_m |Σ_l ε_l v_l C_jlm| t_m`` ``(N, 6)``
    over the 32 sign patterns ``ε`` of :data:`hexcert.nonlinear.CORNERS` (``C``
    ``(N, 6, 6, m)``, ``t`` ``(N, m)``, ``v`` ``(N, 6)``), each pattern's sum in two halves
    (``ε = (ε_A, ε_B)``: 4 × 8 patterns)."""
    N, m = C.shape[0], C.shape[3]
    out = np.empty((N, 6))
    SA, SB = _corner_halves()
    acc = np.empty(32)
    ha = np.empty(4)
    hb = np.empty(8)
    for p in range(N):
        for j in range(6):
            for c in range(32):
                acc[c] = 0.0
            for k in range(m):
                c0 = v[p, 0] * C[p, j, 0, k]
                c1 = v[p, 1] * C[p, j, 1, k]
                c2 = v[p, 2] * C[p, j, 2, k]
                c3 = v[p, 3] * C[p, j, 3, k]
                c4 = v[p, 4] * C[p, j, 4, k]
                c5 = v[p, 5] * C[p, j, 5, k]
                for a in range(4):
                    ha[a] = c0 + SA[a, 1] * c1 + SA[a, 2] * c2
                for b in range(8):
                    hb[b] = SB[b, 0] * c3 + SB[b, 1] * c4 + SB[b, 2] * c5
                tk = t[p, k]
                for b in range(8):
                    for a in range(4):
                        acc[a + 4 * b] += abs(ha[a] + hb[b]) * tk
            best = acc[0]
            for c in range(1, 32):
                best = max(best, acc[c])
            out[p, j] = best
    return out


@njit(cache=True)
def loop_kernel(Pq, PB, Pa, w, R):  # pragma: no cover
    """``Pq_i + w_i·PB_i - ŵ_i·Pa_i`` ``(N, 6, k)`` (``ŵ_i = Rᵀ w_i``) of
    :func:`hexcert.nonlinear.loop_matrix` for the columns ``Pq`` ``(6, k)``, ``PB``, ``Pa``
    ``(6, 3, k)``."""
    N, k = w.shape[0], Pq.shape[1]
    K = np.empty((N, 6, k))
    for p in range(N):
        for i in range(6):
            w0, w1, w2 = w[p, i, 0], w[p, i, 1], w[p, i, 2]
            h0 = w0 * R[p, 0, 0] + w1 * R[p, 1, 0] + w2 * R[p, 2, 0]
            h1 = w0 * R[p, 0, 1] + w1 * R[p, 1, 1] + w2 * R[p, 2, 1]
            h2 = w0 * R[p, 0, 2] + w1 * R[p, 1, 2] + w2 * R[p, 2, 2]
            for m in range(k):
                K[p, i, m] = (Pq[i, m] + (w0 * PB[i, 0, m] + w1 * PB[i, 1, m] + w2 * PB[i, 2, m])
                              - (h0 * Pa[i, 0, m] + h1 * Pa[i, 1, m] + h2 * Pa[i, 2, m]))
    return K


@njit(cache=True)
def sensitivity_kernel(Jinv, K, t, struts):  # pragma: no cover
    """``G = J⁻¹ K`` ``(N, 6, m)``, its box widths ``|G| t`` and the struts' ``τ = |K| t``
    ``(N, 6)`` (before any pad). ``struts`` ``(m, 6)``: for each column of ``K`` the struts
    (rows) where it can be non-zero, in increasing order, ``-1`` after them (the terms of the
    other rows are 0: the sums are the same, but for the sign of a zero)."""
    N, m = K.shape[0], K.shape[2]
    G = np.empty((N, 6, m))
    gamma = np.empty((N, 6))
    tau = np.empty((N, 6))
    for p in range(N):
        for i in range(6):
            s = 0.0
            for c in range(m):
                s += abs(K[p, i, c]) * t[c]
            tau[p, i] = s
        for j in range(6):
            for c in range(m):
                s = 0.0
                for r in range(6):
                    i = struts[c, r]
                    if i < 0:
                        break
                    s += Jinv[p, j, i] * K[p, i, c]
                G[p, j, c] = s
            s = 0.0
            for c in range(m):
                s += abs(G[p, j, c]) * t[c]
            gamma[p, j] = s
    return G, gamma, tau


@njit(cache=True)
def sign_sup_kernel(b, G, t):  # pragma: no cover
    """``C`` ``(N,)`` of :func:`hexcert.nonlinear.with_second_order`: the largest
    ``Σ_m |Σ_k ε_k b_k G_km| t_m`` over the sign patterns ``ε = (1, ±1, ±1)`` of the rows
    ``b`` ``(N, k)``, ``G`` ``(N, k, m)`` (``k ≤ 3``)."""
    N, k, m = G.shape
    C = np.empty(N)
    for p in range(N):
        best = 0.0
        for e in range(4):
            e1 = 1.0 if e & 1 else -1.0
            e2 = 1.0 if e & 2 else -1.0
            s = 0.0
            for c in range(m):
                v = b[p, 0] * G[p, 0, c]
                if k > 1:
                    v += e1 * b[p, 1] * G[p, 1, c]
                if k > 2:
                    v += e2 * b[p, 2] * G[p, 2, c]
                s += abs(v) * t[c]
            best = max(best, s)
        C[p] = best
    return C


@njit(cache=True)
def second_order_phi_kernel(y, dq, beta, alpha_base, w, rho, q):  # pragma: no cover
    """:func:`hexcert.nonlinear.second_order_phi` ``(N, 6)``, strut by strut:
    ``½ w·(ω × (ω × ρ)) + w·(ω × Rα) + (‖u¹‖² - δq²) / (2 q)``,
    ``u¹ = δr + ω × ρ + Rα - β``."""
    N = y.shape[0]
    out = np.empty((N, 6))
    for p in range(N):
        o0, o1, o2 = y[p, 3], y[p, 4], y[p, 5]
        for i in range(6):
            r0, r1, r2 = rho[p, i, 0], rho[p, i, 1], rho[p, i, 2]
            a0, a1, a2 = alpha_base[p, i, 0], alpha_base[p, i, 1], alpha_base[p, i, 2]
            c0, c1, c2 = o1 * r2 - o2 * r1, o2 * r0 - o0 * r2, o0 * r1 - o1 * r0   # ω × ρ
            d0, d1, d2 = o1 * c2 - o2 * c1, o2 * c0 - o0 * c2, o0 * c1 - o1 * c0   # ω × (ω × ρ)
            e0, e1, e2 = o1 * a2 - o2 * a1, o2 * a0 - o0 * a2, o0 * a1 - o1 * a0   # ω × Rα
            u0 = y[p, 0] + c0 + a0 - beta[p, i, 0]
            u1 = y[p, 1] + c1 + a1 - beta[p, i, 1]
            u2 = y[p, 2] + c2 + a2 - beta[p, i, 2]
            w0, w1, w2 = w[p, i, 0], w[p, i, 1], w[p, i, 2]
            out[p, i] = (0.5 * (w0 * d0 + w1 * d1 + w2 * d2) + (w0 * e0 + w1 * e1 + w2 * e2)
                         + (u0 * u0 + u1 * u1 + u2 * u2 - dq[p, i] * dq[p, i]) / (2 * q[p, i]))
    return out


@njit(cache=True)
def merge_kernel(x, merged, m):  # pragma: no cover
    """:meth:`hexcert.nonlinear.PartsMap.merge`: ``z`` ``(N, m)`` with ``z_k = Σ x_j`` over the
    sources ``j`` of merged variable ``k`` (``merged`` ``(n,)``, ``-1`` for none)."""
    N, n = x.shape
    z = np.zeros((N, m))
    for p in range(N):
        for j in range(n):
            k = merged[j]
            if k >= 0:
                z[p, k] += x[p, j]
    return z


@njit(cache=True)
def start_kernel(p, R, y):  # pragma: no cover
    """The poses ``(p + y_r, exp([y_ω]) R)`` ``((N, 3), (N, 3, 3))`` of errors ``y`` ``(N, 6)``
    at nominal poses ``p``, ``R`` (Newton's start in :func:`hexcert.nonlinear.true_errors`)."""
    N = p.shape[0]
    pp = np.empty((N, 3))
    Rp = np.empty((N, 3, 3))
    E = np.empty((3, 3))
    for n in range(N):
        for x in range(3):
            pp[n, x] = p[n, x] + y[n, x]
        _exp_so3(y[n, 3], y[n, 4], y[n, 5], E)
        _rotate_left(E, R[n], Rp[n])
    return pp, Rp


@njit(cache=True)
def pose_error_kernel(p, R, pp, Rp, small):  # pragma: no cover
    """The errors ``y = (p' - p, log(R' Rᵀ))`` ``(N, 6)`` of poses ``pp``, ``Rp`` (as
    :func:`hexcert.rotations.log_so3`, its series below the angle ``small``) and ``(N,)``
    where the angle is within 10⁻⁶ of π (left to the caller: the axis from the symmetric
    part)."""
    N = p.shape[0]
    y = np.empty((N, 6))
    near_pi = np.zeros(N, dtype=np.bool_)
    M = np.empty((3, 3))
    for n in range(N):
        for x in range(3):
            y[n, x] = pp[n, x] - p[n, x]
            for z in range(3):
                M[x, z] = Rp[n, x, 0] * R[n, z, 0] + Rp[n, x, 1] * R[n, z, 1] \
                    + Rp[n, x, 2] * R[n, z, 2]
        cos = min(max((M[0, 0] + M[1, 1] + M[2, 2] - 1.0) / 2.0, -1.0), 1.0)
        theta = np.arccos(cos)
        if theta < small:
            scale = 0.5 + theta * theta / 12.0
        else:
            scale = theta / (2.0 * np.sin(theta))
        y[n, 3] = scale * (M[2, 1] - M[1, 2])
        y[n, 4] = scale * (M[0, 2] - M[2, 0])
        y[n, 5] = scale * (M[1, 0] - M[0, 1])
        near_pi[n] = np.pi - theta < 1e-6
    return y, near_pi


@njit(cache=True)
def _cross_into(a, b, out):  # pragma: no cover
    """``a × b`` (3,) into ``out``, as :func:`hexcert.geometry.cross`."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def frame_kernel(v):  # pragma: no cover
    """:func:`hexcert.nonlinear.frame_of`, one pose at a time (the same operations)."""
    N = v.shape[0]
    F = np.empty((N, 3, 3))
    a = np.empty(3)
    for p in range(N):
        n = np.sqrt(v[p, 0] * v[p, 0] + v[p, 1] * v[p, 1] + v[p, 2] * v[p, 2])
        u = F[p, 0]
        if n > 0:
            for x in range(3):
                u[x] = v[p, x] / n
        else:
            u[0], u[1], u[2] = 1.0, 0.0, 0.0
        k = 0
        for x in range(1, 3):
            if abs(u[x]) < abs(u[k]):
                k = x
        a[0], a[1], a[2] = 0.0, 0.0, 0.0
        a[k] = 1.0
        e1 = F[p, 1]
        _cross_into(u, a, e1)
        m = np.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
        for x in range(3):
            e1[x] = e1[x] / m
        _cross_into(u, e1, F[p, 2])
    return F

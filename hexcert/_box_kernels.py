"""Compiled loops of the branch and bound over pose boxes (:mod:`hexcert.pose_boxes`).

The tests, their inequalities and every constant are stated and proved in
:mod:`hexcert.pose_boxes` and ``docs/nonlinear.md`` §4b; a kernel here evaluates them term by
term, one pose at a time. Coordinates: a box is ``s_c ± h`` in the strut coordinates of the
nominal pose, ``y = J⁻¹ s`` (``J⁻¹`` the computed matrix, taken as an exact linear map).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._kernels import _exp_so3, _rotate_columns, identity_plus

PAD = 1e-9
"""Relative pad of every comparison of a strut's bounds (their terms are sums of a few dozen
products of numbers within ``10³`` of the design's size, each rounded by ``u ≈ 1.1·10⁻¹⁶``)."""

MAX_ANGLE = 1.0
"""The largest ``θ̄ = ‖ω_c‖ + ‖Δω‖`` a box may reach (radians): below 2π the rotation's left
Jacobian is regular and the series bounds hold at any angle; 1 keeps ``e^θ̄`` below 2.72."""

SHARP_BELOW = 1.5
"""The sharp regularity bound is tried only where the entrywise one is below this (on Table 1
boxes at t/size 3.5e-3 and 1e-2 it was 3-18 % below the entrywise one; above, the box is
split at once: a matter of time, not of soundness)."""

MAX_VERTEX_COLS = 8
"""Where the strut test's upper end misses an exclusion by its normal term, the strut's joints
are taken at the vertices of ``Z`` (:func:`_vertex_high`) when at most this many variables
move the strut (at most 2⁸ vertices: those moving only its length are taken apart)."""

LEFT_BELOW = 1.05
"""``I − C N`` is tried only where the bound of ``I − N C`` stayed below this. On boxes of Table
1 map poses the bound of ``I − N C`` is 20-40 % below that of ``I − C N``, on the 6-3 design
sometimes above it; measured on 20 map poses (ad hoc): at t/size 5e-3 the sum of the bounds
133.77 with this, 133.76 trying it always, 133.84 never (the 6-3 at 5e-3: 2.286, 2.270,
2.300), the time within the machine's noise of never: a matter of time, not of soundness."""

SQRT_4_3 = 1.1548
"""Above ``2/√3 = 1.15470…``: ``‖D²n[a, a]‖ ≤ (2/√3) ‖a‖²/ℓ²`` for the unit vector ``n = L/ℓ``."""


@njit(cache=True)
def _left_jacobian(w0, w1, w2, Jl):  # pragma: no cover
    """``J_l(ω) = I + β W + γ W²``, ``β = (1 − cos θ)/θ²``, ``γ = (θ − sin θ)/θ³`` (series
    below θ = 10⁻³): the derivative of ``exp`` is ``d exp([ω])[δ] = [J_l(ω) δ]× exp([ω])``."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = np.sqrt(th2)
    if th < 1e-3:
        be = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
        ga = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0
    else:
        be = (1.0 - np.cos(th)) / th2
        ga = (th - np.sin(th)) / (th2 * th)
    identity_plus(w0, w1, w2, th2, be, ga, Jl)


@njit(cache=True)
def _rotated_joint(Ec, RPa, i, m):  # pragma: no cover
    """``E_c (R Pa)_m`` of strut ``i``: how variable ``m`` moves its platform joint (base
    frame, at the box centre's rotation)."""
    return (Ec[0, 0] * RPa[i, 0, m] + Ec[0, 1] * RPa[i, 1, m] + Ec[0, 2] * RPa[i, 2, m],
            Ec[1, 0] * RPa[i, 0, m] + Ec[1, 1] * RPa[i, 1, m] + Ec[1, 2] * RPa[i, 2, m],
            Ec[2, 0] * RPa[i, 0, m] + Ec[2, 1] * RPa[i, 1, m] + Ec[2, 2] * RPa[i, 2, m])


@njit(cache=True)
def _rows_change(Jl, vc, u, ell, dr0, dr1, dr2, dw0, dw1, dw2, e0, e1, e2, out, i):  # pragma: no cover
    """Row ``i`` of ``dN`` (``N``'s rows ``(n, v'' × n)``) for a move ``(dr, dω)`` of the pose
    and ``e`` of the platform joint (base frame; the leg moves by ``dL = dr + (J_l dω) × v_c +
    e − d_base``, here with ``d_base`` folded into ``dr``): ``dn = P⊥ dL / ℓ``,
    ``d(v'' × n) = dv'' × u + v_c × dn``, ``dv'' = (J_l dω) × v_c + e``."""
    g0 = Jl[0, 0] * dw0 + Jl[0, 1] * dw1 + Jl[0, 2] * dw2
    g1 = Jl[1, 0] * dw0 + Jl[1, 1] * dw1 + Jl[1, 2] * dw2
    g2 = Jl[2, 0] * dw0 + Jl[2, 1] * dw1 + Jl[2, 2] * dw2
    vx, vy, vz = vc[0], vc[1], vc[2]
    dv0 = g1 * vz - g2 * vy + e0
    dv1 = g2 * vx - g0 * vz + e1
    dv2 = g0 * vy - g1 * vx + e2
    dL0 = dr0 + dv0
    dL1 = dr1 + dv1
    dL2 = dr2 + dv2
    dd = dL0 * u[0] + dL1 * u[1] + dL2 * u[2]
    dn0 = (dL0 - dd * u[0]) / ell
    dn1 = (dL1 - dd * u[1]) / ell
    dn2 = (dL2 - dd * u[2]) / ell
    out[i, 0], out[i, 1], out[i, 2] = dn0, dn1, dn2
    out[i, 3] = dv1 * u[2] - dv2 * u[1] + vy * dn2 - vz * dn1
    out[i, 4] = dv2 * u[0] - dv0 * u[2] + vz * dn0 - vx * dn2
    out[i, 5] = dv0 * u[1] - dv1 * u[0] + vx * dn1 - vy * dn0


@njit(cache=True)
def _struts(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, sc, h, stop, lo, hi,
            ELL, NV, UC, VC, N0, kk, Ec, Jl, geo, DL, KS, AB, GZ, OWN):  # pragma: no cover
    """The strut test's intervals ``lo_i ≤ F̃_i ≤ hi_i`` over the box and ``Z`` (padded by the
    rounding slack), into ``lo``, ``hi``; the centre's legs ``ℓ``, ``|R a_i|``, ``u``, ``v_c``,
    lines ``N_c`` and the linear terms ``|k_ij| h_j`` for the regularity test and the split;
    ``DL`` the largest ``‖A J⁻¹ Δs‖`` over the box; ``geo[1:]`` gets ``(d_ω, e^θ̄)``; ``KS``
    the linear terms ``k_ij`` themselves and ``AB`` the ends without them, ``a_i + k_i·Δs ≤
    F̃_i ≤ b_i + k_i·Δs`` at every point (for :func:`_contract`; ``b_i = inf`` where the upper
    end is not bounded); ``GZ[i, c]`` the joints' linear form ``g_i`` in ``z`` (column ``c`` of
    the strut's variables) and ``OWN[i] = Σ |g_i| t`` its range (for :func:`_pairs_exclude`).
    Returns
    ``-1`` where the box is too large to bound (``θ̄`` above :data:`MAX_ANGLE`, or a leg that may
    vanish: ``hi = inf`` there), the first strut that excludes the box when ``stop`` (it
    returns there), else ``6``."""
    yc = np.zeros(6)
    for k in range(6):
        acc = 0.0
        for j in range(6):
            acc += Jinv[k, j] * sc[j]
        yc[k] = acc
    rw = np.zeros(3)        # |Δω_k| ≤ rw_k over the box (for the split's shares)
    for k in range(3):
        acc = 0.0
        for j in range(6):
            acc += abs(Jinv[3 + k, j]) * h[j]
        rw[k] = acc
    # ‖Δω‖ ≤ d_ω: the largest ‖J⁻¹_ω Δs‖ over the box (centred at 0)
    dw = _box_norm(Jinv, 3, 6, np.zeros(6), h)
    thb = np.sqrt(yc[3] ** 2 + yc[4] ** 2 + yc[5] ** 2) + dw
    for i in range(6):
        lo[i] = -np.inf
        hi[i] = np.inf
    if not thb <= MAX_ANGLE:
        return -1
    _exp_so3(yc[3], yc[4], yc[5], Ec)
    _left_jacobian(yc[3], yc[4], yc[5], Jl)
    eth = np.exp(thb)
    geo[1] = dw
    geo[2] = eth
    L = np.zeros(3)
    a = np.zeros(6)
    PC = np.zeros((3, 6))      # the columns of P⊥ A J⁻¹ times h
    PK = np.zeros(6)           # and of u·A J⁻¹ = kᵀ
    CF = np.zeros((3, 6))      # the columns of A J⁻¹ times h
    EC = np.zeros((3, cols.shape[1]))   # a strut's joint columns E_c R Pa_m − PB_m
    result = 6
    for i in range(6):
        nv = np.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        vc = VC[i]
        u = UC[i]
        for k in range(3):
            vc[k] = Ec[k, 0] * v[i, 0] + Ec[k, 1] * v[i, 1] + Ec[k, 2] * v[i, 2]
        for k in range(3):
            L[k] = p[k] + yc[k] + vc[k] - B[i, k]
        ell = np.sqrt(L[0] ** 2 + L[1] ** 2 + L[2] ** 2)
        if not ell > 0.0:
            return -1
        for k in range(3):
            u[k] = L[k] / ell
        cx = vc[1] * u[2] - vc[2] * u[1]
        cy = vc[2] * u[0] - vc[0] * u[2]
        cz = vc[0] * u[1] - vc[1] * u[0]
        # the leg's derivative in y: u·dL = aᵀ dy, a = (u, J_lᵀ (v_c × u))
        for k in range(3):
            a[k] = u[k]
            a[3 + k] = Jl[0, k] * cx + Jl[1, k] * cy + Jl[2, k] * cz
        lin = 0.0
        for j in range(6):
            kj = 0.0
            for l in range(6):
                kj += a[l] * Jinv[l, j]
            lin += abs(kj) * h[j]
            kk[i, j] = abs(kj) * h[j]
            KS[i, j] = kj
            PK[j] = kj * h[j]
            # dL along s_j: (J⁻¹e_j)_r + (J_l (J⁻¹e_j)_ω) × v_c, its part normal to u, × h_j
            g0 = Jl[0, 0] * Jinv[3, j] + Jl[0, 1] * Jinv[4, j] + Jl[0, 2] * Jinv[5, j]
            g1 = Jl[1, 0] * Jinv[3, j] + Jl[1, 1] * Jinv[4, j] + Jl[1, 2] * Jinv[5, j]
            g2 = Jl[2, 0] * Jinv[3, j] + Jl[2, 1] * Jinv[4, j] + Jl[2, 2] * Jinv[5, j]
            c0 = Jinv[0, j] + g1 * vc[2] - g2 * vc[1]
            c1 = Jinv[1, j] + g2 * vc[0] - g0 * vc[2]
            c2 = Jinv[2, j] + g0 * vc[1] - g1 * vc[0]
            d = c0 * u[0] + c1 * u[1] + c2 * u[2]
            PC[0, j] = (c0 - d * u[0]) * h[j]
            PC[1, j] = (c1 - d * u[1]) * h[j]
            PC[2, j] = (c2 - d * u[2]) * h[j]
            CF[0, j], CF[1, j], CF[2, j] = c0 * h[j], c1 * h[j], c2 * h[j]
        # ‖P⊥ A J⁻¹ Δs‖ and ‖A J⁻¹ Δs‖ are convex in Δs: their maxima at vertices of the box
        top = 0.0
        full = 0.0
        for pat in range(32):
            x0 = PC[0, 0]
            x1 = PC[1, 0]
            x2 = PC[2, 0]
            xp = PK[0]
            for j in range(1, 6):
                if (pat >> (j - 1)) & 1:
                    x0 -= PC[0, j]
                    x1 -= PC[1, j]
                    x2 -= PC[2, j]
                    xp -= PK[j]
                else:
                    x0 += PC[0, j]
                    x1 += PC[1, j]
                    x2 += PC[2, j]
                    xp += PK[j]
            sq = x0 * x0 + x1 * x1 + x2 * x2
            top = max(top, sq)
            full = max(full, sq + xp * xp)
        perp = np.sqrt(top) * (1.0 + 1e-12)
        DL[i] = np.sqrt(full) * (1.0 + 1e-12)
        rem = 0.5 * eth * dw * dw * nv
        own = 0.0       # max |u·(E_c R Pa − PB) z − Pq z| over Z
        own_leg = 0.0   # max |u·(E_c R Pa − PB) z| over Z
        for c in range(ncol[i]):
            m = cols[i, c]
            e0, e1, e2 = _rotated_joint(Ec, RPa, i, m)
            e0, e1, e2 = e0 - PB[i, 0, m], e1 - PB[i, 1, m], e2 - PB[i, 2, m]
            EC[0, c], EC[1, c], EC[2, c] = e0, e1, e2
            x = u[0] * e0 + u[1] * e1 + u[2] * e2
            GZ[i, c] = x - Pq[i, m]
            own += abs(x - Pq[i, m]) * t[m]
            own_leg += abs(x) * t[m]
        OWN[i] = own
        own += dw * abar[i]
        own_leg += dw * abar[i]
        mu = ell - q[i]
        rho = lin + rem + own
        rho_leg = lin + rem + own_leg
        slack = PAD * (ell + q[i] + rho)
        lo[i] = mu - rho - slack                                  # ‖L'‖ ≥ ℓ_c + u·Δ
        AB[i, 0] = lo[i] + lin
        AB[i, 1] = np.inf
        ELL[i] = ell
        NV[i] = nv
        N0[i, 0], N0[i, 1], N0[i, 2] = u[0], u[1], u[2]
        N0[i, 3], N0[i, 4], N0[i, 5] = cx, cy, cz
        if ell - rho_leg > 0.0:
            pi_ = perp + rem + abar[i] + bbar[i]
            quad = pi_ * pi_ / (2.0 * (ell - rho_leg))
            hi[i] = mu + rho + quad + slack
            AB[i, 1] = hi[i] - lin
            if hi[i] >= 0.0 and hi[i] - quad < 0.0 and ncol[i] <= MAX_VERTEX_COLS:
                hi[i] = min(hi[i], _vertex_high(L, u, q[i], EC, Pq, t, cols, ncol[i], i, DL[i],
                                                lin + rem + dw * abar[i]) + slack)
            if lo[i] <= 0.0 <= hi[i] and lo[i] + quad > 0.0:
                lo[i] = max(lo[i], _dual_low(L, u, q[i], EC, Pq, t, cols, ncol[i], i, CF,
                                             rem + dw * abar[i]) - slack)
        else:
            result = -1
        if stop and (lo[i] > 0.0 or hi[i] < 0.0):
            return i
        # how much halving the box could do for this strut's test: kk's row is its terms, the
        # linear ones and each coordinate's share of the rotation's rest (of d_ω² = Σ_j h_j
        # Σ_k rw_k |J⁻¹_ω,kj|)
        if dw > 0.0:
            for j in range(6):
                kk[i, j] += rem * h[j] * (rw[0] * abs(Jinv[3, j]) + rw[1] * abs(Jinv[4, j])
                                          + rw[2] * abs(Jinv[5, j])) / (dw * dw)
        pe = abar[i] + bbar[i]
        up = (mu - own) / (lin + rem + 1e-300)
        dn = (-mu - own - pe * pe / (2.0 * max(ell - rho_leg, 1e-300))) / (lin + rem + perp
                                                                            + 1e-300)
        kk[i, 6] = max(up, dn)
    return result


@njit(cache=True)
def _vertex_high(L, u, q, EC, Pq, t, cols, nc, i, A, rest):  # pragma: no cover
    """A second upper end of strut ``i``'s ``F̃_i`` over the box and ``Z``, with its joints at
    the vertices of ``Z``: ``F̃_i = ‖X_z + a + ε‖ − q_i − (P_q z)_i``, ``X_z = L_c + D_c z``
    (``D_c = E_c R Pa − PB``, its columns ``EC``), ``a = A J⁻¹ Δs`` (``u·a ≤ Σ_j |k_j| h_j``,
    ``‖a‖ ≤ A``), ``‖ε‖`` ≤ the rotation's rest and ``d_ω ā_i``; ``‖X + a‖ ≤ ‖X‖ + n_X·a +
    ‖a‖²/(2‖X‖)`` (``√(x² + b) ≤ x + b/2x``) and ``n_X·a ≤ u·a + ‖n_X − u‖ ‖a‖``, so ``F̃_i ≤
    max_z [‖X_z‖ − (P_q z)_i + ‖n_z − u‖ A + A²/(2‖X_z‖)] + Σ_j |k_j| h_j + ‖ε‖ − q_i``, the
    bracket taken at every vertex of the variables that move the strut's joints (a Gray-code
    walk: one column changes a step), those that move only its length by ``|P_q| t``, ``rest``
    the last two terms' bounds. ``inf`` where some ``‖X_z‖ ≤ A``."""
    x0, x1, x2 = L[0], L[1], L[2]
    pz = 0.0
    free = 0.0          # the variables that move no joint: their −(P_q z)_i at its largest
    act = np.zeros(nc, dtype=np.int64)
    na = 0
    for c in range(nc):
        m = cols[i, c]
        if EC[0, c] == 0.0 and EC[1, c] == 0.0 and EC[2, c] == 0.0:
            free += abs(Pq[i, m]) * t[m]
            continue
        act[na] = c
        na += 1
        x0 -= t[m] * EC[0, c]
        x1 -= t[m] * EC[1, c]
        x2 -= t[m] * EC[2, c]
        pz -= t[m] * Pq[i, m]
    up = np.zeros(nc, dtype=np.bool_)
    top = -np.inf
    for k in range(1 << na):
        if k > 0:
            b = 0
            while not (k >> b) & 1:
                b += 1
            c = act[b]
            m = cols[i, c]
            sg = -2.0 * t[m] if up[b] else 2.0 * t[m]
            up[b] = not up[b]
            x0 += sg * EC[0, c]
            x1 += sg * EC[1, c]
            x2 += sg * EC[2, c]
            pz += sg * Pq[i, m]
        nx = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if not nx > A:
            return np.inf
        d0, d1, d2 = x0 / nx - u[0], x1 / nx - u[1], x2 / nx - u[2]
        g = nx - pz + np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * A + A * A / (2.0 * nx)
        top = max(top, g)
    return top * (1.0 + 1e-12) + free + rest - q


@njit(cache=True)
def _dual_low(L, u, q, EC, Pq, t, cols, nc, i, CF, rest):  # pragma: no cover
    """A second lower end of strut ``i``'s ``F̃_i`` over the box and ``Z``: for every unit
    ``w``, ``‖L_c + a + ε + D z‖ ≥ w·(L_c + a + D_c z) − ‖ε‖`` (``D(y) z = D_c z +
    (E − E_c) R α``, ``D_c``'s columns ``EC``, ``|w·(E − E_c) R α| ≤ d_ω ā_i``), so
    ``F̃_i ≥ w·L_c − Σ_j |w·(A J⁻¹)_j| h_j − Σ_m |w·D_c,m − (P_q)_im| t_m − rest − q_i``
    (``rest`` the rotation's rest and ``d_ω ā_i``), exact at ``w = u`` (the first lower end)
    and larger at the direction of the leg where that bound is reached; two such steps from
    ``u``, the largest kept."""
    w0, w1, w2 = u[0], u[1], u[2]
    best = -np.inf
    for _ in range(3):
        val = w0 * L[0] + w1 * L[1] + w2 * L[2]
        x0, x1, x2 = L[0], L[1], L[2]
        for j in range(6):
            d = w0 * CF[0, j] + w1 * CF[1, j] + w2 * CF[2, j]
            val -= abs(d)
            sg = -1.0 if d > 0.0 else 1.0
            x0 += sg * CF[0, j]
            x1 += sg * CF[1, j]
            x2 += sg * CF[2, j]
        for c in range(nc):
            m = cols[i, c]
            e0, e1, e2 = EC[0, c], EC[1, c], EC[2, c]
            d = w0 * e0 + w1 * e1 + w2 * e2 - Pq[i, m]
            val -= abs(d) * t[m]
            sg = -t[m] if d > 0.0 else t[m]
            x0 += sg * e0
            x1 += sg * e1
            x2 += sg * e2
        best = max(best, val * (1.0 - 1e-12 * np.sign(val)) - rest - q)
        nx = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if not nx > 0.0:
            break
        w0, w1, w2 = x0 / nx, x1 / nx, x2 / nx
    return best


@njit(cache=True)
def strut_intervals_kernel(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, sc,
                           h):  # pragma: no cover
    """``(lo (6,), hi (6,))`` of :func:`_struts` for one box (all six struts; ``±inf`` where
    the box is too large to bound)."""
    lo = np.zeros(6)
    hi = np.zeros(6)
    _struts(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, sc, h, False, lo, hi,
            np.zeros(6), np.zeros(6), np.zeros((6, 3)), np.zeros((6, 3)), np.zeros((6, 6)),
            np.zeros((6, 7)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros(6),
            np.zeros((6, 6)), np.zeros((6, 2)), np.zeros((6, cols.shape[1])), np.zeros(6))
    return lo, hi


@njit(cache=True)
def box_test_kernel(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, pairs, sc, h,
                    want_regular, info):  # pragma: no cover
    """:func:`_box_test` without the contraction (the box is left as it is)."""
    return _box_test(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, pairs, sc, h,
                     want_regular, False, info)


@njit(cache=True)
def _box_test(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, pairs, sc, h,
              want_regular, contract, info):  # pragma: no cover
    """One box ``s_c ± h`` at one pose: ``(excluded, regular, split)``.

    ``excluded``: some strut cannot close anywhere in the box for any ``z`` (the strut test:
    its interval from :func:`_struts` misses 0), or two struts that share variables (``pairs``,
    :func:`hexcert.pose_boxes.shared_pairs`) cannot close at the same ``z``
    (:func:`_pairs_exclude`); ``regular``: the perturbed Jacobian is regular on the box for
    every ``z`` (:func:`_regular`; only when ``want_regular`` and the box is not excluded);
    ``split``: the coordinate whose halving shrinks the most promising strut test the most
    (``-1``: none). ``info[0]``, ``info[1]``: the entrywise and the sharp contraction bounds
    reached (0 where not computed). ``contract``: ``sc``, ``h`` become the part of the box
    that can hold solutions (:func:`_contract`; ``regular`` then holds of the box of the last
    strut test, which holds that part)."""
    info[0] = 0.0
    info[1] = 0.0
    lo = np.zeros(6)
    hi = np.zeros(6)
    ELL = np.zeros(6)
    NV = np.zeros(6)
    UC = np.zeros((6, 3))
    VC = np.zeros((6, 3))
    N0 = np.zeros((6, 6))
    kk = np.zeros((6, 7))
    Ec = np.zeros((3, 3))
    Jl = np.zeros((3, 3))
    geo = np.zeros(3)
    DL = np.zeros(6)
    KS = np.zeros((6, 6))
    AB = np.zeros((6, 2))
    GZ = np.zeros((6, cols.shape[1]))
    OWN = np.zeros(6)
    hb = h.copy()       # the box the terms of the last _struts call are for
    for _ in range(CONTRACT_ROUNDS):
        for j in range(6):
            hb[j] = h[j]
        r = _struts(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, sc, h, True, lo,
                    hi, ELL, NV, UC, VC, N0, kk, Ec, Jl, geo, DL, KS, AB, GZ, OWN)
        if 0 <= r < 6:
            return True, False, -1
        if r < 0:
            return False, False, -1
        if pairs.shape[0] and _pairs_exclude(pairs, cols, ncol, t, KS, AB, GZ, OWN, hb):
            return True, False, -1
        if not contract:
            break
        cut = _contract(KS, AB, sc, h)
        if cut > 1.0:
            return True, False, -1
        if cut < RETEST_CUT:
            break
    best, strut = -1e300, 0
    for i in range(6):
        if kk[i, 6] > best:
            best, strut = kk[i, 6], i
    split = -1
    if best > 0.5:
        top = -1.0
        for j in range(6):
            if kk[strut, j] > top:
                top = kk[strut, j]
                split = j
    if not want_regular:
        return False, False, split
    return False, _regular(Jinv, RPa, PB, t, cols, ncol, abar, bbar, hb, DL, geo[1], geo[2],
                           Ec, Jl, ELL, NV, UC, VC, N0, info), split


@njit(cache=True)
def _pairs_exclude(pairs, cols, ncol, t, KS, AB, GZ, OWN, h):  # pragma: no cover
    """Whether two struts ``(i, l)`` of ``pairs`` that share variables cannot close at one
    ``z``. Without the joints' linear form, the ends of :func:`_struts` give ``F̃_i = 0 ⇒
    g_i·z ∈ I_i = [−(b_i − o_i) − λ_i, −(a_i + o_i) + λ_i]`` (``o_i = Σ |g_i| t``, ``λ_i =
    Σ_j |k_ij| h_j``); the pair needs ``(g_i·z, g_l·z) ∈ I_i × I_l`` for one ``z ∈ Z``. The
    image of ``Z`` is a zonotope of the plane (generators ``(g_im, g_lm) t_m``), the
    rectangle and it are convex: they miss each other iff an edge normal of one separates them
    (the rectangle's axes are the strut tests; the zonotope's edges lie along its
    generators), each side padded by ``10⁻¹²`` of its terms."""
    gx = np.zeros(pairs.shape[1])
    gy = np.zeros(pairs.shape[1])
    for q_ in range(pairs.shape[0]):
        i, l = pairs[q_, 0, 0], pairs[q_, 0, 1]
        if not (AB[i, 1] < np.inf and AB[l, 1] < np.inf):
            continue
        lam_i = 0.0
        lam_l = 0.0
        for j in range(6):
            lam_i += abs(KS[i, j]) * h[j]
            lam_l += abs(KS[l, j]) * h[j]
        xl = -(AB[i, 1] - OWN[i]) - lam_i
        xh = -(AB[i, 0] + OWN[i]) + lam_i
        yl = -(AB[l, 1] - OWN[l]) - lam_l
        yh = -(AB[l, 0] + OWN[l]) + lam_l
        cx, rx = 0.5 * (xl + xh), 0.5 * (xh - xl)
        cy, ry = 0.5 * (yl + yh), 0.5 * (yh - yl)
        # the generators, one a variable that moves either strut (0 for the one it does not)
        k = 0
        for e in range(1, pairs.shape[1]):
            ci, cl = pairs[q_, e, 0], pairs[q_, e, 1]
            if ci < 0 and cl < 0:
                break
            m = cols[i, ci] if ci >= 0 else cols[l, cl]
            gx[k] = GZ[i, ci] * t[m] if ci >= 0 else 0.0
            gy[k] = GZ[l, cl] * t[m] if cl >= 0 else 0.0
            k += 1
        for e in range(k):
            nx, ny = -gy[e], gx[e]
            if nx == 0.0 or ny == 0.0:
                continue        # an axis: the strut test's own
            zon = 0.0
            for f in range(k):
                zon += abs(nx * gx[f] + ny * gy[f])
            rect = abs(nx) * rx + abs(ny) * ry
            cen = abs(nx * cx + ny * cy)
            if cen > (zon + rect) * (1.0 + 1e-12) + 1e-12 * (abs(nx * cx) + abs(ny * cy)):
                return True
    return False


CONTRACT_SWEEPS = 2
"""Sweeps of :func:`_contract` over the six struts."""

CONTRACT_ROUNDS = 3
"""Strut tests of one box in :func:`_box_test` at most: each after a contraction that cut at
least :data:`RETEST_CUT` of a half-width (the terms of the test shrink with the box)."""

RETEST_CUT = 0.2
"""See :data:`CONTRACT_ROUNDS`."""


@njit(cache=True)
def _contract(KS, AB, sc, h):  # pragma: no cover
    """Shrink the box ``s_c ± h`` (in place) to the part that can hold solutions: a solution
    has ``F̃_i = 0``, so ``−b_i ≤ k_i·Δs ≤ −a_i`` (:func:`_struts`' ``KS``, ``AB``: these hold
    at every point of the box, ``Δs = s − s_c``), and strut ``i`` bounds ``k_ii Δs_i`` by the
    others' ranges (a Gauss-Seidel sweep of interval arithmetic; ``k ≈ I`` near the nominal
    pose). Returns the largest share of a half-width cut (0 to 1), or 2 where some ``Δs_i`` has
    no value left: no solution in the box. The new box lies in the old one up to ``10⁻¹⁵`` of
    its size (the rounding of its centre and half-widths is taken outward)."""
    dl = np.empty(6)
    dh = np.empty(6)
    for j in range(6):
        dl[j] = -h[j]
        dh[j] = h[j]
    moved = False
    for _ in range(CONTRACT_SWEEPS):
        for i in range(6):
            k = KS[i, i]
            if not (AB[i, 1] < np.inf and abs(k) > 0.0 and h[i] > 0.0):
                continue
            # Σ_{j≠i} k_ij Δs_j ∈ [smin, smax]
            smin = 0.0
            smax = 0.0
            for j in range(6):
                if j == i:
                    continue
                x = KS[i, j]
                if x >= 0.0:
                    smin += x * dl[j]
                    smax += x * dh[j]
                else:
                    smin += x * dh[j]
                    smax += x * dl[j]
            # k Δs_i ∈ [−b − smax, −a − smin], widened by the rounding of these sums
            pad = 1e-14 * (abs(AB[i, 0]) + abs(AB[i, 1]) + abs(smin) + abs(smax))
            lo_ = -AB[i, 1] - smax - pad
            hi_ = -AB[i, 0] - smin + pad
            if k > 0.0:
                a, b = lo_ / k, hi_ / k
            else:
                a, b = hi_ / k, lo_ / k
            if a > dl[i]:
                dl[i] = a
                moved = True
            if b < dh[i]:
                dh[i] = b
                moved = True
            if dl[i] > dh[i]:
                return 2.0
    cut = 0.0
    if moved:
        for j in range(6):
            c = sc[j] + 0.5 * (dl[j] + dh[j])
            w = 0.5 * (dh[j] - dl[j])
            e = 1e-15 * (abs(sc[j]) + h[j])
            if h[j] > 0.0:
                cut = max(cut, 1.0 - w / h[j])
            sc[j] = c
            h[j] = min(w + e, h[j])
    return cut


@njit(cache=True)
def _regular(Jinv, RPa, PB, t, cols, ncol, abar, bbar, h, DL, dw, eth, Ec, Jl, ELL, NV, UC,
             VC, N0, info):  # pragma: no cover
    """The regularity test of :func:`box_test_kernel`: a weighted row-sum norm of
    ``I − N(y, z) C`` or of ``I − C N(y, z)`` below 1 over the box and ``Z`` (``C = N_c⁻¹``,
    ``N = N_c + Σ_j D_j Δs_j + Σ_m P_m z_m + rest``). Row ``i`` of ``(N − N_c) C`` is strut
    ``i``'s own change: its bound takes the worst ``z`` of that strut alone, where a row of
    ``C (N − N_c)`` adds the six struts' worst cases (tried second)."""
    C = np.linalg.inv(N0)
    m_all = t.size
    # the second-order rest of each row along the segment from (y_c, 0): ½ max ‖n''‖, ½ max ‖r''‖
    rest_n = np.zeros(6)
    rest_r = np.zeros(6)
    for i in range(6):
        nv = NV[i]
        # ≥ ‖L'‖: the centre's derivative at the worst vertex, its change along the segment,
        # the joints
        lam1 = DL[i] + eth * dw * dw * nv + dw * abar[i] + abar[i] + bbar[i]
        lmin = ELL[i] - lam1                                       # ≤ ‖L‖ on the segment
        if lmin <= 0.0:
            return False
        lam2 = eth * dw * dw * (nv + abar[i]) + 2.0 * dw * abar[i]  # ≥ ‖L''‖ = ‖v''_tt‖
        nu2 = SQRT_4_3 * lam1 * lam1 / (lmin * lmin) + lam2 / lmin    # ≥ ‖n''‖
        mu1 = dw * (nv + abar[i]) + abar[i]                        # ≥ ‖v''_t‖
        rest_n[i] = 0.5 * nu2
        rest_r[i] = 0.5 * (lam2 + 2.0 * mu1 * lam1 / lmin + (nv + abar[i]) * nu2)
    # the rows' changes D_j (columns s_j of the box) and P_m (z_m), one strut at a time
    kmax = 6 + cols.shape[1]
    DR = np.zeros((6, kmax, 6))       # row i of D_j, of P_m
    WD = np.zeros((6, kmax))          # h_j, t_m
    VAR = np.zeros((6, kmax), dtype=np.int64)   # j, or 6 + m
    nd = np.zeros(6, dtype=np.int64)
    D = np.zeros((6, 6))
    for j in range(6):
        if h[j] == 0.0:
            continue
        for i in range(6):
            _rows_change(Jl, VC[i], UC[i], ELL[i], Jinv[0, j], Jinv[1, j], Jinv[2, j],
                         Jinv[3, j], Jinv[4, j], Jinv[5, j], 0.0, 0.0, 0.0, D, i)
            r = nd[i]
            for l in range(6):
                DR[i, r, l] = D[i, l]
            WD[i, r] = h[j]
            VAR[i, r] = j
            nd[i] += 1
    for i in range(6):
        for c in range(ncol[i]):
            m = cols[i, c]
            if t[m] == 0.0:
                continue
            e0, e1, e2 = _rotated_joint(Ec, RPa, i, m)
            _rows_change(Jl, VC[i], UC[i], ELL[i], -PB[i, 0, m], -PB[i, 1, m], -PB[i, 2, m],
                         0.0, 0.0, 0.0, e0, e1, e2, D, i)
            r = nd[i]
            for l in range(6):
                DR[i, r, l] = D[i, l]
            WD[i, r] = t[m]
            VAR[i, r] = 6 + m
            nd[i] += 1
    # I − N C: row i's terms (D_j or P_m)[i, :] C, its rest (rn, rr)·C with ‖rn‖ ≤ rest_n,
    # ‖rr‖ ≤ rest_r, and the rounding of N_c C
    T = np.zeros((6, kmax, 6))
    ER = np.zeros((6, 6))
    cn = np.zeros(6)
    cr = np.zeros(6)
    for l in range(6):
        cn[l] = np.sqrt(C[0, l] ** 2 + C[1, l] ** 2 + C[2, l] ** 2)
        cr[l] = np.sqrt(C[3, l] ** 2 + C[4, l] ** 2 + C[5, l] ** 2)
    for i in range(6):
        for l in range(6):
            acc = 0.0
            for k in range(6):
                acc += N0[i, k] * C[k, l]
            ER[i, l] = (2.0 * abs(acc - (1.0 if i == l else 0.0)) + 1e-12
                        + rest_n[i] * cn[l] + rest_r[i] * cr[l])
        for r in range(nd[i]):
            for l in range(6):
                acc = 0.0
                for k in range(6):
                    acc += DR[i, r, k] * C[k, l]
                T[i, r, l] = acc
    if _contracts(T, WD, nd, ER, info):
        return True
    if min(info[0], info[1] if info[1] > 0.0 else np.inf) > LEFT_BELOW:
        return False
    # I − C N: row k's terms C D_j, C P_m (every variable), C·rest, and the rounding of C N_c
    nr = 6 + m_all
    T = np.zeros((6, nr, 6))
    WR = np.zeros((6, nr))
    for k in range(6):
        for l in range(6):
            acc = 0.0
            for i in range(6):
                acc += C[k, i] * N0[i, l]
            ER[k, l] = 2.0 * abs(acc - (1.0 if k == l else 0.0)) + 1e-12
    for i in range(6):
        for r in range(nd[i]):
            v_ = VAR[i, r]
            for k in range(6):
                c_ = C[k, i]
                WR[k, v_] = WD[i, r]
                for l in range(6):
                    T[k, v_, l] += c_ * DR[i, r, l]
        for k in range(6):
            c_ = abs(C[k, i])
            for l in range(3):
                ER[k, l] += c_ * rest_n[i]
            for l in range(3, 6):
                ER[k, l] += c_ * rest_r[i]
    nt = np.full(6, nr, dtype=np.int64)
    return _contracts(T, WR, nt, ER, info)


@njit(cache=True)
def _contracts(T, WT, nt, ER, info):  # pragma: no cover
    """Whether ``max_k (Σ_l |M_kl| w_l)/w_k < 1`` for every ``M = Σ_r T[k, r, :] δ_r + R``,
    ``|δ_r| ≤ WT[k, r]``, ``|R| ≤ ER`` (row ``k``'s terms ``r < nt[k]``): first with the
    entrywise bound ``E = Σ_r |T| WT + ER`` (weights ``w`` from its power iteration), then, where
    that is below :data:`SHARP_BELOW`, with the linear part's weighted row sums exactly, the
    largest over the signs of the columns (ε₀ = +1; the sums of columns 0-2 and 3-5 apart,
    4 × 8 patterns). ``info[0]``, ``info[1]`` keep the smallest entrywise and sharp bounds
    reached (0: none yet)."""
    E = np.zeros((6, 6))
    for k in range(6):
        for l in range(6):
            acc = ER[k, l]
            for r in range(nt[k]):
                acc += abs(T[k, r, l]) * WT[k, r]
            E[k, l] = acc
    w = np.ones(6)
    w2 = np.zeros(6)
    best = 1e300
    for _ in range(12):
        ratio = 0.0
        for k in range(6):
            acc = 0.0
            for l in range(6):
                acc += E[k, l] * w[l]
            w2[k] = acc
            ratio = max(ratio, acc / w[k])
        best = min(best, ratio)
        if not _next_weights(w, w2):
            break
    if info[0] == 0.0 or best < info[0]:
        info[0] = best
    if best < 1.0 - PAD:
        return True
    if best > SHARP_BELOW:
        return False
    fa = np.zeros(4)
    fb = np.zeros(8)
    acc = np.zeros(32)
    for _ in range(6):
        ratio = 0.0
        for k in range(6):
            for c in range(32):
                acc[c] = 0.0
            for r in range(nt[k]):
                wr = WT[k, r]
                if wr == 0.0:
                    continue
                x0 = T[k, r, 0] * w[0]
                x1 = T[k, r, 1] * w[1]
                x2 = T[k, r, 2] * w[2]
                x3 = T[k, r, 3] * w[3]
                x4 = T[k, r, 4] * w[4]
                x5 = T[k, r, 5] * w[5]
                fa[0], fa[1], fa[2], fa[3] = x0 + x1 + x2, x0 + x1 - x2, x0 - x1 + x2, x0 - x1 - x2
                for c in range(8):
                    fb[c] = (x3 if c & 1 else -x3) + (x4 if c & 2 else -x4) + (x5 if c & 4
                                                                             else -x5)
                for ca in range(4):
                    for cb in range(8):
                        acc[8 * ca + cb] += abs(fa[ca] + fb[cb]) * wr
            sup = 0.0
            for c in range(32):
                sup = max(sup, acc[c])
            for l in range(6):
                sup += ER[k, l] * w[l]
            w2[k] = sup * (1.0 + 1e-12)
            ratio = max(ratio, w2[k] / w[k])
        best = min(best, ratio)
        if info[1] == 0.0 or best < info[1]:
            info[1] = best
        if best < 1.0 - PAD:
            return True
        if not _next_weights(w, w2):
            break
    return False


@njit(cache=True)
def _next_weights(w, w2):  # pragma: no cover
    """The power iteration's next weights ``w = w2 / max(w2)`` (kept above 10⁻³⁰); false where
    ``w2`` is 0 (the iteration stops)."""
    top = 0.0
    for k in range(6):
        top = max(top, w2[k])
    if not top > 0.0:
        return False
    for k in range(6):
        w[k] = max(w2[k] / top, 1e-30)
    return True


@njit(cache=True)
def _box_norm(Jinv, r0, r1, sc, h):  # pragma: no cover
    """``max ‖(J⁻¹ s)[r0:r1]‖`` over the box ``s_c ± h`` (convex: at one of its 64 vertices),
    padded: a box's bound on the target, and ``d_ω`` (rows 3-5, ``s_c = 0``)."""
    yc = np.zeros(3)
    M = np.zeros((3, 6))
    for k in range(r0, r1):
        acc = 0.0
        for j in range(6):
            acc += Jinv[k, j] * sc[j]
            M[k - r0, j] = Jinv[k, j] * h[j]
        yc[k - r0] = acc
    top = 0.0
    for pat in range(64):
        s = 0.0
        for k in range(r1 - r0):
            x = yc[k]
            for j in range(6):
                x += M[k, j] if (pat >> j) & 1 else -M[k, j]
            s += x * x
        top = max(top, s)
    return np.sqrt(top) * (1.0 + 1e-12)


@njit(cache=True)
def _heap_push(key, idx, n, k, b):  # pragma: no cover
    """Push box ``b`` with key ``k`` on the max-heap ``(key, idx)`` of ``n`` entries."""
    i = n
    key[i], idx[i] = k, b
    while i > 0:
        parent = (i - 1) // 2
        if key[parent] >= key[i]:
            break
        key[parent], key[i] = key[i], key[parent]
        idx[parent], idx[i] = idx[i], idx[parent]
        i = parent
    return n + 1


@njit(cache=True)
def _heap_pop(key, idx, n):  # pragma: no cover
    """Remove the top of the max-heap of ``n`` entries (read it before): ``n − 1``."""
    n -= 1
    key[0], idx[0] = key[n], idx[n]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        c = left
        if left + 1 < n and key[left + 1] > key[left]:
            c = left + 1
        if key[i] >= key[c]:
            break
        key[c], key[i] = key[i], key[c]
        idx[c], idx[i] = idx[i], idx[c]
        i = c
    return n


@njit(cache=True)
def _halve(SC, SH, b, j, sgn, out):  # pragma: no cover
    """Box ``out`` := the half of box ``b`` on the side ``sgn`` of its centre along ``j``."""
    SC[out] = SC[b]
    SH[out] = SH[b]
    SH[out, j] = SH[b, j] / 2
    SC[out, j] = SC[b, j] + sgn * SH[b, j] / 2


@njit(cache=True)
def _widest(h, c, skip):  # pragma: no cover
    """The coordinate of the largest ``h_j / c_j`` (``skip``: a coordinate never taken)."""
    jm = 0
    top = -1.0
    for j in range(6):
        if j == skip or not c[j] > 0.0:
            continue
        r = h[j] / c[j]
        if r > top:
            top = r
            jm = j
    return jm


FACES, COVER, EMPTY = 1, 2, 3
"""Why :func:`pose_boxes_kernel` gave no bound at a pose: the box budget ran out on the faces
of the start box or before its regular cover; or no box was left (impossible: ``y = 0`` closes
at ``z = 0``; a guard). 0 marks a proof."""


@njit(cache=True)
def _bound_pose(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar, pairs, lo, hi, r0,
                r1, lower, gap, max_boxes):  # pragma: no cover
    """One pose: ``(upper, boxes, code)`` (``upper = inf`` and the phase's code where the box
    budget ran out before a proof)."""
    info = np.zeros(2)
    cap = max_boxes + 2
    SC = np.zeros((cap, 6))
    SH = np.zeros((cap, 6))
    stack = np.zeros(cap, dtype=np.int64)
    c = (hi - lo) / 2
    mid = (hi + lo) / 2
    tests = 0
    # 1. no solution on the faces of the start box [lo, hi]
    for f in range(12):
        i = f // 2
        for j in range(6):
            SC[0, j] = mid[j]
            SH[0, j] = c[j]
        SC[0, i] = hi[i] if f % 2 else lo[i]
        SH[0, i] = 0.0
        stack[0] = 0
        ns = 1
        nb = 1
        while ns > 0:
            ns -= 1
            b = stack[ns]
            tests += 1
            if tests > max_boxes:
                return np.inf, tests, FACES
            ex, _, split = _box_test(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar,
                                     pairs, SC[b], SH[b], False, True, info)
            if ex:
                continue
            if nb + 2 > cap:
                return np.inf, tests, FACES
            jm = split if split >= 0 and split != i else _widest(SH[b], c, i)
            for sgn in (-1.0, 1.0):
                _halve(SC, SH, b, jm, sgn, nb)
                stack[ns] = nb
                ns += 1
                nb += 1
    # 2. the start box, until every box left is regular (the faces' tests, a tenth of the cost
    # of one with the regularity test, are not counted against the budget of 2 and 3)
    on_faces = tests
    tests = 0
    for j in range(6):
        SC[0, j] = mid[j]
        SH[0, j] = c[j]
    stack[0] = 0
    ns = 1
    nb = 1
    key = np.zeros(cap)
    heap = np.zeros(cap, dtype=np.int64)
    nh = 0
    while ns > 0:
        ns -= 1
        b = stack[ns]
        tests += 1
        if tests > max_boxes:
            return np.inf, on_faces + tests, COVER
        ex, reg, split = _box_test(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar,
                                   pairs, SC[b], SH[b], True, True, info)
        if ex:
            continue
        if reg:
            nh = _heap_push(key, heap, nh, _box_norm(Jinv, r0, r1, SC[b], SH[b]), b)
            continue
        if nb + 2 > cap:
            return np.inf, on_faces + tests, COVER
        jm = split if split >= 0 else _widest(SH[b], c, -1)
        for sgn in (-1.0, 1.0):
            _halve(SC, SH, b, jm, sgn, nb)
            stack[ns] = nb
            ns += 1
            nb += 1
    # 3. the largest bound of the regular boxes, refined where it is above (1 + gap) lower,
    # each split along the coordinate that moves the target most (Σ_rows |J⁻¹_kj| h_j)
    weight = np.zeros(6)
    for j in range(6):
        for k in range(r0, r1):
            weight[j] += abs(Jinv[k, j])
    while nh > 0:
        top, b = key[0], heap[0]
        if top <= lower * (1.0 + gap) or tests + 2 > max_boxes or nb + 2 > cap:
            return top, on_faces + tests, 0
        nh = _heap_pop(key, heap, nh)
        jm = 0
        best = -1.0
        for j in range(6):
            r = weight[j] * SH[b, j]
            if r > best:
                best = r
                jm = j
        for sgn in (-1.0, 1.0):
            _halve(SC, SH, b, jm, sgn, nb)
            tests += 1
            ex, _, _ = _box_test(Jinv, p, B, v, q, RPa, PB, Pq, t, cols, ncol, abar, bbar,
                                 pairs, SC[nb], SH[nb], False, True, info)
            if not ex:      # a part of a regular box: regular
                nh = _heap_push(key, heap, nh, _box_norm(Jinv, r0, r1, SC[nb], SH[nb]), nb)
            nb += 1
    return np.inf, on_faces + tests, EMPTY


@njit(cache=True)
def pose_boxes_kernel(Jinv, p, R, B, v, q, Pa, PB, Pq, t, cols, ncol, abar, bbar, pairs, lo, hi,
                      r0, r1, lower, gap, max_boxes):  # pragma: no cover
    """:func:`_bound_pose` at N poses: ``(upper (N,), boxes (N,), code (N,))``."""
    N = p.shape[0]
    m = t.size
    upper = np.full(N, np.inf)
    boxes = np.zeros(N, dtype=np.int64)
    code = np.zeros(N, dtype=np.int64)
    RPa = np.zeros((6, 3, m))
    for n in range(N):
        for i in range(6):
            _rotate_columns(R[n], Pa[i], RPa[i])
        upper[n], boxes[n], code[n] = _bound_pose(
            Jinv[n], p[n], B[n], v[n], q[n], RPa, PB, Pq, t, cols, ncol, abar, bbar, pairs,
            lo[n], hi[n], r0, r1, lower[n], gap, max_boxes)
    return upper, boxes, code

"""The branch and bound over pose boxes (:mod:`hexcert.pose_boxes`): each inequality of its
tests against sampling and finite differences on the exact closure, and its bound against
adversarial searches and brute force on the real robot."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert import _box_kernels as BK
from hexcert import nonlinear as nl
from hexcert import pose_boxes as pb
from hexcert.bounds.core import CertifyOptions
from hexcert.errors import TARGETS, source_widths
from hexcert.kinematics import legs
from hexcert.rotations import exp_so3, skew, tilt_azimuth
from hexcert.workspace import workspace

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]


@cache
def _map(name):
    d = hc.designs.load(name)
    p, R, *_ = workspace(d, d.size / 75 * 4, 20.0).poses()
    return d, p, R


class Pose:
    """One map pose of a design at tolerances ``frac · size``, with what the kernels take."""

    def __init__(self, name, frac, seed, tolerances=None):
        d, P, Rs = _map(name)
        k = int(np.random.default_rng(seed).integers(len(P)))
        self.d, self.p, self.R = d, P[k], Rs[k]
        tol = tolerances or hc.Tolerances.uniform(frac * d.size)
        self.pm = pm = nl.PartsMap.of(d, source_widths(d, tol))
        lg = legs(d, self.p[None], self.R[None])
        self.B, self.v, self.q = lg.B[0], lg.Ra[0], lg.q[0]
        self.Jinv = np.linalg.inv(lg.J[0])
        self.tau = (np.abs(nl.loop_matrix(pm, lg.w, self.R[None])) @ pm.t)[0]
        cols, ncol = pb.strut_columns(pm.Pq, pm.PB, pm.Pa)
        abar, bbar, _ = pm.part_radii
        RPa = np.ascontiguousarray(np.einsum("ab,ibm->iam", self.R, pm.Pa))
        self.args = (self.Jinv, self.p.copy(), self.B.copy(), self.v.copy(), self.q.copy(),
                     RPa, pm.PB.copy(), pm.Pq.copy(), pm.t, cols, ncol, abar, bbar)
        self.pairs = pb.shared_pairs(cols, ncol)

    def closure(self, y, z):
        """``F̃_i(y, z) = ‖L_i'‖ − q_i'`` ``(k, 6)`` and the perturbed lines ``N`` ``(k, 6, 6)``
        at points ``y`` ``(k, 6)``, ``z`` ``(k, m)``."""
        dq, beta, alpha = self.pm.move(z)
        E = exp_so3(y[:, 3:])
        vpp = np.einsum("kab,kib->kia", E, self.v[None] + np.einsum("ab,kib->kia", self.R,
                                                                      alpha))
        L = self.p + y[:, None, :3] + vpp - self.B[None] - beta
        ell = np.linalg.norm(L, axis=2)
        n = L / ell[..., None]
        return ell - self.q - dq, np.concatenate([n, np.cross(vpp, n)], axis=2)

    def sample(self, sc, h, k, rng):
        """``k`` points of the box (a quarter at its vertices) and of ``Z`` (half at corners)."""
        u = rng.uniform(-1, 1, (k, 6))
        u[: k // 4] = np.sign(u[: k // 4])
        s = sc + u * h
        z = rng.uniform(-1, 1, (k, self.pm.m))
        z[: k // 2] = np.sign(z[: k // 2])
        return s @ self.Jinv.T, z * self.pm.t


def _box(P, rng, scale):
    """A random box around the solutions' region (``s_c`` within ``±1.5 τ``)."""
    sc = rng.uniform(-1.5, 1.5, 6) * P.tau
    h = rng.uniform(0.0, scale, 6) * P.tau
    if rng.random() < 0.3:
        h[rng.integers(6)] = 0.0      # a face box
    return sc, h


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_strut_intervals_hold_over_the_box(seed):
    """``lo_i ≤ F̃_i(y, z) ≤ hi_i`` at sampled points of random boxes × ``Z`` (vertices,
    interior, corners of ``Z``), the three designs, t/size 1e-3 to 5e-3."""
    rng = np.random.default_rng(seed)
    P = Pose(DESIGNS[seed % 3], float(rng.choice([1e-3, 3.5e-3, 5e-3])), seed)
    for _ in range(6):
        sc, h = _box(P, rng, 0.6)
        lo, hi = BK.strut_intervals_kernel(*P.args, sc, h)
        y, z = P.sample(sc, h, 300, rng)
        F, _ = P.closure(y, z)
        assert (F >= lo - 1e-12).all() and (F <= hi + 1e-12).all()


def test_strut_intervals_are_tight_on_small_boxes():
    """On a box of width 10⁻³ τ the interval is within 1 % of the sampled range of ``F̃_i``
    plus the joints' width (it is a centred form: its excess shrinks with the box)."""
    rng = np.random.default_rng(3)
    P = Pose("jelenkovic2004-table1", 3.5e-3, 5)
    sc = rng.uniform(-1, 1, 6) * P.tau
    h = 1e-3 * P.tau
    lo, hi = BK.strut_intervals_kernel(*P.args, sc, h)
    y, z = P.sample(sc, h, 4000, rng)
    F, _ = P.closure(y, z)
    width = F.max(axis=0) - F.min(axis=0)
    assert ((hi - lo) <= 1.01 * width + 2e-3 * P.tau).all()


def test_line_derivatives_are_the_finite_differences():
    """The kernel's ``D_j = ∂N/∂s_j`` and ``P_m = ∂N/∂z_m`` (:func:`_rows_change`) at a box
    centre against central differences of the perturbed lines."""
    rng = np.random.default_rng(11)
    P = Pose("wang-xu-6-3", 2e-3, 2)
    sc = rng.uniform(-1, 1, 6) * P.tau
    yc = P.Jinv @ sc
    _, N0 = P.closure(yc[None], np.zeros((1, P.pm.m)))
    Ec, Jl = np.zeros((3, 3)), np.zeros((3, 3))
    BK._exp_so3(*yc[3:], Ec)
    BK._left_jacobian(*yc[3:], Jl)
    vc = P.v @ Ec.T
    L = P.p + yc[:3] + vc - P.B
    ell = np.linalg.norm(L, axis=1)
    u = L / ell[:, None]
    assert np.allclose(N0[0], np.hstack([u, np.cross(vc, u)]), atol=1e-14)
    eps = 1e-6
    D = np.zeros((6, 6))
    for j in range(6):
        for i in range(6):
            BK._rows_change(Jl, vc[i], u[i], ell[i], *P.Jinv[:3, j], *P.Jinv[3:, j],
                            0.0, 0.0, 0.0, D, i)
        dy = eps * P.Jinv[:, j]
        _, Np = P.closure((yc + dy)[None], np.zeros((1, P.pm.m)))
        _, Nm = P.closure((yc - dy)[None], np.zeros((1, P.pm.m)))
        assert np.allclose(D, (Np[0] - Nm[0]) / (2 * eps), atol=1e-7)
    RPa = P.args[5]
    for m in range(P.pm.m):
        for i in range(6):
            e = Ec @ RPa[i, :, m]
            BK._rows_change(Jl, vc[i], u[i], ell[i], *(-P.pm.PB[i, :, m]), 0.0, 0.0, 0.0,
                            *e, D, i)
        dz = np.zeros((1, P.pm.m))
        dz[0, m] = eps
        _, Np = P.closure(yc[None], dz)
        _, Nm = P.closure(yc[None], -dz)
        assert np.allclose(D, (Np[0] - Nm[0]) / (2 * eps), atol=1e-7)


def test_unit_vector_and_rotation_rests():
    """The constants of the rests: ``‖D²n[a, a]‖ ≤ (2/√3) ‖a‖²/ℓ²`` (central second
    differences; the maximum is reached), ``‖J_l(ω)‖ ≤ 1``, ``‖(E(ω) − E(ω_c)) x‖ ≤ ‖Δω‖ ‖x‖``
    and ``‖E(ω_c + Δω) v − E_c v − (J_l Δω) × E_c v‖ ≤ ½ e^θ̄ ‖Δω‖² ‖v‖``."""
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(2000):
        L, a = rng.normal(size=3) * rng.uniform(0.1, 10), rng.normal(size=3)
        e = 1e-3 * np.linalg.norm(L) / np.linalg.norm(a)

        def n(x):
            return x / np.linalg.norm(x)

        d2 = (n(L + e * a) - 2 * n(L) + n(L - e * a)) / e**2
        ratios.append(np.linalg.norm(d2) * (L @ L) / (a @ a))
    assert max(ratios) <= BK.SQRT_4_3 * (1 + 1e-4)
    assert max(ratios) > 0.99 * 2 / np.sqrt(3)
    Jl, Ec = np.zeros((3, 3)), np.zeros((3, 3))
    for _ in range(2000):
        wc = rng.normal(size=3) * rng.uniform(0, 0.6)
        dw = rng.normal(size=3) * rng.uniform(0, 0.4)
        v = rng.normal(size=3)
        BK._left_jacobian(*wc, Jl)
        BK._exp_so3(*wc, Ec)
        assert np.allclose(Ec, exp_so3(wc[None])[0], atol=1e-15)
        assert np.linalg.norm(Jl, 2) <= 1 + 1e-12
        E1 = exp_so3((wc + dw)[None])[0]
        assert np.linalg.norm((E1 - Ec) @ v) <= np.linalg.norm(dw) * np.linalg.norm(v) * (1 + 1e-12)
        th = np.linalg.norm(wc) + np.linalg.norm(dw)
        rest = E1 @ v - Ec @ v - np.cross(Jl @ dw, Ec @ v)
        assert np.linalg.norm(rest) <= 0.5 * np.exp(th) * (dw @ dw) * np.linalg.norm(v) + 1e-15
    # the left Jacobian is exp's derivative: exp([ω + εδ]) ≈ exp([ε J_l δ]) exp([ω])
    wc, d = rng.normal(size=3) * 0.5, rng.normal(size=3)
    BK._left_jacobian(*wc, Jl)
    e = 1e-6
    dE = (exp_so3((wc + e * d)[None])[0] - exp_so3((wc - e * d)[None])[0]) / (2 * e)
    g = Jl @ d
    assert np.allclose(dE, skew(g[None])[0] @ exp_so3(wc[None])[0], atol=1e-8)


def _point_ends(P, y):
    """``_vertex_high`` and ``_dual_low`` of every strut at the point ``y`` (a box with
    ``h = 0``: no pose part, no rotation rest) and the strut's ``F̃_i`` at the vertices of its
    variables (brute force, numpy)."""
    Ec = np.zeros((3, 3))
    BK._exp_so3(*y[3:], Ec)
    cols, ncol = pb.strut_columns(P.pm.Pq, P.pm.PB, P.pm.Pa)
    RPa = P.args[5]
    L = P.p + y[:3] + P.v @ Ec.T - P.B
    hi, lo, top = np.zeros(6), np.zeros(6), np.zeros(6)
    for i in range(6):
        u = L[i] / np.linalg.norm(L[i])
        c = cols[i, :ncol[i]]
        D = Ec @ RPa[i][:, c] - P.pm.PB[i][:, c]            # the joints' columns E_c R Pa − PB
        EC = np.ascontiguousarray(np.pad(D, ((0, 0), (0, cols.shape[1] - c.size))))
        hi[i] = BK._vertex_high(L[i], u, P.q[i], EC, P.pm.Pq, P.pm.t, cols, ncol[i], i, 0.0,
                                0.0)
        lo[i] = BK._dual_low(L[i], u, P.q[i], EC, P.pm.Pq, P.pm.t, cols, ncol[i], i,
                             np.zeros((3, 6)), 0.0)
        V = np.array([np.where(np.array(b) > 0, 1.0, -1.0) for b in np.ndindex(*(2,) * c.size)])
        X = L[i] + (V * P.pm.t[c]) @ D.T
        top[i] = (np.linalg.norm(X, axis=1) - (V * P.pm.t[c]) @ P.pm.Pq[i, c]).max() - P.q[i]
    return hi, lo, top


@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "wang-xu-6-3"])
def test_vertex_and_dual_ends_at_a_point(name):
    """At a point (``h = 0``) the vertex upper end is the exact maximum of ``F̃_i`` over ``Z``
    (convex in ``z``: at a vertex, brute force over them) and the dual lower end lies below
    every sampled value and within 1 % of ``τ`` of the smallest found by a local search."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(13)
    P = Pose(name, 1e-2, 3)
    for _ in range(8):
        y = P.Jinv @ (rng.uniform(-1.5, 1.0, 6) * P.tau)
        hi, lo, top = _point_ends(P, y)
        assert np.allclose(hi, top, rtol=0, atol=1e-11 * P.q.max())
        ys, z = P.sample(np.zeros(6), np.zeros(6), 400, rng)
        F, _ = P.closure(y + 0 * ys, z)
        assert (F <= hi + 1e-12).all() and (F >= lo - 1e-12).all()
        for i in range(6):
            res = minimize(lambda x, y=y, i=i: P.closure(y[None], (x * P.pm.t)[None])[0][0, i],
                           np.zeros(P.pm.m), bounds=[(-1, 1)] * P.pm.m, method="L-BFGS-B")
            assert lo[i] <= res.fun + 1e-12
            assert res.fun - lo[i] <= 1e-2 * P.tau[i]


def _marginal_boxes(P, rng, count):
    """Boxes the strut test keeps that are close to exclusion: a depth-first split of random
    face boxes of the start box, the kept boxes after a few levels (where the new ends act)."""
    lo, hi = -2.5 * P.tau, 1.3 * P.tau
    mid, c = (hi + lo) / 2, (hi - lo) / 2
    info = np.zeros(2)
    out = []
    while len(out) < count:
        f = int(rng.integers(12))
        i = f // 2
        sc, h = mid.copy(), c.copy()
        sc[i], h[i] = (hi[i] if f % 2 else lo[i]), 0.0
        stack, tests = [(sc, h)], 0
        while stack and tests < 400 and len(out) < count:
            sc, h = stack.pop()
            tests += 1
            ex, _, split = BK.box_test_kernel(*P.args, P.pairs, sc, h, False, info)
            if ex:
                continue
            if tests > 30:
                out.append((sc.copy(), h.copy()))
            j = split if split >= 0 and split != i else int(np.argmax(np.where(
                np.arange(6) == i, -1.0, h / c)))
            for sg in (-1.0, 1.0):
                s2, h2 = sc.copy(), h.copy()
                h2[j] /= 2
                s2[j] += sg * h2[j]
                stack.append((s2, h2))
    return out


@pytest.mark.parametrize("name,frac", [("jelenkovic2004-table1", 1e-2),
                                       ("jelenkovic2004-table1", 7e-3),
                                       ("wang-xu-6-3", 5e-3)])
def test_strut_intervals_hold_on_marginal_boxes(name, frac):
    """On boxes close to exclusion (where the vertex upper end and the dual lower end replace
    the first ones) the intervals hold at sampled points of box × ``Z`` and at the ends of a
    local search for the extremes of each ``F̃_i``."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(17)
    P = Pose(name, frac, 1)
    for sc, h in _marginal_boxes(P, rng, 12):
        lo, hi = BK.strut_intervals_kernel(*P.args, sc, h)
        y, z = P.sample(sc, h, 300, rng)
        F, _ = P.closure(y, z)
        assert (F >= lo - 1e-12).all() and (F <= hi + 1e-12).all()
        n = P.pm.m

        def f(x, i, sign, sc=sc, h=h):
            yy = P.Jinv @ (sc + x[:6] * h)
            return sign * P.closure(yy[None], (x[6:] * P.pm.t)[None])[0][0, i]

        for i in rng.choice(6, 2, replace=False):
            for sign in (-1.0, 1.0):
                x0 = np.concatenate([np.sign(rng.normal(size=6)), np.sign(rng.normal(size=n))])
                res = minimize(f, x0, args=(i, sign), bounds=[(-1, 1)] * (6 + n),
                               method="L-BFGS-B")
                val = sign * res.fun
                assert lo[i] - 1e-12 <= val <= hi[i] + 1e-12


@pytest.mark.parametrize("name", DESIGNS)
def test_regular_boxes_have_regular_lines(name):
    """Where the regularity test holds, ``ρ(I − C N(y, z))`` at sampled points of the box ×
    ``Z`` stays below the bound it reached (``C = N_c⁻¹``): the perturbed robot is regular
    there for every ``z``."""
    rng = np.random.default_rng(7)
    info = np.zeros(3)
    checked = 0
    for seed in range(18):
        P = Pose(name, (1e-3, 2e-3, 5e-3)[seed % 3], seed)
        for _ in range(4):
            sc, h = _box(P, rng, 0.4)
            h = np.maximum(h, 1e-3 * P.tau)
            ex, reg, _ = BK.box_test_kernel(*P.args, P.pairs, sc, h, True, info)
            if ex or not reg:
                continue
            bound = min(b for b in info[:2] if b > 0)     # the one that proved
            _, N0 = P.closure((P.Jinv @ sc)[None], np.zeros((1, P.pm.m)))
            C = np.linalg.inv(N0[0])
            y, z = P.sample(sc, h, 200, rng)
            _, N = P.closure(y, z)
            rho = np.abs(np.linalg.eigvals(np.eye(6) - C @ N)).max(axis=1)
            assert (rho <= bound * (1 + 1e-9)).all()
            checked += 1
    assert checked >= 10


def _solutions(P, rng, k):
    """``k`` solutions ``(s, z)`` of the perturbed closure (``F̃ = 0``): the assembly continued
    from the nominal pose at points ``z`` of ``Z`` (half at corners), in strut coordinates."""
    z = rng.uniform(-1, 1, (k, P.pm.m))
    z[: k // 2] = np.sign(z[: k // 2])
    z *= P.pm.t
    lg = legs(P.d, np.repeat(P.p[None], k, 0), np.repeat(P.R[None], k, 0))
    y, good, _ = nl.continuation(P.d, np.repeat(P.p[None], k, 0), np.repeat(P.R[None], k, 0),
                                 lg.B, lg.q, P.pm, z)
    y, z = y[good], z[good]
    F, _ = P.closure(y, z)
    assert np.abs(F).max() <= 1e-9 * P.q.max()
    return y @ np.linalg.inv(P.Jinv).T, z


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_contraction_keeps_every_solution(seed):
    """The contracted box (:func:`_contract`) holds every solution of the box it came from: boxes
    drawn around solutions of the perturbed robot (one a vertex, one on a face of the box, the
    rest inside; half-widths up to 0.6 τ, face boxes too), the three designs, t/size 2e-3 to
    1e-2. None is excluded and each solution stays in its contracted box."""
    rng = np.random.default_rng(seed)
    P = Pose(DESIGNS[seed % 3], float(rng.choice([2e-3, 5e-3, 1e-2])), seed)
    S, _ = _solutions(P, rng, 40)
    info = np.zeros(2)
    for n, s in enumerate(S):
        h = rng.uniform(0.0, 0.6, 6) * P.tau
        u = rng.uniform(-1, 1, 6)
        if n % 3 == 0:
            u = np.sign(u)                  # the solution at a vertex of the box
        elif n % 3 == 1:
            u[rng.integers(6)] = 1.0        # on a face
        if n % 4 == 0:
            j = rng.integers(6)             # a face box through the solution
            h[j], u[j] = 0.0, 0.0
        sc, hc_ = s - u * h, h.copy()
        ex, _, _ = BK._box_test(*P.args, P.pairs, sc, hc_, False, True, info)
        assert not ex
        slack = 1e-12 * P.tau.max() + 1e-14 * np.abs(sc)
        assert (np.abs(s - sc) <= hc_ + slack).all()
        assert (hc_ <= h).all()


@pytest.mark.parametrize("frac", [3.5e-3, 7e-3])
def test_shared_joints_exclude_only_boxes_without_a_common_z(frac):
    """On the 6-3 design (struts 0-1, 2-3, 4-5 share a platform joint) the pair test
    (:func:`_pairs_exclude`) excludes boxes the strut tests keep, and on each of them a local
    search for a common closure of the pair (``min F̃_i² + F̃_l²`` over box × ``Z``, from
    corners and the centre) stays away from 0: the pair has no common ``z`` there."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(23)
    P = Pose("wang-xu-6-3", frac, 4)
    assert P.pairs[:, 0].tolist() == [[0, 1], [2, 3], [4, 5]]
    none = P.pairs[:0]
    info = np.zeros(2)
    found = []
    for _ in range(3000):
        sc, h = _box(P, rng, 0.3)
        ex0, _, _ = BK.box_test_kernel(*P.args, none, sc, h, False, info)
        if ex0:
            continue
        ex, _, _ = BK.box_test_kernel(*P.args, P.pairs, sc, h, False, info)
        if ex:
            found.append((sc, h))
        if len(found) == 12:
            break
    assert len(found) >= 8
    m = P.pm.m
    for sc, h in found:
        def f(x, sc=sc, h=h, pair=(0, 1)):
            y = P.Jinv @ (sc + x[:6] * h)
            F, _ = P.closure(y[None], (x[6:] * P.pm.t)[None])
            return float(F[0, pair[0]] ** 2 + F[0, pair[1]] ** 2)

        for pair in P.pairs:
            best = np.inf
            for start in range(4):
                x0 = np.zeros(6 + m) if start == 0 else np.sign(rng.normal(size=6 + m))
                res = minimize(f, x0, args=(sc, h, tuple(pair[0])), method="L-BFGS-B",
                               bounds=[(-1, 1)] * (6 + m))
                best = min(best, res.fun)
            # a pair that excludes has no common zero; others may have one
            alone = BK.box_test_kernel(*P.args, np.array([pair]), sc, h, False, info)[0]
            if alone:
                assert np.sqrt(best) > 1e-9 * P.tau.max()


def test_contraction_is_the_interval_hull_on_one_strut():
    """On strut-length errors alone at a point in the other coordinates (``h_j = 0`` but for
    one), the contracted interval of ``s_i`` is within 1 % of ``τ`` of the range the solutions
    take there: the sweep loses little where ``k ≈ I``."""
    d, P_, R_ = _map("jelenkovic2004-table1")
    P = Pose("jelenkovic2004-table1", 0.0, 6, tolerances=hc.Tolerances(strut_length=0.2))
    info = np.zeros(2)
    sc = np.zeros(6)
    for i in range(6):
        h = np.zeros(6)
        h[i] = 3.0 * P.tau[i]
        s2, h2 = sc.copy(), h.copy()
        ex, _, _ = BK._box_test(*P.args, P.pairs, s2, h2, False, True, info)
        assert not ex
        # at Δs = 0 but s_i, strut i closes where s_i − δq_i ≈ 0: |s_i| ≤ τ_i to second order
        lo, hi = s2[i] - h2[i], s2[i] + h2[i]
        assert lo <= -P.tau[i] * (1 - 1e-3) and hi >= P.tau[i] * (1 - 1e-3)
        assert hi - lo <= 2 * P.tau[i] * 1.01 + 0.02 * P.tau[i]


def test_heap_gives_the_largest_first():
    rng = np.random.default_rng(1)
    keys = rng.normal(size=500)
    key, idx = np.zeros(500), np.zeros(500, dtype=np.int64)
    n = 0
    for b, k in enumerate(keys):
        n = BK._heap_push(key, idx, n, k, b)
    order = []
    while n:
        order.append(idx[0])
        n = BK._heap_pop(key, idx, n)
    assert np.array_equal(order, np.argsort(-keys, kind="stable")) or \
        np.array_equal(keys[order], np.sort(keys)[::-1])


def _attack(d, p, R, tol, target, upper, rng, corners=40, interior=10, climbs=12):
    """The largest continued true error found: the first-order witness, random corners and
    interior points, 1-flip ascent from the best (every one followed from the nominal pose)."""
    ts = source_widths(d, tol)
    w = hc.certify_poses(d, p, R, tol, target=target).witness
    cands = [w, -w] + [rng.choice([-1.0, 1.0], w.shape) * ts for _ in range(corners)]
    cands += [rng.uniform(-1, 1, w.shape) * ts for _ in range(interior)]
    vals = np.stack([nl.continued_errors(d, p, R, X, target) for X in cands], axis=1)
    vals = np.nan_to_num(vals, nan=-1.0)
    best = vals.max(axis=1)
    x = np.stack(cands, axis=1)[np.arange(len(p)), vals.argmax(axis=1)]
    for j in rng.choice(np.flatnonzero(ts > 0), climbs, replace=False):
        x2 = x.copy()
        x2[:, j] = -x2[:, j]
        v2 = np.nan_to_num(nl.continued_errors(d, p, R, x2, target), nan=-1.0)
        up = v2 > best
        x[up], best[up] = x2[up], v2[up]
    return best


@pytest.mark.parametrize("target", ["position", "orientation"])
def test_boxes_prove_where_the_enclosure_stops_and_hold_against_a_search(target):
    """Table 1 at t/size 3.5e-3 (±0.175): the branch and bound proves map poses the enclosure
    leaves unbounded, never above the enclosure's bound where both prove, and no true error an
    adversarial search finds exceeds its bound; ``lower`` (raised by ascent on the true model
    where the boxes run) is the witness's continued true error."""
    d, P, Rs = _map("jelenkovic2004-table1")
    idx = np.random.default_rng(4).choice(len(P), 10, replace=False)
    p, R = P[idx], Rs[idx]
    tol = hc.Tolerances.uniform(3.5e-3 * d.size)
    plain = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
    boxed = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear",
                             options=CertifyOptions(pose_boxes=20_000))
    old, new = np.isfinite(plain.upper), np.isfinite(boxed.upper)
    assert (new & ~old).sum() >= 3 and (new >= old).all()
    assert (boxed.upper[old] <= plain.upper[old]).all()
    # the witness is raised by ascent on the true model where the boxes ran; lower is still the
    # continued true error at it
    assert (boxed.lower >= plain.lower).all() and (boxed.lower > plain.lower).any()
    again = nl.continued_errors(d, p, R, boxed.witness, target)
    assert np.allclose(again, boxed.lower, rtol=1e-9)
    found = _attack(d, p[new], R[new], tol, target, boxed.upper[new], np.random.default_rng(9))
    assert (found <= boxed.upper[new]).all()
    assert (boxed.lower[new] <= boxed.upper[new]).all()
    assert (found >= 0.8 * boxed.upper[new]).all()      # and not far above what is reached


def test_boxes_against_brute_force_on_the_strut_lengths():
    """Strut-length errors only (six variables, ±0.5 on Table 1 = t/size 1e-2): the bound
    holds over the 64 corners and 400 interior points of the box (continued true errors) and
    is within 15 % of the largest."""
    d, P, Rs = _map("jelenkovic2004-table1")
    idx = np.random.default_rng(2).choice(len(P), 6, replace=False)
    p, R = P[idx], Rs[idx]
    tol = hc.Tolerances(strut_length=0.5)
    cert = hc.certify_poses(d, p, R, tol, model="nonlinear",
                            options=CertifyOptions(pose_boxes=20_000))
    ts = source_widths(d, tol)
    on = np.flatnonzero(ts > 0)
    assert on.size == 6
    rng = np.random.default_rng(5)
    X = [np.array(c) for c in np.ndindex(*(2,) * 6)]
    pts = [np.where(np.array(c) > 0, 1.0, -1.0) for c in X]
    pts += [rng.uniform(-1, 1, 6) for _ in range(400)]
    best = np.zeros(len(p))
    for u in pts:
        x = np.zeros((len(p), ts.size))
        x[:, on] = u * ts[on]
        best = np.maximum(best, np.nan_to_num(nl.continued_errors(d, p, R, x), nan=0.0))
    ok = np.isfinite(cert.upper)
    assert ok.sum() >= 4
    assert (best[ok] <= cert.upper[ok]).all()
    assert (cert.upper[ok] <= 1.15 * best[ok]).all()


def test_a_fold_stays_unbounded_with_boxes():
    """The Table 1 pose whose witness meets a fold at t/size 1e-2 (see test_nonlinear) has no
    finite bound with the branch and bound either."""
    d = hc.designs.load("jelenkovic2004-table1")
    p = np.array([[-16.0, 0.0, 60.0]])
    R = tilt_azimuth(np.radians([20.0]), np.radians([45.0]), 0.0)
    cert = hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.01 * d.size), model="nonlinear",
                            options=CertifyOptions(pose_boxes=5_000))
    assert cert.upper[0] == np.inf and cert.status[0] == "nonlinear-unbounded"


@pytest.mark.parametrize("bad", [-1, 2.5])
def test_a_bad_budget_is_refused(bad):
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    with pytest.raises(ValueError, match="pose_boxes"):
        hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.01), model="nonlinear",
                         options=CertifyOptions(pose_boxes=bad))


def test_targets_rows_are_the_objective():
    """The bound of a box is the largest ``‖(J⁻¹ s)[rows]‖`` over its vertices (brute force)."""
    rng = np.random.default_rng(0)
    Jinv = rng.normal(size=(6, 6))
    for target in ("position", "orientation"):
        r0, r1, _ = TARGETS[target].rows.indices(6)
        sc, h = rng.normal(size=6), rng.uniform(0, 1, 6)
        V = np.array([sc + h * np.where(np.array(c) > 0, 1, -1) for c in np.ndindex(*(2,) * 6)])
        best = np.linalg.norm((V @ Jinv.T)[:, r0:r1], axis=1).max()
        assert best <= BK._box_norm(Jinv, r0, r1, sc, h) <= best * (1 + 1e-11)


def test_the_map_and_the_cli_take_the_budget(tmp_path, capsys):
    """``certify_workspace(..., pose_boxes=N)`` proves at least the poses the enclosure proves,
    keeps the budget in the run's configuration (so chunks of another budget do not mix), and
    refuses it for the first-order model; the CLI's ``--pose-boxes`` likewise (exit 2, one
    line)."""
    from hexcert.cli import main

    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances.uniform(3.5e-3 * d.size)
    kw = dict(spacing=16.0, cone_deg=10.0, model="nonlinear",
              workspace_options=hc.WorkspaceOptions(rings=1, azimuths=2))
    plain = hc.certify_workspace(d, tol, **kw)
    boxed = hc.certify_workspace(d, tol, pose_boxes=20_000, **kw)
    a, b = np.isfinite(plain["upper"]), np.isfinite(boxed["upper"])
    assert (b >= a).all() and b.sum() > a.sum()
    assert (boxed["upper"][a] <= plain["upper"][a]).all()
    assert boxed.attrs["config"]["pose_boxes"] == 20_000
    assert boxed.attrs["config"]["pose_box_gap"] == pb.GAP
    assert "pose_boxes" not in plain.attrs["config"]
    assert "pose_box_gap" not in plain.attrs["config"]
    # short chunks where the boxes run: an interrupted run keeps all but the last minute
    from hexcert import tables

    assert boxed.attrs["config"]["chunk_rows"] == tables.BOX_CHUNK_ROWS
    assert plain.attrs["config"]["chunk_rows"] == tables.CHUNK_ROWS
    with pytest.raises(ValueError, match="pose_boxes"):
        hc.certify_workspace(d, tol, spacing=16.0, pose_boxes=10)
    with pytest.raises(ValueError, match="pose_boxes"):
        hc.certify_workspace(d, tol, pose_boxes=-2, **kw)
    out = tmp_path / "m.csv"
    code = main(["certify", d.name, "--tolerance", "0.175", "--spacing", "16", "--rings", "1",
                 "--azimuths", "2", "--cone-deg", "10", "--pose-boxes", "10", "--quiet",
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "model='nonlinear'" in err
    code = main(["certify", d.name, "--tolerance", "0.175", "--spacing", "16", "--rings", "1",
                 "--azimuths", "2", "--cone-deg", "10", "--model", "nonlinear",
                 "--pose-boxes", "2000", "--quiet", "--out", str(out), "--report",
                 str(tmp_path / "m.html")])
    said = capsys.readouterr().out
    html = (tmp_path / "m.html").read_text()
    assert "up to 2,000 box tests a pose" in html and "branch and" in html
    assert f"gap above {pb.GAP:.0%}" in html       # the gap the run recorded
    from hexcert.store import read_table

    table = read_table(out)
    assert code == 0 and table.attrs["config"]["pose_boxes"] == 2000
    assert (table["model"] == "nonlinear").all()
    assert "may prove some of them" not in said
    # poses left unproved with the boxes on: the headline does not suggest them again
    code = main(["certify", d.name, "--tolerance", "0.5", "--spacing", "16", "--rings", "1",
                 "--azimuths", "2", "--cone-deg", "10", "--model", "nonlinear",
                 "--pose-boxes", "10", "--quiet", "--out", str(tmp_path / "big.csv")])
    said = capsys.readouterr().out
    assert code == 0 and "nonlinear-unbounded" in said
    assert "may prove some of them" not in said


def test_a_run_resumed_with_another_refinement_gap_is_refused(tmp_path, monkeypatch):
    """The gap the refinement stops at is part of a boxed run's identity: chunks computed with
    another one are not mixed into a resumed run (``ValueError`` naming it)."""
    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances.uniform(3.5e-3 * d.size)
    kw = dict(spacing=24.0, cone_deg=10.0, model="nonlinear", pose_boxes=200,
              workspace_options=hc.WorkspaceOptions(rings=1, azimuths=2))
    parts = tmp_path / "m.parts"
    first = hc.certify_workspace(d, tol, parts=parts, **kw)
    again = hc.certify_workspace(d, tol, parts=parts, resume=True, **kw)
    assert np.array_equal(first["upper"], again["upper"])
    hc.certify_workspace(d, tol, parts=parts, **kw)      # leave the chunks of a run behind
    monkeypatch.setattr(pb, "GAP", pb.GAP / 2)
    with pytest.raises(ValueError, match="pose_box_gap"):
        hc.certify_workspace(d, tol, parts=parts, resume=True, **kw)

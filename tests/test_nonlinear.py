"""The nonlinear certificate (``model="nonlinear"``): every inequality of its proof against
finite differences, sampling or brute force on the exact forward kinematics, and the bound
against adversarial searches on the real robot."""

from __future__ import annotations

import warnings
from dataclasses import replace
from functools import cache
from itertools import product

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert import nonlinear as nl
from hexcert.errors import TARGETS, inverse_jacobian, source_widths
from hexcert.kinematics import legs
from hexcert.perturb import perturbed_robot, true_error
from hexcert.rotations import exp_so3, tilt_azimuth
from hexcert.workspace import workspace

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]


@pytest.fixture(scope="module")
def designs():
    return {n: hc.designs.load(n) for n in DESIGNS}


@cache
def _map(name):
    d = hc.designs.load(name)
    p, R, *_ = workspace(d, d.size / 75 * 4, 20.0).poses()
    return p, R


def map_poses(design, k, seed=0):
    """``k`` poses of the design's own workspace map (spacing ~ size/19, 20° cone)."""
    p, R = _map(design.name)
    idx = np.random.default_rng(seed).choice(len(p), min(k, len(p)), replace=False)
    return p[idx], R[idx]


def continued_error(design, p, R, x, target="position", steps=8):
    """The true error of the assembly continued from the nominal pose: exact FK of the
    perturbed robot at ``s x`` for ``s = 1/steps ... 1``, each started at the previous one."""
    pose = (p, R)
    for s in np.linspace(0, 1, steps + 1)[1:]:
        robot, q = perturbed_robot(design, p, R, s * x)
        fk = robot.forward_kinematics(q, initial=pose)
        if not fk.converged:
            return np.full(3, np.nan)
        pose = (fk.position, fk.rotation)
    return TARGETS[target].true_error(p, R, *pose)


class Setup:
    """The pieces of :func:`hexcert.nonlinear._chunk` at a few poses."""

    def __init__(self, design, p, R, tol):
        self.design, self.p, self.R = design, p, R
        self.ts = source_widths(design, tol)
        self.pm = nl.PartsMap.of(design, self.ts)
        self.own = nl.OwnColumns.of(self.pm)
        self.lg = legs(design, p, R)
        self.Jinv, self.cond, _ = inverse_jacobian(self.lg.J)
        self.K = nl.loop_matrix(self.pm, self.lg.w, R)
        self.G = self.Jinv @ self.K
        self.rho = np.linalg.norm(self.lg.Ra, axis=2)
        self.gamma = np.abs(self.G) @ self.pm.t
        self.ss = nl.strut_space(self.Jinv, self.K, self.pm.t, self.lg.w, self.lg.Ra,
                                 self.pm.part_radii)

    def phi2(self, i, y, z):
        """``Φ₂(y, z)`` at pose i for rows of y, z."""
        n = y.shape[0]
        dq, beta, alpha = self.pm.move(z)
        ab = np.einsum("xy,niy->nix", self.R[i], alpha)
        w, Ra, q = (np.repeat(a[i:i + 1], n, 0) for a in (self.lg.w, self.lg.Ra, self.lg.q))
        return nl.second_order_phi(y, dq, beta, ab, w, Ra, q)

    def phi(self, i, y, z):
        """The exact ``Φ(y, z) = F(y, z) - J y + K z`` at pose i."""
        dq, beta, alpha = self.pm.move(z)
        lg = self.lg
        ap = self.design.platform_joints[None] + alpha
        Rp = exp_so3(y[:, 3:]) @ self.R[i]
        d = self.p[i] + y[:, None, :3] + np.einsum("nxy,niy->nix", Rp, ap) - lg.B[i] - beta
        F = (np.einsum("nix,nix->ni", d, d) - (lg.q[i] + dq) ** 2) / (2 * lg.q[i])
        return F - y @ lg.J[i].T + z @ self.K[i].T

    def corners(self, k, rng):
        return np.where(rng.random((k, self.pm.m)) < 0.5, -1.0, 1.0) * self.pm.t


# -- the pieces ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", DESIGNS)
def test_parts_map_moves_the_parts_as_the_sources_do(designs, name):
    """``PartsMap`` merges sources with the same action exactly: the perturbed robot built from
    the merged ``z`` is the one :func:`hexcert.perturb.perturbed_robot` builds from ``x``."""
    d = designs[name]
    p, R = map_poses(d, 1)
    tol = hc.Tolerances.uniform(1e-3 * d.size)
    s = Setup(d, p, R, tol)
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, s.ts.size) * s.ts
    z = s.pm.merge(x[None])
    robot, q = perturbed_robot(d, p[0], R[0], x)
    dq, beta, alpha = s.pm.move(z)
    np.testing.assert_allclose(robot.base_joints, s.lg.B[0] + beta[0], atol=1e-12)
    np.testing.assert_allclose(robot.platform_joints, d.platform_joints + alpha[0], atol=1e-12)
    np.testing.assert_allclose(q, s.lg.q[0] + dq[0], atol=1e-12)
    assert (np.abs(z[0]) <= s.pm.t + 1e-15).all()


@pytest.mark.parametrize("name", DESIGNS)
def test_merged_loop_matrix_is_the_first_order_model(designs, name):
    d = designs[name]
    p, R = map_poses(d, 5)
    tol = hc.Tolerances.uniform(1e-3 * d.size)
    s = Setup(d, p, R, tol)
    em = hc.errors.error_matrices(d, p, R, tol, "position")
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (5, s.ts.size)) * s.ts
    z = s.pm.merge(x)
    np.testing.assert_allclose(np.einsum("nkm,nm->nk", s.G[:, :3], z),
                               np.einsum("nkj,nj->nk", em.G, x), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("name", DESIGNS)
def test_second_order_phi_is_the_quadratic_part(designs, name):
    """``Φ(εy, εz) / ε² → Φ₂(y, z)`` (the closure's exact nonlinear part, finite differences)."""
    d = designs[name]
    p, R = map_poses(d, 3, seed=3)
    s = Setup(d, p, R, hc.Tolerances.uniform(1e-2 * d.size))
    rng = np.random.default_rng(4)
    for i in range(3):
        y = rng.normal(size=(4, 6)) * np.r_[np.full(3, d.size), np.ones(3)] * 1e-2
        z = s.corners(4, rng)
        exact = s.phi2(i, y, z)
        for eps in (1e-3, 1e-4):
            fd = s.phi(i, eps * y, eps * z) / eps**2
            np.testing.assert_allclose(fd, exact, rtol=3e-2 * eps / 1e-3 + 1e-6,
                                       atol=1e-9 * np.abs(exact).max())


@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_second_order_term_against_the_true_robot(designs, name, target):
    """``h(z) = -J⁻¹ Φ₂(G z, z)`` is the second-order term of the true error:
    ``(e(εz) - ε G z) / ε² → h(z)``."""
    d = designs[name]
    p, R = map_poses(d, 2, seed=5)
    s = Setup(d, p, R, hc.Tolerances.uniform(2e-4 * d.size))
    rows = TARGETS[target].rows
    rng = np.random.default_rng(6)
    for i in range(2):
        z = s.corners(1, rng)
        y1 = s.G[i] @ z[0]
        h = -(s.Jinv[i] @ s.phi2(i, y1[None], z)[0])[rows]
        x = s.pm.sources(z)[0] * s.ts
        vals = []
        for eps in (1.0, 0.5):
            e = true_error(d, p[i], R[i], eps * x, target)
            vals.append((e - eps * y1[rows]) / eps**2)
        # the third-order part halves with ε: Richardson-extrapolate
        np.testing.assert_allclose(2 * vals[1] - vals[0], h, rtol=2e-2,
                                   atol=2e-2 * np.abs(h).max())


@pytest.mark.parametrize("name", DESIGNS)
def test_second_order_bound_holds_over_the_box(designs, name):
    """``|h_k(z)| ≤ b_k`` at random corners, interior points and after hill climbing on each
    ``±h_k`` (1-flip moves); and the bound is within a measured factor of the best found (3
    on the 6-6 designs; 8 on the 6-3 design, whose shared joints the bound treats as two)."""
    d = designs[name]
    p, R = map_poses(d, 6, seed=7)
    s = Setup(d, p, R, hc.Tolerances.uniform(2e-4 * d.size))
    b = nl.second_order_bound(-s.Jinv, s.ss, s.own, s.lg.w, s.lg.Ra, s.lg.q, R, s.Jinv)
    rng = np.random.default_rng(8)
    for i in range(len(p)):
        def h(Z, i=i):
            return -s.phi2(i, Z @ s.G[i].T, Z) @ s.Jinv[i].T
        Z = np.vstack([s.corners(400, rng), rng.uniform(-1, 1, (200, s.pm.m)) * s.pm.t])
        assert (np.abs(h(Z)) <= b[i] * (1 + 1e-9)).all()
        best = np.zeros(6)
        for k in range(6):
            for sign in (1.0, -1.0):
                Zc = s.corners(8, rng)
                v = sign * h(Zc)[:, k]
                for _ in range(4):
                    for j in range(s.pm.m):
                        Z2 = Zc.copy()
                        Z2[:, j] *= -1
                        v2 = sign * h(Z2)[:, k]
                        up = v2 > v
                        Zc[up], v[up] = Z2[up], v2[up]
                assert v.max() <= b[i, k] * (1 + 1e-9)
                best[k] = max(best[k], v.max())
        factor = 8 if name == "wang-xu-6-3" else 3
        assert (b[i] <= factor * best + 1e-30).all(), (b[i], best)


def _along_bounds(s, Fr, rows, R, rng):
    """The bound along the frame ``Fr`` alone (:func:`along_direction`; the smaller of the
    eigenvalue split's and Gershgorin's shifts', so that a test against it holds for both),
    split with a second frame at a random corner ``σ₂ ≠ ±σ*`` at every pose (:func:`along_split`), as the
    certificate takes it (:func:`along_bound`), and split into orthants
    (:func:`along_orthants`, with the frame ``Fr`` bounding every orthant as well; never
    above the orthants alone)."""
    Jr = s.Jinv[:, rows]
    forms = nl.strut_forms(s.ss, s.own, s.lg.w, s.lg.q, R, s.Jinv)
    pad = nl.rounding_pad(s.pm.m, s.cond)
    k_own = s.own.loop(s.lg.w, R)

    def frame(F):
        qp = nl.quadratic_parts(-F @ Jr, forms, s.lg.q, s.ss.Z, eigen=True)
        return qp.rows(slice(0, 1)), np.hypot(qp.b[:, 1], qp.b[:, 2])

    parts, b_perp = frame(Fr)
    single = nl.along_direction(Fr, Jr, s.ss.tau, parts, b_perp, k_own, s.own.t, pad)
    shifts = replace(parts, lam=None, V=None)
    single = np.minimum(single, nl.along_direction(Fr, Jr, s.ss.tau, shifts, b_perp, k_own,
                                                   s.own.t, pad))
    sig1 = np.where(np.einsum("nk,nkj->nj", Fr[:, 0], Jr) * s.ss.tau >= 0, 1.0, -1.0)
    sig2 = sig1.copy()
    n = len(sig1)
    flip = rng.random((n, 6)) < 0.5
    flip[np.arange(n), rng.integers(0, 6, n)] = True          # at least one flipped ...
    keep = rng.integers(0, 6, n)
    flip[np.arange(n), keep] = False                          # ... and one kept: σ₂ ≠ ±σ*
    sig2[flip] *= -1
    Fr2 = nl.frame_of(np.einsum("nkj,nj->nk", Jr, s.ss.tau * sig2))
    parts2, b_perp2 = frame(Fr2)
    split = nl.along_split(sig1, sig2, ((Fr, parts), (Fr2, parts2)), s.ss.tau, Jr,
                           (b_perp, b_perp2), k_own, s.own.t, pad)
    along = nl.along_bound(Fr, Jr, s.ss, s.own, forms, s.lg.q, pad, k_own)
    alone = nl.along_orthants(Jr, s.ss.tau, forms, s.lg.q, s.ss.Z, k_own, s.own.t, pad)
    # with the first-order worst case's frame bounding the orthants too: never above
    orthants = nl.along_orthants(Jr, s.ss.tau, forms, s.lg.q, s.ss.Z, k_own, s.own.t, pad,
                                 main=(Fr, parts, b_perp))
    assert (orthants <= alone * (1 + 1e-12)).all()
    return single, split, along, orthants


def _worst_frame(d, n, seed, frac):
    """At ``n`` map poses (``seed``) and t/size ``frac``, position target: the pieces of
    :func:`_chunk` the bound along the worst direction takes, and the frame ``Fr`` of the
    first-order worst case."""
    p, R = map_poses(d, n, seed=seed)
    tol = hc.Tolerances.uniform(frac * d.size)
    s = Setup(d, p, R, tol)
    rows = TARGETS["position"].rows
    forms = nl.strut_forms(s.ss, s.own, s.lg.w, s.lg.q, R, s.Jinv)
    fo = hc.certify_poses(d, p, R, tol)
    Fr = nl.frame_of(np.einsum("nkm,nm->nk", s.G[:, rows], nl._merged_corner(s.pm, fo.witness)))
    return (s, s.Jinv[:, rows], forms, nl.rounding_pad(s.pm.m, s.cond), s.own.loop(s.lg.w, R),
            fo, Fr)


@pytest.mark.parametrize("name", DESIGNS)
def test_pruned_points_keep_the_largest_value(designs, name):
    """:func:`along_values` computes the own variables' terms only at the points that can
    reach the largest value: against each corner evaluated alone (exact there), at the 32
    corners and at the split's points under a mask, the largest value agrees (to the rounding
    pad's share, which takes the triangle inequality's bounds of the terms it skipped), and
    every other wanted entry is at least the exact one (an upper bound of ``F``), most of them
    strictly (skipped)."""
    s, Jr, forms, pad, k_own, fo, Fr = _worst_frame(designs[name], 40, 21, 2e-3)
    N = len(fo.upper)
    eigen = nl.quadratic_parts(-Fr[:, :1] @ Jr, forms, s.lg.q, s.ss.Z, eigen=True)
    b_perp = np.full(N, 0.1 * float(np.median(fo.upper)))
    rng = np.random.default_rng(3)
    rest = np.abs(rng.normal(size=(N, 3))) * 1e-3 * fo.upper[:, None]
    split = np.broadcast_to(nl.SPLIT_POINTS, (N,) + nl.SPLIT_POINTS.shape)
    mask = rng.random((N, 2, split.shape[1])) < 0.5
    for r, (pts, m), parts in product((None, rest), ((None, None), (split, mask)),
                                      (eigen, replace(eigen, lam=None, V=None))):
        got = nl.along_values(Fr, Jr, s.ss.tau, parts, b_perp, k_own, s.own.t, pad,
                              pts=pts, rest=r, mask=m)
        every = nl.CORNERS[None] if pts is None else pts
        exact = np.concatenate([nl.along_values(
            Fr, Jr, s.ss.tau, parts, b_perp, k_own, s.own.t, pad,
            pts=np.broadcast_to(every[:, c:c + 1], (N, 1, 6)), rest=r)
            for c in range(every.shape[1])], axis=2)
        if m is not None:
            exact = np.where(m, exact, 0.0)
        top_g, top_e = got.max(axis=(1, 2)), exact.max(axis=(1, 2))
        assert np.allclose(top_g, top_e, rtol=1e-8, atol=0)
        assert (got >= exact * (1 - 1e-8)).all()
        assert (got > exact * (1 + 1e-11)).mean() > 0.3      # most points were skipped


@pytest.mark.parametrize("name", DESIGNS)
def test_gershgorin_and_eigen_tangents_agree_at_the_worst_corner(designs, name):
    """The excess ``(σ - σ*)ᵀN(σ - σ*)`` of either split vanishes at ``σ*``: where the largest
    value of :func:`along_values` is that of a branch exact at ``±σ*`` (``star``), it is the
    same with Gershgorin's shifts and with the eigenvalue split (to the pads), so never above
    the eigenvalue split's largest value; and :func:`along_bound`, which keeps the former
    there, is never above the eigenvalue split's single frame by more than the pads."""
    s, Jr, forms, pad, k_own, fo, Fr = _worst_frame(designs[name], 60, 31, 2e-4)
    qp = nl.quadratic_parts(-Fr @ Jr, forms, s.lg.q, s.ss.Z)
    shifts = qp.rows(slice(0, 1))
    eigen = shifts.with_eigen()
    b_perp = np.hypot(qp.b[:, 1], qp.b[:, 2])
    F_s, star = nl.along_values_star(Fr, Jr, s.ss.tau, shifts, b_perp, k_own, s.own.t, pad)
    F_e = nl.along_values(Fr, Jr, s.ss.tau, eigen, b_perp, k_own, s.own.t, pad)
    assert star.mean() > 0.3
    top_s, top_e = F_s.max(axis=(1, 2)), F_e.max(axis=(1, 2))
    assert (top_s[star] <= top_e[star] * (1 + 1e-7)).all()
    # at σ* itself, the exact branch: the same value for both (to the pads)
    sig = np.where(np.einsum("nk,nkj->nj", Fr[:, 0], Jr) * s.ss.tau >= 0, 1.0, -1.0)
    at_s, at_e = (nl.along_values_star(Fr, Jr, s.ss.tau, parts, b_perp, k_own, s.own.t, pad,
                                       pts=sig[:, None, :], exact=True)
                  for parts in (shifts, eigen))
    both = at_s[1] & at_e[1]
    assert both.mean() > 0.3
    assert np.allclose(at_s[0].max(axis=(1, 2))[both], at_e[0].max(axis=(1, 2))[both],
                       rtol=1e-7, atol=0)
    single = nl.along_direction(Fr, Jr, s.ss.tau, eigen, b_perp, k_own, s.own.t, pad)
    along = nl.along_bound(Fr, Jr, s.ss, s.own, forms, s.lg.q, pad, k_own)
    assert (along <= single * (1 + 1e-8)).all()


@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_bound_along_the_worst_direction_holds_over_the_box(designs, name, target):
    """``max ‖G z + h(z)‖ ≤`` :func:`along_direction`, :func:`along_split` (with a random
    second corner) and :func:`along_bound` at random corners, interior points and after 1-flip
    hill climbing on the second-order model from ``±`` the first-order witness and from random
    corners; and :func:`along_bound` with :func:`with_second_order` is tight: within 1 % of the
    best found at every pose on Table 1 at t/size = 2e-4, 5 % on Table 3, 70 % on the 6-3
    design (whose shared joints the strut variables treat as two)."""
    d = designs[name]
    p, R = map_poses(d, 8, seed=11)
    tol = hc.Tolerances.uniform(2e-4 * d.size)
    s = Setup(d, p, R, tol)
    rows = TARGETS[target].rows
    fo = hc.certify_poses(d, p, R, tol, target=target)
    z = nl._merged_corner(s.pm, fo.witness)
    Fr = nl.frame_of(np.einsum("nkm,nm->nk", s.G[:, rows], z))
    single, split, along, orthants = _along_bounds(s, Fr, rows, R, np.random.default_rng(13))
    b = nl.second_order_bound(-s.Jinv, s.ss, s.own, s.lg.w, s.lg.Ra, s.lg.q, R, s.Jinv)
    old = nl.with_second_order(fo.upper, b[:, rows], s.G[:, rows], s.pm.t)
    rng = np.random.default_rng(12)
    for i in range(len(p)):
        def model(Z, i=i):
            y1 = Z @ s.G[i].T
            return np.linalg.norm((y1 - s.phi2(i, y1, Z) @ s.Jinv[i].T)[:, rows], axis=1)
        Z = np.vstack([z[i:i + 1], -z[i:i + 1], s.corners(300, rng),
                       rng.uniform(-1, 1, (100, s.pm.m)) * s.pm.t])
        v = model(Z)
        assert (v <= single[i]).all() and (v <= split[i]).all() and (v <= along[i]).all()
        assert (v <= orthants[i]).all()
        Zc = np.vstack([z[i:i + 1], -z[i:i + 1], s.corners(6, rng)])
        v = model(Zc)
        for _ in range(3):
            for j in range(s.pm.m):
                Z2 = Zc.copy()
                Z2[:, j] *= -1
                v2 = model(Z2)
                up = v2 > v
                Zc[up], v[up] = Z2[up], v2[up]
        assert v.max() <= min(single[i], split[i], along[i], orthants[i])
        slack = {"jelenkovic2004-table1": 0.01, "jelenkovic2004-table3": 0.05}.get(name, 0.7)
        assert min(along[i], old[i]) <= v.max() * (1 + slack) + 1e-30, (along[i], old[i], v.max())


@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "wang-xu-6-3"])
def test_bound_along_the_worst_direction_against_every_corner(designs, name):
    """Strut lengths, the base joints of struts 1 and 2 and the platform joint of strut 3
    (15 variables on Table 1, 14 on the 6-3 design, whose platform joints are shared): the
    second-order model at every corner and at interior points stays below
    :func:`along_direction`, :func:`along_split` (a random second corner),
    :func:`along_orthants` and :func:`along_bound` (t/size = 1e-3), for both targets; with a
    random ``rest`` the model moved by every ``ε = ±rest`` stays below the bound with it."""
    d = designs[name]
    p, R = map_poses(d, 3, seed=21)
    t = 1e-3 * d.size
    joints = np.zeros((6, 3))
    joints[:2] = t
    platform = np.zeros((6, 3))
    platform[2] = t
    tol = hc.Tolerances(strut_length=t, base_joint=joints, platform_joint=platform)
    s = Setup(d, p, R, tol)
    m = s.pm.m
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * m)).reshape(m, -1).T
    rng = np.random.default_rng(22)
    for target in ("position", "orientation"):
        rows = TARGETS[target].rows
        fo = hc.certify_poses(d, p, R, tol, target=target)
        z = nl._merged_corner(s.pm, fo.witness)
        Fr = nl.frame_of(np.einsum("nkm,nm->nk", s.G[:, rows], z))
        single, split, along, orthants = _along_bounds(s, Fr, rows, R, rng)
        # with a rest: F ≥ ‖v + ε‖² for every |ε_k| ≤ rest_k
        rest = rng.uniform(0, 0.05, (len(p), 3)) * fo.upper[:, None]
        with_rest = nl.along_bound(Fr, s.Jinv[:, rows], s.ss, s.own,
                                   nl.strut_forms(s.ss, s.own, s.lg.w, s.lg.q, R, s.Jinv),
                                   s.lg.q, nl.rounding_pad(m, s.cond), s.own.loop(s.lg.w, R),
                                   rest)
        eps_signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
        for i in range(len(p)):
            Z = np.vstack([signs * s.pm.t, rng.uniform(-1, 1, (2000, m)) * s.pm.t])
            y1 = Z @ s.G[i].T
            hv = (y1 - s.phi2(i, y1, Z) @ s.Jinv[i].T)[:, rows]
            v = np.linalg.norm(hv, axis=1)
            assert v.max() <= min(single[i], split[i], along[i], orthants[i]), (target, i)
            worst = max(np.linalg.norm(hv + e * rest[i], axis=1).max() for e in eps_signs)
            assert worst <= with_rest[i]


@pytest.mark.parametrize("name", DESIGNS)
def test_higher_order_and_derivative_bounds(designs, name):
    """On sampled points of ``{G z + Δ : |Δ| ≤ δ}``: ``|Φ - Φ₂| ≤ A`` and the derivative of
    ``Φ - Φ₂`` in ``y`` (finite differences) within ``D_r``, ``D_ω``; ``J⁻¹ ∂Φ₂/∂y`` within
    ``E_z + E_Δ δ`` entrywise."""
    d = designs[name]
    p, R = map_poses(d, 4, seed=9)
    s = Setup(d, p, R, hc.Tolerances.uniform(2e-3 * d.size))
    rng = np.random.default_rng(10)
    delta = 0.3 * s.gamma
    omega1 = np.linalg.norm(s.gamma[:, 3:], axis=1)
    A, D_r, D_w, _ = nl._higher(delta, omega1, s.ss, s.rho, s.lg.q, s.pm.part_radii[0])
    Ez, Ed = nl.linear_parts(s.own, s.Jinv, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss)
    E = Ez + np.einsum("njla,na->njl", Ed, delta)
    h = 1e-7
    for i in range(len(p)):
        Z = np.vstack([s.corners(60, rng), rng.uniform(-1, 1, (60, s.pm.m)) * s.pm.t])
        Y = Z @ s.G[i].T + rng.uniform(-1, 1, (Z.shape[0], 6)) * delta[i]
        rest = s.phi(i, Y, Z) - s.phi2(i, Y, Z)
        assert (np.abs(rest) <= A[i] * (1 + 1e-6) + 1e-14).all()
        for l in range(6):
            step = np.zeros(6)
            step[l] = h * (s.lg.q[i].mean() if l < 3 else 1.0)
            grad = ((s.phi(i, Y + step, Z) - s.phi2(i, Y + step, Z))
                    - (s.phi(i, Y - step, Z) - s.phi2(i, Y - step, Z))) / (2 * step[l])
            bound = D_r[i] if l < 3 else D_w[i]
            assert (np.abs(grad) <= bound * (1 + 1e-3) + 1e-9).all()
            g2 = (s.phi2(i, Y + step, Z) - s.phi2(i, Y - step, Z)) / (2 * step[l])
            JM = g2 @ s.Jinv[i].T          # (J⁻¹ ∂Φ₂/∂y_l) per row j
            assert (np.abs(JM) <= E[i][:, l] * (1 + 1e-6) + 1e-12).all()


# -- the certificate ----------------------------------------------------------------------------

def adversarial_max(design, p, R, ts, target, witness, rng, corners=24, climbs=2):
    """The largest true (continued) error found: the witness, random corners, random interior
    points, and 1-flip hill climbing from the best corners."""
    def err(x):
        return float(np.linalg.norm(continued_error(design, p, R, x, target, steps=2)))

    cands = [witness] + [np.where(rng.random(ts.size) < 0.5, -ts, ts) for _ in range(corners)]
    cands += [rng.uniform(-1, 1, ts.size) * ts for _ in range(corners // 3)]
    vals = [err(x) for x in cands]
    best_val = max(vals)
    order = np.argsort(vals)[::-1][:climbs]
    for k in order:
        x, v = cands[k].copy(), vals[k]
        for j in rng.permutation(ts.size)[:12]:
            if ts[j] == 0:
                continue
            x2 = x.copy()
            x2[j] = -x2[j] if x2[j] != 0 else ts[j]
            v2 = err(x2)
            if v2 > v:
                x, v = x2, v2
        best_val = max(best_val, v)
    return best_val


@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("frac", [2e-4, 2e-3])
def test_upper_holds_for_the_real_robot(designs, name, target, frac):
    """No true error found by an adversarial search on the exact FK exceeds ``upper``; ``lower``
    is the true error at its witness, recomputed by continuation."""
    d = designs[name]
    p, R = map_poses(d, 6, seed=11)
    tol = hc.Tolerances.uniform(frac * d.size)
    ts = source_widths(d, tol)
    pc = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
    assert pc.model == "nonlinear"
    rng = np.random.default_rng(12)
    for i in range(len(p)):
        true_at_witness = np.linalg.norm(continued_error(d, p[i], R[i], pc.witness[i], target))
        assert pc.lower[i] == pytest.approx(true_at_witness, rel=1e-8, abs=1e-14)
        if not np.isfinite(pc.upper[i]):
            assert pc.status[i] == "nonlinear-unbounded"
            continue
        found = adversarial_max(d, p[i], R[i], ts, target, pc.witness[i], rng)
        assert found <= pc.upper[i], (i, found, pc.upper[i])
        assert pc.upper[i] >= pc.upper_first_order[i]


def test_sharper_rest_near_the_mark_at_the_maps_worst_poses(designs, monkeypatch):
    """The main job's map poses where the bound is furthest above first order (Table 1, ±0.01,
    (-18, ±16, 66), tilt 20°, azimuth ±45°): the sharper test's rest, taken where the bound
    exceeds SHARP_REST_RATIO, brings it below 2 % of first order for both targets; it never
    raises a bound, and the adversarial search on the exact FK stays below it."""
    d = designs["jelenkovic2004-table1"]
    p = np.array([[-18.0, -16.0, 66.0], [-18.0, 16.0, 66.0]])
    R = tilt_azimuth(np.radians([20.0, 20.0]), np.radians([45.0, -45.0]))
    tol = hc.Tolerances.uniform(0.01)
    ts = source_widths(d, tol)
    rng = np.random.default_rng(21)
    for target in ("orientation", "position"):
        pc = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
        with monkeypatch.context() as m:
            m.setattr(nl, "SHARP_REST_RATIO", np.inf)
            without = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
        assert (pc.upper <= without.upper).all() and (pc.upper < without.upper).any()
        assert (pc.upper <= 1.02 * pc.upper_first_order).all(), (target, pc.upper /
                                                                   pc.upper_first_order)
        for i in range(len(p)):
            found = adversarial_max(d, p[i], R[i], ts, target, pc.witness[i], rng)
            assert pc.lower[i] <= found * (1 + 1e-9) and found <= pc.upper[i]


def test_brute_force_on_a_small_box(designs):
    """Strut lengths only (six variables): every corner and a grid of interior points on the
    exact FK stay below ``upper``, which is within 2 % of the largest of them."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 4, seed=13)
    tol = hc.Tolerances(strut_length=0.05)
    pc = hc.certify_poses(d, p, R, tol, model="nonlinear")
    ts = source_widths(d, tol)
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6)).reshape(6, -1).T
    idx = np.flatnonzero(ts)
    for i in range(len(p)):
        X = np.zeros((len(signs) + 64, ts.size))
        X[:len(signs), idx] = signs * ts[idx]
        X[len(signs):, idx] = np.random.default_rng(i).uniform(-1, 1, (64, 6)) * ts[idx]
        vals = [np.linalg.norm(continued_error(d, p[i], R[i], x, steps=1)) for x in X]
        assert max(vals) <= pc.upper[i]
        assert pc.upper[i] <= 1.02 * max(vals)
        assert pc.lower[i] <= max(vals) * (1 + 1e-12)


def test_near_singular_pose_is_unbounded(designs):
    """At p = (3.6, 3.0, 0.6) of the 6-3 design errors of t/size = 2e-4 can carry the robot
    through a singularity: no finite bound there (nor at 1e-2, where the sharper test for large
    tolerances runs); and tolerances far too large for any proof come out unbounded too."""
    d = designs["wang-xu-6-3"]
    R = tilt_azimuth(0.0, 0.0)
    for tol in (hc.Tolerances.uniform(0.0004), hc.Tolerances.uniform(1e-2 * d.size)):
        pc = hc.certify_poses(d, [3.6, 3.0, 0.6], R, tol, model="nonlinear")
        if pc.status[0] not in ("singular", "unreachable"):
            assert pc.status[0] == "nonlinear-unbounded"
            assert pc.upper[0] == np.inf
            assert np.isfinite(pc.upper_first_order[0])
    p, R = map_poses(d, 8, seed=14)
    big = hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.2 * d.size), model="nonlinear")
    assert (big.status == "nonlinear-unbounded").all()
    assert np.isinf(big.upper).all()


def test_no_tolerance_is_exact(designs):
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 3)
    pc = hc.certify_poses(d, p, R, hc.Tolerances(), model="nonlinear")
    assert (pc.upper == 0).all() and (pc.lower == 0).all()


def test_first_order_model_is_unchanged(designs):
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 20)
    tol = hc.Tolerances.uniform(0.01)
    fo = hc.certify_poses(d, p, R, tol)
    nlc = hc.certify_poses(d, p, R, tol, model="nonlinear")
    assert fo.model == "first-order"
    np.testing.assert_array_equal(fo.upper_first_order, fo.upper)
    np.testing.assert_array_equal(nlc.upper_first_order, fo.upper)
    assert (nlc.upper >= fo.upper).all()


def test_tight_at_the_papers_tolerance(designs):
    """Table 1 at ±0.01, both targets: the real robot's bound stays within 2 % of the
    first-order one at every pose of the sample (median within 0.5 %), and the interval is
    narrow: relative gap at most 3 % at every pose."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 300, seed=15)
    for target in ("position", "orientation"):
        pc = hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.01), target=target,
                              model="nonlinear")
        assert (pc.status == "certified").all()
        ratio = pc.upper / pc.upper_first_order
        assert np.median(ratio) <= 1.005 and ratio.max() <= 1.02, (target, ratio.max())
        assert pc.relative_gap.max() <= 0.03, (target, pc.relative_gap.max())


@pytest.mark.parametrize("bad, exc", [("second-order", ValueError), (2, TypeError),
                                      ("Nonlinear", ValueError)])
def test_bad_model(designs, bad, exc):
    d = designs["jelenkovic2004-table1"]
    p, R = d.nominal_pose()
    with pytest.raises(exc, match="model"):
        hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.01), model=bad)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.sampled_from([1e-4, 5e-4, 1e-3]),
       name=st.sampled_from(DESIGNS), target=st.sampled_from(["position", "orientation"]))
def test_property_upper_above_random_true_errors(designs, seed, frac, name, target):
    """Random map poses, per-coordinate tolerances with some fields zero, random points of the
    box: the continued true error never exceeds a finite ``upper``."""
    d = designs[name]
    rng = np.random.default_rng(seed)
    p, R = map_poses(d, 2, seed=seed)
    s = frac * d.size
    tol = hc.Tolerances(strut_length=rng.uniform(0, s, 6), slider=rng.uniform(0, s, 6),
                        base_joint=rng.uniform(0, s, (6, 3)) * (rng.random() < 0.7),
                        base_joint_centre=rng.uniform(0, s, 3),
                        platform_joint=rng.uniform(0, s, (6, 3)),
                        platform_joint_centre=rng.uniform(0, s) * (rng.random() < 0.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pc = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
    ts = source_widths(d, tol)
    for i in range(len(p)):
        if not np.isfinite(pc.upper[i]):
            continue
        for x in [np.where(rng.random(ts.size) < 0.5, -ts, ts) for _ in range(4)]:
            e = np.linalg.norm(continued_error(d, p[i], R[i], x, target, steps=2))
            assert e <= pc.upper[i]


# -- tables, command line, report ---------------------------------------------------------------

def test_workspace_table_for_the_real_robot(designs):
    d = designs["jelenkovic2004-table1"]
    tol = hc.Tolerances.uniform(0.01)
    fo = hc.certify_workspace(d, tol, spacing=8.0)
    t = hc.certify_workspace(d, tol, spacing=8.0, model="nonlinear")
    assert list(t.columns) == hc.tables.COLUMNS
    assert (t["model"] == "nonlinear").all() and (fo["model"] == "first-order").all()
    np.testing.assert_array_equal(t["upper_first_order"], fo["upper"])
    assert (t["upper"] >= t["upper_first_order"]).all()
    assert t.attrs["config"]["model"] == "nonlinear"
    assert hc.summarize(t).attrs["model"] == "nonlinear"
    with pytest.raises(ValueError, match="model"):
        hc.certify_workspace(d, tol, spacing=8.0, model="quadratic")


def test_cli_model_option_and_hint(capsys, tmp_path):
    from hexcert.cli import main

    code = main(["certify", "jelenkovic2004-table1", "--tolerance", "0.01", "--spacing", "8",
                 "--out", str(tmp_path / "fo.csv")])
    out = capsys.readouterr().out
    assert code == 0
    assert "certified for the first-order model" in out.splitlines()[0]
    assert "--model nonlinear certifies the real robot" in out   # 2.7 % at the worst pose
    code = main(["certify", "jelenkovic2004-table1", "--tolerance", "0.01", "--spacing", "8",
                 "--model", "nonlinear", "--out", str(tmp_path / "nl.csv"), "--report",
                 str(tmp_path / "nl.html")])
    out = capsys.readouterr().out
    assert code == 0
    assert "certified for the real robot" in out.splitlines()[0]
    html = (tmp_path / "nl.html").read_text()
    assert "certified for the real robot" in html and "nonlinear-unbounded" in html
    assert "box tests a pose" not in html       # the pose boxes were off
    code = main(["certify", "jelenkovic2004-table1", "--model", "second-order",
                 "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "--model" in err and len(err.strip().splitlines()) == 1


def test_cli_unbounded_poses_are_said(capsys, tmp_path):
    from hexcert.cli import main

    code = main(["certify", "jelenkovic2004-table1", "--tolerance", "0.5", "--spacing", "8",
                 "--model", "nonlinear", "--out", str(tmp_path / "nl.csv"), "--spec", "1"])
    out = capsys.readouterr().out
    assert code == 3    # no proof: the specification is not met
    assert "not certified at any" in out.splitlines()[0]
    assert "nonlinear-unbounded" in out
    assert "--pose-boxes 20000" in out      # the branch and bound that may prove some


def _continued_batch(design, p, R, X, target):
    """Continued true errors for corners ``X`` ``(N, n)`` at N poses (batched, four steps)."""
    return nl.continued_errors(design, p, R, X, target)


@pytest.mark.slow
@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("frac", [2e-4, 2e-3, 3.5e-3, 1e-2])
def test_sound_on_hundreds_of_poses(designs, name, frac):
    """The issue's check: hundreds of map poses, both targets; 40 random corners, 10 interior
    points and 1-flip ascent on the exact closure never exceed ``upper``."""
    d = designs[name]
    p, R = map_poses(d, 200, seed=21)
    tol = hc.Tolerances.uniform(frac * d.size)
    ts = source_widths(d, tol)
    rng = np.random.default_rng(22)
    for target in ("position", "orientation"):
        pc = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
        ok = np.isfinite(pc.upper)
        if not ok.any():
            continue
        P, Rs, up = p[ok], R[ok], pc.upper[ok]
        best = _continued_batch(d, P, Rs, pc.witness[ok], target)
        x_best = pc.witness[ok].copy()
        for k in range(50):
            X = (np.where(rng.random((len(P), ts.size)) < 0.5, -1.0, 1.0) if k < 40
                 else rng.uniform(-1, 1, (len(P), ts.size))) * ts
            v = _continued_batch(d, P, Rs, X, target)
            assert not (v > up).any()
            better = np.nan_to_num(v, nan=-1) > best
            best[better], x_best[better] = v[better], X[better]
        for j in rng.permutation(np.flatnonzero(ts))[:20]:
            X = x_best.copy()
            X[:, j] = -X[:, j]
            v = _continued_batch(d, P, Rs, X, target)
            assert not (v > up).any()
            better = np.nan_to_num(v, nan=-1) > best
            best[better], x_best[better] = v[better], X[better]


def test_second_order_combination_against_brute_force():
    """``max ‖G z + h‖ ≤ (U1² + 2C + ‖b‖²)^½`` for every corner and every ``|h| ≤ b``, with
    ``U1`` the exact first-order maximum (8 variables, all 256 corners, h at the extremes)."""
    rng = np.random.default_rng(23)
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 8)).reshape(8, -1).T
    for _ in range(30):
        G = rng.normal(size=(1, 3, 8))
        t = rng.uniform(0.1, 1, 8)
        b = rng.uniform(0, 0.3, (1, 3))
        V = signs * t @ G[0].T                      # every corner's G z
        U1 = np.linalg.norm(V, axis=1).max()
        bound = nl.with_second_order(np.array([U1]), b, G, t)[0]
        hs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T * b[0]
        worst = max(np.linalg.norm(V + h, axis=1).max() for h in hs)
        assert worst <= bound * (1 + 1e-12)
        assert bound <= U1 + np.linalg.norm(b) + 1e-12


def test_contraction_constant_is_a_norm_of_the_derivative_bound():
    """``L`` is ``max_j (E v)_j / v_j`` for some ``v > 0``: never below the spectral radius of
    ``E`` (no norm is), never above the δ-weighted one, and close to the spectral radius."""
    rng = np.random.default_rng(24)
    E = rng.random((200, 6, 6)) ** 3
    E[:100, 0, 1:] *= 50                       # badly scaled rows, as δ weights see them
    delta = rng.uniform(0.01, 1, (200, 6))
    L = nl._contraction(E, delta)
    spectral = np.abs(np.linalg.eigvals(E)).max(axis=1)
    weighted = (np.einsum("njl,nl->nj", E, delta) / delta).max(axis=1)
    assert (L >= spectral * (1 - 1e-9)).all()
    assert (L <= weighted * (1 + 1e-12)).all()
    assert np.median(L / spectral) < 1.01


@pytest.mark.parametrize("name", DESIGNS)
def test_rotation_and_joint_radii_hold_over_the_box(designs, name):
    """``‖G_ω z‖ ≤ rotation_radius`` and ``‖u_i¹(G z)‖ ≤ U_i`` at random corners (exact at a
    corner of the 6-6 designs)."""
    d = designs[name]
    p, R = map_poses(d, 5, seed=25)
    s = Setup(d, p, R, hc.Tolerances.uniform(1e-3 * d.size))
    om = nl.rotation_radius(s.gamma, s.ss)
    rng = np.random.default_rng(26)
    for i in range(len(p)):
        Z = s.corners(2000, rng)
        Y = Z @ s.G[i].T
        assert (np.linalg.norm(Y[:, 3:], axis=1) <= om[i]).all()
        dq, beta, alpha = s.pm.move(Z)
        u1 = (Y[:, None, :3] + np.cross(Y[:, None, 3:], s.lg.Ra[i]) +
              np.einsum("xy,niy->nix", R[i], alpha) - beta)
        assert (np.linalg.norm(u1, axis=2) <= s.ss.U[i] * (1 + 1e-12)).all()


def test_rotation_constants():
    """The series bounds of ``exp([ω]×)`` (docs/nonlinear.md §2), and the derivative of the
    tails by finite differences, over random ω up to the accepted 0.5 rad."""
    from hexcert.rotations import skew

    rng = np.random.default_rng(27)
    for _ in range(300):
        w = rng.normal(size=3) * rng.uniform(0, 0.5)
        v = rng.normal(size=3)
        th = np.linalg.norm(w)
        E, W = exp_so3(w), skew(w)
        nv = np.linalg.norm(v)
        assert np.linalg.norm((E - np.eye(3)) @ v) <= th * nv + 1e-15
        assert np.linalg.norm((E - np.eye(3) - W) @ v) <= nl._c2(th) * nv + 1e-15
        assert np.linalg.norm((E - np.eye(3) - W - W @ W / 2) @ v) <= nl._c3(th) * nv + 1e-15
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        h = 1e-6

        def tail2(x, v=v):
            return (exp_so3(x) - np.eye(3) - skew(x) - skew(x) @ skew(x) / 2) @ v

        def tail1(x, v=v):
            return (exp_so3(x) - np.eye(3) - skew(x)) @ v

        g2 = (tail2(w + h * d) - tail2(w - h * d)) / (2 * h)
        g1 = (tail1(w + h * d) - tail1(w - h * d)) / (2 * h)
        assert np.linalg.norm(g2) <= nl._c2(th) * nv * (1 + 1e-5) + 1e-9
        assert np.linalg.norm(g1) <= nl._expm1(th) * nv * (1 + 1e-5) + 1e-9


def test_continuous_regions_for_the_real_robot_from_the_cli(capsys, tmp_path):
    """``--continuous --model nonlinear``: the statement is the real robot's, above the
    first-order one of the same cells."""
    from hexcert.cli import main

    common = ["certify", "jelenkovic2004-table1", "--spacing", "8", "--continuous",
              "--rel-gap", "0.5", "--volume-gap", "3", "--max-cells", "100000", "--quiet"]
    code = main(common + ["--model", "nonlinear", "--out", str(tmp_path / "x.csv")])
    text = capsys.readouterr().out
    assert code == 0
    assert "position error of the real robot ≤" in text
    r = hc.certify_region(hc.designs.load("jelenkovic2004-table1"),
                          hc.Tolerances.uniform(0.01), rel_gap=0.5, model="nonlinear",
                          options=hc.RegionOptions(volume_gap=3.0, max_cells=100_000))
    assert r.model == "nonlinear" and r.lower <= r.upper < np.inf


def test_nonlinear_map_on_two_processes_and_resume_identity(designs, tmp_path):
    """The nonlinear map is the same on two local processes; a run store of the first-order
    model is not resumed as a nonlinear run (the model is part of the run identity)."""
    d = designs["jelenkovic2004-table1"]
    tol = hc.Tolerances.uniform(0.01)
    one = hc.certify_workspace(d, tol, spacing=8.0, model="nonlinear")
    two = hc.certify_workspace(d, tol, spacing=8.0, model="nonlinear", jobs=2)
    pd_testing = pytest.importorskip("pandas.testing")
    pd_testing.assert_frame_equal(one, two)
    parts = tmp_path / "t.parts"
    hc.certify_workspace(d, tol, spacing=8.0, parts=parts)
    with pytest.raises(ValueError, match="model"):
        hc.certify_workspace(d, tol, spacing=8.0, parts=parts, resume=True, model="nonlinear")


@pytest.mark.parametrize("t", [1e-100, 1e-30, 1e-12, 1e-6])
def test_tiny_tolerances_keep_a_sound_and_tight_interval(designs, t):
    """Down to 1e-100 of the size: the bound never falls below the first-order one (squares
    that underflow once made it 0), and the lower bound, from the proof itself where the
    closure's rounding hides the error, stays within a millionth of it (the second-order gap,
    about 100 t/size, where that is larger)."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 20, seed=28)
    pc = hc.certify_poses(d, p, R, hc.Tolerances.uniform(t * d.size), model="nonlinear")
    assert (pc.status == "certified").all() or (pc.status == "exact").all()
    assert (pc.upper >= pc.upper_first_order).all()
    assert (pc.lower <= pc.upper).all()
    assert pc.relative_gap.max() < max(1e-6, 1e3 * t)


def test_tolerances_below_the_range_are_refused(designs):
    d = designs["jelenkovic2004-table1"]
    p, R = d.nominal_pose()
    with pytest.raises(ValueError, match="tolerances"):
        hc.certify_poses(d, p, R, hc.Tolerances.uniform(1e-130 * d.size), model="nonlinear")
    pc = hc.certify_poses(d, p, R, hc.Tolerances.uniform(1e-130 * d.size))   # first order: fine
    assert np.isfinite(pc.upper).all()


# -- the sharper test for large tolerances ------------------------------------------------------

def _t1(s, i, Y):
    """``T1_i = w_i·(E - I - W - W²/2) ρ_i`` ``(n, 6)`` at pose i for rows of ``Y``."""
    from hexcert.rotations import skew

    out = np.empty((Y.shape[0], 6))
    for r, y in enumerate(Y):
        W = skew(y[3:])
        tail = exp_so3(y[3:]) - np.eye(3) - W - W @ W / 2
        out[r] = np.einsum("ix,ix->i", s.lg.w[i], s.lg.Ra[i] @ tail.T)
    return out


@pytest.mark.parametrize("name", DESIGNS)
def test_linear_coefficients_are_the_derivative(designs, name):
    """``Σ_m C[..., m] z_m = J⁻¹ ∂Φ₂/∂y`` at ``y = G z`` (central differences, exact for the
    quadratic ``Φ₂`` up to rounding), at corners and interior points."""
    d = designs[name]
    p, R = map_poses(d, 3, seed=30)
    s = Setup(d, p, R, hc.Tolerances.uniform(3e-3 * d.size))
    C = nl.linear_coefficients(s.pm, s.Jinv, s.G, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss.S)
    rng = np.random.default_rng(31)
    for i in range(len(p)):
        Z = np.vstack([s.corners(5, rng), rng.uniform(-1, 1, (5, s.pm.m)) * s.pm.t])
        Y = Z @ s.G[i].T
        for l in range(6):
            step = np.zeros(6)
            step[l] = 1e-3 * (d.size if l < 3 else 1.0)
            fd = (s.phi2(i, Y + step, Z) - s.phi2(i, Y - step, Z)) / (2 * step[l])
            JM = fd @ s.Jinv[i].T
            lin = np.einsum("jm,nm->nj", C[i, :, l], Z)
            np.testing.assert_allclose(lin, JM, rtol=1e-7, atol=1e-9 * np.abs(JM).max())


def test_linear_sup_is_the_exact_maximum(designs):
    """Strut lengths only (six variables): ``linear_sup`` is the largest weighted row sum of
    ``|J⁻¹ M(G z, z)|`` over all 64 corners (where the convex function peaks), and below the
    entrywise ``E_z v``; with every source: above every sampled point, below ``E_z v``."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 4, seed=32)
    rng = np.random.default_rng(33)
    for tol in (hc.Tolerances(strut_length=0.2), hc.Tolerances.uniform(3e-3 * d.size)):
        s = Setup(d, p, R, tol)
        C = nl.linear_coefficients(s.pm, s.Jinv, s.G, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss.S)
        Ez, _ = nl.linear_parts(s.own, s.Jinv, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss)
        v = rng.uniform(0.1, 1, (len(p), 6))
        sup = nl.linear_sup(C, s.pm.t, v)
        assert (sup <= np.einsum("njl,nl->nj", Ez, v) * (1 + 1e-12)).all()
        if s.pm.m == 6:
            Z = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6)).reshape(6, -1).T * s.pm.t
        else:
            Z = np.vstack([s.corners(400, rng), rng.uniform(-1, 1, (100, s.pm.m)) * s.pm.t])
        vals = np.abs(np.einsum("njlm,km->nkjl", C, Z)) @ v[:, None, :, None]   # (N, k, 6, 1)
        best = vals[..., 0].max(axis=1)
        assert (best <= sup * (1 + 1e-12)).all()
        if s.pm.m == 6:
            np.testing.assert_allclose(best, sup, rtol=1e-12)


@pytest.mark.parametrize("name", DESIGNS)
def test_rotation_tail_and_the_split_remainder(designs, name):
    """On sampled points of ``{G z + Δ : |Δ| ≤ δ}`` at t/size 3e-3: ``|J⁻¹ T1| ≤ v`` and its
    derivative in ``y`` (finite differences) within ``M``; ``|Φ - Φ₂ - T1| ≤ A`` and its
    derivative within ``D_r``, ``D_ω`` of the split remainder; the tail bounds never above
    ``|J⁻¹|`` times the strut terms they replace."""
    d = designs[name]
    p, R = map_poses(d, 4, seed=34)
    s = Setup(d, p, R, hc.Tolerances.uniform(3e-3 * d.size))
    rng = np.random.default_rng(35)
    delta = 0.3 * s.gamma
    omega1 = nl.rotation_radius(s.gamma, s.ss)
    a = s.pm.part_radii[0]
    A, D_r, D_w, th = nl._higher(delta, omega1, s.ss, s.rho, s.lg.q, a, split=True)
    v, M = nl.rotation_tail(delta, th, s.gamma, s.Jinv, s.ss.S)
    absJ = np.abs(s.Jinv)
    assert (v <= np.einsum("nki,ni->nk", absJ, nl._c3(th) * s.rho) * (1 + 1e-12)).all()
    assert (M[:, :, 3:] <= np.einsum("nki,ni->nk", absJ, nl._c2(th) * s.rho)[..., None]
            * (1 + 1e-12)).all()
    h = 1e-6
    for i in range(len(p)):
        Z = np.vstack([s.corners(40, rng), rng.uniform(-1, 1, (20, s.pm.m)) * s.pm.t])
        Y = Z @ s.G[i].T + rng.uniform(-1, 1, (Z.shape[0], 6)) * delta[i]
        assert (np.linalg.norm(Y[:, 3:], axis=1) <= th[i, 0]).all()
        T1 = _t1(s, i, Y)
        assert (np.abs(T1 @ s.Jinv[i].T) <= v[i] * (1 + 1e-6) + 1e-15).all()
        rest = s.phi(i, Y, Z) - s.phi2(i, Y, Z) - T1
        assert (np.abs(rest) <= A[i] * (1 + 1e-6) + 1e-14).all()
        for l in range(6):
            step = np.zeros(6)
            step[l] = h * (s.lg.q[i].mean() if l < 3 else 1.0)
            t_p, t_m = _t1(s, i, Y + step), _t1(s, i, Y - step)
            gt = ((t_p - t_m) / (2 * step[l])) @ s.Jinv[i].T
            assert (np.abs(gt) <= M[i][:, l] * (1 + 1e-4) + 1e-9).all()
            g = ((s.phi(i, Y + step, Z) - s.phi2(i, Y + step, Z) - t_p)
                 - (s.phi(i, Y - step, Z) - s.phi2(i, Y - step, Z) - t_m)) / (2 * step[l])
            bound = D_r[i] if l < 3 else D_w[i]
            assert (np.abs(g) <= bound * (1 + 1e-3) + 1e-9).all()


def test_sharp_contraction_is_a_norm_of_the_derivative(designs):
    """``_contraction_sharp``: never below the spectral radius of ``|A(z)| + F`` at sampled
    ``z`` (no norm of a matrix bounded by it is), never above the entrywise constant."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 5, seed=36)
    s = Setup(d, p, R, hc.Tolerances.uniform(3e-3 * d.size))
    C = nl.linear_coefficients(s.pm, s.Jinv, s.G, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss.S)
    Ez, _ = nl.linear_parts(s.own, s.Jinv, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss)
    rng = np.random.default_rng(37)
    F = rng.random((len(p), 6, 6)) * 0.05
    delta = s.gamma

    def linear(v):
        return nl.linear_sup(C, s.pm.t, v)

    L = nl._contraction_sharp(linear, F, Ez + F, delta)
    assert (L <= nl._contraction(Ez + F, delta) * (1 + 1e-12)).all()
    Z = s.corners(200, rng)
    for i in range(len(p)):
        A = np.abs(np.einsum("jlm,km->kjl", C[i], Z)) + F[i]
        assert (np.abs(np.linalg.eigvals(A)).max(axis=1) <= L[i] * (1 + 1e-9)).all()


@pytest.mark.parametrize("name, frac", [("jelenkovic2004-table1", 3.5e-3),
                                        ("wang-xu-6-3", 1.7e-3)])
def test_sharp_test_is_sound_beyond_the_entrywise_one(designs, name, frac):
    """Where only the sharp test proves (poses the entrywise test leaves unbounded): every
    continued true solution at random corners lies in the enclosure ``|y - G z| ≤ δ``, and no
    true error an adversarial search finds exceeds ``upper``."""
    d = designs[name]
    p, R = map_poses(d, 40, seed=38)
    tol = hc.Tolerances.uniform(frac * d.size)
    s = Setup(d, p, R, tol)
    b = nl.second_order_bound(-s.Jinv, s.ss, s.own, s.lg.w, s.lg.Ra, s.lg.q, R, s.Jinv)
    Ez, Ed = nl.linear_parts(s.own, s.Jinv, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss)
    plain = nl.enclose(b, s.Jinv, s.gamma, s.ss, Ez, Ed, s.rho, s.lg.q, s.pm.part_radii)
    pad = nl.rounding_pad(s.pm.m, s.cond)[:, None]
    todo = np.flatnonzero(~plain.proved)
    sharp = nl.enclose_sharp(plain, todo, b, s.Jinv, s.G, s.gamma, s.ss, Ez, Ed, s.rho,
                             s.lg.q, s.lg.w, s.lg.Ra, R, s.pm, pad)
    assert (sharp.proved >= plain.proved).all()
    only = np.flatnonzero(sharp.proved & ~plain.proved)
    assert only.size >= 2, "the sharp test proves nothing the entrywise one does not"
    only = only[:4]
    rng = np.random.default_rng(39)
    Z = np.vstack([s.corners(12, rng), rng.uniform(-1, 1, (4, s.pm.m)) * s.pm.t])
    for z in Z:
        zz = np.repeat(z[None], only.size, axis=0)
        y, good, _ = nl.continuation(d, p[only], R[only], s.lg.B[only], s.lg.q[only], s.pm, zz)
        assert good.all()
        off = np.abs(y - np.einsum("nim,nm->ni", s.G[only], zz))
        assert (off <= sharp.delta[only]).all()
    ts = source_widths(d, tol)
    pc = hc.certify_poses(d, p[only], R[only], tol, model="nonlinear")
    assert np.isfinite(pc.upper).all()
    for k, i in enumerate(only):
        found = adversarial_max(d, p[i], R[i], ts, "position", pc.witness[k], rng,
                                corners=12, climbs=1)
        assert found <= pc.upper[k]
        assert pc.lower[k] <= found * (1 + 1e-9)


def test_joint_sup_with_the_enclosure_term(designs):
    """With the six columns of ``J⁻¹ H^y Δ`` appended (widths ``c δ`` pose by pose),
    ``linear_sup`` bounds ``Σ_l |(J⁻¹ M(G z, z) + c J⁻¹ H^y Δ)_jl| v_l`` at sampled ``z`` and
    ``|Δ| ≤ δ`` (corners of both boxes and interior points), and stays below the separate
    entrywise bound ``(E_z + c E_Δ(δ)) v``."""
    d = designs["jelenkovic2004-table1"]
    p, R = map_poses(d, 4, seed=40)
    s = Setup(d, p, R, hc.Tolerances.uniform(3e-3 * d.size))
    C = nl.linear_coefficients(s.pm, s.Jinv, s.G, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss.S)
    T = np.einsum("nji,nila->njla", s.Jinv, nl.strut_hessians(s.lg.Ra, s.lg.q, s.ss.S))
    Ez, Ed = nl.linear_parts(s.own, s.Jinv, s.lg.w, s.lg.Ra, s.lg.q, R, s.ss)
    rng = np.random.default_rng(41)
    delta = 0.2 * s.gamma
    v = rng.uniform(0.1, 1, (len(p), 6))
    for c in (0.5, 1.0):
        widths = np.concatenate([np.broadcast_to(s.pm.t, (len(p), s.pm.m)), c * delta], axis=1)
        sup = nl.linear_sup(np.concatenate([C, T], axis=3), widths, v)
        entrywise = Ez + c * np.einsum("njla,na->njl", Ed, delta)
        assert (sup <= np.einsum("njl,nl->nj", entrywise, v) * (1 + 1e-12)).all()
        for i in range(len(p)):
            Z = np.vstack([s.corners(300, rng), rng.uniform(-1, 1, (100, s.pm.m)) * s.pm.t])
            D = np.where(rng.random((Z.shape[0], 6)) < 0.5, -1.0, 1.0) * delta[i]
            D[300:] *= rng.uniform(0, 1, (100, 6))
            A = np.einsum("jlm,km->kjl", C[i], Z) + c * np.einsum("jla,ka->kjl", T[i], D)
            assert (np.abs(A) @ v[i] <= sup[i] * (1 + 1e-12)).all()


def test_at_a_hundredth_of_the_size_the_witness_carries_the_robot_through_a_singularity():
    """Table 1 at t/size = 1e-2, p = (-16, 0, 60), tool axis tilted 20° at azimuth 45°: the
    first-order witness, followed from the nominal pose, meets a fold of the perturbed robot
    at 41 % of the way (its Jacobian's smallest singular value falls from 0.63 to 0): the
    continued assembly does not exist there, so ``nonlinear-unbounded`` is the only sound
    answer. At the paper's tolerance the same corner is followed to the end."""
    d = hc.designs.load("jelenkovic2004-table1")
    p = np.array([[-16.0, 0.0, 60.0]])
    R = tilt_azimuth(np.radians([20.0]), np.radians([45.0]), 0.0)
    big = hc.Tolerances.uniform(0.01 * d.size)
    x = hc.certify_poses(d, p, R, big).witness
    lims = [nl.continuation_limit(d, p, R, sign * x) for sign in (1.0, -1.0)]
    fold = [lim for lim in lims if lim.meets_singularity[0]]
    assert len(fold) == 1
    assert 0.3 < fold[0].reached[0] < 0.5
    assert fold[0].sigma_min[0] < 1e-3 * fold[0].sigma_nominal[0]
    cert = hc.certify_poses(d, p, R, big, model="nonlinear")
    assert cert.upper[0] == np.inf and cert.status[0] == "nonlinear-unbounded"
    small = hc.certify_poses(d, p, R, hc.Tolerances.uniform(0.01)).witness
    for sign in (1.0, -1.0):
        lim = nl.continuation_limit(d, p, R, sign * small)
        assert lim.reached[0] == 1.0 and not lim.meets_singularity[0]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_true_pose_start_and_pose_errors_invert_each_other(seed):
    """Newton's start ``(p + y_r, exp([y_ω]) R)`` and the pose errors ``(p' - p, log(R' Rᵀ))``
    (compiled) recover ``y`` at random poses and angles up to π; the kernel flags the angles
    within 10⁻⁶ of π, where :func:`hexcert.nonlinear.true_errors` takes ``log_so3``'s axis."""
    from hexcert import _kernels as K
    from hexcert.rotations import SMALL_ANGLE, log_so3
    rng = np.random.default_rng(seed)
    n = 64
    p = rng.normal(size=(n, 3)) * 10
    R = exp_so3(rng.normal(size=(n, 3)))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.concatenate([rng.uniform(0, 3.1, n - 8), [0.0, 1e-12, 1e-9, 3e-8,
                                                         np.pi - 1e-3, np.pi - 1e-7, 3.0, 0.5]])
    y = np.hstack([rng.normal(size=(n, 3)), axis * angle[:, None]])
    pp, Rp = K.start_kernel(p, R, y)
    np.testing.assert_allclose(Rp, exp_so3(y[:, 3:]) @ R, rtol=0, atol=1e-14)
    assert np.array_equal(pp, p + y[:, :3])
    back, near_pi = K.pose_error_kernel(p, R, pp, Rp, SMALL_ANGLE)
    assert np.array_equal(near_pi, np.pi - angle < 1e-6)
    back[near_pi, 3:] = log_so3(Rp[near_pi] @ np.swapaxes(R[near_pi], 1, 2))
    np.testing.assert_allclose(back[:, :3], y[:, :3], rtol=0, atol=1e-13)
    # the log (by the trace, as log_so3) amplifies the rounding of R' Rᵀ by about 1 / sin θ
    far = angle < np.pi - 1e-3
    scale = 1e-14 * (1 + 1 / np.sin(np.maximum(angle[far], 1e-3)))[:, None]
    ref = log_so3(Rp[far] @ np.swapaxes(R[far], 1, 2))
    assert (np.abs(back[far, 3:] - ref) <= 10 * scale).all()
    assert (np.abs(back[far, 3:] - y[far, 3:]) <= 100 * scale).all()
    # within 10⁻³ of π, log_so3's own accuracy (its axis from the symmetric part next to π)
    np.testing.assert_allclose(back[~far, 3:], y[~far, 3:], rtol=0, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)
       .filter(lambda v: max(map(abs, v)) == 0 or max(map(abs, v)) > 1e-150))
def test_frame_of_is_orthonormal_along_its_vector(v):
    """``frame_of`` (compiled): orthonormal rows to rounding, the first along ``v`` (the x axis
    where ``v = 0``), right-handed; for ``v`` whose squares are normal floats or 0 (below
    1e-154 ``‖v‖`` underflows, as before; the certificate's ``G z`` is never that small)."""
    v = np.array([v, [0.0, 0.0, 0.0], [1e-300, 0.0, 0.0]])
    F = nl.frame_of(v)
    np.testing.assert_allclose(F @ np.swapaxes(F, 1, 2), np.broadcast_to(np.eye(3), F.shape),
                               atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-15)
    n = np.linalg.norm(v, axis=1)
    for k in range(3):
        if n[k] > 0:
            np.testing.assert_allclose(F[k, 0], v[k] / n[k], atol=1e-15)
    assert np.array_equal(F[1, 0], [1.0, 0.0, 0.0])


def test_sensitivities_over_the_moved_struts_equal_the_full_product(designs):
    """``G = J⁻¹K`` summed over the struts each merged variable moves (``PartsMap.struts``)
    equals the product over all rows (their terms are 0), and so do its widths."""
    for d in designs.values():
        p, R = map_poses(d, 40, seed=3)
        s = Setup(d, p, R, hc.Tolerances.uniform(2e-4 * d.size))
        G, gamma, tau = nl.sensitivities(s.Jinv, s.K, s.pm.t, s.pm.struts)
        rows = np.zeros(s.K.shape[1:], dtype=bool)     # (6, m): where a column may be non-0
        for c, struts in enumerate(s.pm.struts):
            rows[struts[struts >= 0], c] = True
        assert (s.K[:, ~rows] == 0).all()
        np.testing.assert_allclose(G, s.G, rtol=1e-14, atol=1e-14 * np.abs(s.G).max())
        np.testing.assert_allclose(gamma, np.abs(s.G) @ s.pm.t, rtol=1e-13)
        np.testing.assert_allclose(tau, np.abs(s.K) @ s.pm.t, rtol=1e-13)

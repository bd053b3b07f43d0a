"""The real robot over whole cells (Theorem R of docs/continuous.md): each inequality of
:func:`hexcert.region.cell_closure` against the exact closure at sampled poses, corners and
points of the enclosure, and the region's statement against true errors."""

import numpy as np
import pytest

import hexcert as hc
from hexcert import region as rg
from hexcert.kinematics import legs
from hexcert.nonlinear import PartsMap, continuation, continued_errors, loop_matrix
from hexcert.poses import source_widths
from hexcert.rotations import exp_so3

from .test_region import inside_poses, random_cells, reachable, sample_poses

DESIGNS = {"jelenkovic2004-table1": 0.01, "jelenkovic2004-table3": 0.01,
           "wang-xu-6-3": 0.0004}
"""Tolerances at which the closure proves most cells (the 6-3 at t/size = 2e-4)."""


@pytest.fixture(scope="module")
def cells():
    """Proved cells of the three built-ins, both targets: design, tolerances, cells, errors."""
    out = {}
    rng = np.random.default_rng(21)
    for name, t in DESIGNS.items():
        d = hc.designs.load(name)
        tol = hc.Tolerances.uniform(t)
        pts = hc.workspace(d, d.size / 12, 20.0).points
        for target in ("position", "orientation"):
            c, h, ob = random_cells(rng, d, pts, 40, 0.004, jitter=0.01)
            ce = rg.cell_errors(d, tol, c, h, rg.orientation_centres(ob),
                                rg.orientation_radius(ob), target, ob=ob, model="nonlinear")
            out[name, target] = (d, tol, c, h, ob, ce)
    return out


def _closure_at(d, tol, p, R, z):
    """Exact pieces at poses ``p, R`` and merged corners or points ``z``: the first-order error
    ``y¹``, the function ``Φ(y)`` of the closure ``J y = K z − Φ(y, z)``, the strut motions."""
    pm = PartsMap.of(d, source_widths(d, tol))
    lg = legs(d, p, R)
    K = loop_matrix(pm, lg.w, R)
    y1 = np.linalg.solve(lg.J, np.einsum("nim,nm->ni", K, z)[..., None])[..., 0]
    dq, beta, alpha = pm.move(z)
    a = np.asarray(d.platform_joints, float)

    def phi(y):
        Rp = exp_so3(y[:, 3:]) @ R
        leg = (p + y[:, :3])[:, None] + np.einsum("nxy,niy->nix", Rp, a[None] + alpha) \
            - lg.B - beta
        F = (np.einsum("nix,nix->ni", leg, leg) - (lg.q + dq) ** 2) / (2 * lg.q)
        lin = np.einsum("nij,nj->ni", lg.J, y) - np.einsum("nim,nm->ni", K, z)
        return F - lin

    u1 = y1[:, None, :3] + np.cross(y1[:, None, 3:], np.einsum("nxy,iy->nix", R, a))
    return pm, y1, phi, u1


def _cell_poses(rng, d, tol, c, h, ob, k, m):
    p, R = sample_poses(rng, c[k], h[k], ob[k], m)
    pm = PartsMap.of(d, source_widths(d, tol))
    z = rng.choice([-1.0, 1.0], (m, pm.m)) * pm.t
    z[m // 2:] *= rng.uniform(0, 1, (m - m // 2, pm.m))       # interior points too
    return p, R, z


def _proved(ce):
    assert ce.closure is not None
    g, cc = ce.closure
    return g, cc


@pytest.mark.parametrize("name", list(DESIGNS))
def test_the_closure_proves_cells_of_every_design(cells, name):
    for target in ("position", "orientation"):
        *_, ce = cells[name, target]
        g, cc = _proved(ce)
        assert cc.proved.sum() >= 5
        assert (cc.contraction[cc.proved] < 1).all()
        fo_ok = np.isfinite(ce.upper)
        assert np.isin(np.flatnonzero(fo_ok), g[cc.proved]).all()


@pytest.mark.parametrize("name", list(DESIGNS))
def test_strut_reach_bounds_every_strut_motion(cells, name):
    """``‖δr¹ + δΩ¹ × R a_i‖ ≤ Ū_i`` at sampled poses of the cell and corners of the box."""
    d, tol, c, h, ob, ce = cells[name, "position"]
    g, cc = _proved(ce)
    rng = np.random.default_rng(22)
    worst = 0.0
    for j, k in enumerate(g[:20]):
        p, R, z = _cell_poses(rng, d, tol, c, h, ob, k, 200)
        _, y1, _, u1 = _closure_at(d, tol, p, R, z)
        worst = max(worst, float((np.linalg.norm(u1, axis=2) / cc.Ubar[j]).max()))
        assert np.linalg.norm(y1[:, 3:], axis=1).max() <= cc.F_w[j]
    assert 0.3 < worst <= 1.0


@pytest.mark.parametrize("name", list(DESIGNS))
def test_phi_and_its_derivative_are_bounded_on_the_enclosure(cells, name):
    """``|Φ_i(y, z)| ≤ φ̄_i`` at points ``y`` of ``Y_z(ε)`` (its boundary included), and the
    derivative bounds against central differences along random directions."""
    d, tol, c, h, ob, ce = cells[name, "orientation"]
    g, cc = _proved(ce)
    rng = np.random.default_rng(23)
    na = np.linalg.norm(d.platform_joints, axis=1)
    radii = PartsMap.of(d, source_widths(d, tol)).part_radii
    checked = 0
    for j in np.flatnonzero(cc.proved)[:12]:
        k = g[j]
        eps = cc.excess[j]
        m = 150
        p, R, z = _cell_poses(rng, d, tol, c, h, ob, k, m)
        _, y1, phi, _ = _closure_at(d, tol, p, R, z)
        v_lo = ce_v_lo(d, c[k], h[k], ob[k])
        ct = rg.closure_terms(eps[None], cc.Ubar[j][None], cc.F_w[j:j + 1], na, radii,
                              v_lo[None])
        dirs = rng.normal(size=(m, 2, 3))
        dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
        scale = rng.uniform(0, 1, (m, 2))
        scale[: m // 3] = 1.0                                   # on the boundary
        y = y1 + np.concatenate([dirs[:, 0] * (scale[:, :1] * eps[0]),
                                 dirs[:, 1] * (scale[:, 1:] * eps[1])], axis=1)
        assert (np.abs(phi(y)) <= ct.phi[0]).all()
        step = 1e-6 * max(eps.max(), 1e-9)
        for block, bound in ((slice(0, 3), ct.d_r[0]), (slice(3, 6), ct.d_w[0])):
            xi = np.zeros_like(y)
            xi[:, block] = rng.normal(size=(m, 3))
            xi[:, block] /= np.linalg.norm(xi[:, block], axis=1, keepdims=True)
            fd = (phi(y + step * xi) - phi(y - step * xi)) / (2 * step)
            assert (np.abs(fd) <= bound * (1 + 1e-6) + 1e-7 * bound.max()).all()
        checked += 1
    assert checked >= 8


def ce_v_lo(d, c, h, ob):
    """The cell's lower bound on the strut lengths (:func:`hexcert.region.cell_reach`)."""
    cr = rg.cell_reach(d, c[None], h[None], rg.orientation_centres(ob[None]),
                       rg.orientation_radius(ob[None]))
    assert cr.v_lo is not None
    return cr.v_lo[0]


@pytest.mark.parametrize("name", list(DESIGNS))
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_the_real_robot_stays_within_the_cell_bound(cells, name, target):
    """Adversarial, on the exact continued closure: random corners and interior points at
    sampled poses of each proved cell, and the first-order witness of each pose with its
    opposite. ``y − y¹`` lies in the enclosure, ``‖e‖`` below the cell's upper bound."""
    d, tol, c, h, ob, ce = cells[name, target]
    g, cc = _proved(ce)
    rows = slice(0, 3) if target == "position" else slice(3, 6)
    rng = np.random.default_rng(24)
    closest = 0.0
    for j in np.flatnonzero(cc.proved)[:15]:
        k = g[j]
        p, R, z = _cell_poses(rng, d, tol, c, h, ob, k, 60)
        pm, y1, _, _ = _closure_at(d, tol, p, R, z)
        cert = hc.certify_poses(d, p, R, tol, target)
        zw = pm.merge(cert.witness)
        zs = np.concatenate([z, zw, -zw])
        ps, Rs = np.concatenate([p] * 3), np.concatenate([R] * 3)
        _, y1s, _, _ = _closure_at(d, tol, ps, Rs, zs)
        lg = legs(d, ps, Rs)
        y, good, _ = continuation(d, ps, Rs, lg.B, lg.q, pm, zs)
        assert good.all()
        dev = y - y1s
        assert (np.linalg.norm(dev[:, :3], axis=1) <= cc.excess[j, 0]).all()
        assert (np.linalg.norm(dev[:, 3:], axis=1) <= cc.excess[j, 1]).all()
        err = np.linalg.norm(y[:, rows], axis=1)
        assert err.max() <= ce.upper[k]
        closest = max(closest, float(err.max() / ce.upper[k]))
    assert closest > 0.5


def test_no_closure_proof_gives_no_number():
    """Tolerances far beyond the closure's reach: every cell unbounded, never a number."""
    d = hc.designs.load("jelenkovic2004-table1")
    rng = np.random.default_rng(25)
    pts = hc.workspace(d, 8.0, 20.0).points
    c, h, ob = random_cells(rng, d, pts, 20, 0.004, jitter=0.01)
    args = (d, hc.Tolerances.uniform(3.0), c, h, rg.orientation_centres(ob),
            rg.orientation_radius(ob))
    first = rg.cell_errors(*args, ob=ob)
    real = rg.cell_errors(*args, ob=ob, model="nonlinear")
    assert np.isfinite(first.upper).sum() > 10
    assert np.isinf(real.upper).all() and real.singular.all()


def test_no_tolerance_adds_nothing():
    """Zero tolerances: the real robot is the nominal one, ``Φ ≡ 0`` on ``Y = {y¹}``."""
    d = hc.designs.load("jelenkovic2004-table1")
    rng = np.random.default_rng(26)
    pts = hc.workspace(d, 8.0, 20.0).points
    c, h, ob = random_cells(rng, d, pts, 10, 0.004, jitter=0.01)
    args = (d, hc.Tolerances(), c, h, rg.orientation_centres(ob), rg.orientation_radius(ob))
    first = rg.cell_errors(*args, ob=ob)
    real = rg.cell_errors(*args, ob=ob, model="nonlinear")
    ok = np.isfinite(first.upper)
    assert ok.sum() > 5
    assert (real.upper[ok] == 0).all() and (first.upper[ok] == 0).all()


@pytest.fixture(scope="module")
def real_region():
    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances.uniform(0.01)
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=200_000)
    return d, tol, hc.certify_region(d, tol, cone_deg=20, rel_gap=0.2, options=opts,
                                     model="nonlinear")


def test_region_statement_holds_for_the_real_robot(real_region):
    """Random poses of the proved-inside cells: the true error at their first-order witness
    and its opposite, continued from the nominal pose, stays below U; L is a true error."""
    d, tol, r = real_region
    assert r.model == "nonlinear" and r.lower <= r.upper < np.inf
    p, R, inside, k = inside_poses(np.random.default_rng(27), r, 600)
    assert reachable(d, p, R).all()
    cert = hc.certify_poses(d, p, R, tol, model="nonlinear")
    assert np.nanmax(cert.lower) <= r.upper
    assert np.nanmax(cert.upper) <= r.upper
    x = cert.witness
    for sign in (1.0, -1.0):
        e = continued_errors(d, p, R, sign * x)
        assert np.nanmax(e) <= r.upper
        assert (e <= inside["upper"].to_numpy()[k]).all()
    worst = continued_errors(d, r.worst_position[None], r.worst_rotation[None],
                             r.witness[None])
    assert worst[0] == pytest.approx(r.lower, rel=1e-6)


def test_the_real_robot_region_is_above_the_first_order_one(real_region):
    d, tol, r = real_region
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=200_000)
    first = hc.certify_region(d, tol, cone_deg=20, rel_gap=0.2, options=opts)
    assert r.volume_inside == first.volume_inside
    assert r.lower >= 0.99 * first.lower
    assert "real robot" in r.statement()

"""Certified bounds over whole cells and over the continuous workspace (hexcert.region).

Every bound of the module is checked against fine sampling of its cell (seeded), and the
error bound also against a local search that tries to break it.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.optimize import minimize

import hexcert as hc
from hexcert import region as rg
from hexcert.kinematics import legs
from hexcert.rotations import log_so3, tilt_azimuth

TOL = hc.Tolerances.uniform(0.01)
BUILTINS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]
CONE = np.radians(20.0)


@pytest.fixture(scope="module")
def maps():
    """Workspace points of each built-in (spacing of a twentieth of its size)."""
    out = {}
    for name in BUILTINS:
        d = hc.designs.load(name)
        out[name] = (d, hc.workspace(d, d.size / 10, 20.0).points)
    return out


def random_cells(rng, d, points, n, scale, jitter=0.05):
    """Cells about workspace points: centres jittered (``jitter``·size), half-widths up to
    ``scale``·size, orientation boxes anywhere in the cone."""
    c = points[rng.integers(0, len(points), n)] + rng.normal(0, jitter * d.size, (n, 3))
    h = rng.uniform(0.002, scale, (n, 3)) * d.size
    ta = rng.uniform(0, CONE, n)
    tb = np.minimum(ta + rng.uniform(0, 0.3, n), CONE)
    pa = rng.uniform(0, 2 * np.pi, n)
    pb = pa + rng.uniform(0, 0.8, n)
    return c, h, np.stack([ta, tb, pa, pb], axis=1)


def sample_poses(rng, c, h, ob, m):
    """``m`` poses of one cell: positions in the box (corners included), axes in the box."""
    u = rng.uniform(-1, 1, (m, 3))
    u[: min(8, m)] = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T[:m]
    p = c + u * h
    th = rng.uniform(ob[0], ob[1], m)
    ph = rng.uniform(ob[2], ob[3], m)
    return p, tilt_azimuth(th, ph, 0.0)


def inside_poses(rng, r, n):
    """``n`` poses of a region's proved-inside cells (positions uniform in a random cell, tool
    axes uniform over the cone's cap), with the cells' table and the cell of each pose."""
    inside = r.cells[r.cells.status == "inside"]
    k = rng.integers(0, len(inside), n)
    p = rng.uniform(inside[["x_lo", "y_lo", "z_lo"]].to_numpy()[k],
                    inside[["x_hi", "y_hi", "z_hi"]].to_numpy()[k])
    R = tilt_azimuth(np.arccos(rng.uniform(np.cos(CONE), 1.0, n)),
                     rng.uniform(0, 2 * np.pi, n), 0.0)
    return p, R, inside, k


def reachable(d, p, R):
    """The workspace's constraints at poses (legs' flags and the base plane)."""
    lg = legs(d, p, R, jacobian=False)
    return (lg.flags == 0) & (lg.A[..., 2] >= 0).all(axis=1)


# -- orientation cells ----------------------------------------------------------------------

def test_orientation_radius_bounds_every_rotation_of_the_box():
    rng = np.random.default_rng(1)
    _, _, ob = random_cells(rng, hc.designs.load("wang-xu-6-3"), np.zeros((1, 3)), 300, 0.1)
    rho = rg.orientation_radius(ob)
    R0 = rg.orientation_centres(ob)
    worst = 0.0
    for k in range(ob.shape[0]):
        _, R = sample_poses(rng, np.zeros(3), np.zeros(3), ob[k], 200)
        ang = np.linalg.norm(log_so3(R @ R0[k].T), axis=1)
        worst = max(worst, float((ang / rho[k]).max()))
    assert worst <= 1.0 + 1e-12
    assert worst > 0.8          # the bound is not loose by much either


def test_initial_orientations_cover_the_cone():
    ob = rg.initial_orientations(CONE, 2, 8)
    assert ob.shape == (16, 4)
    assert ob[:, 0].min() == 0 and ob[:, 1].max() == CONE
    assert np.isclose(ob[:, 3].max(), 2 * np.pi)


# -- reachability --------------------------------------------------------------------------

@pytest.mark.parametrize("name", BUILTINS)
def test_inside_cells_are_reachable_at_every_sampled_pose(maps, name):
    d, points = maps[name]
    rng = np.random.default_rng(2)
    c, h, ob = random_cells(rng, d, points, 3000, 0.02)
    cr = rg.cell_reach(d, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob))
    assert not (cr.inside & cr.outside).any()
    idx = np.flatnonzero(cr.inside)
    assert idx.size > 30
    for k in idx[:200]:
        p, R = sample_poses(rng, c[k], h[k], ob[k], 100)
        assert reachable(d, p, R).all(), f"cell {k} proved inside has an unreachable pose"


@pytest.mark.parametrize("name", BUILTINS)
def test_outside_cells_fail_at_their_centre_orientation_everywhere(maps, name):
    d, points = maps[name]
    rng = np.random.default_rng(3)
    c, h, ob = random_cells(rng, d, points, 3000, 0.02, jitter=0.2)
    R0 = rg.orientation_centres(ob)
    cr = rg.cell_reach(d, c, h, R0, rg.orientation_radius(ob))
    idx = np.flatnonzero(cr.outside)
    assert idx.size > 30
    for k in idx[:200]:
        p, _ = sample_poses(rng, c[k], h[k], ob[k], 100)
        assert not reachable(d, p, np.broadcast_to(R0[k], (100, 3, 3))).any()


@pytest.mark.parametrize("name", BUILTINS)
def test_strut_direction_bound_holds_on_samples(maps, name):
    """Lemma 2's Δw against the strut directions of sampled poses."""
    d, points = maps[name]
    rng = np.random.default_rng(4)
    c, h, ob = random_cells(rng, d, points, 400, 0.02)
    R0 = rg.orientation_centres(ob)
    cr = rg.cell_reach(d, c, h, R0, rg.orientation_radius(ob))
    w0 = legs(d, c, R0, jacobian=False).w
    checked = 0
    for k in range(c.shape[0]):
        p, R = sample_poses(rng, c[k], h[k], ob[k], 60)
        lg = legs(d, p, R, jacobian=False)
        ok = np.isfinite(lg.w).all(axis=(1, 2)) & (lg.flags == 0)
        if not ok.any() or not np.isfinite(w0[k]).all():
            continue
        dev = np.linalg.norm(lg.w[ok] - w0[k], axis=2).max(axis=0)
        if d.file_type == "guideway" and not cr.inside[k]:
            continue            # the slider's range is only bounded where its root exists
        assert (dev <= cr.dw[k] + 1e-12).all()
        checked += 1
    assert checked > 50


# -- error bounds --------------------------------------------------------------------------

def test_box_norm_is_the_maximum_over_the_box():
    rng = np.random.default_rng(5)
    M = rng.normal(size=(50, 3, 6))
    d = rng.uniform(0, 2, (50, 6))
    b = rg.box_norm(M, d)
    signs = np.array(np.meshgrid(*[[-1, 1]] * 6)).reshape(6, -1).T       # all 64
    brute = np.linalg.norm(np.einsum("nrk,sk->nsr", M * d[:, None, :], signs), axis=2).max(1)
    assert np.allclose(b, brute, rtol=1e-14)
    u = rng.uniform(-1, 1, (50, 1000, 6)) * d[:, None, :]
    assert (np.linalg.norm(np.einsum("nrk,nsk->nsr", M, u), axis=2).max(1) <= b + 1e-12).all()


@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "jelenkovic2004-table3"])
def test_centre_value_is_the_certificate_where_sources_act_on_one_strut(maps, name):
    d, points = maps[name]
    rng = np.random.default_rng(6)
    c, h, ob = random_cells(rng, d, points, 50, 0.01)
    R0 = rg.orientation_centres(ob)
    ce = rg.cell_errors(d, TOL, c, h, R0, rg.orientation_radius(ob))
    cert = hc.certify_poses(d, c, R0, TOL)
    ok = np.isfinite(cert.upper) & np.isfinite(ce.centre)
    assert ok.sum() > 20
    assert np.allclose(ce.centre[ok], cert.upper[ok], rtol=1e-9)


def _sampled_max(d, c, h, ob, rng, m, target="position"):
    p, R = sample_poses(rng, c, h, ob, m)
    return hc.certify_poses(d, p, R, TOL, target).upper


@pytest.mark.parametrize("name", BUILTINS)
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_cell_upper_bound_holds_at_every_sampled_pose(maps, name, target):
    """Brute force: the bound against the certified worst case at 300 poses of each cell."""
    d, points = maps[name]
    rng = np.random.default_rng(7)
    c, h, ob = random_cells(rng, d, points, 40, 0.01)
    ce = rg.cell_errors(d, TOL, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob),
                        target, ob=ob)
    finite = np.flatnonzero(np.isfinite(ce.upper))
    assert finite.size > 10
    assert ce.centred is not None and np.isfinite(ce.centred).sum() > 10
    for k in finite:
        sampled = _sampled_max(d, c[k], h[k], ob[k], rng, 300, target)
        assert np.nanmax(sampled) <= ce.upper[k]
        assert np.nanmax(sampled) <= ce.centred[k]       # the centred form on its own
        assert ce.centre[k] <= ce.upper[k]


def test_a_search_cannot_break_the_cell_bound(maps):
    """Adversarial: maximise the certified worst case over the cell by Nelder-Mead from the
    best of 100 samples, in the cell's own coordinates."""
    d, points = maps["jelenkovic2004-table1"]
    rng = np.random.default_rng(8)
    c, h, ob = random_cells(rng, d, points, 6, 0.004)
    ob[:, 1] = np.minimum(ob[:, 0] + 0.02, CONE)
    ob[:, 3] = ob[:, 2] + 0.05
    ce = rg.cell_errors(d, TOL, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob),
                        ob=ob)
    assert ce.centred is not None
    first = rg.cell_errors(d, TOL, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob))
    assert (ce.centred < first.upper).sum() >= 4      # the centred form is the one tested
    for k in np.flatnonzero(np.isfinite(ce.upper)):
        lo = np.concatenate([c[k] - h[k], ob[k, [0, 2]]])
        hi = np.concatenate([c[k] + h[k], ob[k, [1, 3]]])

        def f(z, k=k, lo=lo, hi=hi):
            z = np.clip(z, lo, hi)
            R = tilt_azimuth(z[3], z[4], 0.0)
            return -float(hc.certify_poses(d, z[None, :3], R[None], TOL).upper[0])

        starts = rng.uniform(lo, hi, (100, 5))
        vals = [f(s) for s in starts]
        res = minimize(f, starts[int(np.argmin(vals))], method="Nelder-Mead",
                       options=dict(maxfev=200, xatol=1e-9, fatol=1e-12))
        assert -res.fun <= ce.upper[k]
        assert -min(vals) <= ce.upper[k]


def _vertical_design():
    """Base and platform joints stacked: at the home pose every strut is vertical and J is
    singular (its translation columns along x and y vanish)."""
    ang = np.radians([0, 50, 120, 170, 240, 290])
    pts = np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], axis=1)
    return hc.GoughStewart(pts, pts, 0.5, 1.5, name="vertical", home_position=[0, 0, 1.0])


def test_a_cell_containing_a_singularity_has_no_finite_bound():
    d = _vertical_design()
    p, R = d.nominal_pose()
    assert np.linalg.cond(d.jacobian(p, R)) > 1e12
    for hw in (1e-6, 1e-3, 0.05, 0.2):
        for off in (0.0, 0.3):          # the singular pose at the centre, or off it
            c = (p + off * hw)[None]
            ob = np.array([[0.0, 0.01, 0.0, 2 * np.pi]])
            ce = rg.cell_errors(d, TOL, c, np.full((1, 3), hw), rg.orientation_centres(ob),
                                rg.orientation_radius(ob), ob=ob)
            assert ce.singular[0] and ce.upper[0] == np.inf


def test_cells_near_a_singularity_bound_the_growing_error():
    """Cells near (not containing) the singular pose: finite bounds above every sample."""
    d = _vertical_design()
    p, _ = d.nominal_pose()
    rng = np.random.default_rng(9)
    ob = np.array([0.0, 0.005, 0.0, 2 * np.pi])
    for dist in (0.05, 0.1, 0.2):
        c = p + np.array([dist, 0.0, 0.0])
        h = np.full(3, dist / 20)
        ce = rg.cell_errors(d, TOL, c[None], h[None], rg.orientation_centres(ob[None]),
                            rg.orientation_radius(ob[None]), ob=ob[None])
        if np.isfinite(ce.upper[0]):
            assert _sampled_max(d, c, h, ob, rng, 200).max() <= ce.upper[0]


# -- the region ----------------------------------------------------------------------------

QUICK = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=400_000)


@pytest.fixture(scope="module")
def quick_region():
    d = hc.designs.load("jelenkovic2004-table1")
    return d, hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.9, options=QUICK)


def test_region_statement_is_sound_on_random_poses(quick_region):
    """Random poses in the proved-inside cells (positions anywhere, tool axes anywhere in the
    cone) are reachable, and none has a certified worst case above U."""
    d, r = quick_region
    assert r.status == "converged" and r.lower <= r.upper < np.inf
    inside = r.cells[r.cells.status == "inside"]
    assert len(inside) > 0
    rng = np.random.default_rng(10)
    k = rng.integers(0, len(inside), 4000)
    lo = inside[["x_lo", "y_lo", "z_lo"]].to_numpy()[k]
    hi = inside[["x_hi", "y_hi", "z_hi"]].to_numpy()[k]
    p = rng.uniform(lo, hi)
    cos_t = rng.uniform(np.cos(CONE), 1.0, k.size)        # uniform over the cone's cap
    R = tilt_azimuth(np.arccos(cos_t), rng.uniform(0, 2 * np.pi, k.size), 0.0)
    assert reachable(d, p, R).all()
    up = hc.certify_poses(d, p, R, TOL).upper
    assert up.max() <= r.upper
    assert (up <= inside["upper"].to_numpy()[k]).all()
    # the worst pose is reachable and its witness reaches L
    assert reachable(d, r.worst_position[None], r.worst_rotation[None]).all()
    prob = hc.error_problem(d, r.worst_position, r.worst_rotation, TOL)
    assert np.linalg.norm(prob.G @ r.witness) == pytest.approx(r.lower, rel=1e-9)


def test_fine_grid_volume_lies_in_the_bracket(quick_region):
    d, r = quick_region
    grid = hc.workspace(d, 1.0, 20.0, rings=3, azimuths=12)
    assert r.volume_inside <= grid.volume <= r.volume_outside
    cells = r.cells
    vol = ((cells.x_hi - cells.x_lo) * (cells.y_hi - cells.y_lo) * (cells.z_hi - cells.z_lo))
    assert vol[cells.status == "inside"].sum() == pytest.approx(r.volume_inside)


def test_grid_points_outside_the_bracket_never_fall_in_outside_cells(quick_region):
    """Every grid point of the workspace lies in a cell not proved outside."""
    d, r = quick_region
    pts = hc.workspace(d, 2.0, 20.0).points
    out = r.cells[r.cells.status == "outside"]
    lo = out[["x_lo", "y_lo", "z_lo"]].to_numpy()
    hi = out[["x_hi", "y_hi", "z_hi"]].to_numpy()
    # interior of outside cells (a grid point on a cell face may belong to its neighbour)
    inside_out = ((pts[:, None] > lo[None] + 1e-9) & (pts[:, None] < hi[None] - 1e-9)).all(2)
    assert not inside_out.any()


def test_a_budget_too_small_gives_a_stated_partial_result():
    d = hc.designs.load("jelenkovic2004-table1")
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=150_000)
    r = hc.certify_region(d, TOL, 20, rel_gap=0.001, options=opts)
    assert r.status == "budget" and r.volume_inside > 0
    assert r.cells_evaluated <= 150_000
    assert "partial" in r.statement()
    assert r.volume_inside <= r.volume_outside
    if np.isfinite(r.lower):
        assert r.lower <= r.upper


def test_a_budget_spent_in_the_first_phase_says_so():
    d = hc.designs.load("jelenkovic2004-table1")
    r = hc.certify_region(d, TOL, 20, options=hc.RegionOptions(max_cells=200))
    assert r.status == "budget" and np.isnan(r.upper)
    assert r.volume_inside <= r.volume_outside


def test_a_time_share_spent_within_a_round_leaves_its_rest_undecided(monkeypatch):
    """Phase 1 looks at the clock between slices of a round: once its share of the time is
    spent, the items not evaluated stay undecided, the phase ends there (the volume bracket
    still holds every grid point) and phase 2 runs on what was proved inside."""
    d = hc.designs.load("jelenkovic2004-table1")
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=400_000, task_cells=64,
                            max_seconds=1e6)
    full = hc.certify_region(d, TOL, 20, rel_gap=0.9, options=opts)
    looks = {"n": 0}

    def out_of_time(self, share=1.0):      # phase 1's share ends at its 30th look within a
        if sys._getframe(1).f_code.co_name != "_reach_phase":     # round (of 47)
            return False
        looks["n"] += 1
        return looks["n"] > 30

    monkeypatch.setattr(rg._Clock, "out_of_time", out_of_time)
    r = hc.certify_region(d, TOL, 20, rel_gap=0.9, options=opts)
    assert looks["n"] == 31                # the share ran out inside a round
    assert r.cells_evaluated < full.cells_evaluated
    assert 0 < r.volume_inside < full.volume_inside
    assert r.volume_inside <= full.volume_outside <= r.volume_outside
    grid = hc.workspace(d, 2.0, 20.0)
    assert r.volume_inside <= grid.volume <= r.volume_outside
    rng = np.random.default_rng(12)
    p, R, inside, k = inside_poses(rng, r, 1500)
    assert reachable(d, p, R).all()
    assert (hc.certify_poses(d, p, R, TOL).upper <= inside["upper"].to_numpy()[k]).all()


def test_a_region_with_a_singularity_inside_stays_unbounded():
    d = _vertical_design()
    opts = hc.RegionOptions(volume_gap=5.0, min_cell=0.2, max_cells=150_000)
    r = hc.certify_region(d, TOL, cone_deg=2.0, rel_gap=0.5, options=opts)
    assert r.volume_inside > 0
    assert r.upper == np.inf and r.status == "budget"
    assert r.singular_cells > 0


@pytest.mark.parametrize("gap", [0, -0.1, 1.0, 2.0])
def test_rel_gap_out_of_range_is_refused(gap):
    with pytest.raises(ValueError, match="rel_gap"):
        hc.certify_region(hc.designs.load("wang-xu-6-3"), TOL, 20, rel_gap=gap)


@pytest.mark.parametrize("cone", [90, 120, -1])
def test_cone_out_of_range_is_refused(cone):
    with pytest.raises(ValueError, match="cone_deg"):
        hc.certify_region(hc.designs.load("wang-xu-6-3"), TOL, cone)


def test_models_and_targets_are_checked():
    d = hc.designs.load("wang-xu-6-3")
    with pytest.raises(ValueError, match="model"):
        hc.certify_region(d, TOL, 20, model="second-order")
    with pytest.raises(ValueError, match="target"):
        hc.certify_region(d, TOL, 20, target="speed")
    with pytest.raises(TypeError, match="tolerances"):
        hc.certify_region(d, 0.01, 20)
    with pytest.raises(ValueError, match="spin_policy"):
        hc.certify_region(d, TOL, 20,
                          workspace_options=hc.WorkspaceOptions(spin_policy="first-feasible"))
    with pytest.raises(ValueError, match="max_cells"):
        hc.certify_region(d, TOL, 20, options=hc.RegionOptions(max_cells=0))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["jelenkovic2004-table3", "wang-xu-6-3"])
def test_region_statement_is_sound_on_the_other_builtins(name):
    d = hc.designs.load(name)
    opts = hc.RegionOptions(volume_gap=2.0, min_cell=d.size / 40, max_cells=600_000)
    r = hc.certify_region(d, TOL, 20, rel_gap=0.9, options=opts)
    assert (r.cells.status == "inside").sum() > 0
    p, R, _, _ = inside_poses(np.random.default_rng(11), r, 2000)
    assert reachable(d, p, R).all()
    up = hc.certify_poses(d, p, R, TOL).upper
    assert up.max() <= r.upper


# -- command line and report ---------------------------------------------------------------

def test_cli_continuous_prints_the_statement_and_the_report_shows_it(tmp_path, capsys):
    from hexcert.cli import main

    out = tmp_path / "r.parquet"
    html = tmp_path / "r.html"
    code = main(["certify", "jelenkovic2004-table1", "--tolerance", "0.01", "--spacing", "4",
                 "--out", str(out), "--continuous", "--rel-gap", "0.9", "--volume-gap", "3",
                 "--max-cells", "200000", "--quiet", "--report", str(html)])
    text = capsys.readouterr().out
    assert code == 0
    assert "anywhere in the proved workspace" in text and "volume bracket [" in text
    page = html.read_text(encoding="utf-8")
    assert 'id="region-upper"' in page and "cells of the continuous workspace" in page
    assert page.index('id="region"') < page.index('id="worst-case"')     # the headline
    from hexcert.store import read_table

    region = read_table(out).attrs["region"]
    assert region["lower"] <= region["upper"]
    assert region["volume_inside"] <= region["volume_outside"]


@pytest.mark.parametrize("argv, field", [(["--rel-gap", "0"], "--rel-gap"),
                                         (["--rel-gap", "-1"], "--rel-gap"),
                                         (["--rel-gap", "1.5"], "--rel-gap"),
                                         (["--cone-deg", "90"], "cone_deg")])
def test_cli_bad_continuous_input_exits_2_with_one_line(tmp_path, capsys, argv, field):
    from hexcert.cli import main

    code = main(["certify", "wang-xu-6-3", "--out", str(tmp_path / "r.csv"), "--continuous"]
                + argv)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and field in err


@pytest.mark.slow
def test_the_study_quick_run_writes_its_results(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, str(root / "studies" / "continuous_workspace" / "run.py"),
                    "--quick", "--out", str(tmp_path)], check=True, capture_output=True)
    text = (tmp_path / "results.md").read_text(encoding="utf-8")
    assert "Produced by `python studies/continuous_workspace/run.py --quick`" in text
    assert "Where the grid misses the maximum" in text


# -- the centred form (Theorem 2) ------------------------------------------------------------

def _params_pose(d, x):
    """Poses at points ``x`` ``(m, 5)`` of the cell coordinates ``(p, θ, φ)``."""
    return x[:, :3], tilt_azimuth(x[:, 3], x[:, 4], 0.0)


def _rows_along(d, x, K_sign, t_src):
    """``w``, ``m = R a × w``, ``ŵ = Rᵀ w``, ``T̃ = Σ σ K t`` at points ``x`` ``(m, 5)``."""
    from hexcert.errors import _loop_matrix
    from hexcert.geometry import in_platform_frame
    p, R = _params_pose(d, x)
    lg = legs(d, p, R)
    wh = in_platform_frame(R, lg.w)
    K, _ = _loop_matrix(d, lg.w, wh)
    return lg.w, lg.J[..., 3:], wh, np.einsum("nij,ij,j->ni", K, K_sign, t_src)


@pytest.mark.parametrize("name", BUILTINS)
def test_centre_derivatives_match_finite_differences(maps, name):
    """``∂_k J`` and ``∂_k K`` at the centre against central differences in ``(p, θ, φ)``."""
    from hexcert.errors import _loop_matrix
    from hexcert.geometry import in_platform_frame
    d, pts = maps[name]
    rng = np.random.default_rng(11)
    n = 20
    x0 = np.concatenate([pts[rng.integers(0, len(pts), n)],
                         rng.uniform(0.05, CONE, (n, 1)), rng.uniform(0, 2 * np.pi, (n, 1))], 1)
    p, R = _params_pose(d, x0)
    lg = legs(d, p, R)
    dJ, dK = rg.centre_derivatives(d, lg.w, lg.Ra, lg.q, R, x0[:, 4])
    eps = 1e-6 * np.array([d.size] * 3 + [1.0, 1.0])
    for k in range(5):
        e = np.zeros(5)
        e[k] = eps[k]
        out = []
        for sgn in (1, -1):
            pp, RR = _params_pose(d, x0 + sgn * e)
            lk = legs(d, pp, RR)
            K, _ = _loop_matrix(d, lk.w, in_platform_frame(RR, lk.w))
            out.append((lk.J, K))
        fdJ = (out[0][0] - out[1][0]) / (2 * eps[k])
        fdK = (out[0][1] - out[1][1]) / (2 * eps[k])
        scale = 1.0 + np.abs(fdJ).max()
        assert np.abs(dJ[:, k] - fdJ).max() <= 1e-5 * scale, k
        assert np.abs(dK[:, k] - fdK).max() <= 1e-5 * (1.0 + np.abs(fdK).max()), k


def _inside_cells(d, pts, rng, n, size):
    """Random cells about workspace points, half-widths ``size``·design size, orientation
    boxes anywhere in the cone, kept where the strut bounds the lemma divides by are positive."""
    c, h, ob = random_cells(rng, d, pts, n, size, jitter=0.0)
    ob[:, 1] = np.minimum(ob[:, 0] + 0.1 * rng.uniform(0.01, 1, n), CONE)
    ob[:, 3] = ob[:, 2] + 0.3 * rng.uniform(0.01, 1, n)
    cr = rg.cell_reach(d, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob))
    keep = (cr.v_lo > 0).all(axis=1)
    if cr.wl_lo is not None:
        keep &= (cr.wl_lo > 0).all(axis=1)
    return c[keep], h[keep], ob[keep], cr


@pytest.mark.parametrize("name", BUILTINS)
def test_segment_derivative_bounds_hold_by_finite_differences(maps, name):
    """Lemma 3: along random segments from the centre to random poses of random cells, the
    first and second derivatives of ``w``, ``m``, ``ŵ`` and ``T̃`` (central differences) stay
    below their bounds; the bounds are not vacuous (the first ones within 30× the largest
    seen)."""
    from hexcert.errors import source_widths
    d, pts = maps[name]
    rng = np.random.default_rng(12)
    t_src = source_widths(d, TOL)
    c, h, ob, _ = _inside_cells(d, pts, rng, 120, 0.03)
    cr = rg.cell_reach(d, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob))
    sb = rg.segment_bounds(d, t_src, h, ob, cr.v_lo, cr.wl_lo)
    assert sb.valid.all()
    x0 = np.concatenate([c, 0.5 * (ob[:, [0]] + ob[:, [1]]), 0.5 * (ob[:, [2]] + ob[:, [3]])], 1)
    width = np.concatenate([h, 0.5 * (ob[:, [1]] - ob[:, [0]]), 0.5 * (ob[:, [3]] - ob[:, [2]])],
                           1)
    from hexcert.errors import _loop_matrix
    from hexcert.geometry import in_platform_frame
    p, R = _params_pose(d, x0)
    lg = legs(d, p, R)
    K0, _ = _loop_matrix(d, lg.w, in_platform_frame(R, lg.w))
    first_seen = np.zeros(4)
    eps = 1e-4
    for _trial in range(4):
        u = rng.uniform(-1, 1, width.shape)
        u[:, :] = np.where(rng.random(width.shape) < 0.5, np.sign(u), u)   # corners too
        delta = u * width
        tau = rng.uniform(eps, 1 - eps)
        rows_m, rows_0, rows_p = [], [], []
        for i in range(x0.shape[0]):
            sig = np.where(K0[i] < 0, -1.0, 1.0)
            out = [_rows_along(d, (x0[i] + (tau + dt) * delta[i])[None], sig, t_src)
                   for dt in (-eps, 0.0, eps)]
            rows_m.append(out[0])
            rows_0.append(out[1])
            rows_p.append(out[2])
        for q, (B1, B2) in enumerate([(sb.W1, sb.W2), (sb.M1, sb.M2), (sb.Wh1, sb.Wh2),
                                      (sb.Y1, sb.Y2)]):
            fm = np.concatenate([r[q] for r in rows_m])
            f0 = np.concatenate([r[q] for r in rows_0])
            fp = np.concatenate([r[q] for r in rows_p])
            d1 = (fp - fm) / (2 * eps)
            d2 = (fp - 2 * f0 + fm) / eps**2
            n1 = np.abs(d1) if d1.ndim == 2 else np.linalg.norm(d1, axis=-1)
            n2 = np.abs(d2) if d2.ndim == 2 else np.linalg.norm(d2, axis=-1)
            assert (n1 <= B1 * (1 + 1e-6) + 1e-9).all(), q
            assert (n2 <= B2 * (1 + 1e-3) + 1e-5 * (1 + B2)).all(), q
            first_seen[q] = max(first_seen[q], float((n1 / B1).max()))
    assert first_seen.min() > 1 / 30, first_seen


def _box_corners_poses(c, h, ob):
    """The 32 corners of one cell in ``(p, θ, φ)`` as poses."""
    s = np.array(np.meshgrid(*[[-1, 1]] * 5)).reshape(5, -1).T
    x = np.concatenate([c, [0.5 * (ob[0] + ob[1]), 0.5 * (ob[2] + ob[3])]]) + s * np.concatenate(
        [h, [0.5 * (ob[1] - ob[0]), 0.5 * (ob[3] - ob[2])]])
    return x[:, :3], tilt_azimuth(x[:, 3], x[:, 4], 0.0)


@pytest.mark.parametrize("name", BUILTINS)
def test_centred_inside_cells_are_reachable_at_every_sampled_pose(maps, name):
    """Lemma 5: every cell the centred form proves inside is reachable at 100 random poses
    and at its 32 corners; the form proves cells the first test cannot (it is not vacuous)."""
    d, points = maps[name]
    rng = np.random.default_rng(13)
    c, h, ob = random_cells(rng, d, points, 3000, 0.02)
    R0, rho = rg.orientation_centres(ob), rg.orientation_radius(ob)
    cr = rg.cell_reach(d, c, h, R0, rho)
    ins = rg.centred_inside(d, c, h, ob, cr)
    assert not (ins & cr.outside).any()
    idx = np.flatnonzero(ins)
    assert idx.size > 30 and (ins & ~cr.inside).sum() > 10
    for k in idx[:200]:
        p, R = sample_poses(rng, c[k], h[k], ob[k], 100)
        pc, Rc = _box_corners_poses(c[k], h[k], ob[k])
        assert reachable(d, np.concatenate([p, pc]), np.concatenate([R, Rc])).all(), k


def test_centred_inside_refuses_cells_across_the_boundary(maps):
    """Cells with an unreachable sampled pose are never proved inside (the converse check,
    on cells straddling the workspace's boundary)."""
    d, points = maps["jelenkovic2004-table1"]
    rng = np.random.default_rng(14)
    c, h, ob = random_cells(rng, d, points, 3000, 0.05, jitter=0.2)
    R0, rho = rg.orientation_centres(ob), rg.orientation_radius(ob)
    ins = rg.centred_inside(d, c, h, ob, rg.cell_reach(d, c, h, R0, rho))
    bad = 0
    for k in range(400):
        p, R = sample_poses(rng, c[k], h[k], ob[k], 60)
        if not reachable(d, p, R).all():
            bad += 1
            assert not ins[k]
    assert bad > 20


def test_dyadic_codes_name_nested_cells(quick_region):
    """Phase 1's cells as dyadic path codes: the box rebuilt from a code is the cell, a parent
    code's box holds its children, and two codes of one depth never overlap."""
    d, r = quick_region
    t = r.cells
    lo = t[["x_lo", "y_lo", "z_lo"]].to_numpy()
    hi = t[["x_hi", "y_hi", "z_hi"]].to_numpy()
    code, depth, ix = rg.dyadic_codes(lo, hi, d.reach())
    assert np.unique(code).size == code.size          # the cells tile: distinct codes
    reach = d.reach()

    def box(c, dd):
        x = np.array([-reach] * 3)
        w = np.array([2 * reach] * 3)
        for j in range(dd):
            bit = (c >> (dd - 1 - j)) & 1
            w[j % 3] /= 2
            x[j % 3] += bit * w[j % 3]
        return x, x + w

    rng = np.random.default_rng(15)
    for i in rng.choice(code.size, 200):
        b_lo, b_hi = box(int(code[i]), int(depth[i]))
        assert np.allclose(b_lo, lo[i]) and np.allclose(b_hi, hi[i])
        if depth[i] > 0:                               # the parent holds the cell
            p_lo, p_hi = box(int(code[i]) >> 1, int(depth[i]) - 1)
            assert (p_lo <= lo[i] + 1e-12).all() and (hi[i] <= p_hi + 1e-12).all()
    vol = np.prod(hi - lo, axis=1)
    assert vol.sum() == pytest.approx((2 * reach) ** 3)


def test_the_6_3_workspace_holds_a_singular_pose():
    """Why the 6-3 design's U stays unbounded: a position cell that is proved inside for a
    small box of tool axes about (15°, 22.5°) has poses, at that one tool axis, where det J
    has both signs, so by continuity along the segment between them (in the box) J is singular
    at a pose of the proved workspace: the worst-case first-order error has no finite maximum
    there, and no finite U can hold."""
    d = hc.designs.load("wang-xu-6-3")
    lo, hi = np.array([0.0, -3.9375, 0.5625]), np.array([0.5625, -3.375, 1.125])
    th, ph = np.radians(15.0), np.radians(22.5)
    ob = np.array([[th - 0.01, th + 0.01, ph - 0.01, ph + 0.01]])
    cr = rg.cell_reach(d, (0.5 * (lo + hi))[None], (0.5 * (hi - lo))[None],
                       rg.orientation_centres(ob), rg.orientation_radius(ob))
    assert cr.inside[0]
    rng = np.random.default_rng(16)
    P = rng.uniform(lo, hi, (500, 3))
    R = np.broadcast_to(tilt_azimuth(th, ph, 0.0), (500, 3, 3)).copy()
    det = np.linalg.det(d.jacobian(P, R))
    i, j = int(np.argmax(det)), int(np.argmin(det))
    assert det[i] > 1e-3 and det[j] < -1e-3
    # the certified error grows without bound towards the sign change on the segment
    t = np.linspace(0, 1, 2001)[:, None]
    seg = P[j] + t * (P[i] - P[j])
    dseg = np.linalg.det(d.jacobian(seg, np.broadcast_to(R[0], (t.size, 3, 3)).copy()))
    k = int(np.flatnonzero(np.diff(np.sign(dseg)))[0])
    near = hc.certify_poses(d, seg[k:k + 2], R[:2], TOL).upper
    assert np.nanmax(near) > 100 * hc.certify_poses(d, P[[i]], R[:1], TOL).upper[0]


# -- the conditioning constraint (max_cond, Lemma 6) --------------------------------------------

@pytest.mark.parametrize("name", BUILTINS)
def test_cond_bounds_hold_at_every_sampled_pose(maps, name):
    """Lemma 6: cond(J) at 200 poses of each cell is at most the cell's bound, and at one tool
    axis (ρ = 0) at least the lower bound; the bounds are not vacuous."""
    from hexcert.workspace import WorkspaceOptions

    d, pts = maps[name]
    rng = np.random.default_rng(41)
    c, h, ob = random_cells(rng, d, pts, 80, 0.002)
    h = np.minimum(h, rng.uniform(0, 0.002, (80, 1)) * d.size)           # small cells
    ob[:, 1] = np.minimum(ob[:, 0] + rng.uniform(0, 0.004, 80), CONE)    # small tool-axis boxes
    ob[:, 3] = ob[:, 2] + rng.uniform(0, 0.01, 80)
    wo = WorkspaceOptions(max_cond=1e9)
    cr = rg.cell_reach(d, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob), wo)
    na = np.linalg.norm(d.platform_joints, axis=1)
    ratios = []
    checked = 0
    for k in range(c.shape[0]):
        p, R = sample_poses(rng, c[k], h[k], ob[k], 200)
        J = d.jacobian(p, R)
        ok = np.isfinite(J).all(axis=(1, 2))
        if not ok.any():
            continue
        cond = np.linalg.cond(J[ok])
        assert cond.max() <= cr.cond_hi[k]
        if np.isfinite(cr.cond_hi[k]):
            ratios.append(cr.cond_hi[k] / cond.max())
        # one tool axis: the centre's, ρ = 0
        R0 = rg.orientation_centres(ob[k:k + 1])
        c0 = rg.cell_reach(d, c[k:k + 1], h[k:k + 1], R0, np.zeros(1), wo)
        J0 = d.jacobian(c[k:k + 1], R0)
        if not np.isfinite(J0).all():
            continue
        _, lo = rg.cond_bounds(J0, c0.dw, na * c0.dw + rg.ROW_PAD * (1.0 + na))
        Jp = d.jacobian(p, np.broadcast_to(R0[0], R.shape).copy())
        okp = np.isfinite(Jp).all(axis=(1, 2))
        assert np.linalg.cond(Jp[okp]).min() >= lo[0]
        checked += 1
    assert checked >= 20 and len(ratios) >= 20
    assert np.median(ratios) < 3.0          # not vacuous


def _centred_cond_of(d, c, h, ob):
    """Lemma 6's first form (:func:`cell_reach`) and the centred form of cells."""
    from hexcert.workspace import WorkspaceOptions

    R0 = rg.orientation_centres(ob)
    cr = rg.cell_reach(d, c, h, R0, rg.orientation_radius(ob), WorkspaceOptions(max_cond=1e9))
    lg = legs(d, c, R0, jacobian=False)
    width = np.concatenate([h, 0.5 * (ob[:, 1:2] - ob[:, 0:1]), 0.5 * (ob[:, 3:4] - ob[:, 2:3])],
                           axis=1)
    sb = rg.segment_bounds(d, np.zeros(len(d.error_sources)), h, ob, cr.v_lo, cr.wl_lo)
    return cr, rg.centred_cond(d, lg.w, lg.Ra, lg.q, R0, ob, width, sb.W2, sb.M2)


@pytest.mark.parametrize("name", BUILTINS)
def test_centred_cond_bound_holds_at_every_sampled_pose(maps, name):
    """The centred form of Lemma 6 (centre's derivative, second-order remainder) holds at 200
    poses of each cell, and is sharper than Lemma 6's first form on most cells."""
    d, pts = maps[name]
    rng = np.random.default_rng(47)
    n = 60
    c, h, ob = random_cells(rng, d, pts, n, 0.002)
    h = np.minimum(h, rng.uniform(0, 0.003, (n, 1)) * d.size)
    ob[:, 1] = np.minimum(ob[:, 0] + rng.uniform(0, 0.01, n), CONE)
    ob[:, 3] = ob[:, 2] + rng.uniform(0, 0.03, n)
    cr, hi = _centred_cond_of(d, c, h, ob)
    checked = 0
    for k in range(n):
        p, R = sample_poses(rng, c[k], h[k], ob[k], 200)
        J = d.jacobian(p, R)
        ok = np.isfinite(J).all(axis=(1, 2))
        if ok.any():
            assert np.linalg.cond(J[ok]).max() <= hi[k]
            checked += np.isfinite(hi[k])
    assert checked >= 20
    fin = np.isfinite(hi) & np.isfinite(cr.cond_hi)
    assert np.mean(hi[fin] <= cr.cond_hi[fin]) > 0.5


def test_preconditioned_cond_holds_for_random_perturbations():
    """Lemma 6b: for ``J = J0 + D`` with ``‖M D‖₂ ≤ η`` (``M`` the computed inverse of ``J0``),
    ``cond(J) ≤ σ₁(J)‖M‖₂ / (1 − e0 − η)``; tight to first order for ``D`` along ``J0``'s weakest
    direction, and never a number where ``e0 + η ≥ 1``."""
    rng = np.random.default_rng(5)
    n = 400
    U, _ = np.linalg.qr(rng.normal(size=(n, 6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(n, 6, 6)))
    s = np.sort(rng.uniform(0.01, 3.0, (n, 6)), axis=1)[:, ::-1]
    J0 = np.matmul(U * s[:, None, :], V.swapaxes(1, 2))
    Us, ss, Vts = np.linalg.svd(J0)
    inv = rg._InverseFrame.of(J0, Us, ss, Vts)
    assert (inv.e0 < 1e-10).all()
    D = rng.normal(size=(n, 6, 6))
    D *= (rng.uniform(0.0, 1.2, n) / np.linalg.norm(np.matmul(inv.M, D), 2, axis=(1, 2)))[:, None,
                                                                                           None]
    D[: n // 4] = -0.5 * ss[: n // 4, -1, None, None] * np.einsum(   # the weakest direction
        "ni,nj->nij", Us[: n // 4, :, -1], Vts[: n // 4, -1, :])
    J = J0 + D
    eta = np.linalg.norm(np.matmul(inv.M, D), 2, axis=(1, 2))
    hi = rg.preconditioned_cond(inv, np.linalg.norm(J, 2, axis=(1, 2)), eta)
    cond = np.linalg.cond(J)
    assert (cond <= hi).all()
    assert np.isinf(hi[inv.e0 + eta >= 1]).all() and (inv.e0 + eta >= 1).any()
    assert np.allclose(hi[: n // 4], cond[: n // 4], rtol=1e-9)


def test_preconditioned_cond_proves_more_of_the_6_3_boundary(maps):
    """On cells of the 6-3 design where cond(J) is 30–90 at the centre (half-width 0.05, tool-
    axis boxes of 0.025 × 0.05 rad), the centred form proves cond ≤ 100 on most: Weyl's
    inequality alone proved about a fifth of them (``docs/continuous.md``, Lemma 6b)."""
    d = hc.designs.load("wang-xu-6-3")
    rng = np.random.default_rng(0)
    p, R, *_ = hc.workspace(d, 0.2, 20.0).poses()
    sv = np.linalg.svd(legs(d, p, R).J, compute_uv=False)
    cond = sv[:, 0] / sv[:, -1]
    c = p[rng.choice(np.flatnonzero((cond > 30) & (cond < 90)), 200, replace=False)]
    h = np.full((200, 3), 0.05)
    th = rng.uniform(0, CONE - 0.05, 200)
    ph = rng.uniform(0, 2 * np.pi, 200)
    ob = np.stack([th, th + 0.025, ph, ph + 0.05], axis=1)
    cr, hi = _centred_cond_of(d, c, h, ob)
    assert np.mean(hi <= 100) > 0.5
    for k in range(0, 200, 10):          # and it holds at sampled poses of the cells
        pk, Rk = sample_poses(rng, c[k], h[k], ob[k], 100)
        J = d.jacobian(pk, Rk)
        ok = np.isfinite(J).all(axis=(1, 2))
        assert np.linalg.cond(J[ok]).max() <= hi[k]


def test_an_optimiser_cannot_break_the_centred_cond_bound():
    """An adversary for Lemma 6 and 6b on 6-3 cells near the singular surface (cond 30–200 at
    the centre): Nelder–Mead over each cell's position and tool-axis box from two starts, and
    the box's 32 corners, never finds a cond(J) above the cell's centred bound."""
    d = hc.designs.load("wang-xu-6-3")
    rng = np.random.default_rng(321)
    p, R, *_ = hc.workspace(d, 0.2, 20.0).poses()
    sv = np.linalg.svd(legs(d, p, R).J, compute_uv=False)
    cond = sv[:, 0] / sv[:, -1]
    n = 24
    c = p[rng.choice(np.flatnonzero((cond > 30) & (cond < 200)), n, replace=False)]
    h = rng.uniform(0.003, 0.03, (n, 3))
    th = rng.uniform(0, CONE - 0.03, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    ob = np.stack([th, th + rng.uniform(0, 0.03, n), ph, ph + rng.uniform(0, 0.06, n)], axis=1)
    _, hi = _centred_cond_of(d, c, h, ob)
    fin = np.flatnonzero(np.isfinite(hi))
    assert fin.size >= n // 2
    for k in fin:
        lo = np.r_[c[k] - h[k], ob[k, 0], ob[k, 2]]
        up = np.r_[c[k] + h[k], ob[k, 1], ob[k, 3]]

        def neg_cond(u, k=k, lo=lo, up=up):
            x = lo + (np.tanh(u) + 1) / 2 * (up - lo)
            J = d.jacobian(x[None, :3], tilt_azimuth(x[3:4], x[4:5], 0.0))
            return -np.linalg.cond(J[0]) if np.isfinite(J).all() else 0.0

        found = max(-neg_cond(s * 20.0) for s in rg._CORNERS)
        for _ in range(2):
            res = minimize(neg_cond, rng.normal(0, 1.5, 5), method="Nelder-Mead",
                           options={"maxiter": 200})
            found = max(found, -res.fun)
        assert found <= hi[k]


def test_max_cond_restricts_the_region_and_says_so(quick_region):
    """The limit is stated, and the grid's volume with the same limit is in the bracket."""
    from hexcert.workspace import WorkspaceOptions

    d = hc.designs.load("wang-xu-6-3")
    wo = WorkspaceOptions(max_cond=100.0)
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=0.1, max_cells=40_000)
    r = hc.certify_region(d, TOL, cone_deg=2, rel_gap=0.5, options=opts, workspace_options=wo)
    assert r.max_cond == 100.0 and "cond(J) ≤ 100" in r.statement()
    assert r.summary()["max_cond"] == 100.0
    plain = quick_region[1]                 # off by default, and then not mentioned
    assert plain.max_cond is None and "cond(J)" not in plain.statement()
    grid = hc.workspace(d, 0.2, 2.0, wo)
    assert r.volume_inside <= grid.volume <= r.volume_outside


def test_a_cell_about_a_singular_pose_is_outside_with_max_cond():
    """A small box about a singular pose of the 6-3 design (det J changes sign there, at one
    tool axis) is proved outside by Lemma 6's lower bound, and cond(J) exceeds the limit at
    every sampled position of it at that tool axis."""
    from hexcert.workspace import WorkspaceOptions

    d = hc.designs.load("wang-xu-6-3")
    R = tilt_azimuth(np.radians(15.0), np.radians(22.5), 0.0)
    a, b = np.array([0.0, -3.9375, 0.5625]), np.array([0.5625, -3.375, 1.125])
    t = np.linspace(0, 1, 4001)[:, None]
    seg = a + t * (b - a)
    det = np.linalg.det(d.jacobian(seg, np.broadcast_to(R, (t.size, 3, 3)).copy()))
    k = int(np.flatnonzero(np.diff(np.sign(det)))[0])
    c = 0.5 * (seg[k] + seg[k + 1])
    h = np.full(3, 2e-4)
    wo = WorkspaceOptions(max_cond=100.0)
    cr = rg.cell_reach(d, c[None], h[None], R[None], np.zeros(1), wo)
    assert cr.outside[0] and not cr.inside[0]
    rng = np.random.default_rng(53)
    p = c + rng.uniform(-1, 1, (500, 3)) * h
    assert np.linalg.cond(d.jacobian(p, np.broadcast_to(R, (500, 3, 3)).copy())).min() > 100
    # without the limit the same cell is not outside
    assert not rg.cell_reach(d, c[None], h[None], R[None], np.zeros(1)).outside[0]


@pytest.mark.slow
def test_max_cond_gives_the_6_3_design_a_finite_bound():
    """With max_cond the 6-3 design's proved workspace holds no singular pose: U is finite,
    every sampled pose of its inside cells is reachable with cond(J) ≤ max_cond and a certified
    worst case at most U, and the fine grid's volume with the same limit is in the bracket."""
    from hexcert.workspace import WorkspaceOptions

    d = hc.designs.load("wang-xu-6-3")
    wo = WorkspaceOptions(max_cond=100.0)
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=0.1, max_cells=700_000)
    r = hc.certify_region(d, TOL, cone_deg=2, rel_gap=0.5, options=opts, workspace_options=wo)
    assert np.isfinite(r.upper) and r.lower <= r.upper and r.volume_inside > 0
    inside = r.cells[r.cells.status == "inside"]
    rng = np.random.default_rng(43)
    k = rng.integers(0, len(inside), 3000)
    p = rng.uniform(inside[["x_lo", "y_lo", "z_lo"]].to_numpy()[k],
                    inside[["x_hi", "y_hi", "z_hi"]].to_numpy()[k])
    cone = np.radians(2.0)
    cos_t = rng.uniform(np.cos(cone), 1.0, k.size)
    R = tilt_azimuth(np.arccos(cos_t), rng.uniform(0, 2 * np.pi, k.size), 0.0)
    assert reachable(d, p, R).all()
    assert np.linalg.cond(d.jacobian(p, R)).max() <= 100.0
    up = hc.certify_poses(d, p, R, TOL).upper
    assert up.max() <= r.upper and (up <= inside["upper"].to_numpy()[k]).all()
    grid = hc.workspace(d, 0.12, 2.0, wo)
    assert r.volume_inside <= grid.volume <= r.volume_outside


def test_max_cond_is_checked():
    from hexcert.workspace import WorkspaceOptions

    d = hc.designs.load("wang-xu-6-3")
    with pytest.raises(ValueError, match="max_cond"):
        hc.certify_region(d, TOL, workspace_options=WorkspaceOptions(max_cond=0.5))
    with pytest.raises(ValueError, match="strut_diameter"):
        hc.certify_region(d, TOL, workspace_options=WorkspaceOptions(strut_diameter=0.1))


def test_cli_max_cond_is_stated_under_the_continuous_statement(tmp_path, capsys):
    from hexcert.cli import main

    code = main(["certify", "wang-xu-6-3", "--tolerance", "0.01", "--spacing", "0.5",
                 "--cone-deg", "2", "--out", str(tmp_path / "r.csv"), "--continuous",
                 "--rel-gap", "0.9", "--volume-gap", "3", "--max-cells", "40000", "--quiet",
                 "--max-cond", "100"])
    text = capsys.readouterr().out
    assert code == 0
    assert "restricted to poses with cond(J) ≤ 100 (max_cond)" in text


@pytest.mark.parametrize("name", BUILTINS)
def test_centre_fails_is_the_constraint_check_at_the_centre_pose(maps, name):
    """The refinement rule of phase 1 (a cell whose centre pose fails is only halved in
    position) reads the constraints at the centre pose exactly."""
    d, pts = maps[name]
    rng = np.random.default_rng(59)
    c, _, ob = random_cells(rng, d, pts, 400, 0.01, jitter=0.15)
    fails = rg.centre_fails(d, c, ob)
    ok = reachable(d, c, rg.orientation_centres(ob))
    assert fails.any() and (~fails).any()
    assert (fails == ~ok).mean() > 0.99 and not (fails & ok).any()


def test_both_refinement_orders_give_a_sound_bracket():
    """crossing_split changes the order of refinement only: both brackets hold the fine grid's
    volume, and the default proves as much with fewer cells."""
    d = hc.designs.load("jelenkovic2004-table1")
    grid = hc.workspace(d, 2.0, 20.0)
    res = {}
    for flag in (True, False):
        opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=3_000_000,
                                reach_share=1.0, crossing_split=flag)
        r = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.9, options=opts)
        assert r.volume_inside <= grid.volume <= r.volume_outside
        res[flag] = r
    assert res[True].cells_evaluated < res[False].cells_evaluated

"""The region's lower bound: a pattern search from the worst pose found raises it, and every
pose it reports is a reachable pose of a proved-inside cell with a certified witness."""

import numpy as np
import pytest

import hexcert as hc
from hexcert import region as rg
from hexcert.rotations import tilt_azimuth

from .test_region import CONE, reachable

TOL = hc.Tolerances.uniform(0.01)


def test_the_search_raises_l_and_stays_in_proved_cells():
    d = hc.designs.load("jelenkovic2004-table1")
    lo = np.array([[20.0, -4.0, 66.0], [24.0, -4.0, 66.0]])
    hi = np.array([[24.0, 4.0, 74.0], [27.0, 4.0, 74.0]])
    p0 = np.array([21.0, 1.0, 70.0])
    R0 = tilt_azimuth(np.radians(10.0), np.radians(150.0), 0.0)
    start = hc.certify_poses(d, p0[None], R0[None], TOL)
    best = (float(start.lower[0]), p0, R0, start.witness[0])
    value, p, R, witness = rg.polish_lower(d, TOL, "position", "auto", "first-order", best,
                                           lo, hi, CONE)
    assert value > 1.02 * best[0]
    assert ((p >= lo) & (p <= hi)).all(axis=1).any()
    assert np.degrees(np.arccos(R[2, 2])) <= 20.0 + 1e-9
    again = hc.certify_poses(d, p[None], R[None], TOL)
    assert again.lower[0] == pytest.approx(value, rel=1e-12)
    prob = hc.error_problem(d, p, R, TOL)
    assert np.linalg.norm(prob.G @ witness) == pytest.approx(value, rel=1e-9)


def test_nothing_inside_leaves_l_alone():
    d = hc.designs.load("jelenkovic2004-table1")
    p0 = np.array([21.0, 1.0, 70.0])
    R0 = tilt_azimuth(np.radians(10.0), np.radians(150.0), 0.0)
    best = (0.1, p0, R0, np.zeros(len(d.error_sources)))
    far = np.array([[100.0, 100.0, 100.0]])
    assert rg.polish_lower(d, TOL, "position", "auto", "first-order", best, far, far + 1,
                           CONE)[0] == 0.1


def test_the_region_worst_pose_is_reachable_and_certified():
    d = hc.designs.load("jelenkovic2004-table1")
    opts = hc.RegionOptions(volume_gap=3.0, min_cell=4.0, max_cells=300_000)
    r = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.05, options=opts)
    inside = r.cells[r.cells.status == "inside"]
    lo = inside[["x_lo", "y_lo", "z_lo"]].to_numpy()
    hi = inside[["x_hi", "y_hi", "z_hi"]].to_numpy()
    p = r.worst_position
    assert ((p >= lo) & (p <= hi)).all(axis=1).any()
    assert reachable(d, p[None], r.worst_rotation[None]).all()
    cert = hc.certify_poses(d, p[None], r.worst_rotation[None], TOL)
    assert cert.lower[0] == pytest.approx(r.lower, rel=1e-12)
    assert r.lower <= r.upper


def test_orientation_boxes_beyond_ninety_degrees_are_refused():
    d = hc.designs.load("jelenkovic2004-table1")
    ob = np.array([[1.4, 1.7, 0.0, 0.5]])
    with pytest.raises(ValueError, match="ob"):
        rg.cell_errors(d, TOL, np.array([[0.0, 0.0, 70.0]]), np.full((1, 3), 0.5),
                       rg.orientation_centres(ob), rg.orientation_radius(ob), ob=ob)

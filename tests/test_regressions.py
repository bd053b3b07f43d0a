"""Named regression tests, one per bug found."""

import dataclasses

import numpy as np

import hexcert as hc
from hexcert.rotations import tilt_azimuth


def test_tiny_tilt_keeps_the_tool_axis():
    # arccos(k_z) lost a 2.5e-9 tilt entirely (k_z rounds to 1); atan2 keeps it.
    R = tilt_azimuth(2.5e-9, 0.0)
    assert abs(R[0, 2] - 2.5e-9) < 1e-20


def test_home_joint_axes_do_not_recurse():
    # the joint axes at the home pose were computed through IK, which checks the joint cones,
    # which need the joint axes: infinite recursion.
    d = dataclasses.replace(hc.designs.load("jelenkovic2004-table1"), joint_axes="home")
    assert d.inverse_kinematics(*d.nominal_pose()).reachable


def test_relaxation_not_reported_as_fallback_when_the_cheap_bound_wins():
    # on a rank-1 problem the triangle bound is exact and beats the SDP certificate; that is
    # still a certified bound, not a solver failure.
    P = hc.BoxQP(np.outer([1.0, 2.0, 0.5], [1.0, -2.0, 3.0, 0.5]), [1.0, 1.0, 1.0, 1.0])
    c = hc.certify(P, "relaxation")
    assert c.status in ("exact", "certified")


def test_empty_coarse_pass_is_not_an_empty_workspace():
    # a workspace the first coarse grid misses must be looked for on finer grids, never
    # reported as volume 0 without checking the requested grid.
    d = hc.GoughStewart.from_radii(10, 5, 30, 30, 11.0, 11.6, None, 0.0)
    ws = hc.workspace(d, 0.25, 0.0, coarse_cells=8)
    assert ws.volume > 0


def test_witness_of_shared_joint_design_is_a_corner_of_the_original_box():
    # merged z columns of the 6-3 design (parallel at the tool point) must expand back to
    # corners of the original 60 sources.
    d = hc.designs.load("wang-xu-6-3")
    pc = hc.certify_poses(d, [[0.01, 0.02, 2.0]], np.eye(3), hc.Tolerances.uniform(0.01))
    P = hc.error_problem(d, [0.01, 0.02, 2.0], np.eye(3), hc.Tolerances.uniform(0.01))
    assert P.is_corner(pc.witness[0])
    # the lower bound is the witness's value less the bound on the error of solving with J
    # (the two values are computed by different sums: a few ulps of the value apart)
    value = P.value(pc.witness[0])
    assert 0 <= value - pc.lower[0] <= P.model_error * (1 + 1e-9) + 8 * np.finfo(float).eps * value


def test_shared_joint_widths_match_the_sources_with_per_strut_tolerances():
    # the batched path took max(t_a + t_d) over the struts of a shared joint, the sources
    # max(t_a) + max(t_d): a smaller box than the real one when different struts hold the maxima.
    d = hc.designs.load("wang-xu-6-3")
    tol = hc.Tolerances(strut_length=0.01, platform_joint=[0.01, 0.02, 0.01, 0.02, 0.01, 0.02],
                        platform_joint_centre=[0.03, 0.01, 0.03, 0.01, 0.03, 0.01])
    p = np.array([[0.05, -0.03, 2.1]])
    R = hc.euler_zyx(0.1, 0.05, -0.02)
    pc = hc.certify_poses(d, p, R, tol)
    c = hc.certify(hc.error_problem(d, p[0], R, tol))
    assert abs(pc.upper[0] - c.upper) <= 1e-12 * c.upper
    assert abs(pc.lower[0] - c.lower) <= 1e-12 * c.lower


def test_nonlinear_certificate_with_a_strut_without_tolerance():
    # a strut whose every source has width 0 has τ_i = 0 and no own variables: the bound along
    # the worst direction divided by its k = 0 (ZeroDivisionError). Both paths (the enclosure,
    # and the pose boxes after it) must bound it, and hold at all 32 corners of the box.
    from hexcert import nonlinear as nl
    from hexcert.bounds.core import CertifyOptions
    from hexcert.errors import source_widths

    d = hc.designs.load("jelenkovic2004-table1")
    p = np.array([[0.0, 0.0, 66.66666666666666], [4.0, -6.0, 70.0]])
    R = np.stack([np.eye(3), tilt_azimuth(np.radians(10.0), np.radians(30.0), 0.0)])
    tol = hc.Tolerances(strut_length=[0.3, 0.3, 0.3, 0.3, 0.3, 0.0])
    ts = source_widths(d, tol)
    on = np.flatnonzero(ts > 0)
    assert on.size == 5
    worst = np.zeros(len(p))
    for c in np.ndindex(*(2,) * 5):
        x = np.zeros((len(p), ts.size))
        x[:, on] = np.where(np.array(c) > 0, 1.0, -1.0) * ts[on]
        worst = np.maximum(worst, nl.continued_errors(d, p, R, x))
    for opts in (None, CertifyOptions(pose_boxes=5_000)):
        pc = hc.certify_poses(d, p, R, tol, model="nonlinear", options=opts)
        assert np.isfinite(pc.upper).all()
        assert (worst <= pc.upper).all() and (pc.lower <= worst * (1 + 1e-12)).all()


def test_pose_boxes_with_a_strut_without_tolerance():
    # every part of strut 2 at width 0 (τ_2 = 0): the start box had width 0 in s_2 and the
    # split divided by it (ZeroDivisionError in the kernel). Now its start box keeps a width
    # (pose_boxes.START_FLOOR), the boxes tighten the enclosure's bounds (gaps above 10 % at
    # t/size 5e-3), and no corner tried exceeds the bound.
    from hexcert import nonlinear as nl
    from hexcert.bounds.core import CertifyOptions
    from hexcert.errors import source_widths
    from hexcert.workspace import workspace

    d = hc.designs.load("jelenkovic2004-table1")
    P, Rs, *_ = workspace(d, d.size / 75 * 4, 20.0).poses()
    idx = np.random.default_rng(0).choice(len(P), 6, replace=False)
    p, R = P[idx], Rs[idx]
    s = 5e-3 * d.size
    sl, bj, pj = np.full(6, s), np.full((6, 3), s), np.full((6, 3), s)
    sl[2], bj[2], pj[2] = 0.0, 0.0, 0.0
    tol = hc.Tolerances(strut_length=sl, base_joint=bj, platform_joint=pj)
    plain = hc.certify_poses(d, p, R, tol, model="nonlinear")
    boxed = hc.certify_poses(d, p, R, tol, model="nonlinear",
                             options=CertifyOptions(pose_boxes=20_000))
    ok = np.isfinite(boxed.upper)
    assert ok.all() and (boxed.upper <= plain.upper).all()
    assert (boxed.upper < 0.95 * plain.upper).any()
    ts = source_widths(d, tol)
    rng = np.random.default_rng(3)
    cands = [boxed.witness, -boxed.witness]
    cands += [np.where(rng.random(boxed.witness.shape) < 0.5, -1.0, 1.0) * ts for _ in range(20)]
    for x in cands:
        e = np.nan_to_num(nl.continued_errors(d, p[ok], R[ok], x[ok]), nan=0.0)
        assert (e <= boxed.upper[ok]).all()

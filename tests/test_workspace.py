import dataclasses

import numpy as np
import pytest

import hexcert as hc
from hexcert.designs import GoughStewart
from hexcert.flags import BASE_JOINT_CONE, LENGTH_RANGE, PLATFORM_JOINT_CONE
from hexcert.workspace import (
    BELOW_BASE,
    COLLISION,
    SINGULAR,
    WorkspaceOptions,
    pose_flags,
    segment_distances,
    workspace,
)

OPTS = WorkspaceOptions()


def simple_gs(**kw):
    """A small Gough-Stewart platform with only length limits."""
    d = GoughStewart.from_radii(10, 5, 30, 30, 8, 14, None, 0.0)
    return dataclasses.replace(d, **kw)


def test_length_constraint_by_hand():
    d = simple_gs()
    # R = I, p on the axis: every strut has horizontal offset |b - a| and vertical z
    off = np.linalg.norm(d.base_joints[0, :2] - d.platform_joints[0, :2])
    z_ok = np.sqrt(11.0**2 - off**2)
    z_short = np.sqrt(7.9**2 - off**2)
    f = pose_flags(d, np.array([[0, 0, z_ok], [0, 0, z_short]]), np.eye(3), OPTS)
    assert f[0] == 0 and f[1] & LENGTH_RANGE


def test_joint_cone_by_hand():
    d = simple_gs(joint_cone_deg=30.0)
    off = np.linalg.norm(d.base_joints[0, :2] - d.platform_joints[0, :2])
    # strut angle from vertical is atan(off / z): inside 30° above z = off / tan(30°)
    z_in, z_out = off / np.tan(np.radians(29)), off / np.tan(np.radians(31))
    d = dataclasses.replace(d, l_min=0.1, l_max=100.0)
    f = pose_flags(d, np.array([[0, 0, z_in], [0, 0, z_out]]), np.eye(3), OPTS)
    assert f[0] == 0
    assert f[1] & BASE_JOINT_CONE and f[1] & PLATFORM_JOINT_CONE


def test_home_joint_axes_follow_the_struts():
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    base, plat = d.joint_axis_vectors
    w = hc.kinematics.legs(d, p[None], R[None]).w[0]
    assert np.allclose(base, w) and np.allclose(plat, w @ R)
    assert pose_flags(d, p[None], R, OPTS)[0] == 0


def test_below_base_by_hand():
    d = simple_gs(l_min=0.1, l_max=100.0)
    f = pose_flags(d, np.array([[0, 0, 1.0], [0, 0, -1.0]]), np.eye(3), OPTS)
    assert f[0] == 0 and f[1] & BELOW_BASE
    off = pose_flags(d, np.array([[0, 0, -1.0]]), np.eye(3),
                     WorkspaceOptions(above_base=False))
    assert off[0] == 0


def test_segment_distance_by_hand():
    P0, P1 = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    Q0, Q1 = np.array([0.5, -1, 2.0]), np.array([0.5, 1, 2.0])
    assert segment_distances(P0, P1, Q0, Q1) == pytest.approx(2.0)
    assert segment_distances(P0, P1, P0 + [3, 0, 0], P1 + [3, 0, 0]) == pytest.approx(2.0)
    assert segment_distances(P0, P1, P0 + [0, 1, 0], P1 + [0, 1, 0]) == pytest.approx(1.0)


def test_collision_constraint():
    ang = np.radians(np.arange(6) * 60.0)
    b = np.stack([10 * np.cos(ang), 10 * np.sin(ang), np.zeros(6)], 1)
    a = b / 2
    d = GoughStewart(b, a, 0.1, 100.0)
    p = np.array([[0, 0, 10.0]])
    assert pose_flags(d, p, np.eye(3), WorkspaceOptions(strut_diameter=0.5))[0] == 0
    # struts 0 and 3 swapped on the platform: they cross in the plane y = 0 at x = 0
    a_cross = a.copy()
    a_cross[[0, 3]] = a[[3, 0]]
    d = GoughStewart(b, a_cross, 0.1, 100.0)
    assert pose_flags(d, p, np.eye(3), WorkspaceOptions(strut_diameter=0.5))[0] & COLLISION
    assert pose_flags(d, p, np.eye(3), OPTS)[0] == 0  # collision is off by default


def test_singularity_constraint():
    d = hc.designs.load("wang-xu-6-3")
    opts = WorkspaceOptions(max_cond=1e6, above_base=False)
    f = pose_flags(d, np.array([[0, 0, 0.0], [0, 0, 2.0]]), np.eye(3), opts)
    assert f[0] & SINGULAR and not f[1] & SINGULAR


def test_volume_against_monte_carlo():
    d = simple_gs()
    ws = workspace(d, 0.25, 0.0)
    lo, hi = ws.box
    rng = np.random.default_rng(0)
    n = 400_000
    pts = lo + rng.random((n, 3)) * (hi - lo)
    ok = d.inverse_kinematics(pts, np.eye(3)).reachable
    ok &= (pts[:, None, 2] + d.platform_joints[None, :, 2] >= 0).all(axis=1)
    frac = ok.mean()
    box = np.prod(hi - lo)
    mc, sigma = frac * box, np.sqrt(frac * (1 - frac) / n) * box
    assert abs(ws.volume - mc) < 3 * sigma + 0.02 * mc


@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "jelenkovic2004-table3"])
def test_soundness_every_point_every_orientation(name):
    d = hc.designs.load(name)
    ws = workspace(d, 4.0, 20.0, keep_removed=True)
    assert ws.points.shape[0] > 50
    p, R, _, _ = ws.poses()
    ik = d.inverse_kinematics(p, R)  # independent path: IK with its own constraints
    assert ik.reachable.all()
    Ra = np.einsum("nij,kj->nki", R, d.platform_joints)
    assert (p[:, None, 2] + Ra[..., 2] >= 0).all()
    # every removed point violates something at the orientation recorded for it
    k = ws.removed_orientation
    R_rm = hc.rotations.tilt_azimuth(ws.orientations[k, 0], ws.orientations[k, 1])
    flags = np.array([pose_flags(d, ws.removed[i:i + 1], R_rm[i], ws.options)[0]
                      for i in range(0, ws.removed.shape[0], 37)])
    assert (flags != 0).all()
    assert (ws.removed_flags != 0).all()
    # the box is tight and checked: no workspace point on its boundary
    lo, hi = ws.box
    assert (ws.points.min(axis=0) > lo).all() and (ws.points.max(axis=0) < hi).all()


def test_spin_policy_first_feasible_only_adds_points():
    d = hc.designs.load("jelenkovic2004-table1")
    a = workspace(d, 4.0, 25.0)
    b = workspace(d, 4.0, 25.0, spin_policy="first-feasible")
    assert b.volume >= a.volume
    p, R, _, _ = b.poses()
    assert d.inverse_kinematics(p, R).reachable.all()
    assert (b.spins != 0).any()


def test_section_and_convergence():
    d = simple_gs()
    ws = workspace(d, 0.5, 0.0)
    sec = ws.section("x", 0.0)
    assert sec.shape[0] > 0 and np.allclose(sec[:, 0], 0.0)
    v, vf, rel = ws.convergence()
    assert v == ws.volume and vf > 0 and rel < 0.1


def test_empty_workspace_is_a_result():
    d = simple_gs(l_min=1.0, l_max=1.001)
    ws = workspace(d, 0.5, 0.0)
    assert ws.volume == 0 and ws.points.shape == (0, 3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(spacing=0.0), "spacing"),
    (dict(spacing=-1.0), "spacing"),
    (dict(cone_deg=90.0), "cone_deg"),
    (dict(cone_deg=120.0), "cone_deg"),
])
def test_bad_workspace_input(kwargs, match):
    args = dict(design=simple_gs(), spacing=1.0, cone_deg=10.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        workspace(**args)


def test_grid_too_large_says_how_many_points():
    with pytest.raises(ValueError, match=r"needs [\d,]+ points"):
        workspace(hc.designs.load("jelenkovic2004-table1"), 0.05, 10.0, max_poses=10**12)
    with pytest.raises(ValueError, match=r"about [\d,]+ poses .* GiB"):
        workspace(hc.designs.load("jelenkovic2004-table1"), 0.05, 10.0)


def test_unknown_option():
    with pytest.raises(ValueError, match="unknown option"):
        workspace(simple_gs(), 1.0, 0.0, colour="red")

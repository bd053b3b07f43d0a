import numpy as np
import pytest

import hexcert as hc
from hexcert.designs import GoughStewart, Guideway


def test_builtin_names():
    assert hc.designs.names() == ["jelenkovic2004-table1", "jelenkovic2004-table3",
                                  "wang-xu-6-3"]


def test_table1_layout_angles():
    d = hc.designs.load("jelenkovic2004-table1")
    base = np.degrees(np.arctan2(d.base_joints[:, 1], d.base_joints[:, 0])) % 360
    plat = np.degrees(np.arctan2(d.platform_joints[:, 1], d.platform_joints[:, 0])) % 360
    assert np.allclose(base, [345, 15, 105, 135, 225, 255])
    assert np.allclose(plat, [315, 45, 75, 165, 195, 285])
    assert np.allclose(np.linalg.norm(d.base_joints[:, :2], axis=1), 50)
    assert np.allclose(np.linalg.norm(d.platform_joints[:, :2], axis=1), 25)
    assert np.allclose(d.platform_joints[:, 2], -10)  # l_tool below the tool point
    assert (d.l_min, d.l_max, d.joint_cone_deg) == (50, 90, 45)


def test_table3_rails_parallel_in_pairs_on_their_circles():
    g = hc.designs.load("jelenkovic2004-table3")
    L = g.rails / np.linalg.norm(g.rails, axis=1, keepdims=True)
    for k in range(3):
        assert np.allclose(L[2 * k], L[2 * k + 1])
        assert np.isclose(np.linalg.norm(g.rail_start[2 * k] - g.rail_start[2 * k + 1]), 10)
    assert np.allclose(np.linalg.norm(g.rail_start[:, :2], axis=1), 75)
    assert np.allclose(np.linalg.norm(g.rail_end[:, :2], axis=1), 10)
    assert np.allclose(g.rail_end[:, 2] - g.rail_start[:, 2], 45)
    assert g.strut_length == 70


def test_wang_xu_shares_platform_joints():
    d = hc.designs.load("wang-xu-6-3")
    assert d.platform_joint_groups == [[0, 1], [2, 3], [4, 5]]
    assert np.allclose(np.linalg.norm(d.base_joints, axis=1), 2)
    assert np.allclose(np.linalg.norm(d.platform_joints, axis=1), 1)


def test_toml_round_trip(design, tmp_path):
    path = tmp_path / "d.toml"
    design.to_toml(path)
    back = hc.designs.load(path)
    assert type(back) is type(design)
    assert back.name == design.name
    for f in ("platform_joints", "base_joints", "rail_start", "rail_end"):
        if hasattr(design, f):
            assert np.array_equal(getattr(back, f), getattr(design, f))
    p, R = design.nominal_pose()
    assert np.array_equal(back.inverse_kinematics(p, R).actuators,
                          design.inverse_kinematics(p, R).actuators)


def test_designs_are_frozen():
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(AttributeError):
        d.l_min = 1
    with pytest.raises(ValueError):
        d.base_joints[0, 0] = 1.0


GOOD_B = GoughStewart.from_radii(50, 25, 30, 30, 50, 90).base_joints
GOOD_A = GoughStewart.from_radii(50, 25, 30, 30, 50, 90).platform_joints


@pytest.mark.parametrize("kwargs, match", [
    (dict(l_min=90, l_max=50), "l_min"),
    (dict(l_min=50, l_max=50), "l_min"),
    (dict(base_joints=GOOD_B[:5]), r"base_joints: expected shape \(6, 3\)"),
    (dict(base_joints=np.vstack([GOOD_B[:5], GOOD_B[:1]])), "base_joints: joints 0 and 5"),
    (dict(platform_joints=np.full((6, 3), np.nan)), "platform_joints: expected finite"),
    (dict(l_min=-1.0), "l_min"),
    (dict(joint_cone_deg=0.0), "joint_cone_deg"),
    (dict(name=""), "name"),
])
def test_gough_stewart_bad_input(kwargs, match):
    args = dict(base_joints=GOOD_B, platform_joints=GOOD_A, l_min=50, l_max=90)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        GoughStewart(**args)


def test_guideway_bad_input():
    g = hc.designs.load("jelenkovic2004-table3")
    with pytest.raises(ValueError, match="rail_end"):
        Guideway(g.rail_start, g.rail_start, 70, g.platform_joints)
    with pytest.raises(ValueError, match="branch"):
        Guideway(g.rail_start, g.rail_end, 70, g.platform_joints, branch="middle")
    with pytest.raises(ValueError, match="strut_length"):
        Guideway(g.rail_start, g.rail_end, float("inf"), g.platform_joints)
    with pytest.raises(ValueError, match="d"):
        Guideway.from_params(75, 10, 45, 30, 10, 70, 30)  # d/2 above r12


def test_from_radii_bad_input():
    with pytest.raises(ValueError, match="alpha_deg"):
        GoughStewart.from_radii(50, 25, 150, 30, 50, 90)
    with pytest.raises(ValueError, match="r_base"):
        GoughStewart.from_radii(0, 25, 30, 30, 50, 90)


@pytest.mark.parametrize("text, match", [
    ('type = "gough-stewart"\nname = "x"\n[from_radii]\nr_base = 50\n', "missing field 'r_platform'"),
    ('type = "gough-stewart"\nbase_joints = []\n', "missing field|expected shape"),
    ('type = "gough-stewart"\ncolour = "red"\n', "unknown key 'colour'"),
    ('type = "tripod"\n', "field 'type'"),
    ('type = "guideway"\n[from_params]\nr11 = 75\nwheels = 3\n', "unknown key 'wheels'"),
    ('this is = not toml = at all', "not a valid TOML"),
])
def test_design_file_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        hc.designs.load(path)


def test_unknown_design_lists_known_ones():
    with pytest.raises(ValueError, match="jelenkovic2004-table1"):
        hc.designs.load("no-such-design")

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import hexcert as hc
from hexcert.rotations import cone_orientations, rot_x, rot_y, rot_z, skew, tilt_azimuth

vec3 = arrays(float, 3, elements=st.floats(-3.0, 3.0))


def test_euler_zyx_matches_wang_xu_eq_14():
    # Wang & Xu eq. (14): the printed matrix is Rz(pi/3) Ry(pi/4) Rx(pi/6).
    printed = np.array([[0.35355, -0.57322, 0.73920],
                        [0.61237, 0.73920, 0.28033],
                        [-0.70711, 0.35355, 0.61237]])
    R = hc.euler_zyx(np.pi / 3, np.pi / 4, np.pi / 6)
    assert np.abs(R - printed).max() < 6e-6


def test_euler_zyx_is_rz_ry_rx():
    z, y, x = 0.3, -0.7, 1.1
    assert np.allclose(hc.euler_zyx(z, y, x), rot_z(z) @ rot_y(y) @ rot_x(x), atol=1e-15)


@given(vec3)
def test_exp_log_round_trip(w):
    if np.linalg.norm(w) >= np.pi - 1e-6:
        w = w / np.linalg.norm(w) * (np.pi - 1e-3)
    R = hc.exp_so3(w)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(hc.log_so3(R), w, atol=1e-9)


def test_exp_small_angle_and_pi():
    w = np.array([1e-10, -2e-10, 3e-10])
    assert np.allclose(hc.exp_so3(w), np.eye(3) + skew(w), atol=1e-18)
    R = hc.exp_so3([0.0, np.pi, 0.0])
    assert np.allclose(np.abs(hc.log_so3(R)), [0, np.pi, 0], atol=1e-7)


def test_exp_batched_equals_single():
    rng = np.random.default_rng(3)
    W = rng.normal(size=(20, 3))
    batch = hc.exp_so3(W)
    for k in range(20):
        assert np.allclose(batch[k], hc.exp_so3(W[k]), atol=1e-15)


@given(st.floats(0, 1.5), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_tool_axis_is_the_z_column(tilt, azimuth, spin):
    R = tilt_azimuth(tilt, azimuth, spin)
    axis = [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]
    assert np.allclose(R[:, 2], axis, atol=1e-12)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_spin_zero_of_vertical_axis_is_identity():
    assert np.allclose(hc.from_tool_axis([0, 0, 1]), np.eye(3))


def test_cone_orientations_layout():
    c = cone_orientations(30, rings=2, azimuths=8)
    assert c.shape == (17, 2)
    assert c[0].tolist() == [0.0, 0.0]
    assert np.isclose(c[:, 0].max(), np.radians(30))


@pytest.mark.parametrize("bad", [90, 120, -1, float("nan")])
def test_cone_rejects_bad_angles(bad):
    with pytest.raises(ValueError, match="cone_deg"):
        cone_orientations(bad)


def test_tool_axis_rejects_downward_and_zero():
    with pytest.raises(ValueError, match="axis"):
        hc.from_tool_axis([0, 0, -1])
    with pytest.raises(ValueError, match="axis"):
        hc.from_tool_axis([0, 0, 0])

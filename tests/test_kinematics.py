import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import hexcert as hc
from hexcert.flags import LENGTH_RANGE, NO_REAL_ROOT, SLIDER_RANGE

from .conftest import DESIGNS, random_poses

# Wang & Xu, section IV: target pose and printed rod lengths.
WX_P = np.array([2.0, 3.0, 1.0])
WX_R = hc.euler_zyx(np.pi / 3, np.pi / 4, np.pi / 6)
WX_PRINTED = np.array([3.94061, 2.45341, 3.19765, 4.78923, 5.39856, 4.34000])


def test_wang_xu_home_lengths():
    d = hc.designs.load("wang-xu-6-3")
    ik = d.inverse_kinematics([0, 0, 2], np.eye(3))
    assert np.allclose(ik.actuators, 2.35285, atol=5e-6)  # printed with five decimals
    assert ik.reachable


def test_wang_xu_target_lengths_agree_where_the_paper_is_consistent():
    # Rods 1 and 6 agree with the printed values; rods 2-5 do not (studies/wang_xu_6_3).
    d = hc.designs.load("wang-xu-6-3")
    q = d.inverse_kinematics(WX_P, WX_R).actuators
    assert abs(q[0] - WX_PRINTED[0]) < 5e-6
    assert abs(q[5] - WX_PRINTED[5]) < 3e-5
    assert np.all(np.abs(q[1:5] - WX_PRINTED[1:5]) > 4e-4)


def test_wang_xu_newton_from_home_reaches_the_target():
    d = hc.designs.load("wang-xu-6-3")
    q = d.inverse_kinematics(WX_P, WX_R).actuators
    fk = d.forward_kinematics(q, initial=([0, 0, 2], np.eye(3)))
    assert fk.converged and fk.iterations <= 10 and fk.residual < 1e-12
    assert np.allclose(fk.position, WX_P, atol=1e-11)
    assert np.allclose(fk.rotation, WX_R, atol=1e-11)


@pytest.mark.parametrize("tau", [0.01, 0.001])
def test_wang_xu_incremental_accuracy_scales_with_tau(tau):
    d = hc.designs.load("wang-xu-6-3")
    q = d.inverse_kinematics(WX_P, WX_R).actuators
    fk = d.forward_kinematics(q, initial=([0, 0, 2], np.eye(3)), method="incremental", tau=tau)
    # eq. (15): n_min = max |L_i - L_i0| / tau increments
    assert fk.iterations == int(np.ceil(np.max(np.abs(q - 2.35285)) / tau - 1e-6))
    err = np.abs(fk.position - WX_P).max()
    assert 0.1 * tau < err < 20 * tau


@pytest.mark.parametrize("name", DESIGNS)
def test_fk_of_ik_round_trip(name):
    d = hc.designs.load(name)
    rng = np.random.default_rng(11)
    p, R = random_poses(d, 3000, rng)
    p, R = p[:1000], R[:1000]
    assert p.shape[0] == 1000
    q = d.inverse_kinematics(p, R).actuators
    fk = d.forward_kinematics(q)  # from the design's nominal pose
    assert fk.converged.mean() >= 0.99
    ok = fk.converged
    err = np.maximum(np.abs(fk.position[ok] - p[ok]).max(axis=1),
                     np.abs(fk.rotation[ok] - R[ok]).max(axis=(1, 2)) * d.size)
    assert err.max() < 1e-9


@pytest.mark.parametrize("name", DESIGNS)
def test_batched_equals_single(name):
    d = hc.designs.load(name)
    p, R = random_poses(d, 30, np.random.default_rng(2))
    ik = d.inverse_kinematics(p, R)
    J = d.jacobian(p, R)
    fk = d.forward_kinematics(ik.actuators)
    for k in range(p.shape[0]):
        one = d.inverse_kinematics(p[k], R[k])
        assert np.array_equal(one.actuators, ik.actuators[k])
        assert one.reachable == ik.reachable[k]
        assert np.allclose(d.jacobian(p[k], R[k]), J[k], atol=1e-15)
        f1 = d.forward_kinematics(ik.actuators[k])
        assert np.allclose(f1.position, fk.position[k], atol=1e-12)


@pytest.mark.parametrize("name", DESIGNS)
def test_jacobian_against_finite_differences(name):
    d = hc.designs.load(name)
    p, R = random_poses(d, 5, np.random.default_rng(4))
    h = 1e-6 * d.size
    from hexcert.kinematics import legs
    for k in range(p.shape[0]):
        lg = legs(d, p[k:k + 1], R[k:k + 1])
        J = lg.J[0]
        S = d.actuator_scale(lg.w, lg.B)[0]
        num = np.zeros((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            pp = p[k] + e[:3]
            RR = hc.exp_so3(e[3:] / d.size * d.size) @ R[k]
            pm = p[k] - e[:3]
            Rm = hc.exp_so3(-e[3:]) @ R[k]
            qp = d.inverse_kinematics(pp, RR).actuators
            qm = d.inverse_kinematics(pm, Rm).actuators
            num[:, j] = (qp - qm) / (2 * h)
        assert np.allclose(S[:, None] * J, num, rtol=1e-5, atol=1e-7)


def test_unreachable_poses_are_masked_with_reasons():
    d = hc.designs.load("jelenkovic2004-table1")
    ik = d.inverse_kinematics([[0, 0, 200.0], [0, 0, 72.0]], np.eye(3))
    assert ik.reachable.tolist() == [False, True]
    assert ik.flags[0] & LENGTH_RANGE
    assert "length outside" in ik.reasons[0] and ik.reasons[1] == ""
    g = hc.designs.load("jelenkovic2004-table3")
    ik = g.inverse_kinematics([[0, 0, 400.0], [0, 0, 20.0]], np.eye(3))
    assert ik.flags[0] & NO_REAL_ROOT and np.isnan(ik.actuators[0]).all()
    assert ik.flags[1] & SLIDER_RANGE and not ik.reachable[1]


def test_guideway_branches_both_close_the_loop():
    g = hc.designs.load("jelenkovic2004-table3")
    p, R = g.nominal_pose()
    lo = g.inverse_kinematics(p, R).actuators
    hi = hc.inverse_kinematics(g, p, R, branch="high").actuators
    assert np.all(lo < hi)
    A = p + g.platform_joints @ R.T
    for s in (lo, hi):
        B = g.rail_start + s[:, None] * g.rails
        assert np.allclose(np.linalg.norm(A - B, axis=1), g.strut_length, atol=1e-10)


def test_fk_reports_non_convergence_for_impossible_lengths():
    d = hc.designs.load("jelenkovic2004-table1")
    fk = d.forward_kinematics([[1.0] * 6, [1.0, 1, 1, 1, 1, 200]])  # no pose has them
    assert not fk.converged.any()
    assert np.isfinite(fk.residual).all()


def test_fk_at_singular_start_does_not_raise():
    d = hc.designs.load("wang-xu-6-3")
    # a planar 6-3 platform in the base plane is singular
    fk = d.forward_kinematics(d.inverse_kinematics([0, 0, 1.0], np.eye(3)).actuators,
                              initial=([0, 0, 0.0], np.eye(3)))
    assert fk.converged in (True, False)


@pytest.mark.parametrize("p, R, match", [
    (np.zeros(4), np.eye(3), "positions"),
    (np.zeros(3), np.eye(4), "rotations"),
    ([np.nan, 0, 0], np.eye(3), "positions: expected finite"),
    (np.zeros(3), np.diag([1, 1, 1.1]), "orthonormal"),
    (np.zeros(3), np.diag([1, 1, -1.0]), "det"),
    (np.zeros((2, 3)), np.stack([np.eye(3)] * 3), "batch size"),
])
def test_bad_poses(p, R, match):
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(ValueError, match=match):
        d.inverse_kinematics(p, R)


def test_bad_fk_input():
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(ValueError, match="actuators"):
        d.forward_kinematics(np.ones(5))
    with pytest.raises(ValueError, match="actuators"):
        d.forward_kinematics([np.inf] * 6)
    with pytest.raises(ValueError, match="method"):
        d.forward_kinematics(np.full(6, 70.0), method="magic")
    with pytest.raises(ValueError, match="initial"):
        d.forward_kinematics(np.full(6, 70.0), initial=np.zeros(3))


@pytest.mark.parametrize("name", DESIGNS)
@given(offset=st.tuples(*[st.floats(-0.06, 0.06)] * 3),
       angles=st.tuples(*[st.floats(-0.25, 0.25)] * 3))
def test_round_trip_property(name, offset, angles):
    """FK∘IK is the identity for every reachable pose near the design's nominal pose."""
    d = hc.designs.load(name)
    p0, _ = d.nominal_pose()
    p = p0 + np.array(offset) * d.size
    R = hc.euler_zyx(*angles)
    ik = d.inverse_kinematics(p, R)
    if not ik.reachable:
        return
    fk = d.forward_kinematics(ik.actuators)
    assert fk.converged
    assert np.allclose(fk.position, p, atol=1e-9 * d.size)
    assert np.allclose(fk.rotation, R, atol=1e-9)

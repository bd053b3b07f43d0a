import numpy as np
import pytest

import hexcert as hc
from hexcert.errors import error_matrices, reduced_error_matrices
from hexcert.perturb import true_error
from hexcert.poses import certify_poses
from hexcert.sources import error_sources

from .conftest import DESIGNS, random_poses

TOL = hc.Tolerances.uniform(0.01)


@pytest.mark.parametrize("name, n", [("jelenkovic2004-table1", 78),
                                     ("jelenkovic2004-table3", 66), ("wang-xu-6-3", 60)])
def test_variable_counts_and_labels(name, n):
    d = hc.designs.load(name)
    p, R = d.nominal_pose()
    P = hc.error_problem(d, p, R, TOL)
    assert P.n == n and P.G.shape == (3, n) and len(set(P.labels)) == n
    assert np.allclose(P.A, P.G.T @ P.G)
    assert "dq[0]" in P.labels and "da[0].x" in P.labels
    if name == "wang-xu-6-3":
        assert "da[2].z" in P.labels and "da[3].x" not in P.labels


@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_first_order_model_against_nonlinear_truth(name, target):
    """Move the real parts by a small x, solve the exact FK with the nominal actuators, and
    compare the pose error with G x: the difference is second order."""
    d = hc.designs.load(name)
    rng = np.random.default_rng(21)
    p, R = random_poses(d, 20, rng)
    for k in range(3):
        P = hc.error_problem(d, p[k], R[k], hc.Tolerances.uniform(1.0), target)
        x0 = rng.uniform(-1, 1, P.n) * d.size
        rel = []
        for scale in (1e-5, 1e-6):
            x = x0 * scale
            e = true_error(d, p[k], R[k], x, target)
            rel.append(np.linalg.norm(e - P.G @ x) / np.linalg.norm(P.G @ x))
        assert rel[1] < 1e-4
        assert rel[1] < 0.2 * rel[0]  # shrinks with the perturbation: first order is right


@pytest.mark.parametrize("name", DESIGNS)
def test_each_source_sign_against_nonlinear_truth(name):
    d = hc.designs.load(name)
    p, R = random_poses(d, 5, np.random.default_rng(1))
    P = hc.error_problem(d, p[0], R[0], hc.Tolerances.uniform(1.0))
    h = 1e-6 * d.size
    for j in range(P.n):
        x = np.zeros(P.n)
        x[j] = h
        e = true_error(d, p[0], R[0], x)
        lin = P.G[:, j] * h
        assert np.linalg.norm(e - lin) <= 1e-4 * np.linalg.norm(lin) + 1e-12 * h, P.labels[j]


@pytest.mark.parametrize("name", DESIGNS)
def test_structural_reduction_equals_presolve(name):
    d = hc.designs.load(name)
    p, R = random_poses(d, 40, np.random.default_rng(5))
    pc = certify_poses(d, p, R, TOL)
    for k in range(0, p.shape[0], 7):
        P = hc.error_problem(d, p[k], R[k], TOL)
        c = hc.certify(P)
        assert c.status == "exact"
        assert pc.lower[k] == pytest.approx(c.lower, rel=1e-12)
        assert pc.upper[k] == pytest.approx(c.upper, rel=1e-12)
        assert P.value(pc.witness[k]) == pytest.approx(pc.lower[k], rel=1e-12)
        assert P.is_corner(pc.witness[k])
    red = reduced_error_matrices(d, p, R, TOL)
    assert red.G.shape[2] == (6 if name != "wang-xu-6-3" else 15)


def test_exact_beats_relaxation_and_matches_brute_force_on_reduced():
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    P = hc.error_problem(d, p + [3, -2, 1], hc.euler_zyx(0.1, 0.2, -0.1), TOL)
    a, r = hc.certify(P, "auto"), hc.certify(P, "relaxation")
    assert a.status == "exact" and a.n_reduced == 6
    assert r.lower <= a.upper * (1 + 1e-12) and r.upper >= a.lower
    from .boxqp_cases import brute_force
    red = hc.presolve(P)
    truth, _ = brute_force(red.problem)
    assert a.lower == pytest.approx(truth, rel=1e-12)


def test_orientation_target():
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    c = hc.certify(hc.error_problem(d, p, R, TOL, target="orientation"))
    assert c.status == "exact" and 0 < c.lower < 0.01


def test_singular_pose_is_unbounded_not_nan():
    d = hc.designs.load("wang-xu-6-3")
    # the planar 6-3 platform lying in the base plane: every strut horizontal
    P = hc.error_problem(d, [0, 0, 0.0], np.eye(3), TOL)
    c = hc.certify(P)
    assert c.status == "singular" and c.upper == np.inf and not np.isnan(c.lower)
    pc = certify_poses(d, [[0, 0, 0.0], [0, 0, 2.0]], np.eye(3), TOL)
    assert pc.status.tolist() == ["singular", "exact"] and pc.upper[0] == np.inf


def test_near_singular_pose_keeps_a_large_bound_and_reports_cond():
    d = hc.designs.load("wang-xu-6-3")
    c = hc.certify(hc.error_problem(d, [0, 0, 1e-4], np.eye(3), TOL))
    assert c.status == "exact" and c.cond > 1e3 and np.isfinite(c.upper)
    far = hc.certify(hc.error_problem(d, [0, 0, 2.0], np.eye(3), TOL))
    assert c.upper > 10 * far.upper


def test_bound_is_linear_in_the_tolerance(design):
    p, R = design.nominal_pose()
    a = hc.certify(hc.error_problem(design, p, R, hc.Tolerances.uniform(0.01)))
    b = hc.certify(hc.error_problem(design, p, R, hc.Tolerances.uniform(0.03)))
    assert b.lower == pytest.approx(3 * a.lower, rel=1e-12)


def test_only_strut_errors_reduce_to_jacobian_inverse():
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    P = hc.error_problem(d, p, R, hc.Tolerances(strut_length=0.01))
    Jinv = np.linalg.inv(d.jacobian(p, R))
    assert np.allclose(P.G[:, :6], Jinv[:3])
    c = hc.certify(P)
    from .boxqp_cases import brute_force
    truth, _ = brute_force(hc.BoxQP(Jinv[:3], np.full(6, 0.01)))
    assert c.lower == pytest.approx(truth, rel=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(strut_length=-0.01), "strut_length: expected non-negative"),
    (dict(base_joint=np.ones(5)), "base_joint: expected a scalar"),
    (dict(slider=np.ones((6, 3))), "slider: expected a scalar or shape"),
    (dict(platform_joint=np.nan), "platform_joint: expected finite"),
])
def test_bad_tolerances(kwargs, match):
    with pytest.raises(ValueError, match=match):
        hc.Tolerances(**kwargs)


def test_tolerance_shapes():
    t = hc.Tolerances(base_joint=[0.1, 0.2, 0.3], platform_joint=np.arange(6.0))
    assert t.base_joint.shape == (6, 3) and np.allclose(t.base_joint[4], [0.1, 0.2, 0.3])
    assert np.allclose(t.platform_joint[:, 1], np.arange(6.0))


def test_bad_target_and_pose():
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = d.nominal_pose()
    with pytest.raises(ValueError, match="target"):
        hc.error_problem(d, p, R, TOL, target="velocity")
    with pytest.raises(ValueError, match="position"):
        hc.error_problem(d, p[:2], R, TOL)
    with pytest.raises(TypeError, match="tolerances"):
        hc.error_problem(d, p, R, 0.01)


def test_error_sources_order():
    d = hc.designs.load("jelenkovic2004-table3")
    labels = [s.label for s in error_sources(d)]
    assert labels[:12] == [f"dq[{i}]" for i in range(6)] + [f"ds[{i}]" for i in range(6)]
    assert not any(lab.startswith("db") for lab in labels)
    em = error_matrices(d, *d.nominal_pose(), TOL)
    assert em.G.shape == (1, 3, 66)


def test_unassembled_pose_is_refused_or_marked():
    g = hc.designs.load("jelenkovic2004-table3")
    with pytest.raises(ValueError, match="cannot be assembled"):
        hc.error_problem(g, [0, 0, 400.0], np.eye(3), TOL)
    pc = certify_poses(g, [[0, 0, 400.0], list(g.nominal_pose()[0])], np.eye(3), TOL)
    assert pc.status.tolist() == ["unreachable", "exact"] and pc.upper[0] == np.inf
    rel = certify_poses(g, [[0, 0, 400.0]], np.eye(3), TOL, method="relaxation")
    assert rel.status.tolist() == ["unreachable"]


def test_solve_error_bounds_the_effect_of_an_inexact_inverse():
    """A deliberately perturbed J⁻¹ stays within the bound that solve_error gives for it."""
    from hexcert.errors import loop_matrix, solve_error, source_widths
    from hexcert.kinematics import legs

    d = hc.designs.load("jelenkovic2004-table1")
    p, R = random_poses(d, 20, np.random.default_rng(8))
    lg = legs(d, p, R)
    K = loop_matrix(d, lg.w, R)
    t = source_widths(d, TOL)
    exact_inv = np.linalg.inv(lg.J)
    rng = np.random.default_rng(9)
    bad = exact_inv * (1 + 1e-7 * rng.standard_normal(exact_inv.shape))
    pad = solve_error(lg.J, bad, K, t, slice(0, 3))
    for k in range(p.shape[0]):
        for _ in range(50):
            x = t * rng.choice([-1.0, 1.0], t.size)
            diff = abs(np.linalg.norm(bad[k, :3] @ K[k] @ x)
                       - np.linalg.norm(exact_inv[k, :3] @ K[k] @ x))
            assert diff <= pad[k]
    assert np.all(pad < 1e-4)  # and it is not vacuous


@pytest.mark.parametrize("name", DESIGNS)
def test_batched_equals_single_with_random_per_coordinate_tolerances(name):
    d = hc.designs.load(name)
    rng = np.random.default_rng(31)
    tol = hc.Tolerances(strut_length=rng.uniform(0, 0.02, 6), slider=rng.uniform(0, 0.02, 6),
                        base_joint=rng.uniform(0, 0.02, (6, 3)),
                        base_joint_centre=rng.uniform(0, 0.02, (6, 3)),
                        platform_joint=rng.uniform(0, 0.02, (6, 3)),
                        platform_joint_centre=rng.uniform(0, 0.02, (6, 3)))
    p, R = random_poses(d, 30, rng)
    pc = certify_poses(d, p, R, tol)
    for k in range(p.shape[0]):
        c = hc.certify(hc.error_problem(d, p[k], R[k], tol))
        assert pc.upper[k] == pytest.approx(c.upper, rel=1e-12)
        assert pc.lower[k] == pytest.approx(c.lower, rel=1e-12)

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import hexcert as hc
from hexcert.bounds import exact, relaxation
from hexcert.bounds.corners import coordinate_search, corner_search
from hexcert.bounds.relaxation import certified_bound, cheap_bound

from .boxqp_cases import brute_force, random_boxqp

REL = 1e-12


def check_certificate(problem, cert, truth, exact_expected):
    assert cert.witness is not None and problem.is_corner(cert.witness)
    assert cert.lower == pytest.approx(problem.value(cert.witness), rel=1e-14, abs=1e-300)
    assert cert.lower <= truth * (1 + REL) + 1e-300
    assert cert.upper >= truth * (1 - 1e-15)
    assert cert.gap >= -1e-15 * max(truth, 1e-300)
    if exact_expected:
        assert abs(cert.lower - truth) <= REL * truth
        assert cert.status == "exact"


@pytest.mark.parametrize("seed", range(4))
def test_auto_and_exact_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    for _ in range(500):
        P = random_boxqp(rng, m_max=12, rank=int(rng.choice([1, 2, 3])))
        truth, _ = brute_force(P)
        for method in ("auto", "exact"):
            check_certificate(P, hc.certify(P, method), truth, exact_expected=True)


def test_rank_six_exact_by_enumeration():
    rng = np.random.default_rng(7)
    for _ in range(200):
        P = random_boxqp(rng, m_max=12, rank=6)
        truth, _ = brute_force(P)
        check_certificate(P, hc.certify(P, "auto"), truth, exact_expected=True)


def test_zonotope_up_to_sixteen_variables():
    rng = np.random.default_rng(8)
    for _ in range(40):
        G = rng.normal(size=(3, 16))
        P = hc.BoxQP(G, 10.0 ** rng.uniform(-2, 2, 16))
        truth, _ = brute_force(P)
        c = hc.certify(P, "exact")
        assert c.method == "exact-zonotope"
        check_certificate(P, c, truth, exact_expected=True)


def test_zonotope_with_many_coplanar_columns():
    # ties: five columns in one plane, as for a shared platform joint of a 6-3 design
    rng = np.random.default_rng(9)
    for _ in range(50):
        plane = rng.normal(size=(3, 2))
        G = np.concatenate([plane @ rng.normal(size=(2, 5)), rng.normal(size=(3, 7))], axis=1)
        P = hc.BoxQP(G, rng.uniform(0.1, 2, 12))
        truth, _ = brute_force(P)
        val, _, _ = exact.zonotope_max(P.G * P.t)
        assert np.sqrt(val) == pytest.approx(truth, rel=REL)
        check_certificate(P, hc.certify(P, "exact"), truth, exact_expected=True)


@pytest.mark.parametrize("seed", range(2))
def test_relaxation_brackets_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(150):
        P = random_boxqp(rng, m_max=10)
        truth, _ = brute_force(P)
        c = hc.certify(P, "relaxation")
        check_certificate(P, c, truth, exact_expected=False)
        assert c.status in ("exact", "certified")
        assert c.upper <= truth * 1.6  # the Shor bound is within pi/2 of the square


def test_relaxation_lower_bound_usually_optimal():
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(100):
        P = random_boxqp(rng, m_max=12, rank=3)
        truth, _ = brute_force(P)
        hits += hc.certify(P, "relaxation").lower >= truth * (1 - 1e-12)
    assert hits >= 95


@given(st.integers(0, 10**6))
def test_certified_bound_holds_for_any_positive_weights(seed):
    rng = np.random.default_rng(seed)
    P = random_boxqp(rng, m_max=10)
    truth, _ = brute_force(P)
    Gh = P.G * P.t
    u = 10.0 ** rng.uniform(-4, 4, P.n)
    assert certified_bound(Gh, u) >= truth * (1 - 1e-15)
    assert cheap_bound(Gh) >= truth * (1 - 1e-15)


@given(st.integers(0, 10**6), st.floats(1e-3, 1e3))
def test_linear_in_a_common_tolerance_scale(seed, scale):
    rng = np.random.default_rng(seed)
    P = random_boxqp(rng, m_max=10, rank=3)
    a = hc.certify(P)
    b = hc.certify(hc.BoxQP(P.G, P.t * scale))
    assert b.lower == pytest.approx(a.lower * scale, rel=1e-12)
    assert b.upper == pytest.approx(a.upper * scale, rel=1e-12)


@given(st.integers(0, 10**6), st.floats(1.0, 10.0))
def test_monotone_in_every_tolerance(seed, factor):
    rng = np.random.default_rng(seed)
    P = random_boxqp(rng, m_max=10, rank=3)
    j = int(rng.integers(P.n))
    t = P.t.copy()
    t[j] *= factor
    assert hc.certify(hc.BoxQP(P.G, t)).lower >= hc.certify(P).lower * (1 - 1e-12)


@given(st.integers(0, 10**6))
def test_invariant_under_presolve(seed):
    rng = np.random.default_rng(seed)
    P = random_boxqp(rng, m_max=12, rank=3)
    red = hc.presolve(P)
    a, b = hc.certify(P), hc.certify(red.problem)
    assert b.lower == pytest.approx(a.lower, rel=1e-12)
    assert red.n_after <= red.n_before
    x = red.expand(b.witness)
    assert P.is_corner(x) and P.value(x) == pytest.approx(a.lower, rel=1e-12)


def test_presolve_merges_parallel_and_drops_zero_columns():
    g = np.array([1.0, 2.0, 2.0])
    G = np.stack([g, -3 * g, np.zeros(3), [0.0, 1, 0]], axis=1)
    red = hc.presolve(hc.BoxQP(G, [1.0, 2.0, 5.0, 1.0]))
    assert red.n_after == 2
    assert sorted(red.problem.t.tolist()) == pytest.approx([1.0, 7 * np.linalg.norm(g)])
    assert red.widening < 1e-15


def test_single_variable():
    P = hc.BoxQP([[3.0], [4.0], [0.0]], [2.0])
    for method in ("auto", "exact", "relaxation"):
        c = hc.certify(P, method)
        assert c.lower == pytest.approx(10.0) and c.upper == pytest.approx(10.0, rel=1e-8)


def test_all_zero_problem():
    c = hc.certify(hc.BoxQP(np.zeros((3, 4)), np.ones(4)))
    assert c.lower == 0 and c.upper == 0 and c.status == "exact"


def test_from_matrix_matches_factor():
    rng = np.random.default_rng(1)
    G = rng.normal(size=(3, 8))
    t = rng.uniform(0.5, 2, 8)
    a = hc.certify(hc.BoxQP(G, t))
    Pm = hc.BoxQP.from_matrix(G.T @ G, t)
    b = hc.certify(Pm)
    truth, _ = brute_force(Pm)
    assert b.lower == pytest.approx(a.lower, rel=1e-10)
    assert b.lower <= truth * (1 + 1e-12) and b.upper >= truth
    assert np.allclose(Pm.A, G.T @ G)


def test_from_matrix_rejects_non_psd_and_asymmetric():
    with pytest.raises(ValueError, match="positive semidefinite"):
        hc.BoxQP.from_matrix(np.diag([1.0, -1.0]), [1, 1])
    with pytest.raises(ValueError, match="symmetric"):
        hc.BoxQP.from_matrix([[1.0, 2.0], [0.0, 1.0]], [1, 1])
    with pytest.raises(ValueError, match="square"):
        hc.BoxQP.from_matrix(np.ones((2, 3)), [1, 1])


@pytest.mark.parametrize("G, t, match", [
    (np.eye(3), [1, 1, -1], "non-negative"),
    (np.eye(3), [1, np.nan, 1], "t: expected finite"),
    (np.eye(3), [1, np.inf, 1], "t: expected finite"),
    ([[1, np.nan, 0]], [1, 1, 1], "G: expected finite"),
    (np.eye(3), [1, 1], "G, t"),
    (np.ones(3), [1, 1, 1], "G: expected a 2-D"),
])
def test_bad_boxqp(G, t, match):
    with pytest.raises(ValueError, match=match):
        hc.BoxQP(G, t)


def test_bad_method_and_labels():
    with pytest.raises(ValueError, match="labels"):
        hc.BoxQP(np.eye(2), [1, 1], labels=["a"])
    with pytest.raises(ValueError, match="method"):
        hc.certify(hc.BoxQP(np.eye(2), [1, 1]), "guess")
    rng = np.random.default_rng(0)
    big = hc.BoxQP(rng.normal(size=(6, 30)), np.ones(30))
    with pytest.raises(ValueError, match="exact"):
        hc.certify(big, "exact")


def test_solver_failure_falls_back_to_a_valid_bound(monkeypatch):
    import cvxpy as cp

    def broken(self, *args, **kwargs):
        raise cp.SolverError("simulated failure")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    rng = np.random.default_rng(3)
    P = hc.BoxQP(rng.normal(size=(6, 20)), np.ones(20))
    c = hc.certify(P, "auto")
    assert c.status == "fallback" and c.upper >= c.lower
    assert c.upper >= hc.certify(hc.BoxQP(P.G, P.t), "relaxation").lower
    assert "error" in c.solver_status


def test_relaxation_on_large_rank_six_problem_is_sound():
    rng = np.random.default_rng(4)
    P = hc.BoxQP(rng.normal(size=(6, 40)), rng.uniform(0.5, 1.5, 40))
    c = hc.certify(P)
    assert c.method == "relaxation" and c.status == "certified"
    assert c.lower <= c.upper and c.relative_gap < 0.2


def test_coordinate_search_is_a_local_optimum():
    rng = np.random.default_rng(2)
    Gh = rng.normal(size=(3, 12))
    val, s = coordinate_search(Gh)
    for j in range(12):
        s2 = s.copy()
        s2[j] = -s2[j]
        assert np.linalg.norm(Gh @ s2) ** 2 <= val * (1 + 1e-12)
    best, _, _ = corner_search(Gh)
    assert best >= val


def test_enumeration_and_zonotope_agree_batched():
    rng = np.random.default_rng(6)
    Gh = rng.normal(size=(200, 3, 12))
    a, _ = exact.enumerate_max(Gh)
    b, s, needs = exact.zonotope_max_batch(Gh)
    assert np.allclose(a, b, rtol=1e-13)
    assert not needs.any()
    assert np.allclose(np.linalg.norm(np.einsum("nrk,nk->nr", Gh, s), axis=1) ** 2, a)


def test_relaxation_compiles_once_per_size():
    rng = np.random.default_rng(0)
    relaxation.sdp_bound(rng.normal(size=(3, 9)))
    n = len(relaxation._CACHE)
    relaxation.sdp_bound(rng.normal(size=(3, 9)))
    assert len(relaxation._CACHE) == n

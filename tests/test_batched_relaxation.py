"""The batched SDP bound and corner search against Clarabel, brute force and their single-pose
forms, on random problems and on the built-in hexapods."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert.bounds import exact
from hexcert.bounds.corners import corner_search_batch
from hexcert.bounds.relaxation import (
    certified_bound,
    certified_bound_batch,
    cheap_bound,
    cheap_bound_batch,
    sdp_bound,
    sdp_bound_batch,
)
from hexcert.errors import reduced_error_matrices

from .boxqp_cases import exact_max
from .conftest import DESIGNS, random_poses

TOL = hc.Tolerances.uniform(0.01)



def real_instances(n_per_design=40, seed=0):
    rng = np.random.default_rng(seed)
    out = {}
    for name in DESIGNS:
        d = hc.designs.load(name)
        p, R = random_poses(d, n_per_design, rng)
        red = reduced_error_matrices(d, p, R, TOL)
        out[name] = red.G * red.t[:, None, :]
    return out


REAL = real_instances()


def _check_against_clarabel(Gh, rtol=1e-6, two_sided=True):
    """Never looser than Clarabel by ``rtol``; its own dual bound consistent with Clarabel's
    certified value; and (``two_sided``) not below it by ``rtol`` either."""
    res = sdp_bound_batch(Gh)
    ref = np.array([sdp_bound(g).upper for g in Gh])
    assert np.all(res.status == "certified")
    assert np.all(res.converged)
    assert np.all(res.upper <= ref * (1 + rtol))
    assert np.all(res.upper * np.sqrt(1 - res.relative_gap) <= ref * (1 + 1e-12))
    if two_sided:
        np.testing.assert_allclose(res.upper, ref, rtol=rtol)
    return res


@pytest.mark.parametrize("name", DESIGNS)
def test_matches_clarabel_on_hexapods(name):
    Gh = REAL[name]
    res = _check_against_clarabel(Gh)
    val, _, pad = exact_max(Gh)
    assert np.all(res.upper >= np.sqrt(val) - pad)


def test_matches_clarabel_on_random_problems():
    rng = np.random.default_rng(1)
    _check_against_clarabel(rng.normal(size=(40, 3, 12)))
    # widths over six decades: Clarabel is then up to ~1e-6 looser than the batched bound
    Gh = rng.normal(size=(40, 3, 12)) * 10.0 ** rng.uniform(-6, 0, size=(40, 1, 12))
    _check_against_clarabel(Gh, two_sided=False)


def test_certificate_recomputed_pose_by_pose():
    Gh = np.concatenate([REAL["wang-xu-6-3"], np.random.default_rng(2).normal(size=(20, 3, 15))])
    res = sdp_bound_batch(Gh)
    for i, g in enumerate(Gh):
        keep = res.u[i] > 0
        norms = np.linalg.norm(g, axis=0)
        tiny = norms[~keep].sum() * (1 + 4 * (g.shape[1] + 3) * np.finfo(float).eps)
        one = min(certified_bound(g[:, keep], res.u[i, keep]) + tiny, cheap_bound(g))
        assert res.upper[i] == pytest.approx(one, rel=1e-13)
    np.testing.assert_allclose(certified_bound_batch(Gh, np.where(res.u > 0, res.u, 1.0)),
                               [certified_bound(g, np.where(u > 0, u, 1.0))
                                for g, u in zip(Gh, res.u)], rtol=1e-13)
    np.testing.assert_allclose(cheap_bound_batch(Gh), [cheap_bound(g) for g in Gh], rtol=1e-13)


def test_Y_is_psd_with_trace_near_the_bound():
    Gh = REAL["jelenkovic2004-table1"]
    res = sdp_bound_batch(Gh)
    assert np.all(np.linalg.eigvalsh(res.Y)[:, 0] >= -1e-12 * np.trace(res.Y, axis1=1, axis2=2))
    np.testing.assert_allclose(np.trace(res.Y, axis1=1, axis2=2), res.upper**2, rtol=1e-6)


@st.composite
def problems(draw):
    """Ĝ with zero columns, parallel columns, widths over six decades, rank 1 to 3."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    m = draw(st.integers(1, 10))
    rank = draw(st.integers(1, 3))
    G = rng.normal(size=(3, rank)) @ rng.normal(size=(rank, m))
    t = 10.0 ** rng.uniform(-6, 0, size=m)
    if m > 2 and draw(st.booleans()):
        G[:, 1] = -2.5 * G[:, 0]
    if draw(st.booleans()):
        G[:, rng.integers(m)] = 0.0
    return (G * t)[None]


@settings(max_examples=40)
@given(problems())
def test_never_below_the_exact_maximum(Gh):
    res = sdp_bound_batch(Gh)
    val, _ = exact.enumerate_max(Gh)
    assert res.upper[0] >= np.sqrt(val[0]) - exact.rounding_pad(Gh)[0]
    assert res.status[0] == "certified"
    cv, s = corner_search_batch(Gh, res.Y)
    assert np.all(np.abs(s) == 1)
    assert cv[0] <= val[0] * (1 + 1e-12) + 1e-300
    # Clarabel can be looser than 1e-6 on widths over six decades; never tighter than the
    # batched method's own dual bound
    ref = sdp_bound(Gh[0]).upper
    assert res.upper[0] <= ref * (1 + 1e-6) + 1e-300
    assert res.upper[0] * np.sqrt(1 - res.relative_gap[0]) <= ref * (1 + 1e-12) + 1e-300


def test_corner_search_reaches_the_maximum_on_hexapods():
    hits = []
    for g in REAL.values():
        v, _, pad = exact_max(g)
        c, s = corner_search_batch(g, sdp_bound_batch(g).Y)
        assert np.all(np.abs(s) == 1)
        np.testing.assert_allclose(c, np.linalg.norm(np.einsum("nrk,nk->nr", g, s), axis=1) ** 2)
        assert np.all(np.sqrt(c) <= np.sqrt(v) + pad)
        hits.append(c >= v * (1 - 1e-12))
        assert c.shape == g.shape[:1] and s.shape == (g.shape[0], g.shape[2])
    assert np.mean(np.concatenate(hits)) >= 0.99


def test_corner_search_batch_never_above_enumeration_on_random():
    rng = np.random.default_rng(3)
    Gh = rng.normal(size=(50, 3, 11))
    v, _ = exact.enumerate_max(Gh)
    c, s = corner_search_batch(Gh)
    assert np.all(c <= v * (1 + 1e-12))
    assert np.mean(c >= v * (1 - 1e-12)) >= 0.9


def test_corner_search_batch_is_seeded():
    Gh = REAL["wang-xu-6-3"][:10]
    a = corner_search_batch(Gh)
    b = corner_search_batch(Gh)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_empty_batches_and_no_variables():
    res = sdp_bound_batch(np.zeros((0, 3, 5)))
    assert res.upper.shape == (0,) and res.u.shape == (0, 5) and res.Y.shape == (0, 3, 3)
    res = sdp_bound_batch(np.zeros((2, 3, 0)))
    assert np.all(res.upper == 0) and np.all(res.status == "certified")
    res = sdp_bound_batch(np.zeros((2, 3, 4)))
    assert np.all(res.upper == 0)
    v, s = corner_search_batch(np.zeros((0, 3, 5)))
    assert v.shape == (0,) and s.shape == (0, 5)
    v, s = corner_search_batch(np.zeros((2, 3, 0)))
    assert np.all(v == 0) and s.shape == (2, 0)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="Gh"):
        sdp_bound_batch(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="finite"):
        sdp_bound_batch(np.full((1, 3, 4), np.nan))
    with pytest.raises(ValueError, match="Y"):
        corner_search_batch(np.ones((2, 3, 4)), Y=np.ones((3, 3)))

"""Certificates at every magnitude: sound or refused, never a wrong ``exact``.

The certificate is homogeneous in the tolerances and in G; the core scales each problem by a
power of two (:mod:`hexcert.bounds.core`, *Scaling*). Regression tests for the bugs found:
tolerances of 1e-157 and below gave ``lower > upper`` or ``upper = 0`` labelled ``exact``,
1e153 and above ``lower = NaN`` labelled ``certified``; on the 6-3 design ``1e80`` put the upper
bound below the true maximum at nearly every pose; ``BoxQP(G * 1e-170, t)`` gave ``(0, 0)``.
"""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexcert import BoxQP, Tolerances, certify, designs
from hexcert.poses import certify_poses

G0 = np.array([[1.0, 0.0, 1.0, 0.3, -0.7], [0.0, 1.0, 1.0, -0.2, 0.4],
               [0.1, 0.2, 0.0, 1.0, 0.5]])
T0 = np.array([1.0, 0.5, 2.0, 1.0, 0.25])


def brute_force(G, t, ga: float = 0.0, ta: float = 0.0) -> float:
    """``log2`` of ``max ‖G diag(t) σ‖`` by enumeration, in scaled arithmetic: G and t are the
    unit-scale data, ``2^ga`` and ``2^ta`` their scales (exact multiplications)."""
    S = np.array(list(itertools.product([-1.0, 1.0], repeat=t.size)))
    v = np.linalg.norm((G * t) @ S.T, axis=0).max()
    return float(np.log2(v) + ga + ta)


def check_sound(c, log2_max: float) -> None:
    assert c.lower <= c.upper
    assert np.log2(c.lower) <= log2_max + 1e-12
    assert np.log2(c.upper) >= log2_max - 1e-12
    if c.status == "exact":
        assert c.upper - c.lower <= 1e-9 * c.upper


@settings(max_examples=40, deadline=None)
@given(kg=st.integers(-1000, 1000), kt=st.integers(-1000, 1000),
       method=st.sampled_from(["auto", "relaxation"]),
       seed=st.integers(0, 2**16))
def test_scaled_problems_are_sound_or_refused(kg, kt, method, seed):
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(3, 5))
    t = rng.uniform(0.1, 1.0, 5)
    try:
        c = certify(BoxQP(np.ldexp(G, kg), np.ldexp(t, kt)), method)
    except ValueError as exc:
        # refused: only where the true maximum is outside the normal range
        assert "outside the range" in str(exc) or "finite" in str(exc)
        assert not (-1000 < kg + kt < 1000)
        return
    check_sound(c, brute_force(G, t, kg, kt))
    assert c.witness is not None and np.array_equal(np.abs(c.witness), np.ldexp(t, kt))


@pytest.mark.parametrize("s", [1e-300, 1e-200, 1e-170, 1e-157, 1e-100, 1e80, 1e153, 1e200,
                               1e300])
def test_decimal_scales_of_g_and_t(s):
    ref = brute_force(G0, T0) + np.log2(s)
    A = G0.T @ G0
    problems = [BoxQP(G0 * s, T0), BoxQP(G0, T0 * s), BoxQP.from_matrix(A, T0 * s)]
    if 1e-150 < s < 1e150:
        problems.append(BoxQP.from_matrix(A * s**2, T0))
    for problem in problems:
        for method in ("auto", "relaxation"):
            c = certify(problem, method)
            check_sound(c, ref)
            assert c.status == "exact"


def test_tiny_g_is_not_zero():
    c = certify(BoxQP(G0 * 1e-170, T0))
    assert c.upper > 0 and c.lower > 0
    check_sound(c, brute_force(G0, T0) + np.log2(1e-170))


@pytest.mark.parametrize("G, t", [(G0 * 1e300, T0 * 1e10), (G0 * 1e-300, T0 * 1e-20)])
def test_out_of_range_is_refused(G, t):
    with pytest.raises(ValueError, match="outside the range"):
        certify(BoxQP(G, t))


@pytest.fixture(scope="module")
def poses():
    out = {}
    for name in ("jelenkovic2004-table1", "wang-xu-6-3"):
        d = designs.load(name)
        from hexcert import workspace
        ws = workspace(d, 8.0 if name.endswith("table1") else 0.6, 20)
        p, R, _, _ = ws.poses()
        out[name] = d, p[:600], R[:600]
    return out


@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "wang-xu-6-3"])
@pytest.mark.parametrize("target", ["position", "orientation"])
def test_maps_scale_with_the_tolerance(poses, name, target):
    d, p, R = poses[name]
    base = certify_poses(d, p, R, Tolerances.uniform(1.0), target)
    for s in (1e-300, 1e-200, 1e-157, 1e80, 1e153, 1e200, 1e300):
        c = certify_poses(d, p, R, Tolerances.uniform(s), target)
        ok = c.status != "unreachable"
        assert np.all(c.lower[ok] <= c.upper[ok])
        assert np.allclose(c.upper[ok] / s, base.upper[ok], rtol=1e-13, atol=0)
        assert np.allclose(c.lower[ok] / s, base.lower[ok], rtol=1e-13, atol=0)
        # the witness is a corner of the given box
        assert np.all(np.isin(c.status[ok], ["exact", "certified"]))
        assert np.allclose(np.abs(c.witness[ok]), s, rtol=1e-15)


def test_map_beyond_the_range_is_refused(poses):
    d, p, R = poses["jelenkovic2004-table1"]
    with pytest.raises(ValueError, match="outside the range"):
        certify_poses(d, p[:5], R[:5], Tolerances.uniform(1e308))
    with pytest.raises(ValueError, match="outside the range"):
        certify_poses(d, p[:5], R[:5], Tolerances.uniform(1e-320))

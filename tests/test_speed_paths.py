"""Properties of the faster paths: each against the path it short-cuts.

- the batched corner search stopped early where the relaxation's bound is met
  (``corner_search_batch(..., upper=, rtol=)``) against the full search, and against the exact
  maximum by enumeration;
- ``certify_poses(method="relaxation")`` with the early stop: every bound is the numpy
  certificate (unchanged), lower ≤ exact maximum ≤ upper on map poses of the 6-3 design.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert.bounds import exact
from hexcert.bounds.core import CertifyOptions
from hexcert.bounds.corners import corner_search_batch
from hexcert.bounds.relaxation import sdp_bound_batch

TOL = hc.Tolerances.uniform(0.01)


def _batch(seed, N, r, m):
    rng = np.random.default_rng(seed)
    Gh = rng.normal(size=(N, r, m))
    # a few rank-1 problems, where the relaxation is exact and the stop applies
    Gh[: N // 3] = rng.normal(size=(N // 3, r, 1)) * rng.normal(size=(N // 3, 1, m))
    return Gh


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12), st.sampled_from([2, 3]),
       st.integers(2, 9))
def test_early_stop_keeps_full_search_results_where_not_met(seed, N, r, m):
    Gh = _batch(seed, N, r, m)
    opts = CertifyOptions().batch_corners
    rel = sdp_bound_batch(Gh)
    full_v, full_s = corner_search_batch(Gh, rel.Y, opts)
    v, s = corner_search_batch(Gh, rel.Y, opts, upper=rel.upper, rtol=1e-10)
    exact_v, _ = exact.enumerate_max(Gh)
    # every value is that of its corner, and a lower bound of the exact maximum
    assert np.allclose(v, np.einsum("nr,nr->n", *(2 * [np.einsum("nrm,nm->nr", Gh, s)])),
                       rtol=1e-14, atol=0)
    assert np.all(v <= exact_v * (1 + 1e-13))
    met = np.sqrt(v) >= (1 - 1e-10) * rel.upper
    # where the bound is met, no corner is better by more than the stop's tolerance
    assert np.all(v[met] >= exact_v[met] * (1 - 1e-10) ** 2)
    # elsewhere the search ran in full, with the same seeded directions: the same corners
    assert np.array_equal(s[~met], full_s[~met]) and np.array_equal(v[~met], full_v[~met])


def test_relaxation_on_map_poses_brackets_the_exact_maximum():
    d = hc.designs.load("wang-xu-6-3")
    p, R, _, _ = hc.workspace(d, 0.5, 20.0).poses()
    p, R = p[::97][:150], R[::97][:150]
    for target in ("position", "orientation"):
        rel = hc.certify_poses(d, p, R, TOL, target, method="relaxation")
        ex = hc.certify_poses(d, p, R, TOL, target, method="exact")
        ok = np.isfinite(ex.upper)
        assert np.all(rel.lower[ok] <= ex.upper[ok]) and np.all(ex.lower[ok] <= rel.upper[ok])
        # the corner search still finds the exact maximum where the relaxation is tight
        tight = ok & (rel.status == "exact")
        assert np.allclose(rel.lower[tight], ex.lower[tight], rtol=1e-9, atol=0)

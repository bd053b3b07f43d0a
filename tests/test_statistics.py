"""The statistical view: the closed-form RMS and the quantiles against a large Monte Carlo."""

import numpy as np
import pytest

import hexcert as hc
from hexcert.errors import error_problem
from hexcert.statistics import StatisticsOptions, order_interval, pose_statistics

from .conftest import random_poses

MC = 1_000_000


def _reference(G, t, distribution, k, rng):
    """‖Gx‖ for MC draws of x, in blocks."""
    out = []
    for _ in range(MC // 100_000):
        if distribution == "uniform":
            x = rng.uniform(-1, 1, (100_000, t.size)) * t
        else:
            x = rng.standard_normal((100_000, t.size)) * t / k
        out.append(np.linalg.norm(x @ G.T, axis=1))
    return np.concatenate(out)


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_rms_and_quantiles_agree_with_a_million_draws(distribution):
    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances(0.01, 0, 0.005, 0.01, 0.015, 0.002)
    p, R = random_poses(d, 3, np.random.default_rng(4))
    spec = 0.03
    s = pose_statistics(d, p, R, tol, distribution=distribution, spec=spec)
    rng = np.random.default_rng(99)
    for k in range(len(p)):
        prob = error_problem(d, p[k], R[k], tol)
        y = _reference(prob.G, prob.t, distribution, 3.0, rng)
        ms, se = np.mean(y**2), np.std(y**2) / np.sqrt(MC)
        assert abs(s.rms[k] ** 2 - ms) <= 4 * se  # the closed form, to the MC's standard error
        for name, q in (("q95", 0.95), ("q9973", 0.9973)):
            ref = np.quantile(y, q)
            assert abs(s.quantiles[name][k] - ref) <= s.errors[name][k] * 1.05 + 1e-12
        pe = np.mean(y > spec)
        assert pe <= s.p_exceed_hi[k] + 1e-3
        cert = hc.certify(prob, "exact")
        assert s.rms[k] < s.q95[k] < s.q9973[k] < cert.upper  # statistics below the worst case


def test_statistical_columns_in_the_table_and_labelled():
    d = hc.designs.load("jelenkovic2004-table1")
    t = hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=10, statistics="normal",
                             spec=0.05, statistics_options=StatisticsOptions(samples=512))
    for c in ("rms", "q95", "q95_err", "q9973", "q9973_err", "p_exceed", "p_exceed_hi"):
        assert c in t.columns
    assert t.attrs["statistics"]["distribution"] == "normal"
    assert (t["rms"] < t["upper"]).all() and (t["q9973"] <= t["upper"]).all()
    with pytest.raises(ValueError, match="spec"):
        hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=10, spec=0.05)
    with pytest.raises(ValueError, match="statistics"):
        hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=10, statistics="poisson")


def test_order_interval_covers_the_quantile():
    k, l, u = order_interval(4096, 0.95, 0.99)
    assert l < k < u and k == int(np.ceil(0.95 * 4096))


def test_bad_options():
    d = hc.designs.load("jelenkovic2004-table1")
    args = (d, [0, 0, 35.0], np.eye(3), hc.Tolerances.uniform(0.01))
    with pytest.raises(ValueError, match="sigma_factor"):
        pose_statistics(*args, distribution="normal", options=StatisticsOptions(sigma_factor=0))
    with pytest.raises(ValueError, match="spec"):
        pose_statistics(*args, spec=-1)
    with pytest.raises(ValueError, match="distribution"):
        pose_statistics(*args, distribution="cauchy")

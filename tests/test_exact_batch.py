"""The batched exact paths against their per-problem forms and brute force.

``zonotope_max_batch`` must give the value of ``zonotope_max`` (1e-12 relative) with a σ that
reaches it, on the 6-3 design's own map poses (grid points on symmetry planes, tilt 0: many
concurrent circles), on the same poses jittered, and on constructed degenerate instances.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert.bounds import core, exact
from hexcert.bounds.presolve import merge_parallel_batch
from hexcert.errors import reduced_error_matrices

from .boxqp_cases import exact_max

REL = 1e-12
TOL = hc.Tolerances.uniform(0.01)



def value(Gh, sig):
    v = np.einsum("nrk,nk->nr", Gh, sig)
    return np.einsum("nr,nr->n", v, v)


def check_batch(Gh, planes=(), max_needs=0):
    """Batched values and σ against zonotope_max for every problem; returns the needs count."""
    val, sig, needs = exact.zonotope_max_batch(Gh, planes)
    assert np.all(np.abs(sig) == 1)
    ref = np.array([exact.zonotope_max(g)[0] for g in Gh])
    scale = np.maximum(ref, np.finfo(float).tiny)
    ok = ~needs
    assert np.all(np.abs(val[ok] - ref[ok]) <= REL * scale[ok])
    assert np.all(np.abs(value(Gh, sig)[ok] - val[ok]) <= REL * scale[ok])
    # flagged or not, a batched value is reached by its σ, so it never exceeds the maximum
    assert np.all(val <= ref + REL * scale)
    assert needs.sum() <= max_needs
    return int(needs.sum())


def map_problems(target, jitter=0.0, spacing=1.5, seed=0):
    """Merged, scaled problems of the 6-3 design on its workspace grid (as certify_poses builds
    them), with the shared-joint plane groups."""
    d = hc.designs.load("wang-xu-6-3")
    p, R, _, _ = hc.workspace(d, spacing, 20.0).poses()
    if jitter:
        rng = np.random.default_rng(seed)
        p = p + rng.uniform(-jitter, jitter, p.shape)
        R = hc.exp_so3(rng.uniform(-jitter, jitter, p.shape)) @ R
    red = reduced_error_matrices(d, p, R, TOL, target)
    ok = ~red.singular
    mc = merge_parallel_batch(red.G[ok] * red.t[ok][:, None, :])
    planes = mc.merged_groups(red.planes)
    return mc.Gh, [g for g in planes if len(g) > 2]


@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("jitter", [0.0, 1e-3])
def test_map_poses_match_per_pose_zonotope(target, jitter):
    Gh, planes = map_problems(target, jitter)
    assert Gh.shape[2] >= 13 and len(planes) == 3
    check_batch(Gh, planes, max_needs=0)


def test_map_poses_have_ties_the_batch_resolves():
    # the symmetric grid makes three or more circles meet at many pair corners
    Gh, planes = map_problems("orientation")
    _, D = exact._unit_columns(Gh)
    pairs = exact._corner_layout(Gh.shape[2], planes)
    s, sin, thr = exact._pair_corners(D, pairs)
    rows, _ = exact._extra_ties(s, thr, pairs, sin >= exact.SIN_DROP)
    assert np.unique(rows).size > Gh.shape[0] // 2


def test_certify_poses_on_map_matches_pose_by_pose():
    d = hc.designs.load("wang-xu-6-3")
    p, R, _, _ = hc.workspace(d, 1.5, 20.0).poses()
    p, R = p[::15], R[::15]
    for target in ("position", "orientation"):
        batch = hc.certify_poses(d, p, R, TOL, target=target)
        for k in range(p.shape[0]):
            c = hc.certify(hc.error_problem(d, p[k], R[k], TOL, target), "exact")
            assert batch.lower[k] == pytest.approx(c.lower, rel=1e-10)
            assert batch.upper[k] >= c.lower * (1 - 1e-12)
            assert batch.status[k] == "exact"


def test_exact_max_counts_fallbacks():
    rng = np.random.default_rng(0)
    Gh = rng.normal(size=(50, 3, 12))
    Gh[0, :, 1] = Gh[0, :, 0]
    Gh[0, :, 2] = -2 * Gh[0, :, 0]  # a column with two parallel partners: degenerate
    before = dict(exact.FALLBACKS)
    bound = core.solve(Gh, "exact")
    assert exact.FALLBACKS["batched"] - before["batched"] == 50
    assert exact.FALLBACKS["per_pose"] - before["per_pose"] == 1
    assert np.allclose(value(Gh, bound.sigma), [exact.zonotope_max(g)[0] for g in Gh], rtol=REL)


# --- degenerate instances --------------------------------------------------------------------

def degenerate(rng, kind, m):
    """One 3 × m instance of a degenerate kind, with widths over six decades."""
    G = rng.normal(size=(3, m))
    if kind == "coplanar":
        k = int(rng.integers(3, m))
        G[:, :k] = rng.normal(size=(3, 2)) @ rng.normal(size=(2, k))
    elif kind == "repeated":
        G[:, 1] = G[:, 0] * rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-2, 2)
    elif kind == "zero":
        G[:, rng.choice(m, 2, replace=False)] = 0.0
    elif kind == "rank1":
        G = rng.normal(size=(3, 1)) @ rng.normal(size=(1, m))
    elif kind == "rank2":
        G = rng.normal(size=(3, 2)) @ rng.normal(size=(2, m))
    elif kind == "symmetric":
        # columns of a regular arrangement: many exact ties (triples of concurrent circles)
        ang = 2 * np.pi * np.arange(m) / m
        G = np.stack([np.cos(ang), np.sin(ang), np.where(np.arange(m) % 2, 1.0, -1.0)])
    elif kind == "axes":
        G = np.eye(3)[:, rng.integers(0, 3, m)] * rng.choice([-1.0, 1.0], m)
    return G * 10.0 ** rng.uniform(-3, 3, m)


KINDS = ["coplanar", "repeated", "zero", "rank1", "rank2", "symmetric", "axes"]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from(KINDS), st.integers(4, 11))
def test_degenerate_instances_match_brute_force(seed, kind, m):
    rng = np.random.default_rng(seed)
    Gh = np.stack([degenerate(rng, kind, m) for _ in range(4)])
    truth, _ = exact.enumerate_max(Gh)
    val, sig, needs = exact.zonotope_max_batch(Gh)
    scale = np.maximum(truth, np.finfo(float).tiny)
    ok = ~needs
    assert np.all(np.abs(val[ok] - truth[ok]) <= REL * scale[ok])
    assert np.all(np.abs(value(Gh, sig)[ok] - val[ok]) <= REL * scale[ok])
    assert np.all(val <= truth + REL * scale)
    ev = value(Gh, core.solve(Gh, "exact").sigma)
    assert np.all(np.abs(ev - truth) <= REL * scale)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6))
def test_known_planes_with_extra_ties_match_brute_force(seed):
    # two plane groups sharing a column, a third column of the other group lying in the first
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    shared = a @ rng.normal(size=2)
    b[:, 0] = shared
    G = np.concatenate([a @ rng.normal(size=(2, 3)), shared[:, None], b @ rng.normal(size=(2, 3)),
                        rng.normal(size=(3, 3))], axis=1)
    G[:, 8] = a @ rng.normal(size=2)  # an outside column in plane a: tied at its normal
    Gh = (G * 10.0 ** rng.uniform(-2, 2, G.shape[1]))[None]
    planes = [[0, 1, 2, 3], [3, 4, 5, 6]]
    truth, _ = exact.enumerate_max(Gh)
    val, sig, needs = exact.zonotope_max_batch(Gh, planes)
    assert not needs[0]
    assert val[0] == pytest.approx(truth[0], rel=REL)
    assert value(Gh, sig)[0] == pytest.approx(truth[0], rel=REL)


def test_exactly_tied_symmetric_instance():
    # a regular hexagonal prism of directions: every corner has ties, and σ must reach the max
    ang = np.pi * np.arange(6) / 3
    G = np.stack([np.cos(ang), np.sin(ang), np.ones(6)])
    G = np.concatenate([G, np.eye(3), -np.eye(3)[:, :1]], axis=1)[None]
    truth, _ = exact.enumerate_max(G)
    assert check_batch(G, max_needs=1) in (0, 1)
    val, _, _ = exact_max(G)
    assert val[0] == pytest.approx(truth[0], rel=REL)


def test_enumerate_max_matches_loop():
    rng = np.random.default_rng(1)
    Gh = rng.normal(size=(300, 3, 6)) * 10.0 ** rng.uniform(-3, 3, (300, 1, 6))
    val, sig = exact.enumerate_max(Gh)
    for k in range(0, 300, 37):
        S = exact.sign_patterns(6)
        ref = np.max(np.sum((S @ Gh[k].T) ** 2, axis=1))
        assert val[k] == pytest.approx(ref, rel=1e-14)
    assert np.allclose(value(Gh, sig), val, rtol=1e-14)

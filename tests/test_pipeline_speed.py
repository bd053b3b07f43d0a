"""The faster pieces of the batched exact pipeline against the implementations they replace.

The previous implementations are kept here as references: the merge of parallel columns (a
double loop testing every pair on the whole batch), the loop matrix (a Python loop over the
sources), ``solve_error`` (``einsum`` and ``np.linalg.norm``), the top contributors (a full
``argsort``). The new ones must give the same groups, the same merged columns and the same
widening bit for bit, the same ``K``, cond(J) and ``J⁻¹`` as numpy, a model-error bound equal
to rounding, and tables that do not depend on ``--jobs``.
"""

import dataclasses

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert import errors
from hexcert.bounds.presolve import BatchReduction, PresolveOptions, merge_parallel_batch
from hexcert.kinematics import legs
from hexcert.poses import top_labels
from hexcert.runs import LocalPool, run_chunks

TOL = hc.Tolerances.uniform(0.01)


def merge_reference(Gh, options=None):
    """The previous ``merge_parallel_batch``: every pair tested on the whole batch."""
    options = options or PresolveOptions()
    N, r, m = Gh.shape
    norms = np.linalg.norm(Gh, axis=1)
    U = Gh / np.where(norms > 0, norms, 1.0)[:, None, :]
    group = np.full(m, -1)
    refs = []
    for j in range(m):
        for k, i in enumerate(refs):
            alpha = np.einsum("nr,nr->n", U[:, :, i], Gh[:, :, j])
            resid = np.linalg.norm(Gh[:, :, j] - alpha[:, None] * U[:, :, i], axis=1)
            if np.all((resid <= options.parallel_rtol * norms[:, j]) & (norms[:, i] > 0)):
                group[j] = k
                break
        else:
            group[j] = len(refs)
            refs.append(j)
    out = np.zeros((N, r, len(refs)))
    sign = np.ones((N, m))
    widening = np.zeros(N)
    for j in range(m):
        i = refs[group[j]]
        alpha = np.einsum("nr,nr->n", U[:, :, i], Gh[:, :, j])
        widening += np.linalg.norm(Gh[:, :, j] - alpha[:, None] * U[:, :, i], axis=1)
        sign[:, j] = np.where(alpha >= 0, 1.0, -1.0)
        out[:, :, group[j]] += np.abs(alpha)[:, None] * U[:, :, i]
    return BatchReduction(out, group, sign, widening)


def loop_matrix_reference(design, w, R):
    """The previous ``loop_matrix``: one column at a time."""
    wh = np.einsum("nji,nkj->nki", R, w)
    sources = design.error_sources
    coef = {rule.name: rule.coefficient(design, w, wh) for rule in {s.kind.rule for s in sources}}
    K = np.zeros((w.shape[0], 6, len(sources)))
    for col, s in enumerate(sources):
        c = coef[s.kind.rule.name]
        for i in s.struts:
            K[:, i, col] = c[:, i] if s.axis < 0 else c[:, i, s.axis]
    return K


def solve_error_reference(J, Jinv, K, t, rows):
    """The previous ``solve_error``."""
    eps = np.finfo(float).eps
    gamma = 8 * J.shape[-1] * eps
    E = J @ Jinv - np.eye(J.shape[-1])
    e = np.linalg.norm(E, axis=(1, 2)) + gamma * np.linalg.norm(np.abs(J) @ np.abs(Jinv),
                                                                axis=(1, 2))
    nJi = np.linalg.norm(Jinv, axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(e < 0.5, nJi * e / (1 - e), np.inf)
    T = np.einsum("nik,k->ni", np.abs(K), t)
    rounding = gamma * np.linalg.norm(np.einsum("nri,ni->nr", np.abs(Jinv[:, rows]), T), axis=1)
    return (delta * np.linalg.norm(T, axis=1) + rounding) * (1 + gamma)


def map_poses(name, spacing, n=600):
    d = hc.designs.load(name)
    p, R, _, _ = hc.workspace(d, spacing, 20.0).poses()
    step = max(1, p.shape[0] // n)
    return d, p[::step][:n], R[::step][:n]


MAPS = [("jelenkovic2004-table1", 4.0), ("wang-xu-6-3", 1.0), ("jelenkovic2004-table3", 6.0)]


def assert_same_merge(a, b):
    assert np.array_equal(a.group, b.group)
    assert np.array_equal(a.sign, b.sign)
    assert np.array_equal(a.Gh, b.Gh)
    assert np.array_equal(a.widening, b.widening)


@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("name,spacing", MAPS)
def test_pipeline_pieces_match_previous_on_map_poses(name, spacing, target):
    d, p, R = map_poses(name, spacing)
    rows = errors.check_target(target)
    lg = legs(d, p, R)
    Jinv, cond, singular = errors.inverse_jacobian(lg.J)
    assert np.allclose(cond, np.linalg.cond(lg.J), rtol=3e-8, atol=0)
    assert np.array_equal(Jinv, np.linalg.inv(lg.J))
    K = errors.loop_matrix(d, lg.w, R)
    # ŵ = Rᵀw by matmul now, by einsum before: the same to a few ulps
    assert np.allclose(K, loop_matrix_reference(d, lg.w, R), rtol=0, atol=1e-15)
    t = errors.source_widths(d, TOL)
    new, old = errors.solve_error(lg.J, Jinv, K, t, rows), solve_error_reference(lg.J, Jinv, K, t,
                                                                                 rows)
    assert np.allclose(new, old, rtol=1e-12, atol=0)
    red = errors.reduced_from_legs(d, lg, R, (Jinv, cond, singular), TOL, rows, with_sources=True)
    assert np.allclose(red.model_error, old, rtol=1e-12, atol=0)
    Gh = red.G * red.t[:, None, :]
    assert_same_merge(merge_parallel_batch(Gh), merge_reference(Gh))
    # the witness's signs read from the coefficients, as from K
    sigma = np.where(np.random.default_rng(0).random((p.shape[0], red.G.shape[2])) < 0.5, -1.0,
                     1.0)
    from_K = dataclasses.replace(red, source_signs=None)
    assert np.array_equal(red.expand(sigma), from_K.expand(sigma))
    assert np.array_equal(red.expand(sigma[::2], slice(None, None, 2)),
                          from_K.expand(sigma[::2], slice(None, None, 2)))


def test_merge_matches_previous_with_parallel_zero_and_nearly_parallel_columns():
    rng = np.random.default_rng(4)
    N = 50
    g = rng.normal(size=(N, 3, 4))
    cols = [g[:, :, 0], 2.5 * g[:, :, 0], g[:, :, 1], np.zeros((N, 3)), -0.3 * g[:, :, 1],
            g[:, :, 2], g[:, :, 2] * (1 + 1e-13) + 1e-12 * g[:, :, 3], g[:, :, 3],
            g[:, :, 3] + 1e-3 * g[:, :, 0]]
    Gh = np.stack(cols, axis=2)
    for rtol in (1e-10, 0.0, 1e-2):
        opts = PresolveOptions(parallel_rtol=rtol)
        a, b = merge_parallel_batch(Gh, opts), merge_reference(Gh, opts)
        assert_same_merge(a, b)
    assert merge_parallel_batch(Gh).Gh.shape[2] < Gh.shape[2]
    # parallel at the first problem only: the screen passes, the batch test must refuse
    Gh2 = Gh.copy()
    Gh2[1:, :, 1] = g[1:, :, 3]
    assert_same_merge(merge_parallel_batch(Gh2), merge_reference(Gh2))
    assert_same_merge(merge_parallel_batch(Gh[:0]), merge_reference(Gh[:0]))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.integers(1, 8), st.integers(1, 9))
def test_merge_matches_previous_random(seed, N, m):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(N, 3, m))
    # copy some columns exactly (scaled) so that groups form
    for j in range(1, m):
        if rng.random() < 0.4:
            base[:, :, j] = rng.normal() * base[:, :, rng.integers(0, j)]
        elif rng.random() < 0.1:
            base[:, :, j] = 0.0
    assert_same_merge(merge_parallel_batch(base), merge_reference(base))


def test_inverse_and_conditioning_against_numpy_with_singular_and_nonfinite_rows():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(20, 6, 6))
    J[3, :, 5] = J[3, :, 4]  # singular
    J[7] = 0.0  # σ₁ = σ₆ = 0: cond is inf
    J[9, 2, 2] = np.nan
    J[11, :, 0] = 1e-14 * J[11, :, 1] + J[11, :, 2]  # badly conditioned, not quite singular
    Jinv, cond, singular = errors.inverse_jacobian(J)
    ref = np.full(20, np.inf)
    fin = np.isfinite(J).all(axis=(1, 2))
    with np.errstate(all="ignore"):
        ref[fin] = np.linalg.cond(J[fin])
    assert np.array_equal(np.isinf(cond), np.isinf(ref))
    assert np.allclose(cond[fin], ref[fin], rtol=3e-8, atol=0)
    assert np.array_equal(singular, ~(ref < hc.kinematics.SINGULAR_COND))
    assert singular[[3, 7, 9]].all()
    assert np.isnan(Jinv[singular]).all()
    assert np.array_equal(Jinv[~singular], np.linalg.inv(J[~singular]))
    # every row regular: no masked copies, same answer
    Jinv2, cond2, _ = errors.inverse_jacobian(J[:3])
    assert np.array_equal(Jinv2, np.linalg.inv(J[:3]))
    assert np.allclose(cond2, np.linalg.cond(J[:3]), rtol=3e-8, atol=0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 14.0))
def test_cond_from_the_gram_matrix(seed, log_cond):
    """cond(J) from the Gram matrix's eigenvalues (below GRAM_COND) or the SVD (above) is
    np.linalg.cond to 3e-8 relative, over condition numbers 1 to 10¹⁴ and scales 10⁻³ to 10³
    (errors._cond's derivation), in one batch so that both paths run together."""
    rng = np.random.default_rng(seed)
    n = 40
    U = np.linalg.qr(rng.normal(size=(n, 6, 6)))[0]
    V = np.linalg.qr(rng.normal(size=(n, 6, 6)))[0]
    logs = np.sort(rng.uniform(0.0, 1.0, size=(n, 6)), axis=1)[:, ::-1]
    logs = (logs - logs[:, -1:]) / np.maximum(logs[:, :1] - logs[:, -1:], 1e-300)
    spread = rng.uniform(0.0, 1.0, size=(n, 1)) * log_cond
    s = 10.0 ** (logs * spread) * 10.0 ** rng.uniform(-3, 3, size=(n, 1))
    J = U * s[:, None, :] @ V
    ref = np.linalg.cond(J)
    cond = errors._cond(J)
    assert np.allclose(cond, ref, rtol=3e-8, atol=0)
    svd = ref > errors.GRAM_COND * (1 + 1e-6)   # the SVD's rows: np.linalg.cond's own values
    assert np.array_equal(cond[svd], ref[svd])


def test_model_error_bound_covers_a_perturbed_inverse():
    """The faster solve_error still bounds the effect of an inexact J⁻¹ (as in test_errors)."""
    d, p, R = map_poses("wang-xu-6-3", 1.5, n=50)
    lg = legs(d, p, R)
    Jinv = np.linalg.inv(lg.J)
    rng = np.random.default_rng(2)
    bad = Jinv * (1 + 1e-9 * rng.normal(size=Jinv.shape))
    K = errors.loop_matrix(d, lg.w, R)
    t = errors.source_widths(d, TOL)
    pad = errors.solve_error(lg.J, bad, K, t, slice(0, 3))
    x = np.sign(rng.normal(size=(50, t.size))) * t
    true = np.linalg.norm(np.einsum("nri,nik,nk->nr", Jinv[:, :3], K, x), axis=1)
    comp = np.linalg.norm(np.einsum("nri,nik,nk->nr", bad[:, :3], K, x), axis=1)
    assert np.all(np.abs(true - comp) <= pad)


def test_top_labels_match_a_full_sort():
    rng = np.random.default_rng(3)
    c = rng.random((200, 12))
    x = rng.normal(size=(200, 12))
    labels = tuple(f"s{j}" for j in range(12))
    order = np.argsort(-c, axis=1)[:, :3]
    ref = (np.where(np.take_along_axis(x, order, axis=1) >= 0, "+", "-").astype(object)
           + np.array(labels, dtype=object)[order])
    assert (top_labels(c, x, labels) == ref).all()
    assert (top_labels(c[:, :3], x[:, :3], labels[:3]).shape == (200, 3))


def _add(a, b, k):
    return pd.DataFrame({"k": [k], "v": [a + b * k]})


def test_local_pool_sends_shared_arguments_once_and_gives_every_chunk():
    with LocalPool(2, (1.0, 2.0)) as pool:
        got = dict(run_chunks(_add, [0, 1, 2, 3], lambda k: (k,), jobs=2, pool=pool))
    assert sorted(got) == [0, 1, 2, 3]
    assert [float(got[k]["v"].iloc[0]) for k in range(4)] == [1.0, 3.0, 5.0, 7.0]
    one = dict(run_chunks(_add, [2], lambda k: (k,), jobs=1, shared=(1.0, 2.0)))
    assert float(one[2]["v"].iloc[0]) == 5.0


def test_jobs_two_and_one_give_the_same_table(monkeypatch):
    from hexcert import tables

    monkeypatch.setattr(tables, "CHUNK_ROWS", 128)
    d = hc.designs.load("wang-xu-6-3")
    a = hc.certify_workspace(d, TOL, spacing=2.0, jobs=1)
    b = hc.certify_workspace(d, TOL, spacing=2.0, jobs=2)
    assert len(a) > 3 * 128
    pd.testing.assert_frame_equal(a, b, check_exact=True)

"""The nonlinear certificate (``model="nonlinear"``) against the first-order one and against an
adversarial search on the real robot: the sections of ``run.py`` that concern it.

For each design, map poses (the design's own workspace, spacing ~ size/19, 20° cone) and
tolerances t/size from 1e-4 to 3e-2: the fraction of poses proved, ``upper / upper_first_order``
and the relative gap over the proved poses; at t/size ∈ {2e-4, 2e-3, 3.5e-3, 1e-2}, the largest
true error an adversarial search finds (the witness, random corners, random interior points, and
1-flip ascent from the best corners, every one solved by continuation on the exact closure)
against ``upper``. The truth is batched: :func:`hexcert.nonlinear.true_errors` with the
perturbation followed from 0 in four steps.
"""

from __future__ import annotations

import numpy as np

import hexcert as hc
from hexcert import nonlinear as nl
from hexcert.errors import TARGETS, source_widths
from hexcert.kinematics import legs
from hexcert.workspace import workspace

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]
SOUNDNESS_FRACTIONS = (2e-4, 2e-3, 3.5e-3, 1e-2)


def map_poses(design, k, rng):
    p, R, *_ = workspace(design, design.size / 75 * 4, 20.0).poses()
    idx = rng.choice(len(p), min(k, len(p)), replace=False)
    return p[idx], R[idx]


def continued(design, p, R, X, target):
    """``‖e‖`` of the continued assembly for corners ``X`` ``(N, n)`` at poses ``(p, R)``
    (NaN where the continuation fails): :func:`hexcert.nonlinear.continued_errors`."""
    return nl.continued_errors(design, p, R, X, target)


def adversarial(design, p, R, tol, target, witness, rng, corners=12, interior=4, climbs=8):
    """The largest continued true error found at each pose (batched over poses)."""
    ts = source_widths(design, tol)
    N, n = len(p), ts.size
    cands = [witness]
    cands += [np.where(rng.random((N, n)) < 0.5, -1.0, 1.0) * ts for _ in range(corners)]
    cands += [rng.uniform(-1, 1, (N, n)) * ts for _ in range(interior)]
    vals = np.stack([continued(design, p, R, X, target) for X in cands], axis=1)
    best = np.nanmax(np.where(np.isnan(vals), -np.inf, vals), axis=1)
    x = np.stack(cands, axis=1)[np.arange(N), np.nanargmax(np.nan_to_num(vals, nan=-1), axis=1)]
    v = best.copy()
    active = np.flatnonzero(ts > 0)
    for j in rng.choice(active, min(climbs, active.size), replace=False):
        x2 = x.copy()
        x2[:, j] = -x2[:, j]
        v2 = continued(design, p, R, x2, target)
        up = np.nan_to_num(v2, nan=-1) > v
        x[up], v[up] = x2[up], v2[up]
    return np.maximum(best, v)


def sweep(s, fractions, n_poses):
    """Rows of the tolerance sweep: design, target, t/size, proved, ratio and gap statistics."""
    rows = []
    for name in DESIGNS:
        d = hc.designs.load(name)
        p, R = map_poses(d, n_poses, s.rng)
        for target in ("position", "orientation"):
            for f in fractions:
                pc = hc.certify_poses(d, p, R, hc.Tolerances.uniform(f * d.size), target=target,
                                      model="nonlinear")
                ok = np.isfinite(pc.upper) & (pc.upper_first_order > 0)
                ratio = pc.upper[ok] / pc.upper_first_order[ok]
                gap = pc.relative_gap[ok]
                rows.append({"design": name, "target": target, "t/size": f,
                             "proved": ok.mean(),
                             "ratio_med": np.median(ratio) if ok.any() else np.nan,
                             "ratio_max": ratio.max() if ok.any() else np.nan,
                             "gap_med": np.median(gap) if ok.any() else np.nan,
                             "gap_max": gap.max() if ok.any() else np.nan})
    return rows


def soundness(s, n_poses):
    """Rows: design, target, t/size, poses proved, largest (found / upper) over them."""
    rows = []
    for name in DESIGNS:
        d = hc.designs.load(name)
        p, R = map_poses(d, n_poses, s.rng)
        for target in ("position", "orientation"):
            for f in SOUNDNESS_FRACTIONS:
                tol = hc.Tolerances.uniform(f * d.size)
                pc = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
                ok = np.isfinite(pc.upper)
                lower_check = continued(d, p[ok], R[ok], pc.witness[ok], target) if ok.any() \
                    else np.zeros(0)
                found = adversarial(d, p[ok], R[ok], tol, target, pc.witness[ok], s.rng) \
                    if ok.any() else np.zeros(0)
                rows.append({"design": name, "target": target, "t/size": f,
                             "poses": len(p), "proved": int(ok.sum()),
                             "found/upper max": float(np.max(found / pc.upper[ok]))
                             if ok.any() else np.nan,
                             "violations": int((found > pc.upper[ok]).sum()),
                             "lower vs truth": float(np.max(np.abs(lower_check - pc.lower[ok])
                                                            / np.maximum(pc.lower[ok], 1e-300)))
                             if ok.any() else np.nan})
    return rows


def singular_paths(s, n_poses, corners=20):
    """Rows: design, t/size, the share of poses where the continuation of some tried corner (the
    position target's first-order witness, its opposite and ``corners`` random corners) meets a
    singularity of the perturbed robot (:func:`hexcert.nonlinear.continuation_limit`): there no
    sound certificate has a finite bound, so ``1 −`` that share is the most any can prove.
    Beside it, the share the certificate proves (position target) at the same poses."""
    rows = []
    for name in DESIGNS:
        d = hc.designs.load(name)
        p, R = map_poses(d, n_poses, s.rng)
        for f in SOUNDNESS_FRACTIONS:
            tol = hc.Tolerances.uniform(f * d.size)
            ts = source_widths(d, tol)
            pc = hc.certify_poses(d, p, R, tol, model="nonlinear")
            w = hc.certify_poses(d, p, R, tol).witness
            tries = [w, -w] + [s.rng.choice([-1.0, 1.0], w.shape) * ts for _ in range(corners)]
            meets = np.zeros(len(p), dtype=bool)
            for x in tries:
                meets |= nl.continuation_limit(d, p, R, x, steps=20).meets_singularity
            rows.append({"design": name, "t/size": f, "poses": len(p),
                         "singular": float(meets.mean()),
                         "proved": float(np.isfinite(pc.upper).mean()),
                         "both": int((meets & np.isfinite(pc.upper)).sum())})
    return rows


BOX_FRACTIONS = (2e-3, 3.5e-3, 5e-3, 7e-3, 1e-2)
BOX_BUDGET = 20_000
BOX_SEED = 2024
"""The boxes' rows draw their poses and searches from ``default_rng([BOX_SEED, k])``, design
``k``."""


def pose_boxes(s, n_poses, budget=BOX_BUDGET):
    """Rows: design, target, t/size, the share proved and the median relative gap without and
    with the branch and bound over pose boxes (``CertifyOptions(pose_boxes=budget)``), its
    seconds a pose (compiled before), and the adversarial search against its bound at the
    poses it proves; each design draws from its own generator."""
    import time

    from hexcert.bounds.core import CertifyOptions

    rows = []
    for k, name in enumerate(DESIGNS):
        # a generator of its own a design: the rows do not move with what the sections before
        # drew (nor with how many poses another design proved)
        rng = np.random.default_rng([BOX_SEED, k])
        d = hc.designs.load(name)
        p, R = map_poses(d, n_poses, rng)
        # compiled once before the clock starts
        hc.certify_poses(d, p[:1], R[:1], hc.Tolerances.uniform(BOX_FRACTIONS[-1] * d.size),
                         model="nonlinear", options=CertifyOptions(pose_boxes=10))
        for target in ("position", "orientation"):
            for f in BOX_FRACTIONS:
                tol = hc.Tolerances.uniform(f * d.size)
                plain = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear")
                t0 = time.perf_counter()
                boxed = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear",
                                         options=CertifyOptions(pose_boxes=budget))
                secs = time.perf_counter() - t0
                a, b = np.isfinite(plain.upper), np.isfinite(boxed.upper)
                found = adversarial(d, p[b], R[b], tol, target, boxed.witness[b], rng) \
                    if b.any() else np.zeros(0)
                rows.append({"design": name, "target": target, "t/size": f, "poses": len(p),
                             "proved": a.mean(), "proved_boxes": b.mean(),
                             "gap_med": np.median(plain.relative_gap[a]) if a.any() else np.nan,
                             "gap_med_boxes": np.median(boxed.relative_gap[b]) if b.any()
                             else np.nan,
                             "found/upper max": float(np.max(found / boxed.upper[b]))
                             if b.any() else np.nan,
                             "violations": int((found > boxed.upper[b]).sum()),
                             "s/pose": secs / len(p)})
    return rows


def stop_fraction(rows, design, target, level=0.5):
    """The smallest t/size of the sweep at which fewer than ``level`` of the poses are proved."""
    for r in rows:
        if r["design"] == design and r["target"] == target and r["proved"] < level:
            return r["t/size"]
    return None


RATE_FRACTIONS = {"jelenkovic2004-table1": (3.5e-3, 1e-2), "jelenkovic2004-table3": (2e-3,)}
"""Where the local rates of :func:`local_rates` are measured: where the certificate stops."""


def _closure(design, p, R, lg, pm, z, y):
    """``F(y, z)`` ``(N, 6)`` of docs/nonlinear.md §1: ``(‖A'_i − B'_i‖² − q'_i²) / (2 q_i)``
    with the parts moved by ``z`` and the pose moved by ``y = (δr, ω)``."""
    dq, beta, alpha = pm.move(z)
    a = np.asarray(design.platform_joints, float)[None] + alpha
    Rp = hc.exp_so3(y[:, 3:]) @ R
    d = (p + y[:, :3])[:, None] + np.einsum("nxy,niy->nix", Rp, a) - (lg.B + beta)
    return ((d * d).sum(axis=2) - (lg.q + dq) ** 2) / (2 * lg.q)


def local_rates(s, n_poses, corners=4):
    """Rows: design, t/size, the spectral radius of the derivative of the closure's fixed-point
    map ``T_z(y) = y − J⁻¹ F(y, z)`` at the continued solution ``y*(z)`` — its local rate of
    contraction, ``ρ(I − J⁻¹ ∂F/∂y)``, ``∂F/∂y`` by central differences — the worst of the
    first-order witness, its opposite and ``corners`` random corners at each pose (poses whose
    continuation fails at one of them are counted at ∞); beside it the certificate's
    contraction constant ``L`` over the whole box (:attr:`NonlinearBounds.contraction`: the
    enclosure's, or the sharper test's where the first fails; ∞ where neither gets so far)."""
    rows = []
    for name, fractions in RATE_FRACTIONS.items():
        d = hc.designs.load(name)
        p, R = map_poses(d, n_poses, s.rng)
        lg = legs(d, p, R)
        Jinv = np.linalg.inv(lg.J)
        for f in fractions:
            tol = hc.Tolerances.uniform(f * d.size)
            ts = source_widths(d, tol)
            pm = nl.PartsMap.of(d, ts)
            fo = hc.certify_poses(d, p, R, tol)
            tries = [fo.witness, -fo.witness] + [s.rng.choice([-1.0, 1.0], fo.witness.shape) * ts
                                                 for _ in range(corners)]
            worst = np.zeros(len(p))
            for x in tries:
                z = pm.merge(x)
                y, good, _ = nl.continuation(d, p, R, lg.B, lg.q, pm, z)
                h = 1e-6 * d.size
                D = np.empty((len(p), 6, 6))
                for k in range(6):
                    e = np.zeros(6)
                    e[k] = h
                    D[:, :, k] = (_closure(d, p, R, lg, pm, z, y + e)
                                  - _closure(d, p, R, lg, pm, z, y - e)) / (2 * h)
                rate = np.abs(np.linalg.eigvals(np.eye(6) - Jinv @ D)).max(axis=1)
                worst = np.maximum(worst, np.where(good, rate, np.inf))
            regular = np.isin(fo.status, ("exact", "certified", "fallback"))
            bounds = nl.certify_nonlinear(d, p, R, ts, TARGETS["position"].rows, fo.upper,
                                          fo.witness, regular, fo.lower, fo.cond)
            L = bounds.contraction
            rows.append({"design": name, "t/size": f, "poses": len(p),
                         "rate_med": float(np.median(worst)),
                         "below_half": float((worst < 0.5).mean()),
                         "below_one": float((worst < 1).mean()),
                         "L_med": float(np.median(L)), "proved": float(bounds.proved.mean())})
    return rows

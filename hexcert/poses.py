"""Certify many poses of one design at once (the batched path behind workspace maps).

For ``method="auto"`` / ``"exact"`` the structural presolve of
:func:`hexcert.errors.reduced_error_matrices` leaves one variable per strut (plus one per
coordinate of a shared platform joint), and :func:`hexcert.bounds.exact.exact_max` solves all
poses together: enumeration of 32 sign vectors for a 6-6 design, zonotope vertices for the 6-3
design. Each witness is expanded to the original error sources and re-evaluated as
``‖J⁻¹[rows] (K x)‖`` with every source; both bounds are widened by
:func:`hexcert.errors.solve_error`. ``method="relaxation"`` certifies pose by pose with the
SDP bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import as_poses
from .bounds import exact
from .bounds.certify import METHODS, CertifyOptions, certify
from .bounds.presolve import merge_parallel_batch
from .errors import (
    check_target,
    error_problem,
    error_sources,
    inverse_jacobian,
    loop_matrix,
    reduced_from_legs,
    solve_error,
    source_widths,
)
from .kinematics import legs

CHUNK = 4096


@dataclass(frozen=True)
class PoseCertificates:
    """Certified intervals for N poses: arrays ``(N,)`` unless noted.

    ``status`` is ``"exact"``, ``"certified"``, ``"singular"`` (``upper = inf``) or
    ``"unreachable"`` (the robot cannot be assembled there; ``upper = inf``).
    """

    lower: np.ndarray
    upper: np.ndarray
    status: np.ndarray  # object array of status words
    method: np.ndarray  # object array of the path taken
    cond: np.ndarray
    witness: np.ndarray  # (N, n) corners in the original error sources
    top: np.ndarray  # (N, 3) object array: labels of the three largest contributors
    labels: tuple
    n_variables: int
    n_reduced: int

    @property
    def gap(self) -> np.ndarray:
        """``upper - lower``."""
        return self.upper - self.lower

    @property
    def relative_gap(self) -> np.ndarray:
        """``(upper - lower) / upper`` (0 where both are 0, 1 where upper is inf)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            rg = np.where(self.upper > 0, self.gap / self.upper, 0.0)
        return np.where(np.isfinite(self.upper), rg, 1.0)


def _coefficient_signs(K: np.ndarray, merged: np.ndarray) -> np.ndarray:
    """Sign of each original source's coefficient on its merged variable, ``(N, n)``: the sign
    of its entry in K on its strut's row; +1 for a shared joint's coordinate (whose merged
    column is its own)."""
    per_strut = merged < 6
    out = np.ones((K.shape[0], merged.size))
    cols = np.flatnonzero(per_strut)
    out[:, cols] = np.sign(K[:, merged[cols], cols])
    return np.where(out == 0, 1.0, out)


def _merged_index(design) -> np.ndarray:
    """Index of the merged variable of each original source (strut, or shared-joint coordinate)."""
    groups = design.platform_joint_groups
    shared = [j for j, g in enumerate(groups) if len(g) > 1]
    out = []
    for _, field, i, k in error_sources(design):
        if field.startswith("platform"):
            out.append(6 + 3 * shared.index(i) + k if len(groups[i]) > 1 else groups[i][0])
        else:
            out.append(i)
    return np.array(out)


def _planes(design) -> list[list[int]]:
    """Merged columns spanning a plane: the two struts of a shared joint and its coordinates."""
    shared = [g for g in design.platform_joint_groups if len(g) > 1]
    return [list(g) + [6 + 3 * s + k for k in range(3)] for s, g in enumerate(shared)
            if len(g) == 2]


def _witness_value(Jinv_rows, K, x, labels):
    """``‖G x‖`` with ``G = J⁻¹[rows] K`` (never formed), and the three largest contributions
    ``(g_j x_j)·e`` along the error direction ``e = Gx/‖Gx‖`` with their signs."""
    v = np.einsum("nri,ni->nr", Jinv_rows, np.einsum("nik,nk->ni", K, x))
    nv = np.linalg.norm(v, axis=1, keepdims=True)
    e = v / np.where(nv > 0, nv, 1.0)
    contrib = x * np.einsum("nik,ni->nk", K, np.einsum("nri,nr->ni", Jinv_rows, e))
    order = np.argsort(-contrib, axis=1)[:, :3]
    lab = np.array(labels, dtype=object)
    sign = np.where(np.take_along_axis(x, order, axis=1) >= 0, "+", "-").astype(object)
    return nv[:, 0], sign + lab[order]


def certify_poses(design, positions, rotations, tolerances, target="position", method="auto",
                  options: CertifyOptions | None = None) -> PoseCertificates:
    """Certified worst-case error at each of N poses (see the module docstring)."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    p, R, _ = as_poses(positions, rotations)
    if method == "relaxation":
        return _pose_by_pose(design, p, R, tolerances, target, method, options)
    labels = tuple(s[0] for s in error_sources(design))
    n = len(labels)
    N = p.shape[0]
    lower, upper, cond = np.zeros(N), np.full(N, np.inf), np.full(N, np.inf)
    status = np.full(N, "singular", dtype=object)
    path = np.full(N, "exact-enumeration", dtype=object)
    witness = np.zeros((N, n))
    top = np.full((N, 3), "", dtype=object)
    merged = _merged_index(design)
    rows = check_target(target)
    t_src = source_widths(design, tolerances)
    n_red = 0
    rtol = (options or CertifyOptions()).exact_rtol
    for a in range(0, N, CHUNK):
        sl = slice(a, a + CHUNK)
        lg = legs(design, p[sl], R[sl])
        inverse = inverse_jacobian(lg.J)
        red = reduced_from_legs(design, lg, R[sl], inverse, tolerances, rows)
        n_red = red.G.shape[2]
        cond[sl] = red.cond
        status[np.arange(N)[sl][red.unassembled]] = "unreachable"
        ok = ~red.singular
        if not ok.any():
            continue
        Gh = red.G[ok] * red.t[ok][:, None, :]
        merged_cols = merge_parallel_batch(Gh)
        planes = [sorted({int(merged_cols.group[c]) for c in grp}) for grp in _planes(design)]
        val, sig_m, pad = exact.exact_max(merged_cols.Gh, [g for g in planes if len(g) > 2])
        sig = sig_m[:, merged_cols.group] * merged_cols.sign
        pad = pad + merged_cols.slack
        w, Rk = lg.w[ok], R[sl][ok]
        K = loop_matrix(design, w, Rk)
        x = sig[:, merged] * _coefficient_signs(K, merged) * t_src
        # the witness re-evaluated in the original sources: ‖J⁻¹[rows] K x‖
        lo, top3 = _witness_value(inverse[0][ok][:, rows], K, x, labels)
        # both bounds hold for the exact J⁻¹, not only for the computed one
        model = solve_error(lg.J[ok], inverse[0][ok], K, t_src, rows)
        lo = np.maximum(lo - model, 0.0)
        up = np.sqrt(val) + pad + model
        idx = np.arange(N)[sl][ok]
        lower[idx], upper[idx], witness[idx] = lo, up, x
        status[idx] = np.where(up - lo <= rtol * np.maximum(up, 1e-300), "exact", "certified")
        n_red = merged_cols.Gh.shape[2]
        path[idx] = "exact-enumeration" if n_red <= 10 else "exact-zonotope"
        top[idx] = top3
    return PoseCertificates(lower, upper, status, path, cond, witness, top, labels, n, n_red)


def _pose_by_pose(design, p, R, tolerances, target, method, options) -> PoseCertificates:
    N = p.shape[0]
    labels = tuple(s[0] for s in error_sources(design))
    out = dict(lower=np.zeros(N), upper=np.zeros(N), cond=np.zeros(N),
               status=np.empty(N, dtype=object), method=np.empty(N, dtype=object),
               witness=np.zeros((N, len(labels))), top=np.full((N, 3), "", dtype=object))
    n_red = 0
    for k in range(N):
        try:
            prob = error_problem(design, p[k], R[k], tolerances, target)
        except ValueError:  # cannot be assembled: nothing to certify
            out["upper"][k], out["cond"][k] = np.inf, np.inf
            out["status"][k] = out["method"][k] = "unreachable"
            continue
        c = certify(prob, method, options)
        out["lower"][k], out["upper"][k], out["cond"][k] = c.lower, c.upper, c.cond
        out["status"][k], out["method"][k], n_red = c.status, c.method, c.n_reduced
        if c.witness is not None:
            out["witness"][k] = c.witness
            out["top"][k] = c.top_contributors(prob)
    return PoseCertificates(labels=labels, n_variables=len(labels), n_reduced=n_red, **out)

"""Exact presolve of a :class:`BoxQP`: drop zero columns, merge parallel columns.

Columns ``g_j = α_j u`` along one direction ``u`` act through the single number
``Σ α_j x_j ∈ [-Σ|α_j| t_j, Σ|α_j| t_j]``: they merge into one variable of half-width
``T = Σ |α_j| t_j`` (the paper's pairing of δb with c and δa with d, 78 → 42, is a special
case; all per-strut sources merge further into one per strut). A column that is parallel only
to within ``parallel_rtol`` leaves a residual ``e_j = g_j - α_j u``; ``widening = Σ ‖e_j‖ t_j``
bounds what merging changed, and every upper bound of the reduced problem plus ``widening`` is
an upper bound of the original one (the ``merge`` part of
:class:`hexcert.bounds.core.Widening`). Each reduction maps a reduced corner back to the
original variables (``expand``), as cvxpy's reductions invert a solution.

>>> import numpy as np
>>> G = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
>>> r = presolve(BoxQP(G, [1.0, 1.0, 5.0]))
>>> r.problem.n, r.problem.t.tolist()
(1, [3.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import BoxQP


@dataclass(frozen=True)
class PresolveOptions:
    """``parallel_rtol``: largest ``‖e_j‖ / ‖g_j‖`` merged; ``zero_rtol``: columns with
    ``‖g_j‖ t_j`` below this fraction of ``Σ ‖g_j‖ t_j`` are dropped (their share goes to the widening)."""

    parallel_rtol: float = 1e-10
    zero_rtol: float = 1e-15


@dataclass(frozen=True)
class Reduction:
    """A reduced problem and the map back: original ``j`` → reduced ``group[j]`` with sign."""

    problem: BoxQP
    """The reduced problem."""
    group: np.ndarray
    """``(n,)`` reduced index of each original variable, -1 if dropped."""
    sign: np.ndarray
    """``(n,)`` sign of ``α_j``, the original column on its reduced one."""
    widening: float
    """Bound on what merging changed in ``‖Gx‖`` (zero for exactly parallel columns)."""
    t: np.ndarray
    """``(n,)`` the original half-widths."""

    @classmethod
    def drop_zero_widths(cls, problem: BoxQP) -> Reduction:
        """The problem without its variables of zero half-width (nothing merged)."""
        keep = problem.t > 0
        group = np.where(keep, np.cumsum(keep) - 1, -1)
        labels = tuple(lab for lab, k in zip(problem.labels, keep) if k)
        return cls(BoxQP(problem.G[:, keep], problem.t[keep], labels, cond=problem.cond),
                   group, np.ones(problem.n), 0.0, problem.t)

    @property
    def n_before(self) -> int:
        """Number of variables before presolve."""
        return self.t.shape[0]

    @property
    def n_after(self) -> int:
        """Number of variables after presolve."""
        return self.problem.n

    def expand(self, y) -> np.ndarray:
        """The original corner for a reduced corner ``y``: ``x_j = sign_j · sign(y_group) · t_j``."""
        y = np.asarray(y, dtype=float)
        s = np.sign(y[np.maximum(self.group, 0)]) if y.size else np.ones(self.t.shape)
        s = np.where((self.group < 0) | (s == 0), 1.0, s)
        return s * self.sign * self.t


def presolve(problem: BoxQP, options: PresolveOptions = PresolveOptions()) -> Reduction:
    """Merge parallel columns and drop zero ones; the reduced problem has the same maximum
    up to ``widening`` (zero for exactly parallel columns)."""
    G, t = problem.G, problem.t
    n = problem.n
    norms = np.linalg.norm(G, axis=0)
    weight = norms * t
    total = float(weight.sum())
    group = np.full(n, -1)
    sign = np.ones(n)
    widening = 0.0
    dirs: list[np.ndarray] = []
    widths: list[float] = []
    labels: list[list[str]] = []
    for j in np.argsort(-weight, kind="stable"):
        if weight[j] <= options.zero_rtol * total or weight[j] == 0:
            widening += float(weight[j])
            continue
        g = G[:, j]
        if dirs:
            U = np.array(dirs)
            alpha = U @ g
            resid = np.linalg.norm(g[None, :] - alpha[:, None] * U, axis=1)
            k = int(np.argmin(resid))
            if resid[k] <= options.parallel_rtol * norms[j]:
                group[j], sign[j] = k, 1.0 if alpha[k] >= 0 else -1.0
                widths[k] += abs(float(alpha[k])) * t[j]
                widening += float(resid[k]) * t[j]
                labels[k].append(problem.labels[j])
                continue
        dirs.append(g / norms[j])
        widths.append(float(norms[j] * t[j]))
        labels.append([problem.labels[j]])
        group[j] = len(dirs) - 1
    if dirs:
        Gr = np.array(dirs).T
    else:
        Gr = np.zeros((G.shape[0], 0))
    reduced = BoxQP(Gr, np.array(widths), tuple("+".join(ls) for ls in labels), cond=problem.cond)
    return Reduction(reduced, group, sign, widening, t)


@dataclass(frozen=True)
class BatchReduction:
    """Columns merged across a batch of scaled problems ``(N, r, m)``."""

    Gh: np.ndarray
    """``(N, r, m')`` the merged problems."""
    group: np.ndarray
    """``(m,)`` merged index of each column."""
    sign: np.ndarray
    """``(N, m)`` sign of each column on its merged one."""
    widening: np.ndarray
    """``(N,)`` bound on what merging changed (as in :class:`Reduction`)."""

    def expand(self, sigma: np.ndarray) -> np.ndarray:
        """Corners ``(N, m)`` of the unmerged problems for merged corners ``sigma`` ``(N, m')``."""
        return sigma[:, self.group] * self.sign

    def merged_groups(self, groups) -> list[list[int]]:
        """Each group of columns (e.g. a plane) as its merged columns, sorted and distinct."""
        return [sorted({int(self.group[c]) for c in g}) for g in groups]


def merge_parallel_batch(Gh: np.ndarray, options: PresolveOptions = PresolveOptions()
                         ) -> BatchReduction:
    """Merge the columns of ``Gh`` (scaled, ``G diag(t)``) that are parallel in every problem of
    the batch: the merged column is ``u Σ_j |ĝ_j·u|`` along the first column's direction u.

    A pair can only pass the test at every problem if it passes at the first one: all pairs are
    screened there in one vectorised pass, with twice the tolerance plus 64 eps (so that no
    rounding of the screen can drop a pair the full test would accept), and only the survivors
    are tested on the whole batch. The groups, the merged columns and the widening are those of
    testing every pair on the whole batch (:func:`_merge_candidates`)."""
    N, r, m = Gh.shape
    norms = np.linalg.norm(Gh, axis=1)  # (N, m)
    U = Gh / np.where(norms > 0, norms, 1.0)[:, None, :]
    # an empty batch passes every test (as testing every pair on it would)
    cand = (_merge_candidates(Gh[:1], U[:1], norms[:1], options.parallel_rtol) if N
            else np.ones((m, m), dtype=bool))
    group = np.full(m, -1)
    refs: list[int] = []
    for j in range(m):
        for k, i in enumerate(refs):
            if not cand[i, j]:
                continue
            alpha = np.einsum("nr,nr->n", U[:, :, i], Gh[:, :, j])
            resid = np.linalg.norm(Gh[:, :, j] - alpha[:, None] * U[:, :, i], axis=1)
            if np.all((resid <= options.parallel_rtol * norms[:, j]) & (norms[:, i] > 0)):
                group[j] = k
                break
        else:
            group[j] = len(refs)
            refs.append(j)
    # every column at once, with the operations of one column at a time: each column's α, its
    # residual and its share |α|·u; the widening and the merged columns are summed column by
    # column in order (the same sums, bit for bit)
    # (N, r, m) each column's reference, C-ordered like Gh (a fancy index on the last axis
    # would give the (N, m, r) memory order, and every product below would be strided)
    Ur = np.take(U, np.array(refs, dtype=np.intp)[group], axis=2)
    alpha = np.einsum("nrj,nrj->nj", Ur, Gh)
    resid = np.linalg.norm(Gh - alpha[:, None, :] * Ur, axis=1)
    share = np.abs(alpha)[:, None, :] * Ur
    widening = np.zeros(N)
    for j in range(m):
        widening += resid[:, j]
    sign = np.where(alpha >= 0, 1.0, -1.0)
    if len(refs) == m:  # nothing merged: each column is 0 + its share (+0.0 for a -0.0)
        out = np.ascontiguousarray(share)  # (no copy: Ur is C-ordered) the layout the
        out += 0.0                          # bounds' products were checked on
        return BatchReduction(out, group, sign, widening)
    out = np.zeros((N, r, len(refs)))
    rank = np.zeros(m, dtype=np.intp)  # place of each column within its group
    for j in range(1, m):
        rank[j] = np.count_nonzero(group[:j] == group[j])
    for k in range(int(rank.max(initial=0)) + 1):
        cols = np.flatnonzero(rank == k)
        out[:, :, group[cols]] += share[:, :, cols]
    return BatchReduction(out, group, sign, widening)


def _merge_candidates(Gh: np.ndarray, U: np.ndarray, norms: np.ndarray, rtol: float
                      ) -> np.ndarray:
    """``(m, m)``: pairs ``(i, j)`` that pass the parallel test with tolerance ``2·rtol`` at every
    problem of ``Gh`` (one or a few), in one vectorised pass; a superset of the pairs the exact
    test of :func:`merge_parallel_batch` accepts there (its rounding, a few eps·‖ĝ_j‖, is
    covered by the doubled tolerance plus ``64 eps``)."""
    alpha = np.einsum("nri,nrj->nij", U, Gh)  # (n, m_i, m_j)
    resid = np.linalg.norm(Gh[:, :, None, :] - alpha[:, None] * U[:, :, :, None], axis=1)
    tol = (2 * rtol + 64 * np.finfo(float).eps) * norms[:, None, :]
    ok = (resid <= tol) & (norms[:, :, None] > 0)
    return ok.all(axis=0)

"""Certify many poses of one design at once (the batched path behind workspace maps).

At each chunk of poses the structural presolve (:func:`hexcert.errors.reduced_from_legs`)
leaves one variable per strut (plus one per coordinate of a shared platform joint), columns
parallel at every pose of the chunk are merged (:func:`hexcert.bounds.presolve.
merge_parallel_batch`), and the certification core (:mod:`hexcert.bounds.core`) bounds them
all together by the chosen method: enumeration of 32 sign vectors for a 6-6 design, zonotope
vertices for the 6-3 design, or the SDP relaxation. Each witness is expanded back through
both reductions to the original error sources and re-evaluated as ``‖J⁻¹[rows] (K x)‖`` with
every source; the core's widening adds :func:`hexcert.errors.solve_error`, so that both bounds
hold for the exact first-order model. The tolerances are brought to unit scale first (a power
of two, :class:`hexcert.bounds.core.Scale`): the bounds are homogeneous in them, and the
widening scales the results back (the argument is in :mod:`hexcert.bounds.core`, *Scaling*).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._checks import as_poses, check_instance, check_option
from .bounds.core import METHODS, CertifyOptions, Scale, Widening, cover_underflow, solve, status_of
from .bounds.presolve import merge_parallel_batch
from .errors import Tolerances, check_target, inverse_jacobian, reduced_from_legs, source_widths
from .kinematics import Legs, legs
from .nonlinear import MODELS, UNBOUNDED, certify_nonlinear
from .pose_boxes import check_pose_boxes
from .sources import FIELDS

if TYPE_CHECKING:
    from .designs.base import Design

CHUNK = 2048
"""Poses certified together (bounds the memory of one batch: at 2048 the loop matrix of a
6-6 design, 7.7 MB, stays in cache, about 10% faster than 4096 on the Table 1 map)."""

STATUSES = ("exact", "certified", "fallback", "singular", "unreachable", "nonlinear-unbounded")
"""Every status a pose can have (``"nonlinear-unbounded"``: ``model="nonlinear"`` and no proof
at the pose, :mod:`hexcert.nonlinear`)."""


@dataclass(frozen=True)
class PoseCertificates:
    """Certified intervals for N poses: arrays ``(N,)`` unless noted."""

    lower: NDArray[np.float64]
    """Value of the witness at each pose (less the model error)."""
    upper: NDArray[np.float64]
    """Proved upper bound (``inf`` where singular or unreachable)."""
    status: NDArray[np.object_]
    """One of :data:`STATUSES`: ``"singular"`` (cond(J) too large, ``upper = inf``) and
    ``"unreachable"`` (the robot cannot be assembled there, ``upper = inf``) beside the core's
    ``"exact"``, ``"certified"``, ``"fallback"``."""
    method: NDArray[np.object_]
    """The path taken at each pose."""
    cond: NDArray[np.float64]
    """cond(J)."""
    witness: NDArray[np.float64]
    """``(N, n)`` corners in the original error sources."""
    top: NDArray[np.object_]
    """``(N, 3)`` labels of the three largest contributors, with the witness's sign."""
    labels: tuple
    """Names of the n sources."""
    n_variables: int
    """Number of original sources."""
    n_reduced: int
    """Variables the core bounded (after both reductions)."""
    value: NDArray[np.float64] | None = None
    """``(N,)`` the witness's ``‖Gx‖`` on every source, before the model widening (0 where
    singular or unreachable)."""
    field_contribution: NDArray[np.float64] | None = None
    """``(N, 6)`` each field of :class:`hexcert.Tolerances`' contribution ``Σ (g_j x_j)·e`` at
    the first-order witness, in the order of :data:`hexcert.sources.FIELDS`; they add up to
    ``value``."""
    model: str = "first-order"
    """The error model the interval is for: ``"first-order"`` (``G x``) or ``"nonlinear"``
    (the real robot, :mod:`hexcert.nonlinear`)."""
    upper_first_order: NDArray[np.float64] | None = None
    """``(N,)`` the first-order upper bound (``upper`` itself for the first-order model)."""

    @property
    def gap(self) -> NDArray[np.float64]:
        """``upper - lower``."""
        return self.upper - self.lower

    @property
    def relative_gap(self) -> NDArray[np.float64]:
        """``(upper - lower) / upper`` (0 where both are 0, 1 where upper is inf)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            rg = np.where(self.upper > 0, self.gap / self.upper, 0.0)
        return np.where(np.isfinite(self.upper), rg, 1.0)


def top_labels(contributions: NDArray[np.float64], x: NDArray[np.float64], labels: tuple,
               k: int = 3) -> NDArray[np.object_]:
    """Labels of the ``k`` largest contributions per row, with the witness's sign (``+dq[2]``).

    The largest ``k`` are taken one ``argmax`` at a time (each then set aside), 6× faster
    than a partition and a sort for ``k = 3`` of 78; of tied contributions the first
    source's comes first. ``contributions`` is left as it was."""
    if contributions.shape[1] > k:
        rows = np.arange(contributions.shape[0])
        order = np.empty((rows.size, k), dtype=np.intp)
        taken = np.empty((rows.size, k))
        for j in range(k):
            order[:, j] = contributions.argmax(axis=1)
            taken[:, j] = contributions[rows, order[:, j]]
            contributions[rows, order[:, j]] = -np.inf
        for j in range(k):
            contributions[rows, order[:, j]] = taken[:, j]
    else:
        order = np.argsort(-contributions, axis=1)[:, :k]
    signed = _signed_labels(tuple(labels))
    negative = (np.take_along_axis(x, order, axis=1) < 0).astype(np.intp)
    return signed[negative, order]


@cache
def _signed_labels(labels: tuple) -> NDArray[np.object_]:
    """``(2, n)``: ``"+label"`` and ``"-label"`` of every source (built once per layout)."""
    out = np.array([["+" + lab for lab in labels], ["-" + lab for lab in labels]], dtype=object)
    out.setflags(write=False)
    return out


def certify_poses(design: Design, positions, rotations, tolerances: Tolerances,
                  target: str = "position", method: str = "auto",
                  options: CertifyOptions | None = None,
                  model: str = "first-order") -> PoseCertificates:
    """Certified worst-case error at each of N poses, of the first-order model or of the real
    robot.

    Parameters
    ----------
    design : Design
        The hexapod.
    positions : array_like, shape (N, 3) or (3,)
        Tool points in the base frame.
    rotations : array_like, shape (N, 3, 3) or (3, 3)
        Platform-to-base rotations (one is broadcast over the positions).
    tolerances : Tolerances
        Half-widths of every error source.
    target : {"position", "orientation"}
        ``δr`` (length units) or ``δΩ`` (radians).
    method : {"auto", "relaxation", "exact"}
        A registered method of :data:`hexcert.bounds.core.METHODS`.
    options : CertifyOptions, optional
        Tolerances and limits of the core.
    model : {"first-order", "nonlinear"}
        ``"first-order"``: the interval holds for ``G x``. ``"nonlinear"``: for the real robot
        (its actuators at the nominal commands, the assembly continued from the nominal pose;
        :mod:`hexcert.nonlinear`): ``lower`` is the true error at ``witness`` (where the
        closure's rounding hides it, at tiny tolerances, a proved lower bound of it), ``upper`` is
        proved, or ``inf`` with status ``"nonlinear-unbounded"`` where no proof is possible;
        ``upper_first_order`` keeps the first-order bound. ``value``, ``top`` and
        ``field_contribution`` stay those of the first-order witness.

    Returns
    -------
    PoseCertificates
        ``lower ≤ max ‖e(x)‖ ≤ upper`` at every pose for the chosen model, the witnesses in the
        original sources, statuses (``unreachable`` where the robot cannot be assembled,
        ``singular`` where J is).

    Raises
    ------
    TypeError
        ``tolerances`` is not a :class:`Tolerances`, or ``target`` / ``method`` not a string.
    ValueError
        A misspelt ``target`` or ``method``, or poses of the wrong shape, not finite, or with
        rotations that are not rotations.
    """
    check_option(method, "method", METHODS)
    check_option(model, "model", MODELS)
    rows = check_target(target)
    opts = options or CertifyOptions()
    check_pose_boxes(opts.pose_boxes, model)
    check_instance(tolerances, "tolerances", Tolerances)
    p, R, _ = as_poses(positions, rotations)
    t_sources = source_widths(design, tolerances)
    scale = Scale.of(t_sources)
    tolerances = Tolerances(**{k: scale.down(getattr(tolerances, k)) for k in FIELDS})
    labels = tuple(s.label for s in design.error_sources)
    N, n = p.shape[0], len(labels)
    out = PoseCertificates(
        lower=np.zeros(N), upper=np.full(N, np.inf), status=np.full(N, "singular", dtype=object),
        method=np.full(N, "exact-enumeration", dtype=object), cond=np.full(N, np.inf),
        witness=np.zeros((N, n)), top=np.full((N, 3), "", dtype=object), labels=labels,
        n_variables=n, n_reduced=0, value=np.zeros(N), field_contribution=np.zeros((N, 6)))
    assert out.value is not None and out.field_contribution is not None
    by_field = np.zeros((n, len(FIELDS)))
    by_field[np.arange(n), [FIELDS.index(s.kind.field) for s in design.error_sources]] = 1.0
    n_red = 0
    geometry: list[tuple[Legs, NDArray[np.float64]]] = []     # for the nonlinear model
    for a in range(0, N, CHUNK):
        sl = slice(a, min(a + CHUNK, N))
        lg = legs(design, p[sl], R[sl])
        inverse = inverse_jacobian(lg.J)
        if model == "nonlinear":
            geometry.append((lg, inverse[0]))
        red = reduced_from_legs(design, lg, R[sl], inverse, tolerances, rows,
                                with_sources=True)
        out.cond[sl] = red.cond
        if red.unassembled.any():
            out.status[a + np.flatnonzero(red.unassembled)] = "unreachable"
        n_red = red.G.shape[2]
        ok = ~red.singular
        if not ok.any():
            continue
        # slices where every pose is regular: no copies of G, K and the outputs
        at = slice(None) if ok.all() else ok
        idx = sl if ok.all() else a + np.flatnonzero(ok)
        merged = merge_parallel_batch(red.G[at] * red.t[at][:, None, :])
        planes = [g for g in merged.merged_groups(red.planes) if len(g) > 2]
        bound = solve(merged.Gh, method, opts, planes)
        xs = red.expand(merged.expand(bound.sigma), at)
        value, contributions = red.value(xs, at)
        x = np.copysign(t_sources, xs)
        assert red.model_error is not None
        widening = Widening(merge=merged.widening, model=red.model_error[at], scale=scale)
        lo, up = widening.lower(value), widening.upper(cover_underflow(bound.upper))
        out.lower[idx], out.upper[idx], out.witness[idx] = lo, up, x
        out.status[idx] = status_of(lo, up, bound.certified, opts.exact_rtol)
        out.method[idx] = bound.path
        out.top[idx] = top_labels(contributions, x, labels)
        out.value[idx] = value
        out.field_contribution[idx] = contributions @ by_field
        n_red = merged.Gh.shape[2]
    if model == "nonlinear":
        kept = (Legs.join([g[0] for g in geometry]),
                geometry[0][1] if len(geometry) == 1 else np.concatenate([g[1] for g in geometry])) \
            if geometry else None
        return _nonlinear(design, p, R, t_sources, rows, out, n_red, opts, kept)
    return PoseCertificates(out.lower, out.upper, out.status, out.method, out.cond, out.witness,
                            out.top, labels, n, n_red, out.value, out.field_contribution,
                            "first-order", out.upper)


def _nonlinear(design: Design, p, R, t_sources, rows: slice, fo: PoseCertificates, n_red: int,
               opts: CertifyOptions, geometry=None) -> PoseCertificates:
    """The real robot's interval from the first-order certificates ``fo`` (and the first-order
    pass's legs and ``J⁻¹``, ``geometry``)."""
    regular = np.isin(fo.status, ("exact", "certified", "fallback"))
    nl = certify_nonlinear(design, p, R, t_sources, rows, fo.upper, fo.witness, regular,
                           fo.lower, fo.cond, geometry, opts.pose_boxes)
    status = fo.status.copy()
    proved = regular & nl.proved
    if proved.any():
        status[proved] = status_of(nl.lower[proved], nl.upper[proved],
                                   fo.status[proved] != "fallback", opts.exact_rtol)
    status[regular & ~nl.proved] = UNBOUNDED
    lower = np.where(regular, nl.lower, 0.0)
    witness = np.where(regular[:, None], nl.witness, 0.0)
    return PoseCertificates(lower, np.where(proved, nl.upper, np.inf), status, fo.method,
                            fo.cond, witness, fo.top, fo.labels, fo.n_variables, n_red, fo.value,
                            fo.field_contribution, "nonlinear", fo.upper)

"""The tolerance budget: each tolerance field's share of the certified worst case, and its
sensitivity.

At a pose the first-order error of a corner ``x`` of the tolerance box is ``‖Gx‖``; along the
error direction ``e = Gx/‖Gx‖`` it splits into the contribution of each source,

    ‖Gx‖ = Σ_j c_j,    c_j = (g_j x_j)·e,

so that, summed over the sources of a group (a :class:`hexcert.Tolerances` field, a strut, a
physical platform joint), the contributions add up to the witness's value exactly. At the
maximising corner every ``c_j ≥ 0`` (flipping ``x_j`` could otherwise only raise ``‖Gx‖``).

**Sensitivity.** The exact first-order worst case ``W(t) = max_σ ‖G Diag(σ) t‖`` is a convex,
piecewise-linear (in each direction of ``t``) function of the half-widths. By Danskin's theorem,
where the maximising corner σ is unique its gradient is ``∂W/∂t_j = (g_j σ_j)·e``; for a group
whose half-widths are ``τ_k`` times fixed ratios (``τ_k`` the largest), scaling the group gives

    ∂W/∂τ_k = Σ_{j∈k} (g_j σ_j)·e · t_j/τ_k = contribution_k / τ_k,

and ``Σ_{j∈k} |g_j·e|`` (the derivative from 0) for a group with ``τ_k = 0``.

**Ties.** Where several corners tie for the maximum (a symmetric pose: the 6-3 platform at
its home pose, Table 1's design on its axis for the orientation error), ``W`` has a kink and
``∂W/∂τ_k`` is one-sided. Danskin's theorem gives the right derivative (``τ_k + h``, a looser
tolerance) as the largest of the tied corners' derivatives, and the left one (``τ_k − h``) as
the smallest; the witness's own corner gives only a subgradient, which may fall anywhere in
between. :func:`pose_budget` therefore enumerates the corners of the merged box (σ and −σ
once) wherever that is cheap (``N · 2^(m-1) ≤`` :data:`TIE_CORNERS`, and ``W > 0``), finds
every corner within :data:`TIE_RTOL` of the maximum, and reports the largest derivative: the
rate at which the worst case grows when the tolerance is loosened. Elsewhere (large batches)
the sensitivity is the witness's subgradient, and ``Budget.tied`` is 0 there to say so.

>>> import hexcert as hc, numpy as np
>>> d = hc.designs.load("jelenkovic2004-table1")
>>> b = pose_budget(d, [0, 0, 35.0], np.eye(3), hc.Tolerances.uniform(0.01))
>>> bool(np.isclose(b.contribution.sum(), b.worst[0]))
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ._checks import as_poses, check_instance, check_option
from .errors import Tolerances, check_target, inverse_jacobian, reduced_from_legs, source_widths
from .kinematics import legs
from .poses import CHUNK, PoseCertificates, certify_poses
from .sources import FIELDS

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]

GROUPINGS = ("field", "strut", "source")
"""How sources are grouped in a budget: per :class:`hexcert.Tolerances` field, per strut (and
per physical platform joint, for the platform's sources), or one source at a time."""

TIE_CORNERS = 2**20
"""Most corners (poses × ``2^(m-1)``, m merged variables) :func:`pose_budget` enumerates to
find every maximising corner at a tie; beyond it the sensitivity is the witness's subgradient."""
TIE_RTOL = 1e-9
"""A corner whose value is within ``TIE_RTOL · W`` of the maximum ``W`` counts as tied (exact
ties at symmetric poses differ by rounding only, ~1e-15 W)."""

SHARE_COLUMNS = tuple(f"share_{f}" for f in FIELDS)
"""The budget columns of a certified table: each field's fraction of ``lower`` at the witness."""


@dataclass(frozen=True)
class Budget:
    """The budget of N poses over K groups of sources; arrays ``(N, K)`` unless noted."""

    groups: tuple[str, ...]
    """Names of the K groups (field names, ``strut[i]`` / ``joint[j]``, or source labels)."""
    worst: FloatArray
    """``(N,)`` ‖Gx‖ at the witness (the contributions add up to it)."""
    contribution: FloatArray
    """``Σ_{j∈k} (g_j x_j)·e``: the group's part of the worst case."""
    sensitivity: FloatArray
    """``∂W/∂τ_k``: the worst case's rate of change per unit of the group's largest half-width
    (its other half-widths scaled with it). Where ``tied > 0``, the right derivative (the
    tolerance loosened): the largest over the maximising corners; where ``tied == 0``, the
    derivative along the witness's corner (a subgradient: equal to it unless corners tie)."""
    width: FloatArray
    """``(K,)`` the group's largest half-width ``τ_k``."""
    tied: NDArray[np.int_] | None = None
    """``(N,)`` maximising corners found by enumeration (σ and −σ counted once; 1: a unique
    maximum, 2 or more: a tie); 0 where they were not enumerated (see :data:`TIE_CORNERS`)."""

    @property
    def share(self) -> FloatArray:
        """``contribution / worst`` (0 where the worst case is 0)."""
        w = self.worst[:, None]
        return np.where(w > 0, self.contribution / np.where(w > 0, w, 1.0), 0.0)

    def frame(self, pose: int = 0) -> pd.DataFrame:
        """One pose's budget as a table: one row per group."""
        return pd.DataFrame({"width": self.width, "contribution": self.contribution[pose],
                             "share": self.share[pose], "sensitivity": self.sensitivity[pose]},
                            index=pd.Index(self.groups, name="group"))


def _group_of(design: Design, by: str) -> tuple[tuple[str, ...], NDArray[np.int_]]:
    """Group names and the group of each source."""
    sources = design.error_sources
    if by == "field":
        names = tuple(FIELDS)
        return names, np.array([names.index(s.kind.field) for s in sources])
    if by == "source":
        return tuple(s.label for s in sources), np.arange(len(sources))
    keys = [f"strut[{s.struts[0]}]" if len(s.struts) == 1 else f"joint[{s.index}]"
            for s in sources]
    names = tuple(dict.fromkeys(sorted(keys, key=lambda k: (k.startswith("joint"), k))))
    return names, np.array([names.index(k) for k in keys])


def pose_budget(design: Design, positions, rotations, tolerances: Tolerances,
                target: str = "position", by: str = "field",
                certificates: PoseCertificates | None = None) -> Budget:
    """The tolerance budget at each of N poses: contribution, share and sensitivity per group.

    Parameters
    ----------
    design : Design
        The hexapod.
    positions, rotations : array_like, shapes (N, 3), (N, 3, 3) (or one pose)
        The poses.
    tolerances : Tolerances
        Half-widths of every error source.
    target : {"position", "orientation"}
        ``δr`` or ``δΩ``.
    by : {"field", "strut", "source"}
        The groups (:data:`GROUPINGS`).
    certificates : PoseCertificates, optional
        :func:`hexcert.certify_poses` of the same poses, if already computed (its witnesses
        are used); certified here otherwise.

    Returns
    -------
    Budget
        Contributions adding up to the witness's ``‖Gx‖`` at each pose. Fields that are not
        sources of the design have contribution 0. Singular or unassembled poses are all 0.
    """
    check_option(by, "by", GROUPINGS)
    rows = check_target(target)
    check_instance(tolerances, "tolerances", Tolerances)
    p, R, _ = as_poses(positions, rotations)
    pc = certificates if certificates is not None else certify_poses(design, p, R, tolerances,
                                                                      target)
    if pc.witness.shape[0] != p.shape[0]:
        raise ValueError(f"certificates: expected {p.shape[0]} poses, got {pc.witness.shape[0]}")
    names, group = _group_of(design, by)
    N, K = p.shape[0], len(names)
    onehot = np.zeros((group.size, K))
    onehot[np.arange(group.size), group] = 1.0
    worst, contribution, slope = np.zeros(N), np.zeros((N, K)), np.zeros((N, K))
    tied, right = np.zeros(N, dtype=int), np.zeros((N, K))
    derivative: list[tuple[int, FloatArray, FloatArray]] = []
    for a in range(0, N, CHUNK):
        sl = slice(a, a + CHUNK)
        lg = legs(design, p[sl], R[sl])
        red = reduced_from_legs(design, lg, R[sl], inverse_jacobian(lg.J), tolerances, rows,
                                with_sources=True)
        assert red.K is not None and red.Jinv_rows is not None
        x = np.where(red.singular[:, None], 0.0, pc.witness[sl])
        K_, Ji = np.nan_to_num(red.K), np.nan_to_num(red.Jinv_rows)
        v = (Ji @ (K_ @ x[:, :, None]))[:, :, 0]
        nv = np.linalg.norm(v, axis=1)
        e = v / np.where(nv > 0, nv, 1.0)[:, None]
        ge = (np.swapaxes(K_, 1, 2) @ (np.swapaxes(Ji, 1, 2) @ e[:, :, None]))[:, :, 0]  # g_j·e
        worst[sl] = nv
        contribution[sl] = (ge * x) @ onehot
        slope[sl] = np.abs(ge) @ onehot
        if N * 2.0 ** (red.G.shape[2] - 1) <= TIE_CORNERS:
            for i in np.flatnonzero(~red.singular & (nv > 0)).tolist():
                tied[a + i], own, own_slope = _tied_derivatives(red, i, onehot)
                derivative.append((a + i, own, own_slope))
    t = source_widths(design, tolerances)
    width = np.zeros(K)
    np.maximum.at(width, group, t)
    for i, own, own_slope in derivative:  # the largest derivative over the tied corners
        right[i] = np.where(width > 0, own / np.where(width > 0, width, 1.0),
                            own_slope).max(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sensitivity = np.where(width > 0, contribution / np.where(width > 0, width, 1.0), slope)
    enumerated = tied > 0
    sensitivity[enumerated] = right[enumerated]
    return Budget(names, worst, contribution, sensitivity, width, tied)


def _tied_derivatives(red, i: int, onehot: FloatArray) -> tuple[int, FloatArray, FloatArray]:
    """At pose ``i`` of a reduced batch: the number of maximising corners of the merged box
    (σ and −σ once), and for each of them the group contributions ``Σ_{j∈k} (g_j x_j)·e``
    and slopes from 0 ``Σ_{j∈k} |g_j·e|`` ``(n_tied, K)`` (the derivatives of the module
    docstring, per tied corner)."""
    Gt = red.G[i] * red.t[i]  # (3, m)
    m = Gt.shape[1]
    signs = 1.0 - 2.0 * ((np.arange(2 ** (m - 1))[:, None] >> np.arange(m - 1)) & 1)
    sigma = np.hstack([np.ones((signs.shape[0], 1)), signs])  # σ_1 = +1: −σ has the same value
    value = np.linalg.norm(sigma @ Gt.T, axis=1)
    top = np.flatnonzero(value >= value.max() * (1 - TIE_RTOL))
    x = red.expand(sigma[top], slice(i, i + 1))  # (n_tied, n) corners on the sources
    Ji, K_ = red.Jinv_rows[i], red.K[i]
    v = x @ (Ji @ K_).T  # (n_tied, 3)
    e = v / np.linalg.norm(v, axis=1, keepdims=True)
    ge = e @ (Ji @ K_)  # (n_tied, n): g_j·e
    return top.size, (ge * x) @ onehot, np.abs(ge) @ onehot


def share_columns(design: Design, positions, rotations, tolerances: Tolerances, target: str,
                  certificates: PoseCertificates) -> dict[str, FloatArray]:
    """``share_<field>`` for every field of :class:`hexcert.Tolerances`: the field's
    fraction of the witness's value (0 for fields that are not sources of the design)."""
    pc = certificates
    if pc.value is None or pc.field_contribution is None:  # certificates built by hand
        share = pose_budget(design, positions, rotations, tolerances, target, "field", pc).share
    else:
        w = pc.value[:, None]
        share = np.where(w > 0, pc.field_contribution / np.where(w > 0, w, 1.0), 0.0)
    return {c: share[:, k] for k, c in enumerate(SHARE_COLUMNS)}


def map_budget(table: pd.DataFrame) -> pd.DataFrame:
    """Over a certified table with the ``share_<field>`` columns: per field, its share at the
    worst pose (largest ``upper``), its mean and largest share over the map, and the fraction
    of poses where it is the largest contributor."""
    cols = [c for c in SHARE_COLUMNS if c in table.columns]
    if not cols or not len(table):
        return pd.DataFrame(columns=["at_worst", "mean", "max", "largest_on"])
    shares = table[cols].to_numpy()
    worst = table["upper"].to_numpy().argmax()
    largest = np.bincount(shares.argmax(axis=1), minlength=len(cols)) / len(table)
    out = pd.DataFrame({"at_worst": shares[worst], "mean": shares.mean(axis=0),
                        "max": shares.max(axis=0), "largest_on": largest},
                       index=pd.Index([c[len("share_"):] for c in cols], name="field"))
    return out[(out["max"] > 0) | (out["at_worst"] > 0)]


def worst_pose_budget(design: Design, tolerances: Tolerances, table: pd.DataFrame,
                      target: str = "position", by: str = "field") -> tuple[pd.Series, Budget]:
    """The budget at the pose of a certified table with the largest ``upper``: its row, and
    the :class:`Budget` of that one pose (with the sensitivities)."""
    from .rotations import tilt_azimuth

    row = table.loc[table["upper"].idxmax()]
    R = tilt_azimuth(np.radians(row["tilt_deg"]), np.radians(row["azimuth_deg"]),
                     np.radians(row["spin_deg"]))
    p = np.array([row["x"], row["y"], row["z"]], dtype=float)
    return row, pose_budget(design, p, R, tolerances, target, by)


def budget_table(design: Design, tolerances: Tolerances, table: pd.DataFrame,
                 target: str = "position") -> pd.DataFrame:
    """The budget of a certified map, one row per tolerance field of the design: at the worst
    pose its half-width, contribution, share and sensitivity ``∂upper/∂t``; over the map its
    mean share and the fraction of poses where it contributes most."""
    _, b = worst_pose_budget(design, tolerances, table, target)
    out = b.frame(0)
    design_fields = [k.field for k in design.source_kinds]
    out = out.loc[[f for f in FIELDS if f in design_fields]]
    over = map_budget(table)
    out["mean_share"] = over["mean"].reindex(out.index).fillna(0.0)
    out["largest_on"] = over["largest_on"].reindex(out.index).fillna(0.0)
    out.attrs["tied"] = int(b.tied[0]) if b.tied is not None else 0
    out.attrs["sensitivity_note"] = sensitivity_note(out.attrs["tied"])
    return out


def sensitivity_note(tied: int) -> str:
    """What the sensitivity of a budget is, from ``Budget.tied`` at its pose ("" for a
    unique maximising corner, where it is the derivative)."""
    if tied == 1:
        return ""
    if tied > 1:
        return (f"{tied} corners of the tolerance box tie for the worst case at this pose, so "
                "d upper/d t is one-sided: the sensitivity is the largest of their "
                "derivatives, the rate at which the worst case grows when the tolerance is "
                "loosened (tightening it may lower it more slowly)")
    return ("the sensitivity is the derivative along the witness's corner, a subgradient: "
            "where corners tie for the worst case, loosening a tolerance may raise it faster")

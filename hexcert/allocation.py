"""Tolerance allocation: the cheapest tolerances whose certified worst case stays below ``E``
at every pose of a workspace map.

**The problem.** One half-width ``τ_k`` per :class:`hexcert.Tolerances` field ``k`` (its other
half-widths keep their ratios to it: ``t_j = τ_k r_j``, ``max r_j = 1``), and

    minimise  Σ_k c_k / τ_k      (or: maximise a common scale α, τ_k = α τ⁰_k)
    s.t.      W_P(τ) ≤ E  at every pose P of the map,   lo_k ≤ τ_k ≤ hi_k,  τ_k fixed,

where ``W_P(τ) = max_σ ‖G_P Diag(σ) t‖`` is the exact first-order worst case. In the merged
layout (:func:`hexcert.errors.reduced_error_matrices`: one variable per strut, and per
coordinate of a shared platform joint) the merged half-widths are linear in τ,
``t̂_P = Σ_k τ_k T_{P,k}``, so for each corner σ of the merged box

    ‖Σ_k τ_k v_{P,k}(σ)‖ ≤ E,   v_{P,k}(σ) = Ĝ_P Diag(σ) T_{P,k},

is a second-order cone constraint on τ, and ``W_P(τ) ≤ E`` is all of them. The set is convex.

**Cutting planes.** Only a few (pose, σ) pairs are active. Each round solves the problem with
the cones found so far (cvxpy + Clarabel), certifies every pose of the map at the answer by the
batched exact path (:func:`hexcert.bounds.core.solve`: its σ is the maximising corner, the
most violated cone of the pose), and adds the cones of the ``AllocationOptions.cuts_per_round``
most violated poses; it stops when no pose exceeds ``E (1 + rtol)``. Every cone is valid for
every τ, so each round's cost is a lower bound on the optimum.

**Finishing.** The answer is pulled back inside by convexity: with ``τ_lo`` the fixed fields
and lower limits, ``W(τ_lo + α(τ - τ_lo)) ≤ α W(τ) + (1-α) W(τ_lo)``, so
``α = (E - W(τ_lo)) / (W(τ) - W(τ_lo))`` makes the worst case ``≤ E``; then it is re-certified
with :func:`hexcert.certify_workspace` (``Allocation.worst``), which holds it to its own
rounding pads, and shrunk again in the rare case those push it above ``E``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ._checks import as_scalar, check_instance, check_option
from .bounds.core import CertifyOptions, solve
from .bounds.presolve import merge_parallel_batch
from .errors import TARGETS, Tolerances, inverse_jacobian, reduced_from_legs
from .exceptions import InputError
from .kinematics import legs
from .poses import CHUNK
from .sources import FIELDS, KINDS
from .tables import certify_workspace
from .workspace import WorkspaceOptions, workspace

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]

COSTS = ("reciprocal", "scale")
"""The cost models: ``Σ c_k / τ_k`` (weights ``c_k``, default 1) or the largest common scale."""


@dataclass(frozen=True)
class AllocationOptions:
    """Every tolerance and limit of the cutting-plane allocation."""

    rtol: float = 1e-5
    """A pose is violated when its worst case exceeds ``E (1 + rtol)``."""
    cuts_per_round: int = 256
    """The most violated poses whose cones are added in one round."""
    initial_cuts: int = 64
    """Poses of the largest worst case at the starting tolerances, added before the first
    solve."""
    max_rounds: int = 60
    """Rounds before giving up (``RuntimeError``)."""
    shrink_margin: float = 1e-9
    """Relative room left below ``E`` when the answer is pulled back inside."""


@dataclass(frozen=True)
class Round:
    """One cutting-plane round: the cone program's answer, and the cuts it added."""

    cost: float
    """The optimum with the cones found so far (a lower bound on the allocation's cost)."""
    worst: float
    """The largest worst case on the map at this round's answer, ``max_P W_P(τ)``."""
    violated: int
    """Poses above ``E (1 + rtol)`` at this round's answer (0 in the last round)."""
    added: NDArray[np.int_]
    """``(n,)`` the poses whose cones were added after this round (the most violated)."""
    added_worst: FloatArray
    """``(n,)`` their worst case ``W_P(τ)`` at this round's answer (each above the limit)."""
    added_sigma: NDArray[np.int8]
    """``(n, m)`` their maximising corners σ in the merged layout: the cones' sign patterns."""


@dataclass(frozen=True)
class Allocation:
    """The allocated tolerances and how they were found."""

    tolerances: Tolerances
    """The allocation (fixed fields at their values; fields not sources of the design at 0)."""
    cost: float
    """The objective: ``Σ c_k / τ_k`` over the free fields (``1/α`` for the ``"scale"`` cost)."""
    worst: float
    """The re-certified worst case: the largest ``upper`` of :func:`hexcert.certify_workspace`
    on the map with :attr:`tolerances` (``≤ max_error``)."""
    rounds: int
    """Cutting-plane rounds (solves of the cone program)."""
    constraints: int
    """Second-order cone constraints in the last round."""
    max_error: float
    widths: dict[str, float]
    """Field → its largest half-width ``τ_k`` (free and fixed fields)."""
    free: tuple[str, ...]
    """The fields that were allocated."""
    weights: dict[str, float]
    """Cost weights of the free fields (1 for the ``"scale"`` cost)."""
    poses: int
    """Poses of the map."""
    seconds: dict[str, float] = field(default_factory=dict)
    """Time spent: ``map`` (the reduced model of every pose), ``solve`` (cone programs),
    ``screen`` (checking the map each round), ``certify`` (the final re-certification)."""
    table: Any = None
    """The re-certified table (:func:`hexcert.certify_workspace`)."""
    history: tuple[Round, ...] = ()
    """Every round, in order (:class:`Round`)."""
    seed: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))
    """The poses whose cones were added before the first solve (the largest worst cases at
    the reference tolerances, :attr:`AllocationOptions.initial_cuts`)."""

    def summary(self) -> pd.DataFrame:
        """One row per field: allocated half-width, whether it was free, and its weight."""
        return pd.DataFrame({"half_width": self.widths,
                             "free": {k: k in self.free for k in self.widths},
                             "weight": {k: self.weights.get(k, np.nan) for k in self.widths}})


def _check_fields(mapping, name: str, design_fields) -> dict:
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise TypeError(f"{name}: expected a dict of field -> value, got {type(mapping).__name__}")
    for key in mapping:
        if key not in FIELDS:
            raise InputError(f"{name}: unknown tolerance field {key!r}; expected one of "
                             f"{', '.join(FIELDS)}")
        if key not in design_fields:
            raise InputError(f"{name}: {key!r} is not an error source of this design (its "
                             f"fields: {', '.join(design_fields)})")
    return dict(mapping)


def _shape(value, key: str) -> tuple[float, np.ndarray]:
    """A field's largest half-width and its ratios (largest 1) from a tolerance value."""
    arr = np.asarray(getattr(Tolerances(**{key: value}), key), dtype=float)
    top = float(arr.max())
    return top, (arr / top if top > 0 else np.ones_like(arr))


class _Map:
    """The reduced model at every pose of the map, linear in the field half-widths."""

    def __init__(self, design: Design, p, R, rows: slice, shapes: dict[str, np.ndarray]):
        self.fields = tuple(shapes)
        Gs, Ts, sing = [], [], []
        for a in range(0, p.shape[0], CHUNK):
            sl = slice(a, a + CHUNK)
            lg = legs(design, p[sl], R[sl])
            inv = inverse_jacobian(lg.J)
            T = []
            for k in self.fields:
                red = reduced_from_legs(design, lg, R[sl], inv, Tolerances(**{k: shapes[k]}), rows)
                T.append(red.t)
            Gs.append(red.G)
            Ts.append(np.stack(T))
            sing.append(red.singular)
            self.planes = list(red.planes)
        self.G = np.concatenate(Gs)
        self.T = np.concatenate(Ts, axis=1)  # (F, N, m)
        self.singular = np.concatenate(sing)

    def worst(self, tau: FloatArray, options: CertifyOptions) -> tuple[FloatArray, FloatArray]:
        """``W_P(τ)`` (the value of the maximising corner) and the corner σ at every pose."""
        N, _, m = self.G.shape
        value, sigma = np.zeros(N), np.ones((N, m))
        for a in range(0, N, CHUNK):
            sl = slice(a, a + CHUNK)
            Gh = self.G[sl] * np.einsum("f,fnm->nm", tau, self.T[:, sl])[:, None, :]
            merged = merge_parallel_batch(Gh)
            planes = [g for g in merged.merged_groups(self.planes) if len(g) > 2]
            b = solve(merged.Gh, "exact", options, planes)
            sigma[sl] = merged.expand(b.sigma)
            value[sl] = np.linalg.norm(np.einsum("nrm,nm->nr", Gh, sigma[sl]), axis=1)
        return value, sigma

    def cones(self, idx, sigma) -> FloatArray:
        """``v_{P,k}(σ)`` for poses ``idx`` and their corners, ``(len(idx), 3, F)``."""
        return np.einsum("nrm,nm,fnm->nrf", self.G[idx], sigma, self.T[:, idx])


def allocate(design: Design, max_error: float, spacing: float = 2.0, cone_deg: float = 20.0,
             target: str = "position", cost=None, fixed: dict | None = None,
             limits: dict | None = None, tolerances: Tolerances | None = None,
             workspace_options: WorkspaceOptions | None = None,
             options: AllocationOptions | None = None, jobs: int = 1) -> Allocation:
    """The cheapest tolerances whose certified worst case is at most ``max_error`` everywhere
    on the workspace map.

    Parameters
    ----------
    design : Design
        The hexapod.
    max_error : float
        ``E``, the limit on the certified first-order error (length units or radians).
    spacing, cone_deg, target, workspace_options
        The map, as :func:`hexcert.certify_workspace`.
    cost : None, dict or "scale"
        ``Σ c_k / τ_k`` with weights ``c_k`` (a dict field → positive weight; fields left out
        weigh 1; None: every weight 1); or ``"scale"``: the largest common scale of the
        reference tolerances.
    fixed : dict, optional
        Field → half-width (scalar or array as in :class:`Tolerances`), kept as given.
    limits : dict, optional
        Field → ``(lo, hi)`` on its largest half-width (what a shop can make); ``None`` for
        no limit on that side.
    tolerances : Tolerances, optional
        Reference tolerances: the ratios inside each field, and the direction of the
        ``"scale"`` cost; default every field 1.
    options : AllocationOptions, optional
        The cutting-plane settings.
    jobs : int
        Worker processes of the final re-certification.

    Returns
    -------
    Allocation
        The tolerances, the cost, the re-certified worst case, the rounds and constraints.

    Raises
    ------
    ValueError
        ``max_error ≤ 0``; an unknown field, or one the design does not have, in ``cost``,
        ``fixed`` or ``limits``; a negative or zero weight; limits with ``lo > hi``; no field
        left to allocate; a singular pose on the map; a limit that the fixed fields and the
        lower limits alone exceed (the message says which fields).
    """
    t_start = time.perf_counter()
    E = as_scalar(max_error, "max_error")
    if E <= 0:
        raise InputError(f"max_error: expected a positive error limit, got {E:g}")
    check_option(target, "target", TARGETS)
    opts = options or AllocationOptions()
    design_fields = tuple(k.field for k in KINDS if k in design.source_kinds)
    fixed = _check_fields(fixed, "fixed", design_fields)
    limits = _check_fields(limits, "limits", design_fields)
    scale_cost = isinstance(cost, str)
    if scale_cost:
        check_option(cost, "cost", ("scale",))
        weights = {}
    else:
        weights = _check_fields(cost, "cost", design_fields)
    for k, c in weights.items():
        c = as_scalar(c, f"cost[{k}]")
        if c <= 0:
            raise InputError(f"cost: the weight of {k!r} must be positive, got {c:g} "
                             "(to keep a field as it is, fix it instead)")
    for k in set(fixed) & set(limits):
        raise InputError(f"fixed and limits: {k!r} is both fixed and limited; give one")
    ref = tolerances if tolerances is not None else Tolerances.uniform(1.0)
    check_instance(ref, "tolerances", Tolerances)

    shapes, tau_ref = {}, {}
    for k in design_fields:
        tau_ref[k], shapes[k] = _shape(fixed.get(k, getattr(ref, k)), k)
    free = tuple(k for k in design_fields if k not in fixed)
    if not free:
        raise InputError("fixed: every tolerance field of the design is fixed; nothing to "
                         "allocate")
    lo = np.zeros(len(free))
    hi = np.full(len(free), np.inf)
    for n, k in enumerate(free):
        if k in limits:
            a, b = limits[k]
            lo[n] = 0.0 if a is None else as_scalar(a, f"limits[{k}] lower", nonnegative=True)
            hi[n] = np.inf if b is None else as_scalar(b, f"limits[{k}] upper", positive=True)
            if lo[n] > hi[n]:
                raise InputError(f"limits[{k}]: lower limit {lo[n]:g} above upper {hi[n]:g}")
    c = np.array([1.0 if scale_cost else float(weights.get(k, 1.0)) for k in free])

    # the map
    ws_opts = workspace_options or WorkspaceOptions()
    ws = workspace(design, spacing, cone_deg, ws_opts)
    p, R, _, _ = ws.poses()
    if p.shape[0] == 0:
        raise InputError("spacing, cone_deg: the workspace map is empty; nothing to allocate for")
    rows = TARGETS[target].rows
    fmap = _Map(design, p, R, rows, shapes)
    if fmap.singular.any():
        raise InputError(f"the map has {int(fmap.singular.sum())} singular poses, where no "
                         "tolerance keeps the worst case finite")
    seconds = {"map": time.perf_counter() - t_start, "solve": 0.0, "screen": 0.0}
    core = CertifyOptions()
    names = fmap.fields
    fix_idx = [names.index(k) for k in fixed]
    free_idx = np.array([names.index(k) for k in free])

    def full(tau_free):
        tau = np.zeros(len(names))
        for i in fix_idx:
            tau[i] = tau_ref[names[i]]
        tau[free_idx] = tau_free
        return tau

    def screen(tau_free):
        t0 = time.perf_counter()
        out = fmap.worst(full(tau_free), core)
        seconds["screen"] += time.perf_counter() - t0
        return out

    # feasibility: the fixed fields and the lower limits alone
    w_lo, _ = screen(lo)
    if w_lo.max() > E:
        what = [f"{k} fixed at ±{tau_ref[k]:g}" for k in fixed]
        what += [f"{k} at its lower limit ±{lo[n]:g}" for n, k in enumerate(free) if lo[n] > 0]
        where = p[int(w_lo.argmax())]
        raise InputError(f"max_error: infeasible: {', '.join(what) or 'the fixed fields'} alone "
                         f"give a worst case of {w_lo.max():.6g} > {E:g} (at the tool point "
                         f"({where[0]:g}, {where[1]:g}, {where[2]:g}))")

    # the starting cones: the largest poses at the reference tolerances
    t_ref_free = np.array([tau_ref[k] if tau_ref[k] > 0 else 1.0 for k in free])
    w0, s0 = screen(t_ref_free)
    unit = E / max(w0.max(), np.finfo(float).tiny)  # a common scale near the answer
    order = np.argsort(-w0)[:opts.initial_cuts]
    cones = [fmap.cones(order, s0[order])]

    import cvxpy as cp

    rounds = 0
    history: list[Round] = []
    while True:
        rounds += 1
        if rounds > opts.max_rounds:
            raise RuntimeError(f"allocate: no convergence in {opts.max_rounds} rounds")
        V = np.concatenate(cones)  # (n_cones, 3, F)
        t0 = time.perf_counter()
        u = cp.Variable(len(free), pos=True)  # τ = unit · t_ref · u
        tau_free = cp.multiply(unit * t_ref_free, u)
        fixed_part = np.einsum("nrf,f->nr", V, full(np.zeros(len(free))))
        A = V[:, :, free_idx].reshape(-1, len(free))
        expr = cp.reshape(A @ tau_free, (V.shape[0], 3), order="C") + fixed_part
        cons: list[Any] = [cp.SOC(np.full(V.shape[0], E), expr, axis=1)]
        cons += [tau_free >= lo, tau_free <= np.where(np.isfinite(hi), hi, 1e300)]
        if scale_cost:
            alpha = cp.Variable(pos=True)
            cons.append(u == alpha)
            objective: Any = cp.Maximize(alpha)
        else:
            objective = cp.Minimize(cp.sum(cp.multiply(c / (unit * t_ref_free), cp.inv_pos(u))))
        prob = cp.Problem(objective, cons)
        prob.solve(solver=cp.CLARABEL)
        seconds["solve"] += time.perf_counter() - t0
        if u.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"allocate: the cone program failed ({prob.status})")
        tau = np.maximum(unit * t_ref_free * np.asarray(u.value), lo)
        tau = np.minimum(tau, hi)
        w, sig = screen(tau)
        bad = np.flatnonzero(w > E * (1 + opts.rtol))
        violated = int(bad.size)
        bad = bad[np.argsort(-w[bad])[:opts.cuts_per_round]]
        bound = 1.0 / (unit * float(prob.value)) if scale_cost else float(prob.value)
        history.append(Round(bound, float(w.max()), violated, bad, w[bad],
                             np.sign(sig[bad]).astype(np.int8)))
        if bad.size == 0:
            break
        cones.append(fmap.cones(bad, sig[bad]))

    # pull back inside by convexity, then re-certify on the map
    W, W_lo = float(w.max()), float(w_lo.max())
    target_E = E * (1 - opts.shrink_margin)
    table = None
    for _ in range(3):
        if W > target_E:
            shrink = (target_E - W_lo) / (W - W_lo)
            tau = lo + shrink * (tau - lo)
        tol = _tolerances(design_fields, names, full(tau), shapes)
        t0 = time.perf_counter()
        table = certify_workspace(design, tol, spacing, cone_deg, target, "auto", ws_opts,
                                  jobs=jobs)
        seconds["certify"] = seconds.get("certify", 0.0) + time.perf_counter() - t0
        W = float(table["upper"].max())
        if W <= E:
            break
        target_E = E * (1 - 10 * opts.shrink_margin)
    value = (1.0 / float(np.min(tau / t_ref_free)) if scale_cost else float(np.sum(c / tau)))
    widths = {k: float(v) for k, v in zip(names, full(tau))}
    seconds["total"] = time.perf_counter() - t_start
    return Allocation(tol, value, W, rounds, int(V.shape[0]), E, widths, free,
                      {k: float(ci) for k, ci in zip(free, c)}, int(p.shape[0]), seconds, table,
                      tuple(history), order)


def _tolerances(design_fields, names, tau, shapes) -> Tolerances:
    return Tolerances(**{k: tau[names.index(k)] * shapes[k] for k in design_fields})


def uniform_scale(design: Design, max_error: float, tolerances: Tolerances, spacing: float = 2.0,
                  cone_deg: float = 20.0, target: str = "position",
                  workspace_options: WorkspaceOptions | None = None) -> tuple[float, float]:
    """The largest common scale ``α`` with ``α · tolerances`` within ``max_error`` on the map
    (the worst case is 1-homogeneous in the tolerances: ``α = E / W``), and ``W``."""
    table = certify_workspace(design, tolerances, spacing, cone_deg, target, "auto",
                              workspace_options)
    W = float(table["upper"].max())
    return float(max_error) / W, W

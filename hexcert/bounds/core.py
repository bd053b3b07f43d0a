"""The certification core: from a batch of reduced problems ``Ĝ`` to bounds, corners and statuses.

Both entry points, :func:`hexcert.certify` (one :class:`~hexcert.bounds.problem.BoxQP`) and
:func:`hexcert.certify_poses` (many poses of a design), reduce their problems first (presolve,
or the structural merge of every per-strut source) and then come here with ``Ĝ = G diag(t)``
of shape ``(N, r, m)``; what they get back is, per problem, a proved bound on
``max ‖Ĝσ‖`` over ``σ ∈ [-1, 1]ᵐ`` and the best corner σ found. What happens here, and only
here:

- **the path** (:data:`METHODS`, one registered function a method): ``"exact"`` enumerates the
  ``2^(m-1)`` corners when ``m ≤ ENUMERATE_UP_TO`` (or when the rank exceeds 3, up to
  ``CertifyOptions.enumeration_limit``), else takes the vertices of the zonotope ``Ĝ·box``
  (rank ≤ ``ZONOTOPE_MAX_RANK``); ``"relaxation"`` is the numpy-verified SDP bound with the
  corner search; ``"auto"`` takes the exact path where it applies and the relaxation elsewhere;
- **the widening** (:class:`Widening`): what is added to the solver's bound (and taken off
  the witness's value) so that the interval holds for the exact model: merging nearly
  parallel columns, the factor of a problem given by its matrix, the error of the computed G;
- **the status rule** (:func:`status_of`): ``"exact"`` when the two bounds agree to
  ``exact_rtol``, ``"certified"`` for a proved gap, ``"fallback"`` where the solver failed and
  only the cheap bound holds; a bound that left the range of normal floating-point numbers is
  refused (``ValueError``), never labelled;
- **the scaling** (:class:`Scale`, below): every bound is computed on problems brought to unit
  size by powers of two.

**Scaling: why the certificate holds at any magnitude.** The problem is homogeneous:
``max ‖(cĜ)σ‖ = c·max ‖Ĝσ‖`` for ``c > 0``, and its witness σ does not change. The rounding
pads of the methods are derived for the usual model ``fl(a ∘ b) = (a ∘ b)(1 + δ)``, which
holds only while no intermediate value overflows or falls below the normal range
(``2^-1022``): ``‖Ĝσ‖²`` of entries ``1e-170`` is zero in floating point, of entries ``1e160``
is inf, and a bound computed there is no bound. So each problem is multiplied by ``2^-e``,
``e`` the binary exponent of its largest entry, before any method sees it (:func:`solve`);
the callers scale their tolerances (or the problem's columns) the same way before the presolve
(:func:`hexcert.certify`, :func:`hexcert.certify_poses`). Multiplying by a power of two is
exact, except where an entry becomes subnormal; the scaled problem ``H`` has its largest
entry in ``[1/2, 1)``, so

- nothing overflows: every product and sum of the methods stays below ``m² r`` or so;
- a value that underflows contributes an absolute error below ``2^-1074`` per operation, and
  an entry rounded to a subnormal moves ``‖Hσ‖`` by at most ``√r·m·2^-1075``; far fewer than
  ``2^100`` of them occur, so together they are below ``2^-900``. The bound on ``max ‖Hσ‖`` is at
  least ``max_j ‖h_j‖ ≥ 1/2``, and ``2^-900 ≤ 2^-899·U``, far below one unit in the last
  place of U (``≥ 2^-53·U``): moving U up to the next float (:func:`cover_underflow`)
  covers them all, and changes a bound by one rounding at most.

The bound is then multiplied back by ``2^e`` (:meth:`Scale.upper`): exact while the result is
a normal number; a result that would be subnormal is rounded up (``nextafter``), one that
would exceed the largest float becomes inf — both are still valid bounds, and
:func:`status_of` refuses them with a ``ValueError`` saying that the problem is outside the
supported range (bounds of magnitude ``2^-1022 ≈ 2.2e-308`` to ``1.8e308``). A lower bound
that would be subnormal is rounded towards zero.

Every bound returned by a method already carries its own rounding pad (derived in
:mod:`hexcert.bounds.exact` and :mod:`hexcert.bounds.relaxation`).

>>> import numpy as np
>>> b = solve(np.array([[[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]]), "auto")
>>> round(float(b.upper[0]), 12), b.path[0]
(2.828427124746, 'exact-enumeration')
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .._checks import check_option
from ..exceptions import InputError
from . import exact
from .corners import CornerSearchOptions, corner_search, corner_search_batch
from .presolve import PresolveOptions
from .relaxation import SOLVERS, RelaxationOptions, sdp_bound, sdp_bound_batch

EPS = np.finfo(float).eps

ENUMERATE_UP_TO = 10
"""Up to this many variables the exact path enumerates the ``2^(m-1)`` corners: cheaper than
the zonotope's O(m²) candidates with their cross products."""

ZONOTOPE_MAX_RANK = 3
"""The zonotope path is exact for ``rank(Ĝ) ≤ 3`` (its vertices come from pairs of circles on
the sphere of directions)."""

TINY = 1e-300
"""Floor of ``upper`` in the relative status test, so that ``0 ≤ 0`` is exact."""

NORMAL_MIN = float(np.finfo(float).tiny)
"""The smallest normal float, ``2^-1022``: bounds below it (but not zero) are refused."""



def cover_underflow(u):
    """``u`` moved up to the next float: covers every absolute underflow error (below
    ``2^-900``) of a bound ``u ≥ 2^-800`` computed at unit scale (module docstring,
    *Scaling*); zero and inf are kept."""
    u = np.asarray(u, dtype=float)
    return np.where((u > 0) & np.isfinite(u), np.nextafter(u, np.inf), u)


@dataclass(frozen=True)
class Scale:
    """Multiplication by ``2^exponent``, exact in floating point barring under- and overflow.

    ``Scale.of(x)`` is the power of two that brings the largest ``|x|`` into ``[1/2, 1)``;
    :meth:`down` applies its inverse to data, :meth:`upper` and :meth:`lower` bring results
    back, rounding outwards where the result is no longer a normal number (module docstring).

    >>> s = Scale.of([3e-200, 1e-201])
    >>> float(s.down(3e-200)) < 1, float(s.upper(s.down(3e-200))) == 3e-200
    (True, True)
    """

    exponent: int = 0

    @classmethod
    def of(cls, values) -> Scale:
        """The scale of the largest ``|value|`` (0 for none or all zero)."""
        top = float(np.max(np.abs(values), initial=0.0))
        return cls(int(np.frexp(top)[1]) if top > 0 and np.isfinite(top) else 0)

    def down(self, x):
        """``x · 2^-exponent`` (exact where the result is a normal number)."""
        return np.ldexp(x, -self.exponent)

    def upper(self, x):
        """``x · 2^exponent``, rounded up where the result is subnormal (inf on overflow)."""
        with np.errstate(over="ignore"):
            y = np.ldexp(x, self.exponent)
        return np.where((np.asarray(x) > 0) & (y < NORMAL_MIN), np.nextafter(y, np.inf), y)

    def lower(self, x):
        """``x · 2^exponent``, rounded towards zero where the result is subnormal."""
        with np.errstate(over="ignore"):
            y = np.ldexp(x, self.exponent)
        return np.where((y > 0) & (y < NORMAL_MIN), np.nextafter(y, 0.0), y)


def batch_exponents(Gh: NDArray[np.float64]) -> NDArray[np.int_]:
    """The exponent of each problem's largest entry, ``(N,)`` (0 for a zero problem)."""
    top = np.max(np.abs(Gh), axis=(1, 2), initial=0.0) if Gh.size else np.zeros(Gh.shape[0])
    return np.where(top > 0, np.frexp(top)[1], 0)


@dataclass(frozen=True)
class CertifyOptions:
    """Every tolerance and limit of the certification core."""

    presolve: PresolveOptions = field(default_factory=PresolveOptions)
    """Tolerances of the single-pose presolve (:func:`hexcert.bounds.presolve`)."""
    corners: CornerSearchOptions = field(default_factory=CornerSearchOptions)
    """The corner search behind the relaxation's lower bound, one problem at a time."""
    batch_corners: CornerSearchOptions = field(default_factory=lambda: CornerSearchOptions(
        n_directions=16, n_rounding=8, n_polish=2))
    """The batched corner search (fewer starts: on 5,000 poses of the 6-3 and Table 1 maps,
    both targets, it reaches the exact maximum on every pose, in a seventh of the time of the
    single-problem settings)."""
    relaxation: RelaxationOptions = field(default_factory=RelaxationOptions)
    """Solver settings of the SDP bound."""
    presolve_relaxation: bool = False
    """Whether :func:`hexcert.certify` presolves before the relaxation (it always does before
    the exact path)."""
    enumeration_limit: int = 16
    """The most variables the exact path enumerates when the zonotope path does not apply
    (rank above ``ZONOTOPE_MAX_RANK``): ``2^(m-1)`` corners."""
    exact_rtol: float = 1e-9
    """``upper - lower ≤ exact_rtol · upper`` is reported as ``"exact"``."""
    corner_stop_rtol: float = 1e-10
    """The batched corner search stops at a pose once a corner is within this of the
    relaxation's bound (:func:`~hexcert.bounds.corners.corner_search_batch`, ``upper``): no
    further search can raise the lower bound by more. Above the SDP's own gap (the batched
    method stops at ``tol_gap = 1e-10`` on the squared bound), below ``exact_rtol``."""
    pose_boxes: int = 0
    """``model="nonlinear"`` only: the budget of box tests a pose of the branch and bound over
    pose boxes (:mod:`hexcert.pose_boxes`), run where the enclosure leaves a pose unproved or
    its gap above 5 %; 0 (the default) leaves it off. The faces of its start box may take as
    many tests again (they are cheaper); 20,000 (the module's ``MAX_BOXES``) is 0.02-0.2 s a
    pose where it runs, and proves all of 40 Table 1 map poses at t/size 3.5e-3 (the
    enclosure alone 35 %; ``studies/nonlinear_validation``)."""


@dataclass(frozen=True)
class BoundResult:
    """What a method gives for a batch of N problems ``Ĝ`` ``(N, r, m)``."""

    upper: NDArray[np.float64]
    """``(N,)`` proved bounds on ``max ‖Ĝσ‖`` (with the method's own rounding pad)."""
    sigma: NDArray[np.float64]
    """``(N, m)`` the best corner found (±1), a witness for the lower bound."""
    path: NDArray[np.object_]
    """``(N,)`` the path taken: ``exact``, ``exact-enumeration``, ``exact-zonotope`` or
    ``relaxation``."""
    certified: NDArray[np.bool_]
    """``(N,)`` false where the solver failed and ``upper`` is only the cheap bound."""
    solver_status: NDArray[np.object_]
    """``(N,)`` the SDP solver's word (``""`` on exact paths)."""
    strategy: NDArray[np.object_]
    """``(N,)`` which corner search found σ (``"enumeration"`` on exact paths)."""


BoundMethod = Callable[..., BoundResult]
"""``method(Gh, options, planes, rank) -> BoundResult``."""

METHODS: dict[str, BoundMethod] = {}
"""The bound methods by name, in the order the CLI lists them."""


def register_method(name: str) -> Callable[[BoundMethod], BoundMethod]:
    """Register ``method(Gh, options, planes, rank) -> BoundResult`` under ``name``: it is then
    accepted by :func:`hexcert.certify`, :func:`hexcert.certify_poses`, the tables and the
    CLI's ``--method``."""

    def add(fn: BoundMethod) -> BoundMethod:
        METHODS[name] = fn
        return fn

    return add


def ranks(Gh: NDArray[np.float64]) -> NDArray[np.int_]:
    """Numerical rank of each ``Ĝ`` (singular values above ``exact.RANK_RTOL · σ₁``); the row
    count bounds it, so no SVD is taken when ``r ≤ ZONOTOPE_MAX_RANK``."""
    N, r, m = Gh.shape
    if r <= ZONOTOPE_MAX_RANK or m == 0:
        return np.full(N, min(r, m), dtype=int)
    s = np.linalg.svd(Gh, compute_uv=False)
    top = s[:, :1]
    return np.where(top[:, 0] > 0, np.sum(s > exact.RANK_RTOL * top, axis=1), 0)


def exact_applies(m: int, rank: NDArray[np.int_], options: CertifyOptions) -> NDArray[np.bool_]:
    """Where an exact path exists: rank ≤ 3 (zonotope) or few enough variables to enumerate."""
    return (rank <= ZONOTOPE_MAX_RANK) | (m <= options.enumeration_limit)


def _result(N: int, m: int, path: str) -> BoundResult:
    return BoundResult(np.zeros(N), np.ones((N, m)), _constant(N, path).copy(),
                       np.ones(N, dtype=bool), _constant(N, "").copy(),
                       _constant(N, "enumeration").copy())


def _constant(N: int, word: str) -> NDArray[np.object_]:
    """``(N,)`` object array of one string, read-only (a view of a cached array where N fits:
    filling an object array costs about 0.1 µs a pose)."""
    base = _CONSTANTS.get(word)
    if base is None or base.size < N:
        base = np.full(max(N, 4096), word, dtype=object)
        base.setflags(write=False)
        _CONSTANTS[word] = base
    return base[:N]


_CONSTANTS: dict[str, NDArray[np.object_]] = {}


@register_method("auto")
def auto_bound(Gh, options: CertifyOptions, planes=(), rank=None) -> BoundResult:
    """The exact path where it applies, the relaxation elsewhere."""
    rank = ranks(Gh) if rank is None else rank
    ok = exact_applies(Gh.shape[2], rank, options)
    if ok.all():
        return exact_bound(Gh, options, planes, rank)
    out = _result(Gh.shape[0], Gh.shape[2], "relaxation")
    for mask, method in ((ok, exact_bound), (~ok, relaxation_bound)):
        if mask.any():
            part = method(Gh[mask], options, planes, rank[mask])
            for name in ("upper", "sigma", "path", "certified", "solver_status", "strategy"):
                getattr(out, name)[mask] = getattr(part, name)
    return out


@register_method("relaxation")
def relaxation_bound(Gh, options: CertifyOptions, planes=(), rank=None) -> BoundResult:
    """The SDP bound (verified in numpy) and the corner search: cvxpy + Clarabel per problem,
    or the batched interior-point method (``RelaxationOptions.solver``)."""
    N, _, m = Gh.shape
    out = _result(N, m, "relaxation")
    solver = check_option(options.relaxation.solver, "solver", SOLVERS)
    if solver == "interior-point" or (solver == "auto" and N > 1):
        batch = sdp_bound_batch(Gh, options.relaxation)
        _, out.sigma[:] = corner_search_batch(Gh, batch.Y, options.batch_corners,
                                              upper=batch.upper, rtol=options.corner_stop_rtol)
        out.upper[:] = batch.upper
        out.certified[:] = batch.status != "fallback"
        out.solver_status[:] = np.where(batch.converged, "converged", "not converged")
        out.strategy[:] = "batch"
        return out
    for k in range(N):
        rel = sdp_bound(Gh[k], options.relaxation)
        _, out.sigma[k], out.strategy[k] = corner_search(Gh[k], options.corners, rel.Y)
        out.upper[k] = rel.upper
        out.certified[k] = rel.status != "fallback"
        out.solver_status[k] = rel.solver_status
    return out


@register_method("exact")
def exact_bound(Gh, options: CertifyOptions, planes=(), rank=None) -> BoundResult:
    """Exact maxima: enumeration for few variables (or rank above 3), zonotope vertices else.

    Raises ``ValueError`` where neither applies. ``planes`` (groups of columns known to span a
    plane) speed up the batched zonotope path.
    """
    N, r, m = Gh.shape
    rank = ranks(Gh) if rank is None else rank
    if not exact_applies(m, rank, options).all():
        first = int(np.flatnonzero(~exact_applies(m, rank, options))[0])
        raise ValueError(f"method: 'exact' needs rank(G) <= {ZONOTOPE_MAX_RANK} or at most "
                         f"{options.enumeration_limit} variables after presolve, got rank "
                         f"{int(rank[first])} with {m}; use 'relaxation' or 'auto'")
    if m == 0:
        return _result(N, m, "exact")
    out = _result(N, m, "exact-zonotope")
    enum = (m <= min(options.enumeration_limit, ENUMERATE_UP_TO)) | (rank > ZONOTOPE_MAX_RANK)
    if enum.all():  # every problem enumerated (a 6-6 design): no masked copies
        val, sigma = exact.enumerate_max(Gh)
        return BoundResult(np.sqrt(val) + exact.rounding_pad(Gh), sigma,
                           _constant(N, "exact-enumeration"), np.ones(N, dtype=bool),
                           _constant(N, ""), _constant(N, "enumeration"))
    if enum.any():
        val, out.sigma[enum] = exact.enumerate_max(Gh[enum])
        out.upper[enum] = np.sqrt(val) + exact.rounding_pad(Gh[enum])
        out.path[enum] = "exact-enumeration"
    zono = np.flatnonzero(~enum)
    if zono.size > 1 and r == 3:
        val, sig, needs = exact.zonotope_max_batch(Gh[zono], planes)
        exact.FALLBACKS["batched"] += zono.size
        exact.FALLBACKS["per_pose"] += int(needs.sum())
        pad = exact.rounding_pad(Gh[zono])
        for k in np.flatnonzero(needs):
            val[k], sig[k], tp = exact.zonotope_max(Gh[zono[k]])
            pad[k] += tp
        out.upper[zono], out.sigma[zono] = np.sqrt(val) + pad, sig
    else:
        for k in zono:
            v, out.sigma[k], tp = exact.zonotope_max(Gh[k])
            out.upper[k] = np.sqrt(v) + (exact.rounding_pad(Gh[k]) + tp)
    return out


def solve(Gh: NDArray[np.float64], method: str, options: CertifyOptions | None = None,
          planes: Sequence[Sequence[int]] = (), rank=None) -> BoundResult:
    """Bound every problem of the batch ``Ĝ`` ``(N, r, m)`` by the registered ``method``.

    Each problem is brought to unit scale first (its largest entry in ``[1/2, 1)``, a power
    of two) and its bound scaled back, moved up one float (module docstring,
    *Scaling*, :func:`cover_underflow`): the method's pads then hold whatever the magnitude
    of ``Ĝ``.
    """
    Gh = np.asarray(Gh, dtype=float)
    e = batch_exponents(Gh)
    H = np.ldexp(Gh, -e[:, None, None])
    out = METHODS[method](H, options or CertifyOptions(), planes, rank)
    with np.errstate(over="ignore"):
        upper = np.ldexp(cover_underflow(out.upper), e)
    upper = np.where((out.upper > 0) & (upper < NORMAL_MIN), np.nextafter(upper, np.inf), upper)
    return replace(out, upper=upper)


@dataclass(frozen=True)
class Widening:
    """What turns a bound on the reduced, computed problem into one on the exact model.

    The interval is ``[lower(value), upper(bound)]`` with, per problem (floats or ``(N,)``
    arrays):

    - ``merge``: merging columns that are parallel only to rounding changes ``‖Ĝσ‖`` by at most
      ``Σ ‖e_j‖ t_j`` (the residuals; :mod:`hexcert.bounds.presolve`), added to the bound;
    - ``factor``: a problem given by its matrix (``BoxQP.from_matrix``) has
      ``A ⪯ GᵀG + f·I``, so ``max xᵀAx ≤ bound² + f Σ t_j²``; ``factor`` is ``f Σ t_j²``;
    - ``model``: the computed G differs from the model's (the solve with J,
      :func:`hexcert.errors.solve_error`) by at most ``model`` in ``‖Gx‖`` over the box: added
      to the upper bound and taken off the witness's value;
    - ``scale``: the problem was solved at the scale ``2^-exponent`` of the caller's data
      (:class:`Scale`; every term above is at that scale): both bounds are brought back to the
      caller's scale, outwards.
    """

    merge: float | NDArray[np.float64] = 0.0
    factor: float | NDArray[np.float64] = 0.0
    model: float | NDArray[np.float64] = 0.0
    scale: Scale = field(default_factory=Scale)

    def upper(self, bound):
        """The proved upper bound from a method's bound on the reduced problem."""
        u = bound + self.merge
        if np.any(np.asarray(self.factor) > 0):
            u = np.sqrt(u**2 + self.factor) * (1 + 4 * EPS)
        return self.scale.upper(u + self.model)

    def lower(self, value):
        """The lower bound from the witness's value (recomputed on the original sources)."""
        return self.scale.lower(np.maximum(value - self.model, 0.0))


def status_of(lower, upper, certified, rtol: float) -> NDArray[np.object_]:
    """``"exact"`` where ``upper - lower ≤ rtol · upper``, else ``"certified"``; ``"fallback"``
    where ``certified`` is false (the solver failed: only the cheap bound holds).

    Raises ``ValueError`` where a bound is not a normal float (module docstring, *Scaling*):
    an upper bound that overflowed (inf or NaN), or a nonzero one below ``2^-1022``; the
    problem is then outside the range the certificate supports.
    """
    lower, upper = np.atleast_1d(lower), np.atleast_1d(upper)
    check_range(lower, upper)
    tight = upper - lower <= rtol * np.maximum(upper, TINY)
    out = np.where(tight, "exact", "certified").astype(object)
    return np.where(np.atleast_1d(certified), out, "fallback").astype(object)


def check_range(lower, upper) -> None:
    """Refuse bounds outside the normal floating-point range (see :func:`status_of`) with an
    :class:`~hexcert.exceptions.InputError` (a ``ValueError``: the input's magnitude is out of
    range; the command line exits with code 2)."""
    bad = ~np.isfinite(upper) | ((upper > 0) & (upper < NORMAL_MIN)) | ~np.isfinite(lower)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"tolerances: the certified bound {float(upper[k]):.3g} (at problem {k}) is outside "
            f"the range of floating-point numbers ({NORMAL_MIN:.3g} to "
            f"{np.finfo(float).max:.3g}); scale the tolerances or the problem (e.g. express "
            "them in another unit)")

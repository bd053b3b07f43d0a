"""``certify``: a certified interval ``[lower, upper]`` for ``max ‖G x‖`` over the box.

``lower`` is the value of an explicit corner (``witness``); ``upper`` is proved: by exact
enumeration (rank ≤ 3 zonotope vertices, or all corners), or by the numpy-verified SDP
certificate. A problem's ``model_error`` (how far its computed G may be from the model's)
widens both. ``status`` says which guarantee holds:

- ``"exact"``: lower and upper agree to ``exact_rtol`` (the maximum is known);
- ``"certified"``: a verified upper bound with a gap;
- ``"fallback"``: the solver failed; the upper bound is the cheap triangle / eigenvalue bound;
- ``"singular"``: the Jacobian is singular: the first-order error is unbounded, ``upper = inf``.

``method="auto"`` presolves (zero and parallel columns) and takes the exact path when rank ≤ 3
or few variables remain, else the relaxation; ``"exact"`` insists on an exact path;
``"relaxation"`` is the SDP bound with the corner search, on the problem as given (or
presolved, with ``CertifyOptions(presolve_relaxation=True)``).

>>> import numpy as np
>>> c = certify(BoxQP(np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]), [1.0, 1.0, 1.0]))
>>> round(c.lower, 12), c.status
(2.828427124746, 'exact')
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import exact
from .corners import CornerSearchOptions, corner_search
from .presolve import PresolveOptions, presolve
from .problem import BoxQP
from .relaxation import RelaxationOptions, sdp_bound

METHODS = ("auto", "relaxation", "exact")
EPS = np.finfo(float).eps


@dataclass(frozen=True)
class CertifyOptions:
    """Every tolerance and limit of :func:`certify`."""

    presolve: PresolveOptions = field(default_factory=PresolveOptions)
    corners: CornerSearchOptions = field(default_factory=CornerSearchOptions)
    relaxation: RelaxationOptions = field(default_factory=RelaxationOptions)
    presolve_relaxation: bool = False
    max_enumerate: int = 16
    exact_rtol: float = 1e-9


@dataclass(frozen=True)
class Certificate:
    """``lower ≤ max ‖G x‖ ≤ upper`` over the box, with the corner ``witness`` reaching ``lower``
    (its value less the problem's ``model_error``)."""

    lower: float
    upper: float
    witness: np.ndarray | None
    status: str
    method: str
    n_variables: int
    n_reduced: int
    seconds: float
    cond: float = 1.0
    labels: tuple = ()
    strategy: str = ""
    solver_status: str = ""

    @property
    def gap(self) -> float:
        """``upper - lower`` (inf at a singular pose)."""
        return self.upper - self.lower

    @property
    def relative_gap(self) -> float:
        """``(upper - lower) / upper``; 0 when both are 0."""
        if self.upper == 0:
            return 0.0
        return self.gap / self.upper if np.isfinite(self.upper) else 1.0

    def contributions(self, problem: BoxQP) -> np.ndarray:
        """Share of each variable in the witness error: ``(g_j x_j)·e`` with ``e = Gx/‖Gx‖``."""
        v = problem.G @ self.witness
        nv = np.linalg.norm(v)
        if nv == 0:
            return np.zeros(problem.n)
        return (problem.G * self.witness).T @ (v / nv)

    def top_contributors(self, problem: BoxQP, k: int = 3) -> list[str]:
        """Labels of the ``k`` largest contributions, with the witness's sign, e.g. ``+dq[2]``."""
        if self.witness is None:
            return []
        c = self.contributions(problem)
        order = np.argsort(-c)[:k]
        return [("+" if self.witness[j] >= 0 else "-") + problem.labels[j] for j in order]


def _rank(Gh: np.ndarray) -> int:
    s = np.linalg.svd(Gh, compute_uv=False)
    return int(np.sum(s > exact.RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0


def _status(lower: float, upper: float, rtol: float, default: str) -> str:
    return "exact" if upper - lower <= rtol * max(upper, 1e-300) else default


def _finish_upper(problem: BoxQP, upper: float) -> float:
    """Add the factorisation pad of a problem given by its matrix, and its model error."""
    if problem._factor_pad > 0:
        extra = problem._factor_pad * float(problem.t @ problem.t)
        upper = float(np.sqrt(upper**2 + extra) * (1 + 4 * EPS))
    return upper + problem.model_error


def _lower(problem: BoxQP, x) -> float:
    """The witness's value, less what the computed G may be off by."""
    return max(0.0, problem.value(x) - problem.model_error)


def certify(problem: BoxQP, method: str = "auto",
            options: CertifyOptions | None = None) -> Certificate:
    """Certified interval for ``max ‖G x‖ s.t. |x_j| ≤ t_j`` (see the module docstring)."""
    if not isinstance(problem, BoxQP):
        raise ValueError(f"problem: expected a BoxQP, got {type(problem).__name__}")
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    opts = CertifyOptions() if options is None else options
    start = time.perf_counter()
    common = dict(n_variables=problem.n, cond=problem.cond, labels=problem.labels)
    if problem.singular:
        return Certificate(0.0, float("inf"), None, "singular", method, n_reduced=problem.n,
                           seconds=time.perf_counter() - start, **common)
    use_presolve = method != "relaxation" or opts.presolve_relaxation
    if use_presolve:
        red = presolve(problem, opts.presolve)
        G, t, slack = red.problem.G, red.problem.t, red.slack
        expand = red.expand
    else:
        keep = problem.t > 0
        G, t, slack = problem.G[:, keep], problem.t[keep], 0.0

        def expand(s, keep=keep):
            x = problem.t.copy()
            x[keep] = s * problem.t[keep]
            return x
    Gh = G * t
    n_red = Gh.shape[1]
    rank = _rank(Gh) if n_red else 0
    exact_ok = rank <= 3 or n_red <= opts.max_enumerate
    if method == "exact" and not exact_ok:
        raise ValueError(f"method: 'exact' needs rank(G) <= 3 or at most {opts.max_enumerate} "
                         f"variables after presolve, got rank {rank} with {n_red}; "
                         "use 'relaxation' or 'auto'")
    if method != "relaxation" and exact_ok:
        if n_red == 0:
            val, sigma, pad, path = 0.0, np.ones(0), 0.0, "exact"
        elif n_red <= min(opts.max_enumerate, 10) or rank > 3:
            v, s = exact.enumerate_max(Gh[None])
            val, sigma, pad, path = float(v[0]), s[0], float(exact.rounding_pad(Gh)), \
                "exact-enumeration"
        else:
            val, sigma, tp = exact.zonotope_max(Gh)
            pad, path = float(exact.rounding_pad(Gh)) + tp, "exact-zonotope"
        x = expand(sigma)
        lower = _lower(problem, x)
        upper = _finish_upper(problem, float(np.sqrt(val)) + pad + slack)
        return Certificate(lower, upper, x, _status(lower, upper, opts.exact_rtol, "certified"),
                           path, n_reduced=n_red, seconds=time.perf_counter() - start,
                           strategy="enumeration", **common)
    rel = sdp_bound(Gh, opts.relaxation)
    _, sigma, strategy = corner_search(Gh, opts.corners, rel.Y)
    x = expand(sigma)
    lower = _lower(problem, x)
    upper = _finish_upper(problem, rel.upper + slack)
    status = "fallback" if rel.status == "fallback" else \
        _status(lower, upper, opts.exact_rtol, "certified")
    return Certificate(lower, upper, x, status, "relaxation", n_reduced=n_red,
                       seconds=time.perf_counter() - start, strategy=strategy,
                       solver_status=rel.solver_status, **common)

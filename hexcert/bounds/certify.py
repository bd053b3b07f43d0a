"""``certify``: a certified interval ``[lower, upper]`` for ``max ‖G x‖`` over the box.

``lower`` is the value of an explicit corner (``witness``); ``upper`` is proved: by exact
enumeration (rank ≤ 3 zonotope vertices, or all corners), or by the numpy-verified SDP
certificate. The path, the widening and the status rule are those of the certification core
(:mod:`hexcert.bounds.core`), shared with the batched :func:`hexcert.certify_poses`:

- ``"exact"``: lower and upper agree to ``exact_rtol`` (the maximum is known);
- ``"certified"``: a verified upper bound with a gap;
- ``"fallback"``: the solver failed; the upper bound is the cheap triangle / eigenvalue bound;
- ``"singular"``: the Jacobian is singular: the first-order error is unbounded, ``upper = inf``.

**Magnitudes.** The problem is first brought to unit scale by powers of two, exactly: column
``j`` of G is multiplied by ``2^-e_j`` (its largest entry then in ``[1/2, 1)``) and its
half-width by ``2^(e_j - E)``, ``E`` chosen so that the largest column of ``Ĝ = G diag(t)``
has its largest entry in ``[1/4, 1)``. Then ``Ĝ' = Ĝ·2^-E``: the maximum, the bounds and the
witness's value scale by ``2^-E`` and the witness keeps its signs (:func:`scaled_problem`).
The presolve, the witness's value and the bound (:mod:`hexcert.bounds.core`, *Scaling*) are
all computed at that scale, where no square overflows or underflows; the results are brought
back by ``2^E``, and a bound that is then no normal float is refused with ``ValueError``.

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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import check_instance, check_option
from .core import METHODS, CertifyOptions, Scale, Widening, cover_underflow, solve, status_of
from .presolve import Reduction, presolve
from .problem import BoxQP

EPS = np.finfo(float).eps

__all__ = ["Certificate", "CertifyOptions", "METHODS", "certify"]


@dataclass(frozen=True)
class Certificate:
    """``lower ≤ max ‖G x‖ ≤ upper`` over the box, with the corner ``witness`` reaching ``lower``
    (its value less the problem's ``model_error``)."""

    lower: float
    """Value of the witness (less the model error): reached by an explicit corner."""
    upper: float
    """Proved upper bound (``inf`` at a singular pose)."""
    witness: NDArray[np.float64] | None
    """A corner ``x`` of the original box (``|x_j| = t_j``), None at a singular pose."""
    status: str
    """``exact``, ``certified``, ``fallback`` or ``singular`` (see the module docstring)."""
    method: str
    """The path taken: ``exact``, ``exact-enumeration``, ``exact-zonotope``, ``relaxation``."""
    n_variables: int
    """Variables of the problem as given."""
    n_reduced: int
    """Variables left after presolve."""
    seconds: float
    """Time taken."""
    cond: float = 1.0
    """cond(J) of the pose the problem came from (1 if none)."""
    labels: tuple = ()
    """Names of the variables."""
    strategy: str = ""
    """Which corner search found the witness (``enumeration`` on exact paths)."""
    solver_status: str = ""
    """The SDP solver's word (``""`` on exact paths)."""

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

    def contributions(self, problem: BoxQP) -> NDArray[np.float64]:
        """Share of each variable in the witness error: ``(g_j x_j)·e`` with ``e = Gx/‖Gx‖``."""
        if self.witness is None:
            return np.zeros(problem.n)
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
        labels = tuple(problem.labels or ())
        return [("+" if self.witness[j] >= 0 else "-") + labels[j] for j in order]


def certify(problem: BoxQP, method: str = "auto",
            options: CertifyOptions | None = None) -> Certificate:
    """Certified interval for ``max ‖G x‖ s.t. |x_j| ≤ t_j``.

    Parameters
    ----------
    problem : BoxQP
        The worst-case problem, e.g. from :func:`hexcert.error_problem`.
    method : {"auto", "relaxation", "exact"}
        ``"auto"`` presolves and takes the cheapest sound path; ``"exact"`` insists on an exact
        one; ``"relaxation"`` is the SDP bound with a corner search (any registered method of
        :data:`hexcert.bounds.core.METHODS` is accepted).
    options : CertifyOptions, optional
        Every tolerance and limit; the defaults when omitted.

    Returns
    -------
    Certificate
        ``lower ≤ max ‖Gx‖ ≤ upper``, the witness corner, the status and the path taken.

    Raises
    ------
    TypeError
        ``problem`` is not a :class:`BoxQP`, or ``method`` not a string.
    ValueError
        ``method`` is not a registered method, or ``"exact"`` has no exact path (rank above 3
        and more than ``options.enumeration_limit`` variables).
    """
    check_instance(problem, "problem", BoxQP)
    check_option(method, "method", METHODS)
    opts = CertifyOptions() if options is None else options
    start = time.perf_counter()
    labels = tuple(problem.labels or ())
    if problem.singular:
        return Certificate(0.0, float("inf"), None, "singular", method, problem.n, problem.n,
                           time.perf_counter() - start, problem.cond, labels)
    scaled, scale, factor = scaled_problem(problem)
    if method != "relaxation" or opts.presolve_relaxation:
        red = presolve(scaled, opts.presolve)
    else:
        red = Reduction.drop_zero_widths(scaled)
    Gh = red.problem.G * red.problem.t
    bound = solve(Gh[None], method, opts)
    xs = red.expand(bound.sigma[0])
    x = np.copysign(problem.t, xs)
    widening = Widening(merge=red.widening, model=scaled.model_error, factor=factor,
                        scale=scale)
    lower = float(widening.lower(scaled.value(xs)))
    upper = float(widening.upper(cover_underflow(float(bound.upper[0]))))
    status = str(status_of(lower, upper, bound.certified, opts.exact_rtol)[0])
    return Certificate(lower, upper, x, status, str(bound.path[0]), problem.n, Gh.shape[1],
                       time.perf_counter() - start, problem.cond, labels,
                       strategy=str(bound.strategy[0]),
                       solver_status=str(bound.solver_status[0]))


def scaled_problem(problem: BoxQP) -> tuple[BoxQP, Scale, float]:
    """``problem`` at unit scale (module docstring, *Magnitudes*): the scaled problem, the
    :class:`Scale` ``2^E`` that brings its results back, and the ``factor`` term of the
    :class:`~hexcert.bounds.core.Widening` at that scale.

    The scaled problem has ``G'_j = G_j 2^-e_j`` and ``t'_j = t_j 2^(e_j - E)``, so that
    ``G' x' = 2^-E G x`` for the corner ``x' `` with the signs of ``x``. Half-widths (and the
    model error) that become subnormal change ``‖G'x'‖`` by less than ``2^-1000`` while the
    maximum is at least ``1/8``: the caller's :func:`~hexcert.bounds.core.cover_underflow`
    covers it. For a problem given by its matrix, ``A' = D A D`` with ``D = diag(2^-e_j)``
    (exact, ``x'ᵀA'x' = 2^-2E xᵀAx``), and ``A ⪯ GᵀG + f I`` becomes
    ``A' ⪯ G'ᵀG' + f D²``, whose term over the box is ``2^-2E f Σ t_j²`` (``factor``).
    """
    G, t = problem.G, problem.t
    colmax = np.max(np.abs(G), axis=0, initial=0.0)
    live = (colmax > 0) & (t > 0)
    e = np.where(colmax > 0, np.frexp(colmax)[1], 0)
    f = np.where(t > 0, np.frexp(t)[1], 0)
    E = int(np.max(e + f, where=live, initial=-(2**31))) if live.any() else 0
    # a column that acts on nothing keeps its half-width in [1/2, 1): only its sign matters
    e = np.where(live | (t == 0), e, E - f)
    with np.errstate(over="ignore", under="ignore"):
        Gs = np.ldexp(G, -e[None, :])
        ts = np.ldexp(t, e - E)
    scale = Scale(E)
    model = float(np.nextafter(np.ldexp(problem.model_error, -E), np.inf)) \
        if problem.model_error > 0 else 0.0
    A = None
    factor = 0.0
    if problem._A is not None:
        with np.errstate(over="ignore", under="ignore"):
            A = np.ldexp(problem._A, -(e[:, None] + e[None, :]))
        if problem.factor_widening > 0:
            root = np.sqrt(problem.factor_widening) * (1 + 2 * EPS)
            with np.errstate(over="ignore", under="ignore"):
                s = np.ldexp(root * t, -E)
            factor = float(s @ s) * (1 + 4 * (problem.n + 2) * EPS) + 2.0**-1000
    if not (np.all(np.isfinite(Gs)) and np.all(np.isfinite(ts))
            and (A is None or np.all(np.isfinite(A))) and np.isfinite(factor)):
        raise ValueError("problem: its columns and half-widths are too far apart in magnitude "
                         "to be scaled into the floating-point range")
    out = BoxQP(Gs, ts, problem.labels, cond=problem.cond, model_error=model, _A=A)
    return out, scale, factor

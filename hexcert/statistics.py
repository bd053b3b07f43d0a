"""The statistical view of the tool error, beside (never instead of) the certified worst case.

With the error sources independent, each on its tolerance box, the first-order error
``y = G x = Σ_j g_j x_j`` at a pose is a random 3-vector with

    E‖Gx‖² = Σ_j ‖g_j‖² Var(x_j),
    Var(x_j) = t_j² / 3          (uniform on [-t_j, t_j], :data:`DISTRIBUTIONS` ``"uniform"``)
    Var(x_j) = (t_j / k)²        (normal with ±t_j = k standard deviations, ``"normal"``),

so the **RMS error** ``sqrt(E‖Gx‖²)`` is exact in closed form. The **quantiles** of ``‖Gx‖``
(95 %, 99.73 %) and the **chance of exceeding** a limit ``spec`` are estimated from
``StatisticsOptions.samples`` independent draws of ``x`` (one seeded set for every pose), with a
distribution-free error bar: the order statistics ``y_(l) ≤ ξ_q ≤ y_(u)`` that hold the true
quantile ``ξ_q`` with probability ``confidence`` (``l``, ``u`` from the binomial law of the count
of draws below ``ξ_q``); the error bar is the larger distance from the estimate to either. The
chance of exceeding ``spec`` comes with its Clopper-Pearson interval at the same confidence.

Everything here is statistical: it describes errors drawn at random, not the worst case, which
is what :func:`hexcert.certify_poses` certifies (the RMS and the quantiles are always below it).

>>> import hexcert as hc, numpy as np
>>> d = hc.designs.load("jelenkovic2004-table1")
>>> s = pose_statistics(d, [0, 0, 35.0], np.eye(3), hc.Tolerances.uniform(0.01))
>>> bool(s.rms[0] < s.q95[0] < s.q9973[0])
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._checks import as_poses, as_scalar, check_instance, check_option
from .errors import Tolerances, check_target, inverse_jacobian, reduced_from_legs
from .exceptions import InputError
from .kinematics import legs

if TYPE_CHECKING:
    from .designs.base import Design

FloatArray = NDArray[np.float64]

DISTRIBUTIONS = ("uniform", "normal")
"""How each error source is drawn: uniform on its box, or normal with ``±t = k σ``."""

QUANTILES = {"q95": 0.95, "q9973": 0.9973}
"""The quantiles of ``‖Gx‖`` reported, by column name."""

STAT_COLUMNS = ("rms", "q95", "q95_err", "q9973", "q9973_err")
"""The statistical columns of a certified table (with ``p_exceed``, ``p_exceed_hi`` when a
``spec`` is given)."""

POSE_BLOCK = 128
"""Poses sampled together (bounds the memory: ``POSE_BLOCK × 3 × samples`` floats)."""


@dataclass(frozen=True)
class StatisticsOptions:
    """Settings of the statistical view."""

    samples: int = 4096
    """Independent draws of the error vector per pose for the quantiles and the exceedance."""
    confidence: float = 0.99
    """Confidence of the quantiles' error bars and of the exceedance interval."""
    seed: int = 20040
    """Seed of the draws (the same for every pose, so the estimates are reproducible)."""
    sigma_factor: float = 3.0
    """``k`` of the normal distribution: the tolerance ``±t`` is ``k`` standard deviations."""


@dataclass(frozen=True)
class PoseStatistics:
    """Statistical error at N poses (arrays ``(N,)``): RMS in closed form, quantiles and the
    chance of exceeding ``spec`` from draws, with their error bars."""

    distribution: str
    rms: FloatArray
    """``sqrt(E‖Gx‖²)``, exact."""
    quantiles: dict[str, FloatArray]
    """Estimated quantiles of ``‖Gx‖`` by name (:data:`QUANTILES`)."""
    errors: dict[str, FloatArray]
    """Their error bars (at ``options.confidence``)."""
    p_exceed: FloatArray | None = None
    """Estimated ``P(‖Gx‖ > spec)`` (None without a spec)."""
    p_exceed_hi: FloatArray | None = None
    """Upper end of its Clopper-Pearson interval."""
    options: StatisticsOptions = field(default_factory=StatisticsOptions)

    @property
    def q95(self) -> FloatArray:
        return self.quantiles["q95"]

    @property
    def q9973(self) -> FloatArray:
        return self.quantiles["q9973"]

    def columns(self) -> dict[str, FloatArray]:
        """The table columns (:data:`STAT_COLUMNS`, and the exceedance with a spec)."""
        out = {"rms": self.rms}
        for name in QUANTILES:
            out[name], out[f"{name}_err"] = self.quantiles[name], self.errors[name]
        if self.p_exceed is not None and self.p_exceed_hi is not None:
            out["p_exceed"], out["p_exceed_hi"] = self.p_exceed, self.p_exceed_hi
        return out


def variances(t: FloatArray, distribution: str, sigma_factor: float) -> FloatArray:
    """``Var(x_j)`` of every source with half-width ``t_j``."""
    if distribution == "uniform":
        return t**2 / 3.0
    return (t / sigma_factor) ** 2


def draws(n: int, t: FloatArray, distribution: str, options: StatisticsOptions) -> FloatArray:
    """``(samples, n)`` independent error vectors (seeded)."""
    rng = np.random.default_rng(options.seed)
    if distribution == "uniform":
        return rng.uniform(-1.0, 1.0, (options.samples, n)) * t
    return rng.standard_normal((options.samples, n)) * (t / options.sigma_factor)


def order_interval(M: int, q: float, confidence: float) -> tuple[int, int, int]:
    """1-based ranks ``(k, l, u)``: the estimate ``y_(k)`` of the q-quantile of M draws and the
    ranks with ``P(y_(l) ≤ ξ_q ≤ y_(u)) ≥ confidence`` (binomial count of draws below ξ_q)."""
    from scipy.stats import binom

    alpha = 1.0 - confidence
    k = int(np.clip(np.ceil(q * M), 1, M))
    l = int(np.clip(binom.ppf(alpha / 2, M, q), 1, M))
    u = int(np.clip(binom.ppf(1 - alpha / 2, M, q) + 1, 1, M))
    return k, l, u


def sample_statistics(norms: FloatArray, confidence: float, spec: float | None = None) -> tuple:
    """Quantiles with error bars (and the exceedance of ``spec``) of the rows of ``norms``
    ``(N, M)``, each row M independent draws of ``‖Gx‖``."""
    M = norms.shape[1]
    ranks = {name: order_interval(M, q, confidence) for name, q in QUANTILES.items()}
    kth = sorted({r - 1 for rr in ranks.values() for r in rr})
    part = np.partition(norms, kth, axis=1)
    quant, err = {}, {}
    for name, (k, l, u) in ranks.items():
        est = part[:, k - 1]
        quant[name] = est
        err[name] = np.maximum(est - part[:, l - 1], part[:, u - 1] - est)
    pe = hi = None
    if spec is not None:
        from scipy.stats import beta

        count = (norms > spec).sum(axis=1)
        pe = count / M
        hi = np.where(count < M, beta.ppf(1 - (1 - confidence) / 2, count + 1,
                                          np.maximum(M - count, 1)), 1.0)
    return quant, err, pe, hi


def pose_statistics(design: Design, positions, rotations, tolerances: Tolerances,
                    target: str = "position", distribution: str = "uniform",
                    spec: float | None = None,
                    options: StatisticsOptions | None = None) -> PoseStatistics:
    """The statistical error at each of N poses, beside the certified worst case.

    Parameters
    ----------
    design : Design
        The hexapod.
    positions, rotations : array_like, shapes (N, 3), (N, 3, 3) (or one pose)
        The poses.
    tolerances : Tolerances
        Half-widths of every error source (the support of the uniform law, or ``k σ``).
    target : {"position", "orientation"}
        ``δr`` or ``δΩ``.
    distribution : {"uniform", "normal"}
        Each source uniform on its box, or normal with ``±t = options.sigma_factor σ``.
    spec : float, optional
        A limit on the error: also estimate ``P(‖Gx‖ > spec)``.
    options : StatisticsOptions, optional
        Draws, confidence, seed, ``k``.

    Returns
    -------
    PoseStatistics
        RMS (exact), 95 % and 99.73 % quantiles with error bars, and the exceedance. NaN at
        singular or unassembled poses.

    Raises
    ------
    ValueError
        A misspelt distribution or target, a negative ``spec``, a non-positive ``sigma_factor``
        or a number of samples below 100.
    """
    check_option(distribution, "distribution", DISTRIBUTIONS)
    rows = check_target(target)
    check_instance(tolerances, "tolerances", Tolerances)
    opts = options or StatisticsOptions()
    as_scalar(opts.sigma_factor, "sigma_factor", positive=True)
    if int(opts.samples) != opts.samples or opts.samples < 100:
        raise InputError(f"samples: expected an integer of at least 100, got {opts.samples}")
    if not 0 < opts.confidence < 1:
        raise InputError(f"confidence: expected a number in (0, 1), got {opts.confidence}")
    if spec is not None:
        spec = as_scalar(spec, "spec")
        if spec < 0:
            raise InputError(f"spec: expected a non-negative error limit, got {spec}")
    p, R, _ = as_poses(positions, rotations)
    N = p.shape[0]
    rms = np.full(N, np.nan)
    quant = {name: np.full(N, np.nan) for name in QUANTILES}
    err = {name: np.full(N, np.nan) for name in QUANTILES}
    pe = np.full(N, np.nan) if spec is not None else None
    hi = np.full(N, np.nan) if spec is not None else None
    for a in range(0, N, POSE_BLOCK * 32):
        sl = slice(a, min(a + POSE_BLOCK * 32, N))
        lg = legs(design, p[sl], R[sl])
        red = reduced_from_legs(design, lg, R[sl], inverse_jacobian(lg.J), tolerances, rows,
                                with_sources=True)
        assert red.K is not None and red.Jinv_rows is not None and red.t_sources is not None
        t = red.t_sources
        X = draws(t.size, t, distribution, opts)
        ok = np.flatnonzero(~red.singular)
        for b in range(0, ok.size, POSE_BLOCK):
            idx = ok[b:b + POSE_BLOCK]
            G = red.Jinv_rows[idx] @ red.K[idx]  # (B, 3, n)
            var = variances(t, distribution, opts.sigma_factor)
            out = idx + a
            rms[out] = np.sqrt(np.einsum("nrj,j->n", G**2, var))
            norms = np.linalg.norm(G @ X.T, axis=1)  # (B, M)
            q, e, pe_b, hi_b = sample_statistics(norms, opts.confidence, spec)
            for name in QUANTILES:
                quant[name][out], err[name][out] = q[name], e[name]
            if pe is not None and hi is not None:
                pe[out], hi[out] = pe_b, hi_b
    return PoseStatistics(distribution, rms, quant, err, pe, hi, opts)

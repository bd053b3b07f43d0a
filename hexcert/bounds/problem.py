"""The worst-case problem ``max ‖G x‖ s.t. -t ≤ x ≤ t`` (first paper, eq. 22: ``E² = xᵀ A x``).

``G`` is ``r × n`` (r = 3 for a position or orientation error), ``t`` the half-widths,
``A = GᵀG``. The maximum of this convex function over the box sits at a corner
``x = t ⊙ σ``, ``σ ∈ {±1}ⁿ``. The problem knows no solver; :mod:`hexcert.bounds` holds them.

>>> import numpy as np
>>> P = BoxQP(np.array([[1.0, 1.0], [0.0, 1.0]]), [1.0, 2.0])
>>> P.value([1.0, 2.0])
3.605551275463989
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import as_array

#: Negative eigenvalues of ``A`` down to ``-PSD_RTOL·‖A‖`` are rounding, not indefiniteness.
PSD_RTOL = 1e-10


@dataclass(frozen=True, eq=False)
class BoxQP:
    """``max ‖G x‖ over |x_j| ≤ t_j``: the worst-case problem at one pose, or any such problem.

    Parameters
    ----------
    G : array_like, shape (r, n)
        The error matrix (r = 3 for a position or orientation error).
    t : array_like, shape (n,)
        Non-negative half-widths of the box.
    labels : sequence of str, optional
        Names of the variables (e.g. ``db[2].y``); ``x[j]`` when omitted.
    cond : float
        Condition number of the Jacobian the problem came from (1 if none).
    singular : bool
        A pose where the first-order error is unbounded (certificates say ``singular``).
    model_error : float
        Bound on how far ``‖G x‖`` with this computed G can be from the model's exact value,
        for every x in the box (for :func:`hexcert.error_problem`: the error of solving with
        J); certificates add it to the upper bound and take it off the lower one (the
        ``model`` part of :class:`hexcert.bounds.core.Widening`).

    Raises
    ------
    ValueError
        G not a finite 2-D array, t not finite, negative or of another length, labels of the
        wrong count, a negative or non-finite model error.

    **Supported range.** Any finite ``G`` and non-negative finite ``t``: :func:`hexcert.certify`
    brings the problem to unit scale by powers of two, column by column (exact), so the
    certificate holds at every magnitude; a problem whose maximum ``‖Gx‖`` is not a normal
    float (below about ``2.2e-308`` but not zero, or above ``1.8e308``) is refused with
    ``ValueError``, and so is one whose columns and half-widths are too far apart to be scaled
    (a product of magnitudes beyond ``2^±2000``).
    """

    G: np.ndarray
    t: np.ndarray
    labels: tuple = ()
    cond: float = 1.0
    singular: bool = False
    model_error: float = 0.0
    _A: np.ndarray | None = field(default=None, repr=False)
    factor_widening: float = field(default=0.0, repr=False)
    """For :meth:`from_matrix`: ``f`` with ``A ⪯ GᵀG + f·I`` (0 otherwise)."""

    def __post_init__(self):
        if not self.singular:
            G = as_array(self.G, "G")
            if G.ndim != 2:
                raise ValueError(f"G: expected a 2-D array (r × n), got shape {G.shape}")
        else:
            G = np.asarray(self.G, dtype=float)
        t = as_array(self.t, "t")
        if t.ndim != 1:
            raise ValueError(f"t: expected a 1-D array of half-widths, got shape {t.shape}")
        if np.any(t < 0):
            raise ValueError(f"t: expected non-negative half-widths, got {t.min()}")
        if G.shape[1] != t.shape[0]:
            raise ValueError(f"G, t: expected G with {t.shape[0]} columns (one per half-width), "
                             f"got shape {G.shape}")
        labels = self.labels
        if labels is None or (len(labels) == 0 and t.shape[0] > 0):
            labels = tuple(f"x[{j}]" for j in range(t.shape[0]))
        labels = tuple(str(s) for s in labels)
        if len(labels) != t.shape[0]:
            raise ValueError(f"labels: expected {t.shape[0]} labels, got {len(labels)}")
        for name, v in (("G", G), ("t", t)):
            v = v.copy()
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "cond", float(self.cond))
        me = float(self.model_error)
        if not (np.isfinite(me) and me >= 0):
            raise ValueError(f"model_error: expected a finite non-negative number, got {me}")
        object.__setattr__(self, "model_error", me)

    @classmethod
    def from_matrix(cls, A, t, labels=None) -> BoxQP:
        """``max xᵀ A x`` over the box for a symmetric PSD ``A``; ``G`` is a factor of ``A``.

        The factor keeps the positive eigenvalues; what rounding leaves between ``A`` and ``GᵀG``
        is padded in the upper bound. Witnesses are valued with ``A`` itself.
        """
        A = as_array(A, "A")
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
        scale = max(float(np.abs(A).max()), np.finfo(float).tiny)
        if np.abs(A - A.T).max() > PSD_RTOL * scale:
            raise ValueError("A: expected a symmetric matrix")
        A = (A + A.T) / 2
        lam, V = np.linalg.eigh(A)
        if lam.min() < -PSD_RTOL * scale * A.shape[0]:
            raise ValueError(f"A: expected a positive semidefinite matrix, got eigenvalue "
                             f"{lam.min():.3g}")
        keep = lam > 0
        G = np.sqrt(lam[keep])[:, None] * V[:, keep].T
        # A ⪯ GᵀG + pad·I despite the rounding of eigh: pad is the residual's largest eigenvalue
        # (padded), so max xᵀAx ≤ max ‖Gx‖² + pad·Σ t_j².
        E = A - G.T @ G
        pad = max(0.0, float(np.linalg.eigvalsh((E + E.T) / 2).max()))
        pad += 8 * A.shape[0] * np.finfo(float).eps * scale
        if G.shape[0] == 0:
            G = np.zeros((1, A.shape[0]))
        return cls(G, t, labels, _A=A, factor_widening=pad)

    @classmethod
    def singular_pose(cls, t, labels, cond: float, rows: int = 3) -> BoxQP:
        """The problem at a pose whose Jacobian is singular: the error is unbounded."""
        return cls(np.full((rows, len(t)), np.nan), t, labels, cond=cond, singular=True)

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.t.shape[0]

    @property
    def A(self) -> np.ndarray:
        """``A = GᵀG`` (or the matrix given to :meth:`from_matrix`)."""
        return self._A if self._A is not None else self.G.T @ self.G

    def value(self, x) -> float:
        """``‖G x‖`` (``sqrt(xᵀ A x)`` for a problem given by its matrix)."""
        x = np.asarray(x, dtype=float)
        if self._A is not None:
            return float(np.sqrt(max(0.0, x @ self._A @ x)))
        return float(np.linalg.norm(self.G @ x))

    def is_corner(self, x, rtol: float = 1e-12) -> bool:
        """Whether ``x`` is a corner of the box (``|x_j| = t_j`` for every j)."""
        x = np.asarray(x, dtype=float)
        return bool(np.all(np.abs(np.abs(x) - self.t) <= rtol * np.maximum(self.t, 1e-300)))

"""Strut geometry shared by designs, kinematics and the workspace (depends on numpy only).

Symbols (first paper, eq. 1-3, 10, 17): ``A_i = p + R a_i`` the platform joint in the base
frame, ``B_i`` the base-side joint, ``q_i w_i = A_i - B_i`` with ``‖w_i‖ = 1``, and the
Jacobian row ``J_i = [w_iᵀ, (R a_i × w_i)ᵀ]``.

>>> import numpy as np
>>> q, w = struts(np.array([[0.0, 0.0, 2.0]]), np.array([[0.0, 0.0, 0.0]]))
>>> float(q[0]), w[0].tolist()
(2.0, [0.0, 0.0, 1.0])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def struts(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Strut lengths ``q_i = ‖A_i - B_i‖`` and unit directions ``w_i`` from ``B_i`` to ``A_i``
    (NaN where a strut has no base point)."""
    d = A - B
    q = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = d / q[..., None]
    return q, w


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a × b`` over the last axis, broadcast (faster than ``np.cross`` on small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def jacobian_rows(Ra: FloatArray, w: FloatArray) -> FloatArray:
    """``J_i = [w_iᵀ, (R a_i × w_i)ᵀ]`` (eq. 10 / 17) for ``Ra``, ``w`` of shape ``(..., 6, 3)``."""
    return np.concatenate([w, np.cross(np.broadcast_to(Ra, w.shape), w)], axis=-1)


def platform_in_base(R: FloatArray, a: FloatArray) -> FloatArray:
    """``R a_i`` for rotations ``(N, 3, 3)`` and platform joints ``(6, 3)``: ``(N, 6, 3)``."""
    return a @ np.swapaxes(R, 1, 2)   # matmul: ten times einsum's speed on these shapes


def in_platform_frame(R: FloatArray, w: FloatArray) -> FloatArray:
    """``ŵ_i = Rᵀ w_i``: strut directions ``(N, 6, 3)`` in the platform frame."""
    return w @ R


def coincident_groups(points: FloatArray, tol: float) -> list[list[int]]:
    """Indices of ``points`` grouped by coincidence (distance ≤ ``tol``), in first-seen order."""
    groups: list[list[int]] = []
    for i, p in enumerate(points):
        for g in groups:
            if np.linalg.norm(points[g[0]] - p) <= tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups

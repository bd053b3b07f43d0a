"""SO(3) helpers and orientation cones.

Symbols: ``[ω]×`` is the skew matrix of ω (``skew``), ``exp([ω]×)`` the rotation by angle ‖ω‖ about
ω (Rodrigues), ``log`` its inverse. A small orientation error δΩ acts as ``R ← (I + [δΩ]×) R``
(first paper, eq. 6: δR = δΩ̃·R).

>>> import numpy as np
>>> R = euler_zyx(np.pi / 3, np.pi / 4, np.pi / 6)   # second paper, eq. (14)
>>> np.round(R[0], 5).tolist()
[0.35355, -0.57322, 0.7392]
"""

from __future__ import annotations

import numpy as np

from ._checks import as_array, as_scalar

#: Below this angle, exp/log use their Taylor series.
SMALL_ANGLE = 1e-8


def skew(w: np.ndarray) -> np.ndarray:
    """``[w]×`` for ``w`` of shape ``(..., 3)``: ``skew(w) @ v == cross(w, v)``."""
    w = np.asarray(w, dtype=float)
    S = np.zeros(w.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def exp_so3(w) -> np.ndarray:
    """Rodrigues' formula ``exp([w]×)`` for ``w`` of shape ``(..., 3)``."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    small = theta < SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = skew(w)
    return np.eye(3) + a * K + b * (K @ K)


def log_so3(R) -> np.ndarray:
    """Rotation vector ``w`` with ``exp_so3(w) == R``, for ``R`` of shape ``(..., 3, 3)``."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin = np.sin(theta)
    small = theta < SMALL_ANGLE
    near_pi = np.pi - theta < 1e-6
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    w = scale[..., None] * v
    if np.any(near_pi):
        # Near θ = π the skew part vanishes; take the axis from the symmetric part.
        B = (R[near_pi] + np.eye(3)) / 2.0
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(B.shape[0]), :, k]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.einsum("...i,...i->...", axis, v[near_pi]))
        sign = np.where(sign == 0, 1.0, sign)
        w[near_pi] = (sign * theta[near_pi])[..., None] * axis
    return w


def rot_x(a) -> np.ndarray:
    """Rotation about x by ``a`` radians (batched over ``a``)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(a) -> np.ndarray:
    """Rotation about y by ``a`` radians (batched over ``a``)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(a) -> np.ndarray:
    """Rotation about z by ``a`` radians (batched over ``a``)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def euler_zyx(z, y, x) -> np.ndarray:
    """``Rz(z) @ Ry(y) @ Rx(x)`` (radians, broadcast over arrays)."""
    z, y, x = (as_array(v, name) for v, name in ((z, "z"), (y, "y"), (x, "x")))
    return rot_z(z) @ rot_y(y) @ rot_x(x)


def euler_zyx_angles(R) -> np.ndarray:
    """The angles ``(z, y, x)`` (radians) of ``R = Rz(z) @ Ry(y) @ Rx(x)``, ``y`` in
    ``[-π/2, π/2]``; the inverse of :func:`euler_zyx` away from ``y = ±π/2``.

    >>> np.degrees(euler_zyx_angles(euler_zyx(*np.radians([60, 45, 30])))).round(6)
    array([60., 45., 30.])
    """
    R = np.asarray(R, dtype=float)
    y = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    z = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    x = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([z, y, x], axis=-1)


def from_tool_axis(axis, spin=0.0) -> np.ndarray:
    """Rotation whose z column is the unit tool ``axis`` ``(..., 3)``, then spun by ``spin`` rad.

    The tilt is the shortest rotation taking the base z axis onto ``axis`` (about ``e_z × axis``);
    the spin is a rotation about the tool axis applied in the platform frame:
    ``R = R_tilt @ Rz(spin)``. An axis pointing straight down is rejected (the tilt is undefined).
    """
    k = as_array(axis, "axis")
    if k.shape[-1:] != (3,):
        raise ValueError(f"axis: expected shape (..., 3), got {k.shape}")
    norm = np.linalg.norm(k, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("axis: expected non-zero tool axes")
    k = k / norm
    if np.any(k[..., 2] <= -1 + 1e-12):
        raise ValueError("axis: a tool axis pointing straight down (-z) has no unique tilt")
    tilt = np.arctan2(np.hypot(k[..., 0], k[..., 1]), k[..., 2])
    rot_axis = np.stack([-k[..., 1], k[..., 0], np.zeros_like(k[..., 0])], axis=-1)
    n = np.linalg.norm(rot_axis, axis=-1, keepdims=True)
    rot_axis = np.where(n > 0, rot_axis / np.where(n > 0, n, 1.0), 0.0)
    R_tilt = exp_so3(rot_axis * tilt[..., None])
    return R_tilt @ rot_z(np.asarray(spin, dtype=float))


def tilt_azimuth(tilt, azimuth, spin=0.0) -> np.ndarray:
    """Rotation whose tool axis is tilted by ``tilt`` from base z towards ``azimuth`` (radians)."""
    tilt, azimuth = np.asarray(tilt, float), np.asarray(azimuth, float)
    axis = np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                     np.cos(tilt)], axis=-1)
    return from_tool_axis(axis, spin)


def cone_orientations(cone_deg: float, rings: int = 2, azimuths: int = 8) -> np.ndarray:
    """Tool-axis directions of an orientation cone: ``(K, 2)`` rows of ``(tilt, azimuth)`` rad.

    The axis along base z comes first, then ``rings`` rings at tilts ``θ·k/rings`` (the last ring
    on the cone's boundary, half-angle θ = ``cone_deg``), each with ``azimuths`` evenly spaced
    directions (first paper, Fig. 5).
    """
    cone = as_scalar(cone_deg, "cone_deg", nonnegative=True)
    if cone >= 90:
        raise ValueError(f"cone_deg: expected an angle below 90 degrees, got {cone}")
    if int(rings) != rings or rings < 0:
        raise ValueError(f"rings: expected a non-negative integer, got {rings}")
    if int(azimuths) != azimuths or azimuths < 1:
        raise ValueError(f"azimuths: expected a positive integer, got {azimuths}")
    rows = [(0.0, 0.0)]
    if cone > 0:
        for k in range(1, int(rings) + 1):
            tilt = np.radians(cone) * k / rings
            rows += [(tilt, 2 * np.pi * j / azimuths) for j in range(int(azimuths))]
    return np.array(rows)

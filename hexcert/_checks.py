"""Input checks at the public boundary.

Every public function converts its array arguments here: the helpers convert, check shape and
finiteness, and raise ``ValueError`` naming the argument and what was expected.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Largest deviation of ``RᵀR`` from the identity accepted for a rotation matrix.
ORTHONORMAL_TOL = 1e-9


def check_option(value: Any, name: str, options: Collection[str]) -> str:
    """Return ``value`` if it is one of the string ``options``.

    Raises ``TypeError`` when ``value`` is not a string and ``ValueError`` naming ``name`` and
    the choices when it is not one of them. The CLI's ``choices=`` use the same ``options``.

    >>> check_option("exact", "method", ("auto", "exact"))
    'exact'
    """
    choices = ", ".join(repr(o) for o in options)
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a string, one of {choices}; got "
                        f"{type(value).__name__}")
    if value not in options:
        raise ValueError(f"{name}: expected one of {choices}, got {value!r}")
    return value


def check_instance(value: Any, name: str, cls: type) -> Any:
    """Return ``value`` if it is an instance of ``cls``, else raise ``TypeError`` naming it."""
    if not isinstance(value, cls):
        raise TypeError(f"{name}: expected a {cls.__name__}, got {type(value).__name__}")
    return value


def as_array(value: Any, name: str, shape: tuple | None = None, *,
             dtype: Any = float) -> NDArray[Any]:
    """Convert ``value`` to a finite float array; ``shape`` entries of ``None`` match any size."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected numbers, got {type(value).__name__}") from exc
    if shape is not None and (
        arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape))
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return arr


def as_scalar(value: Any, name: str, *, positive: bool = False,
              nonnegative: bool = False) -> float:
    """Convert ``value`` to a finite float, optionally requiring ``> 0`` or ``>= 0``."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number, got {value!r}") from exc
    if not np.isfinite(x):
        raise ValueError(f"{name}: expected a finite number, got {x}")
    if positive and x <= 0:
        raise ValueError(f"{name}: expected a positive number, got {x}")
    if nonnegative and x < 0:
        raise ValueError(f"{name}: expected a non-negative number, got {x}")
    return x


def as_poses(positions: Any, rotations: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Batch ``positions`` ``(N, 3)`` / ``(3,)`` and ``rotations`` ``(N, 3, 3)`` / ``(3, 3)``.

    Returns ``(p, R, single)`` with ``p`` of shape ``(N, 3)``, ``R`` of shape ``(N, 3, 3)`` and
    ``single`` true when both inputs were unbatched. A single rotation is broadcast over a batch of
    positions. Rotations must be orthonormal with determinant +1.
    """
    p = as_array(positions, "positions")
    R = as_array(rotations, "rotations")
    single = p.ndim == 1 and R.ndim == 2
    if p.ndim == 1:
        p = p[None]
    if R.ndim == 2:
        R = R[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions: expected shape (N, 3) or (3,), got {np.shape(positions)}")
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotations: expected shape (N, 3, 3) or (3, 3), got {np.shape(rotations)}")
    if R.shape[0] == 1 and p.shape[0] > 1:
        R = np.broadcast_to(R, (p.shape[0], 3, 3))
    elif p.shape[0] == 1 and R.shape[0] > 1:
        p = np.broadcast_to(p, (R.shape[0], 3))
    if p.shape[0] != R.shape[0]:
        raise ValueError(
            f"positions and rotations: expected the same batch size, got {p.shape[0]} and {R.shape[0]}"
        )
    check_rotations(R, "rotations")
    return p, R, single


def check_rotations(R: NDArray[np.float64], name: str) -> None:
    """Raise unless every ``R[k]`` is orthonormal (to ``ORTHONORMAL_TOL``) with det +1."""
    if R.shape[0] == 0:
        return
    dev = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(dev > ORTHONORMAL_TOL)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{name}: expected orthonormal rotation matrices, but |RᵀR - I| = {dev[k]:.3g} "
            f"at index {k}"
        )
    det = np.linalg.det(R)
    bad = np.flatnonzero(det < 0)
    if bad.size:
        raise ValueError(f"{name}: expected det(R) = +1, got a reflection at index {int(bad[0])}")


def unbatch(value: Any, single: bool) -> Any:
    """Return ``value[0]`` for unbatched inputs, ``value`` otherwise."""
    return value[0] if single else value

"""Input checks at the public boundary.

Every public function converts its array arguments here: the helpers convert, check shape and
finiteness, and raise :class:`~hexcert.exceptions.InputError` (a ``ValueError``) naming the
argument and what was expected, or :class:`~hexcert.exceptions.InputTypeError` (a
``TypeError``) for a value of the wrong type: strings and booleans are not numbers here, even
where ``float()`` would take them (``"50"``, ``True``). Values quoted in messages are
shortened (:func:`shown`): a message is one line of at most a few hundred characters, with
control characters escaped.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import InputError, InputTypeError

#: Largest deviation of ``RᵀR`` from the identity accepted for a rotation matrix.
ORTHONORMAL_TOL = 1e-9
#: Most characters of a value quoted in an error message.
SHOWN_CHARS = 60


def shown(value: Any, limit: int = SHOWN_CHARS) -> str:
    """``repr(value)`` for a message: control characters escaped, cut to ``limit`` characters.

    >>> shown("a" * 100, 12)
    "'aaaaaaa...(102 characters)"
    >>> print(shown(chr(27) + "[31m"))
    '\\x1b[31m'
    """
    if isinstance(value, np.ndarray) and value.size > 8:
        text = f"array of shape {value.shape}"
    elif isinstance(value, (list, tuple)) and len(value) > 8:
        text = f"{type(value).__name__} of {len(value)} elements"
    else:
        text = repr(value)
    text = printable(text)
    if len(text) > limit:
        text = f"{text[:limit - 4]}...({len(text)} characters)"
    return text


def printable(text: str) -> str:
    """``text`` with every control or non-printable character escaped (``\x1b``, ``\n``)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def _kind(value: Any) -> str | None:
    """The name of a non-number type found in ``value`` (strings, booleans), or None."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        return type(value).__name__
    if isinstance(value, np.ndarray):
        return {"b": "bool", "U": "str", "S": "bytes"}.get(value.dtype.kind)
    if isinstance(value, (list, tuple)):
        stack = [value]
        seen = 0
        while stack:
            for v in stack.pop():
                seen += 1
                if isinstance(v, (list, tuple)):
                    stack.append(v)
                elif isinstance(v, (str, bytes, bool, np.bool_)):
                    return type(v).__name__
            if seen > 10_000_000:
                break
    return None


def check_option(value: Any, name: str, options: Collection[str]) -> str:
    """Return ``value`` if it is one of the string ``options``.

    Raises ``TypeError`` when ``value`` is not a string and ``ValueError`` naming ``name`` and
    the choices when it is not one of them. The CLI's ``choices=`` use the same ``options``.

    >>> check_option("exact", "method", ("auto", "exact"))
    'exact'
    """
    choices = ", ".join(repr(o) for o in options)
    if not isinstance(value, str):
        raise InputTypeError(f"{name}: expected a string, one of {choices}; got "
                             f"{type(value).__name__}")
    if value not in options:
        raise InputError(f"{name}: expected one of {choices}, got {shown(value)}")
    return value


def check_instance(value: Any, name: str, cls: type) -> Any:
    """Return ``value`` if it is an instance of ``cls``, else raise ``TypeError`` naming it."""
    if not isinstance(value, cls):
        raise InputTypeError(f"{name}: expected a {cls.__name__}, got {type(value).__name__}")
    return value


def as_array(value: Any, name: str, shape: tuple | None = None, *,
             dtype: Any = float) -> NDArray[Any]:
    """Convert ``value`` to a finite float array; ``shape`` entries of ``None`` match any size.

    Raises ``InputTypeError`` for strings or booleans (anywhere in ``value``), ``InputError``
    for ragged or non-numeric input, a wrong shape, or NaN / inf.
    """
    kind = _kind(value) if dtype is float else None
    if kind is not None:
        raise InputTypeError(f"{name}: expected numbers, got a {kind}")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name}: expected numbers (an array of one shape), got "
                         f"{type(value).__name__}") from exc
    if shape is not None and (
        arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape))
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got NaN or inf")
    return arr


def as_scalar(value: Any, name: str, *, positive: bool = False,
              nonnegative: bool = False) -> float:
    """Convert ``value`` to a finite float, optionally requiring ``> 0`` or ``>= 0``."""
    kind = _kind(value)
    if kind is not None:
        raise InputTypeError(f"{name}: expected a number, got a {kind} ({shown(value)})")
    if np.ndim(value) != 0:
        raise InputTypeError(f"{name}: expected a number, got {shown(value)}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputTypeError(f"{name}: expected a number, got {shown(value)}") from exc
    if not np.isfinite(x):
        raise InputError(f"{name}: expected a finite number, got {x}")
    if positive and x <= 0:
        raise InputError(f"{name}: expected a positive number, got {x}")
    if nonnegative and x < 0:
        raise InputError(f"{name}: expected a non-negative number, got {x}")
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
        raise InputError(f"positions: expected shape (N, 3) or (3,), got {p.shape}")
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise InputError(f"rotations: expected shape (N, 3, 3) or (3, 3), got {R.shape}")
    if R.shape[0] == 1 and p.shape[0] > 1:
        R = np.broadcast_to(R, (p.shape[0], 3, 3))
    elif p.shape[0] == 1 and R.shape[0] > 1:
        p = np.broadcast_to(p, (R.shape[0], 3))
    if p.shape[0] != R.shape[0]:
        raise InputError(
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
        raise InputError(
            f"{name}: expected orthonormal rotation matrices, but |RᵀR - I| = {dev[k]:.3g} "
            f"at index {k}"
        )
    det = np.linalg.det(R)
    bad = np.flatnonzero(det < 0)
    if bad.size:
        raise InputError(f"{name}: expected det(R) = +1, got a reflection at index {int(bad[0])}")


def unbatch(value: Any, single: bool) -> Any:
    """Return ``value[0]`` for unbatched inputs, ``value`` otherwise."""
    return value[0] if single else value

"""Assertions on certified error tables, for any project's pytest.

>>> import hexcert as hc
>>> from hexcert.testing import assert_certified, assert_error_below
>>> t = hc.certify_workspace(hc.designs.load("jelenkovic2004-table1"),
...                          hc.Tolerances.uniform(0.01), spacing=8.0)
>>> assert_certified(t, max_relative_gap=1e-9)
>>> assert_error_below(t, 0.5, unit="mm")
>>> assert_error_below(t, 0.5, unit="in")
Traceback (most recent call last):
...
AssertionError: the table's position errors are in mm, the limit is in in; refusing to compare
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def _pose(row) -> str:
    return (f"point {int(row['point'])} at ({row['x']:g}, {row['y']:g}, {row['z']:g}), "
            f"orientation {int(row['orientation'])} (tilt {row['tilt_deg']:.1f}°, azimuth "
            f"{row['azimuth_deg']:.1f}°, spin {row['spin_deg']:.1f}°)")


def _check(table) -> None:
    if not isinstance(table, pd.DataFrame):
        raise TypeError(f"table: expected a pandas DataFrame, got {type(table).__name__}")
    for col in ("lower", "upper", "relative_gap", "status"):
        if col not in table.columns:
            raise ValueError(f"table: missing column '{col}' (use hexcert.certify_workspace)")


def assert_certified(table: pd.DataFrame, max_relative_gap: float = 0.0) -> None:
    """Every pose has a verified bound whose relative gap is at most ``max_relative_gap``."""
    _check(table)
    bad = table[~table["status"].isin(["exact", "certified"])]
    if len(bad):
        row = bad.iloc[0]
        raise AssertionError(f"{len(bad)} of {len(table)} poses are not certified; first: "
                             f"{_pose(row)} has status {row['status']!r}")
    if len(table) and table["relative_gap"].max() > max_relative_gap:
        row = table.loc[table["relative_gap"].idxmax()]
        n = int((table["relative_gap"] > max_relative_gap).sum())
        raise AssertionError(f"{n} of {len(table)} poses have a relative gap above "
                             f"{max_relative_gap:g}; worst: {_pose(row)} with "
                             f"[{row['lower']:.6g}, {row['upper']:.6g}] (gap "
                             f"{row['relative_gap']:.3g})")


ANGLE_UNITS = {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "µrad": 1e-6, "deg": np.pi / 180}
"""Angle units a limit on an orientation error may be given in, and their size in radians."""


def _limit_in_table_units(table: pd.DataFrame, limit: float, unit: str | None,
                          target: str | None) -> float:
    units = table.attrs.get("units")
    if unit is None and target is None:
        return limit
    if not isinstance(units, dict):
        raise AssertionError("the table carries no units (attrs['units']); use a table of "
                             "hexcert.certify_workspace or hexcert.store.read_table")
    have = units.get("target", "position")
    if target is not None and target != have:
        raise AssertionError(f"the table holds {have} errors, not {target}; refusing to compare")
    if unit is None:
        return limit
    error = units.get("error")
    if error == "rad" and unit in ANGLE_UNITS:
        return limit * ANGLE_UNITS[unit]
    if unit != error:
        raise AssertionError(f"the table's {have} errors are in {error}, the limit is in "
                             f"{unit}; refusing to compare")
    return limit


def assert_error_below(table: pd.DataFrame, limit: float, unit: str | None = None,
                       target: str | None = None) -> None:
    """The certified upper bound is below ``limit`` at every pose.

    With ``unit`` (``"mm"``; for an orientation error ``"deg"``, ``"urad"``, ``"rad"``) and
    ``target`` (``"position"``, ``"orientation"``), the table's own units
    (``attrs["units"]``) must match: a table of another target, or of another length unit,
    is refused (``AssertionError``); an angle limit is converted to radians.
    """
    _check(table)
    shown = f"{limit:g}" + (f" {unit}" if unit else "")
    limit = _limit_in_table_units(table, limit, unit, target)
    if len(table) and not np.all(table["upper"] < limit):
        row = table.loc[table["upper"].idxmax()]
        n = int((table["upper"] >= limit).sum())
        raise AssertionError(f"{n} of {len(table)} poses may exceed {shown}; worst: "
                             f"{_pose(row)} with certified upper bound {row['upper']:.6g} "
                             f"(witnessed {row['lower']:.6g})")

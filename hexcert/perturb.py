"""The nonlinear truth behind the first-order model: a real, perturbed robot.

An error vector ``x`` (in the order of :func:`hexcert.errors.error_sources`) moves the real
parts: base joints ``B_i + δb_i + c_i`` (sliders also by ``ds_i`` along their rail), platform
joints ``a_j + δa_j + d_j`` (platform frame; one displacement per physical joint), struts
``q_i + δq_i``. The controller commands the nominal actuators, so the sliders stay at their
commanded rail parameters; the real pose solves the exact closure of the perturbed robot
(Newton FK from the nominal pose). Its difference from the nominal pose is
``δr = p' - p`` and ``δΩ = log(R' Rᵀ)``, which ``G x`` approximates to first order.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_array, as_poses
from .designs.gough_stewart import GoughStewart
from .errors import error_sources
from .kinematics import legs
from .rotations import log_so3


def perturbed_robot(design, position, rotation, x):
    """The perturbed robot as a Gough-Stewart platform with its actuators frozen at the
    nominal commands: ``(design', strut lengths q')`` for error vector ``x``."""
    p, R, _ = as_poses(position, rotation)
    sources = error_sources(design)
    x = as_array(x, "x", (len(sources),))
    lg = legs(design, p, R)
    B = lg.B[0].copy()
    q = lg.q[0].copy()
    a = np.array(design.platform_joints, dtype=float)
    groups = design.platform_joint_groups
    if design.actuator_kind == "slider":
        rails = design.rails / np.linalg.norm(design.rails, axis=1, keepdims=True)
    for value, (_, field, i, k) in zip(x, sources):
        if field == "strut_length":
            q[i] += value
        elif field == "slider":
            B[i] += value * rails[i]
        elif field in ("base_joint", "base_joint_centre"):
            B[i, k] += value
        else:
            for s in groups[i]:
                a[s, k] += value
    robot = GoughStewart(B, a, l_min=1e-9, l_max=1e9, name=f"{design.name} (perturbed)")
    return robot, q


def true_pose(design, position, rotation, x, tol=None):
    """Real tool pose ``(p', R', converged)`` of the perturbed robot (exact FK)."""
    robot, q = perturbed_robot(design, position, rotation, x)
    fk = robot.forward_kinematics(q, initial=(np.asarray(position, float),
                                              np.asarray(rotation, float)), tol=tol)
    return fk.position, fk.rotation, bool(fk.converged)


def true_error(design, position, rotation, x, target="position") -> np.ndarray:
    """Exact pose error of the perturbed robot: ``δr`` or ``δΩ`` (NaN if FK fails)."""
    p2, R2, ok = true_pose(design, position, rotation, x)
    if not ok:
        return np.full(3, np.nan)
    if target == "position":
        return p2 - np.asarray(position, float)
    if target == "orientation":
        return log_so3(R2 @ np.asarray(rotation, float).T)
    raise ValueError(f"target: expected 'position' or 'orientation', got {target!r}")

"""The nonlinear truth behind the first-order model: a real, perturbed robot.

An error vector ``x`` (in the order of :func:`hexcert.sources.error_sources`) moves the real
parts by each source's perturbation rule (:mod:`hexcert.sources`): base joints
``B_i + δb_i + c_i`` (sliders also by ``ds_i`` along their rail), platform joints
``a_j + δa_j + d_j`` (platform frame; one displacement per physical joint), struts
``q_i + δq_i``. The controller commands the nominal actuators, so the sliders stay at their
commanded rail parameters; the real pose solves the exact closure of the perturbed robot
(Newton FK from the nominal pose). Its difference from the nominal pose is
``δr = p' - p`` and ``δΩ = log(R' Rᵀ)`` (:data:`hexcert.errors.TARGETS`), which ``G x``
approximates to first order.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._checks import as_array, as_poses, check_option
from .designs.gough_stewart import GoughStewart
from .errors import TARGETS
from .kinematics import legs
from .sources import RobotParts

if TYPE_CHECKING:
    from .designs.base import Design


def perturbed_robot(design: Design, position, rotation, x) -> tuple[GoughStewart, np.ndarray]:
    """The perturbed robot as a Gough-Stewart platform with its actuators frozen at the
    nominal commands: ``(design', strut lengths q')`` for error vector ``x``."""
    p, R, _ = as_poses(position, rotation)
    sources = design.error_sources
    x = as_array(x, "x", (len(sources),))
    lg = legs(design, p, R)
    parts = RobotParts(lg.B[0].copy(), np.array(design.platform_joints, dtype=float),
                       lg.q[0].copy())
    for value, source in zip(x, sources):
        source.move(parts, design, float(value))
    robot = GoughStewart(parts.B, parts.a, l_min=1e-9, l_max=1e9,
                         name=f"{design.name} (perturbed)")
    return robot, parts.q


def true_pose(design: Design, position, rotation, x, tol=None):
    """Real tool pose ``(p', R', converged)`` of the perturbed robot (exact FK)."""
    robot, q = perturbed_robot(design, position, rotation, x)
    fk = robot.forward_kinematics(q, initial=(np.asarray(position, float),
                                              np.asarray(rotation, float)), tol=tol)
    return fk.position, fk.rotation, bool(fk.converged)


def true_error(design: Design, position, rotation, x, target: str = "position") -> np.ndarray:
    """Exact pose error of the perturbed robot: ``δr`` or ``δΩ`` (NaN if FK fails)."""
    check_option(target, "target", TARGETS)
    p2, R2, ok = true_pose(design, position, rotation, x)
    if not ok:
        return np.full(3, np.nan)
    return TARGETS[target].true_error(np.asarray(position, float), np.asarray(rotation, float),
                                      p2, R2)

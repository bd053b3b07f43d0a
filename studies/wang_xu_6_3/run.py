"""Wang & Xu's 6-3 example reproduced: geometry, rod lengths, Newton against rod increments.

    python studies/wang_xu_6_3/run.py [--quick] [--out DIR]

Writes ``results.md`` and ``accuracy.png`` (Figs. 4 and 5 of the paper, redrawn).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402

PAPER_R = np.array([[0.35355, -0.57322, 0.73920], [0.61237, 0.73920, 0.28033],
                    [-0.70711, 0.35355, 0.61237]])
PAPER_L = np.array([3.94061, 2.45341, 3.19765, 4.78923, 5.39856, 4.34000])
PAPER_G = {0.01: np.array([[0.37181, -0.58479, 0.73343, 1.98830],
                           [0.60037, 0.75247, 0.29237, 3.00250],
                           [-0.72172, 0.32403, 0.62164, 1.03430]]),
           0.001: np.array([[0.35566, -0.57461, 0.7384, 1.99861],
                            [0.61098, 0.74072, 0.28172, 3.00029],
                            [-0.7087, 0.35015, 0.61358, 1.00414]])}
P_TARGET = np.array([2.0, 3.0, 1.0])
HOME = (np.array([0.0, 0.0, 2.0]), np.eye(3))
R_TARGET = hc.euler_zyx(np.pi / 3, np.pi / 4, np.pi / 6)
"""The target rotation: the reading of the printed matrix (see the target pose section)."""


def pose_error(fk):
    """Largest error of the pose (as the paper: the largest element of g - g_e)."""
    return float(max(np.abs(fk.position - P_TARGET).max(),
                     np.abs(fk.rotation - R_TARGET).max()))


def layout_matches(R):
    """Printed target lengths matched (to 1e-4) by each rotation of the hexagon-and-triangle
    layout (15° steps) and each cyclic order / reversal of the struts: best count, and how
    many distinct layouts reach it."""
    best, count = 0, 0
    for phi0 in range(0, 360, 15):
        a = [[np.cos(np.radians(phi0 + 120 * k)), np.sin(np.radians(phi0 + 120 * k)), 0]
             for k in range(3) for _ in (0, 1)]
        b = [[2 * np.cos(np.radians(phi0 + 120 * k + s)), 2 * np.sin(np.radians(phi0 + 120 * k + s)),
              0] for k in range(3) for s in (-30, 30)]
        lengths = np.linalg.norm(P_TARGET + np.array(a) @ R.T - np.array(b), axis=1)
        for shift in range(6):
            for rev in (False, True):
                idx = np.roll(np.arange(6), shift)
                idx = idx[::-1] if rev else idx
                m = int(np.sum(np.abs(lengths[idx] - PAPER_L) < 1e-4))
                if m > best:
                    best, count = m, 1
                elif m == best:
                    count += 1
    return best, count



@dataclasses.dataclass(frozen=True)
class Setup:
    """What every section reads: the 6-3 design, its rod lengths at home and at the target,
    and the quick/full settings."""

    d: hc.designs.Design
    """The 6-3 design (``wang-xu-6-3``)."""
    quick: bool
    """The smaller run (``--quick``)."""
    out: Path
    """The output folder (results.md and the figure)."""
    home: np.ndarray
    """Rod lengths at the home pose ``HOME``."""
    q: np.ndarray
    """Rod lengths at the target pose (``P_TARGET``, ``R_TARGET``), by inverse kinematics."""

    @classmethod
    def from_args(cls, args) -> Setup:
        d = hc.designs.load("wang-xu-6-3")
        return cls(d=d, quick=args.quick, out=args.out,
                   home=d.inverse_kinematics(*HOME).actuators,
                   q=d.inverse_kinematics(P_TARGET, R_TARGET).actuators)


def header_section(s: Setup) -> list[str]:
    return ["# Wang & Xu, 6-3 Stewart platform: forward kinematics reproduced", "",
            f"Produced by `{command_line('wang_xu_6_3/run.py', s.quick)}`.", ""]


def geometry_section(s: Setup) -> list[str]:
    """The geometry read into the paper (its Table 1 is missing), and why."""
    best, count = layout_matches(R_TARGET)
    return ["## Geometry (the paper's Table 1 is missing)", "",
            "Base: a regular hexagon on a circle of radius 2, vertices at 0°, 60°, …, 300°. "
            "Platform: a triangle on radius 1, vertices at 30°, 150°, 270°, vertex *k* shared by "
            "struts 2k and 2k+1 (strut 2k from base vertex 60°·2k, strut 2k+1 from 60°·(2k+1)). "
            "Both platforms are planar and the tool point is the platform centre.",
            "",
            "Why this reading: at the home pose z = 2 every rod measures "
            f"√(4 + |b − a|²) = {s.home[0]:.5f} (paper: 2.35285), which needs each base vertex 30° "
            "from its platform vertex — a regular hexagon around the triangle. Over the rotations "
            "of that layout in 15° steps and the cyclic orders and reversals of the struts, at "
            f"most {best} printed target lengths are matched to 10⁻⁴; {count} combinations reach "
            f"{best}, all the same robot up to a relabelling by the 120° symmetry, which is the "
            "one used here.", ""]


def target_pose_section(s: Setup) -> list[str]:
    """The target rotation: the paper's eq. (14) against its printed matrix."""
    return ["## Target pose", "",
            "The paper's eq. (14) calls its angles (π/6, π/4, π/3) but prints "
            "`Rz(π/3)·Ry(π/4)·Rx(π/6)`; we use the printed matrix's reading, "
            "`euler_zyx(π/3, π/4, π/6)`, which equals it to "
            f"{np.abs(R_TARGET - PAPER_R).max():.1e} (its rounding).", ""]


def rod_lengths_section(s: Setup) -> list[str]:
    """The rod lengths at the target against the printed ones, and the pose the printed ones
    belong to."""
    rows = []
    for i in range(6):
        diff = s.q[i] - PAPER_L[i]
        rows.append([i + 1, f"{PAPER_L[i]:.5f}", f"{s.q[i]:.5f}", f"{diff:+.5f}",
                     "agrees" if abs(diff) < 5e-5 else "does not agree"])
    fk_paper = s.d.forward_kinematics(PAPER_L, initial=HOME)
    return [md_table(["rod", "paper", "hexcert IK", "difference", "verdict"], rows), "",
            "Rods 1 and 6 agree to the printed precision (rod 6 within 2·10⁻⁵); rods 2-5 differ by "
            "5·10⁻⁴ to 8·10⁻³, far above rounding. The printed rounded matrix changes the lengths "
            "by less than 10⁻⁵, so the difference is not rounding: those four printed values are "
            "not consistent with the paper's own geometry and pose. We do not fit the geometry to "
            "them.", "",
            f"For reference, the printed lengths are those of the pose p = "
            f"{np.round(fk_paper.position, 4).tolist()} (Newton, residual "
            f"{fk_paper.residual:.1e}), {np.abs(fk_paper.position - P_TARGET).max():.3f} "
            "away from the stated target.", ""]


def newton_section(s: Setup) -> tuple[list[str], list, int]:
    """Newton's method from home, iteration by iteration; returns the iterations too, as
    (iteration, pose error, residual), and the number it takes to converge."""
    newton = []
    for k in range(1, 9):
        fk = s.d.forward_kinematics(s.q, initial=HOME, max_iter=k)
        newton.append((k, pose_error(fk), float(fk.residual)))
    fk = s.d.forward_kinematics(s.q, initial=HOME)
    lines = ["## Newton's method on SE(3) from the home pose", "",
             md_table(["iteration", "pose error", "closure residual"],
                      [[k, f"{e:.2e}", f"{r:.2e}"] for k, e, r in newton]), "",
             f"Converged: {bool(fk.converged)} after {int(fk.iterations)} iterations, residual "
             f"{fk.residual:.1e} (target: below 1e-12 in at most 10).", ""]
    return lines, newton, int(fk.iterations)


def increment_sweep(s: Setup) -> list:
    """The rod-increment scheme over the step limits τ: (τ, steps, pose error, position
    error)."""
    inc = []
    for tau in np.geomspace(0.05, 0.0005, 5 if s.quick else 13):
        f = s.d.forward_kinematics(s.q, initial=HOME, method="incremental", tau=tau)
        inc.append((tau, int(f.iterations), pose_error(f),
                    float(np.abs(f.position - P_TARGET).max())))
    return inc


def rod_increments_section(s: Setup, newton_iterations: int) -> tuple[list[str], list]:
    """The paper's rod-increment scheme against its printed results and against Newton;
    returns the τ sweep too (``increment_sweep``)."""
    inc = increment_sweep(s)
    rows = []
    for tau, g in PAPER_G.items():
        f = s.d.forward_kinematics(s.q, initial=HOME, method="incremental", tau=tau)
        rows.append([tau, int(f.iterations), f"{np.abs(g[:, 3] - P_TARGET).max():.5f}",
                     f"{np.abs(f.position - P_TARGET).max():.5f}",
                     np.round(g[:, 3], 5).tolist(), np.round(f.position, 5).tolist()])
    n_min = np.abs(s.q - s.home).max()
    lines = ["## The paper's rod-increment scheme", "",
             "Each step moves every rod by `τ_i = clip(l*_i − l_i, ±τ)` along its planned path and "
             "solves the linearised equations (13) once, open loop; we update the pose with the "
             "exponential map (the paper's `I + Ω` is not a rotation). Its error is of the order "
             f"of τ; the number of steps is `n_min = max|L_i − L_i0| / τ` = {n_min:.5f} / τ "
             "(eq. 15).", "",
             md_table(["τ", "steps", "paper position error", "ours", "paper position",
                       "ours"], rows), "",
             "The paper's final positions are not reproduced to the digit (its target lengths "
             "are not ours, and its update differs), but the scaling is: the error falls in "
             "proportion to τ while the steps grow as 1/τ.", "",
             md_table(["τ", "steps", "pose error", "position error"],
                      [[f"{t:.4g}", n, f"{e:.2e}", f"{pe:.2e}"] for t, n, e, pe in inc]), "",
             "Newton reaches machine precision in "
             f"{newton_iterations} linear solves; the rod-increment scheme needs "
             f"{inc[-1][1]} solves for an error of {inc[-1][2]:.1e}.", ""]
    return lines, inc


def figures_section(s: Setup, newton: list, inc: list) -> list[str]:
    """The paper's Figs. 4 and 5 redrawn: accuracy against τ and against iterations."""
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    t, n, e, _ = zip(*inc)
    ax[0].loglog(t, e, "o-", label="rod increments")
    ax[0].set_xlabel("τ"), ax[0].set_ylabel("largest pose error")
    ax[0].set_title("accuracy against τ (paper Fig. 4)")
    ax[1].loglog(n, e, "o-", label="rod increments")
    k, ne, _ = zip(*newton)
    ax[1].semilogy(k, np.maximum(ne, 1e-17), "s-", label="Newton")
    ax[1].set_xlabel("iterations (linear solves)"), ax[1].set_ylabel("largest pose error")
    ax[1].set_title("accuracy against iterations (paper Fig. 5)")
    ax[1].legend()
    save_figure(fig, s.out / "accuracy.png")
    return ["![accuracy](accuracy.png)", ""]


def main():
    s = Setup.from_args(parse_args(__doc__, Path(__file__).parent))
    out = header_section(s)
    out += geometry_section(s)
    out += target_pose_section(s)
    out += rod_lengths_section(s)
    newton_lines, newton, newton_iterations = newton_section(s)
    out += newton_lines
    increment_lines, inc = rod_increments_section(s, newton_iterations)
    out += increment_lines
    out += figures_section(s, newton, inc)
    write(s.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

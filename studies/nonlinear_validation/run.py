"""First-order bounds against the nonlinear truth.

    python studies/nonlinear_validation/run.py [--quick] [--out DIR]

For each design and pose: certify the worst case, apply the witness corner to the real geometry
(joints moved, struts longer or shorter), solve the exact forward kinematics of the perturbed
robot with the nominal actuator commands, and compare its true tool error with the certified
first-order value, for tolerances from 1e-4 to 1e-1 of the design's size. Then random corners
and random interior points of the box (Monte Carlo) show how far typical errors sit below the
worst case. Writes ``results.md`` and ``residual.png``, ``monte_carlo.png``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import certificate as cert  # noqa: E402

import hexcert as hc  # noqa: E402
from hexcert.perturb import true_error  # noqa: E402

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]


def test_poses(design, k, rng):
    """The nominal pose and ``k - 1`` reachable poses tilted inside a 20° cone."""
    p0, R0 = design.nominal_pose()
    out = [(p0, R0)]
    while len(out) < k:
        p = p0 + rng.normal(size=3) * 0.05 * design.size
        R = hc.rotations.tilt_azimuth(np.radians(rng.uniform(0, 20)), rng.uniform(0, 2 * np.pi))
        if design.inverse_kinematics(p, R).reachable:
            out.append((p, R))
    return out


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every section reads: the quick/full settings and the one seeded generator, drawn
    from in the order of the sections."""

    quick: bool
    """The smaller run (``--quick``)."""
    out: Path
    """The output folder (results.md and the figures)."""
    rng: np.random.Generator
    """The study's random numbers (seed 2024), shared by the sections in their order."""
    fractions: np.ndarray
    """The tolerances swept, as fractions t / size of each design's size."""
    n_poses: int
    """Poses per design in the tolerance sweep (the nominal pose and tilted ones)."""
    n_mc: int
    """Random corners, and random interior points, of the Monte Carlo run."""
    k_true: int
    """How many of the random corners are also solved exactly (nonlinear FK)."""

    @classmethod
    def from_args(cls, args) -> Setup:
        q = args.quick
        n_mc = 60 if q else 400
        return cls(quick=q, out=args.out, rng=np.random.default_rng(2024),
                   fractions=np.geomspace(1e-4, 1e-1, 4 if q else 7), n_poses=2 if q else 3,
                   n_mc=n_mc, k_true=min(n_mc, 40 if q else 100))


def header_section(s: Setup) -> list[str]:
    return ["# First-order bounds against the nonlinear truth", "",
            f"Produced by `{command_line('nonlinear_validation/run.py', s.quick)}`.", "",
            "The certified interval bounds the *first-order* error `G x`. Here the witness "
            "corner x* is applied to the real geometry and the perturbed robot's exact pose is "
            "solved (Newton FK with the nominal actuator commands). The relative difference "
            "`(‖true error‖ − ‖G x*‖) / ‖G x*‖` is the second-order residual; where it is small "
            "the certificate speaks for the real robot.", ""]


def witness_residuals(design, poses, t):
    """Relative residual ``(‖true error‖ − upper) / upper`` at each pose's witness corner under
    all errors ±t; also the last pose's certificate and true error."""
    tol = hc.Tolerances.uniform(t)
    res = []
    for p, R in poses:
        P = hc.error_problem(design, p, R, tol)
        c = hc.certify(P)
        e = np.linalg.norm(true_error(design, p, R, c.witness))
        res.append((e - c.upper) / c.upper)
    return np.array(res), c, e


def tolerance_sweep_section(s: Setup) -> tuple[list[str], dict]:
    """The residual at the witness for each design and tolerance; returns the largest
    |residual| per tolerance too (design name → list over ``s.fractions``)."""
    rows, curves = [], {}
    for name in DESIGNS:
        d = hc.designs.load(name)
        poses = test_poses(d, s.n_poses, s.rng)
        curves[name] = []
        for frac in s.fractions:
            t = frac * d.size
            res, c, e = witness_residuals(d, poses, t)
            failed = int(np.sum(~np.isfinite(res)))
            worst = float(np.nanmax(np.abs(res))) if failed < res.size else np.nan
            curves[name].append(worst)
            note = f" ({failed} of {res.size}: FK of the perturbed robot has no solution)" \
                if failed else ""
            rows.append([name, f"{frac:.0e}", f"{t:.3g}", f"{c.upper:.4g}",
                         f"{e:.4g}" if np.isfinite(e) else "no pose", f"{worst:.1e}{note}"])
    lines = ["## Tolerance sweep", "",
             md_table(["design", "t / size", "t", "certified (last pose)",
                       "true error at the witness (last pose)",
                       "largest |relative residual| over the poses"], rows), ""]
    return lines, curves


def second_order_section(s: Setup, curves: dict) -> list[str]:
    """The slope k of |residual| ≈ k · t / size, and the tolerances up to which first order
    holds to 1% and 10%."""
    limits, ks = [], {}
    for name in DESIGNS:
        r = np.array(curves[name])
        # residual grows linearly with t: fit r ≈ k·(t/size) on the finite points
        k = float(np.nanmedian(r / s.fractions))
        ks[name] = k
        limits.append([name, f"{k:.2f}", f"{0.01 / k:.1e}", f"{0.1 / k:.1e}"])
    return ["The residual grows in proportion to the tolerance (second order): "
            "`|residual| ≈ k · t / size`. First order is trustworthy to 1% below "
            "`t / size = 0.01 / k` and to 10% below `0.1 / k`:", "",
            md_table(["design", "k (median over the sweep)", "1% up to t / size",
                      "10% up to t / size"], limits), "",
            "For the papers' tolerance (0.01 on the Table 1 design, t / size = 2e-4) the "
            f"residual is about {100 * ks[DESIGNS[0]] * 2e-4:.2f}%: the first-order certificate "
            "speaks for the real robot. At t / size = 0.1 the perturbed robot can have no "
            "pose at all with the nominal commands: far outside first order.", ""]


def monte_carlo_design(s: Setup, name: str):
    """Random corners and interior points of one design's box at a tilted pose: the table row
    and the two samples of error / certified worst case (corners, interior)."""
    d = hc.designs.load(name)
    t = 0.01 * d.size / 50  # the paper's 0.01 on the 50-sized Table 1 design, scaled
    tol = hc.Tolerances.uniform(t)
    p, R = test_poses(d, 2, s.rng)[1]
    P = hc.error_problem(d, p, R, tol)
    c = hc.certify(P)
    corners = P.t * s.rng.choice([-1.0, 1.0], size=(s.n_mc, P.n))
    interior = P.t * s.rng.uniform(-1, 1, size=(s.n_mc, P.n))
    lin_c = np.linalg.norm(corners @ P.G.T, axis=1) / c.upper
    lin_i = np.linalg.norm(interior @ P.G.T, axis=1) / c.upper
    true_c = np.array([np.linalg.norm(true_error(d, p, R, x)) for x in corners[:s.k_true]])
    gap_true = np.max(np.abs(true_c / c.upper - lin_c[:s.k_true]))
    row = [name, f"{t:.3g}", f"{c.upper:.4g}",
           f"{np.median(lin_c):.2f} / {np.quantile(lin_c, 0.95):.2f} / {lin_c.max():.2f}",
           f"{np.median(lin_i):.2f} / {np.quantile(lin_i, 0.95):.2f} / {lin_i.max():.2f}",
           f"{gap_true:.1e}"]
    return row, (lin_c, lin_i)


def monte_carlo_section(s: Setup) -> tuple[list[str], dict]:
    """Monte Carlo at the papers' tolerance; returns the samples too (name → (corners,
    interior))."""
    mc_rows, hists = [], {}
    for name in DESIGNS:
        row, hists[name] = monte_carlo_design(s, name)
        mc_rows.append(row)
    lines = ["## How far typical errors sit below the worst case", "",
             f"{s.n_mc} random corners and {s.n_mc} random interior points of the tolerance box "
             "(all errors ±t, the paper's 0.01 scaled by size / 50) at one tilted pose per "
             "design; errors as fractions of the certified worst case "
             "(median / 95th percentile / largest seen).", "",
             md_table(["design", "t", "certified worst case", "random corners",
                       "random interior points",
                       "true vs first-order, corners (largest difference)"], mc_rows), "",
             "A Monte Carlo run of this size never gets near the worst case: its largest "
             "sample is a fraction of the certified value, and it says nothing about the "
             "corners it did not draw. The certificate does.", ""]
    return lines, hists


def figures_section(s: Setup, curves: dict, hists: dict) -> list[str]:
    """The residual against the tolerance, and the Monte Carlo histograms."""
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in DESIGNS:
        ax.loglog(s.fractions, curves[name], "o-", label=name)
    ax.axhline(0.01, color="grey", ls=":", lw=1)
    ax.set_xlabel("tolerance t / design size"), ax.set_ylabel("|relative residual|")
    ax.set_title("true error at the witness vs first order")
    ax.legend(fontsize=8)
    save_figure(fig, s.out / "residual.png")
    fig, axes = plt.subplots(1, len(DESIGNS), figsize=(12, 3.4), sharey=True)
    for ax, name in zip(axes, DESIGNS):
        lin_c, lin_i = hists[name]
        ax.hist(lin_i, bins=30, range=(0, 1), alpha=0.6, label="interior")
        ax.hist(lin_c, bins=30, range=(0, 1), alpha=0.6, label="corners")
        ax.axvline(1.0, color="k")
        ax.set_title(name, fontsize=9), ax.set_xlabel("error / certified worst case")
    axes[0].legend(fontsize=8)
    save_figure(fig, s.out / "monte_carlo.png")
    return ["![residual](residual.png)", "", "![Monte Carlo](monte_carlo.png)", ""]


def certificate_section(s: Setup) -> list[str]:
    """The nonlinear certificate beside the first-order one, over a tolerance sweep, and an
    adversarial search on the real robot against it."""
    fractions = np.geomspace(1e-4, 3e-2, 4 if s.quick else 9)
    n_sweep, n_sound = (40, 24) if s.quick else (300, 120)
    rows = cert.sweep(s, fractions, n_sweep)
    lines = ["## The nonlinear certificate (`model=\"nonlinear\"`)", "",
             f"{n_sweep} poses of each design's own workspace map (spacing size/19, 20° cone), "
             "every source within ±t. *proved*: the fraction of poses with a finite bound for "
             "the real robot (the rest are `nonlinear-unbounded`); *ratio*: `upper / "
             "upper_first_order`; *gap*: `(upper − lower) / upper`, both over the proved poses "
             "(docs/nonlinear.md).", ""]

    def f(v, spec=".3f"):
        return "–" if not np.isfinite(v) else format(v, spec)

    lines.append(md_table(["design", "target", "t/size", "proved", "ratio median", "ratio max",
                           "gap median", "gap max"],
                          [[r["design"], r["target"], f"{r['t/size']:.1e}", f(r["proved"], ".2f"),
                            f(r["ratio_med"], ".4f"), f(r["ratio_max"], ".4f"),
                            f(r["gap_med"], ".4f"), f(r["gap_max"], ".4f")] for r in rows]))
    lines += ["", "Where the certificate stops holding (fewer than half of the poses proved):", ""]
    for name in cert.DESIGNS:
        for target in ("position", "orientation"):
            stop = cert.stop_fraction(rows, name, target)
            lines.append(f"- {name}, {target}: " + (f"from t/size = {stop:.1e}" if stop else
                                                     "beyond the sweep"))
    sound = cert.soundness(s, n_sound)
    lines += ["", f"Soundness: {n_sound} poses a design, at each proved pose an adversarial "
              "search on the exact closure (the witness, 12 random corners, 4 random interior "
              "points, 1-flip ascent on 8 sources from the best), every candidate followed from "
              "the nominal pose in four steps. *found/upper*: the largest true error found over "
              "the certified upper bound (must stay ≤ 1); *lower vs truth*: the largest relative "
              "difference between `lower` and the continued true error at its witness.", ""]
    lines.append(md_table(["design", "target", "t/size", "poses", "proved", "found/upper max",
                           "violations", "lower vs truth"],
                          [[r["design"], r["target"], f"{r['t/size']:.1e}", r["poses"],
                            r["proved"], f(r["found/upper max"], ".4f"), r["violations"],
                            f(r["lower vs truth"], ".1e")] for r in sound]))
    lines.append("")
    sing = cert.singular_paths(s, n_sound)
    lines += ["### Where no sound certificate can exist", "",
              f"The same {n_sound} poses a design: the share where the perturbation, followed "
              "from the nominal pose (`hexcert.nonlinear.continuation_limit`: 20 steps, each "
              "halved where Newton fails, down to 1e-9), carries the robot into a singularity "
              "before the corner — its Jacobian's smallest singular value falls below 10⁻³ of "
              "the nominal one and the assembly ends — for one of 22 corners tried (the "
              "first-order witness, its opposite, 20 random). There the continued assembly "
              "does not exist at that corner: `nonlinear-unbounded` is the only sound answer, "
              "so *at most provable* = 1 − *singular path* is an upper limit for any "
              "certificate (more corners can only lower it). *both*: poses proved although a "
              "singular path was found (must be 0).", ""]
    lines.append(md_table(["design", "t/size", "poses", "singular path", "at most provable",
                           "proved", "both"],
                          [[r["design"], f"{r['t/size']:.1e}", r["poses"],
                            f"{r['singular']:.2f}", f"{1 - r['singular']:.2f}",
                            f"{r['proved']:.2f}", r["both"]] for r in sing]))
    lines.append("")
    n_rate = 20 if s.quick else 60
    rates = cert.local_rates(s, n_rate)
    lines += ["### What the mechanics allow where the certificate stops", "",
              f"{n_rate} map poses: the local rate of the closure's fixed-point map "
              "`T_z(y) = y − J⁻¹ F(y, z)` at the continued solution (the spectral radius of its "
              "derivative, by central differences), the worst of the first-order witness, its "
              "opposite and 4 random corners a pose (∞ where a continuation fails), against "
              "the certificate's contraction constant `L` over the whole box (∞ where its test "
              "stops before it: δ not finite or θ̄ beyond 0.5). A rate below 1 at every corner "
              "means the assembly is locally well-posed there; the certificate needs `L < 1` "
              "for all corners at once, from bounds over the box (docs/nonlinear.md §4a).", ""]
    lines.append(md_table(["design", "t/size", "poses", "rate median", "rate < 0.5",
                           "rate < 1", "L median", "proved"],
                          [[r["design"], f"{r['t/size']:.1e}", r["poses"],
                            f"{r['rate_med']:.3f}", f"{r['below_half']:.2f}",
                            f"{r['below_one']:.2f}", f(r["L_med"], ".3f"), f"{r['proved']:.2f}"]
                           for r in rates]))
    lines.append("")
    lines += certificate_figure(s, rows)
    lines += pose_boxes_section(s)
    return lines


def pose_boxes_section(s: Setup) -> list[str]:
    """The branch and bound over pose boxes (opt-in) next to the certificate alone."""
    n = 8 if s.quick else 40
    rows = cert.pose_boxes(s, n)

    def f(v, spec=".3f"):
        return "–" if not np.isfinite(v) else format(v, spec)

    lines = ["### Boxes of the pose space", "",
             f"{n} map poses a design: the certificate alone against the same with the branch "
             "and bound over pose boxes (`CertifyOptions(pose_boxes="
             f"{cert.BOX_BUDGET:_})`, docs/nonlinear.md §4b), which runs where the enclosure "
             "leaves a pose unproved or with a gap above 5 % and keeps the smaller bound. "
             "*gap*: the median relative gap `(upper − lower)/upper` over the poses proved; "
             "*s a pose*: the time of the certificate with the boxes over the poses; "
             "*found/upper*: the adversarial search of the soundness table against the "
             "bound, at the poses proved with the boxes (must stay ≤ 1).", ""]
    lines.append(md_table(["design", "target", "t/size", "proved", "proved with boxes", "gap",
                           "gap with boxes", "s a pose", "found/upper max", "violations"],
                          [[r["design"], r["target"], f"{r['t/size']:.1e}",
                            f"{r['proved']:.2f}", f"{r['proved_boxes']:.2f}",
                            f(r["gap_med"]), f(r["gap_med_boxes"]), f"{r['s/pose']:.3f}",
                            f(r["found/upper max"], ".4f"), r["violations"]] for r in rows]))
    lines.append("")
    plt = pyplot()
    if plt is None:
        return lines + [NO_FIGURES, ""]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name in cert.DESIGNS:
        rs = [r for r in rows if r["design"] == name and r["target"] == "position"]
        x = [r["t/size"] for r in rs]
        line, = ax.semilogx(x, [r["proved_boxes"] for r in rs], "-", marker="o",
                            label=f"{name}, with boxes")
        ax.semilogx(x, [r["proved"] for r in rs], "--", marker="x", color=line.get_color(),
                    label=f"{name}, enclosure alone")
    ax.set_xlabel("t / size")
    ax.set_ylabel("poses proved (position)")
    ax.legend(fontsize=6)
    save_figure(fig, s.out / "pose_boxes.png")
    return lines + ["![pose boxes](pose_boxes.png)", ""]


def certificate_figure(s: Setup, rows) -> list[str]:
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in cert.DESIGNS:
        for target, style in (("position", "-"), ("orientation", "--")):
            rs = [r for r in rows if r["design"] == name and r["target"] == target]
            x = [r["t/size"] for r in rs]
            axes[0].semilogx(x, [r["proved"] for r in rs], style, marker="o",
                             label=f"{name} {target}")
            axes[1].loglog(x, [r["ratio_med"] - 1 for r in rs], style, marker="o")
    axes[0].set_xlabel("t / size")
    axes[0].set_ylabel("poses proved")
    axes[0].legend(fontsize=6)
    axes[1].set_xlabel("t / size")
    axes[1].set_ylabel("median upper / upper_first_order − 1")
    fig.tight_layout()
    save_figure(fig, s.out / "certificate.png")
    return ["![nonlinear certificate](certificate.png)", ""]


def main():
    s = Setup.from_args(parse_args(__doc__, Path(__file__).parent))
    out = header_section(s)
    sweep_lines, curves = tolerance_sweep_section(s)
    out += sweep_lines
    out += second_order_section(s, curves)
    mc_lines, hists = monte_carlo_section(s)
    out += mc_lines
    out += figures_section(s, curves, hists)
    out += certificate_section(s)
    write(s.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

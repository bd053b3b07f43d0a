"""Jelenkovic & Budin reproduced: workspace volumes (Tables 1, 3), error statistics (Tables 2,
4), cross-sections at x = 0 (Figs. 6, 7), and the search spaces.

    python studies/jelenkovic2004/run.py [--quick] [--out DIR]

Writes ``results.md`` and the figures ``fig6_table1.png``, ``fig7_table3.png``. The paper states
neither the orientation cone, nor its sampling, nor the grid, nor where the joint cones point;
every one of them is swept here and the reading used is named.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert.bounds.corners import coordinate_search  # noqa: E402
from hexcert.designs import GoughStewart, Guideway  # noqa: E402
from hexcert.designs.guideway import parallel_rail_pairs  # noqa: E402

PAPER_VOLUME = {"jelenkovic2004-table1": 31858.0, "jelenkovic2004-table3": 108060.0}
PAPER_STATS = {"jelenkovic2004-table1": (0.2382, 0.1867, 0.2733, 0.0167),
               "jelenkovic2004-table3": (0.3189, 0.1357, 0.9315, 0.1444)}
TOL = hc.Tolerances.uniform(0.01)


def volume(design, h, cone, **kw):
    return hc.workspace(design, h, cone, **kw).volume


def pct(v, ref):
    return f"{100 * (v - ref) / ref:+.1f}%"


def _stats_comment(tables, n1, n3) -> str:
    """What the statistics say, from the numbers themselves."""
    def rel(name):
        s = hc.summarize(tables[name]).loc["upper"]
        return {k: (s[k] - PAPER_STATS[name][i]) / PAPER_STATS[name][i]
                for i, k in enumerate(("avg", "min", "max", "stdev"))}

    r1, r3 = rel(n1), rel(n3)
    above = [k for k in ("avg", "min", "max") if r1[k] > 0]
    text = (f"Table 1: the exact worst case is above the paper's {', '.join(above)} "
            f"(by {', '.join(f'{100 * r1[k]:.1f}%' for k in above)}); the stdev differs by "
            f"{100 * r1['stdev']:+.1f}%. A heuristic search that stops short of the maximum "
            "under-reports the error; the paper's numbers sitting below the exact ones is "
            "consistent with that (its workspace and ours also differ a little, see the "
            "volumes). ")
    below = [k for k in ("avg", "max") if r3[k] < 0]
    if below:
        text += (f"Table 4 is not reproduced: our guideway model's {' and '.join(below)} are "
                 f"below the paper's (by {', '.join(f'{-100 * r3[k]:.0f}%' for k in below)}), "
                 "which no search shortfall can explain (a lower bound cannot exceed the "
                 "maximum of the same model), so the models differ: the reading of Fig. 2 "
                 "(see the volumes above) and the error sources (the paper counts 60 for this "
                 "model, we have 66: δs and δq both, per strut).")
    return text


def _between(stats, paper) -> str:
    """Which of the paper's statistics lie between those of the two readings."""
    keys = ("avg", "min", "max", "stdev")
    inside = [k for i, k in enumerate(keys)
              if min(s[k] for s in stats) <= paper[i] <= max(s[k] for s in stats)]
    outside = [k for k in keys if k not in inside]
    text = f"The paper's {', '.join(inside) or 'statistics'} lie between the two readings"
    return text + (f"; its {', '.join(outside)} outside both." if outside else ".")


def _trend(pts) -> str:
    """Mean error in the top and bottom thirds of the section's height."""
    z = pts["z"]
    lo, hi = z.quantile(1 / 3), z.quantile(2 / 3)
    top, bottom = pts[z >= hi]["upper_mean"].mean(), pts[z <= lo]["upper_mean"].mean()
    return f"mean error {bottom:.4f} in the lowest third of the heights, {top:.4f} in the top third"


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every section reads: the paper's two models and the quick/full settings."""

    d1: GoughStewart
    """The Table 1 model (Gough-Stewart)."""
    d3: Guideway
    """The Table 3 model (guideway)."""
    quick: bool
    """The smaller run (``--quick``)."""
    out: Path
    """The output folder (results.md and the figures)."""
    h_sweep: float
    """Grid spacing of the sweeps."""
    h_final: float
    """Grid spacing of the reading used and of the error statistics."""
    cones: list[float]
    """Orientation-cone half-angles swept (degrees)."""

    @classmethod
    def from_args(cls, args) -> Setup:
        q = args.quick
        return cls(d1=hc.designs.load("jelenkovic2004-table1"),
                   d3=hc.designs.load("jelenkovic2004-table3"), quick=q, out=args.out,
                   h_sweep=4.0 if q else 2.0, h_final=2.0 if q else 1.0,
                   cones=[0, 10, 20, 30] if q else [0, 5, 10, 15, 17.5, 20, 22.5, 25, 30])


@dataclasses.dataclass(frozen=True)
class ConeSweep:
    """Workspace volume against cone half-angle, per reading of the joint axes."""

    crossing: dict
    """``(axes, k)`` → the cone at which Table k's volume crosses the paper's (interpolated)."""
    compromise: dict
    """``axes`` → (cone, Table 1 volume, Table 3 volume) closest to both papers' volumes."""


def header_section(s: Setup) -> list[str]:
    return ["# Jelenkovic & Budin, Error Analysis of a Stewart Platform: reproduced", "",
            f"Produced by `{command_line('jelenkovic2004/run.py', s.quick)}`. Tolerances: all "
            "errors ±0.01 (the paper's Tables 1 and 3). Lengths have no unit, as in the paper.", ""]


def volume_section(s: Setup) -> tuple[list[str], ConeSweep]:
    """The cone × joint-axes sweep of both volumes, where each crosses the paper's, and the
    best compromise for both."""
    rows = []
    curve = {(axes, k): [] for axes in ("vertical", "home") for k in (1, 3)}
    for axes in ("vertical", "home"):
        for cone in s.cones:
            v1 = volume(dataclasses.replace(s.d1, joint_axes=axes), s.h_sweep, cone)
            v3 = volume(dataclasses.replace(s.d3, joint_axes=axes), s.h_sweep, cone)
            rows.append([axes, cone, f"{v1:g}", pct(v1, 31858), f"{v3:g}", pct(v3, 108060)])
            curve[axes, 1].append(v1)
            curve[axes, 3].append(v3)
    # cone at which each volume crosses the paper's (linear interpolation in the sweep)
    crossing = {(axes, k): float(np.interp(-PAPER_VOLUME[n], -np.array(curve[axes, k]), s.cones))
                for axes in ("vertical", "home") for k, n in ((1, s.d1.name), (3, s.d3.name))}
    # the best compromise for both volumes, per reading of the joint axes
    compromise = {}
    for axes in ("vertical", "home"):
        dev = [max(abs(a / 31858 - 1), abs(b / 108060 - 1))
               for a, b in zip(curve[axes, 1], curve[axes, 3])]
        k = int(np.argmin(dev))
        compromise[axes] = (s.cones[k], curve[axes, 1][k], curve[axes, 3][k])
    lines = ["## Workspace volume (Tables 1 and 3)", "",
             "The working area is the set of tool points reachable for *every* orientation of a "
             "cone of tool axes (the paper's Fig. 5). Unknowns: the cone's half-angle, its "
             "sampling, the spin policy, the grid, and the axes of the joint cones γ = 45°: "
             "`vertical` (base z and platform z) or `home` (each joint centred on its strut at "
             "the home pose, the usual way of mounting a joint).", "",
             f"### Cone half-angle × joint axes (default sampling: 17 axes, spin 0, spacing "
             f"{s.h_sweep:g})", "",
             md_table(["joint axes", "cone (°)", "Table 1 volume", "vs 31858",
                       "Table 3 volume", "vs 108060"], rows), ""]
    return lines, ConeSweep(crossing, compromise)


def sampling_section(s: Setup) -> list[str]:
    """Both volumes against the sampling of the orientation cone and the spin policy."""
    samplings = [(1, 4), (1, 8), (2, 8), (3, 12)] + ([] if s.quick else [(4, 16), (6, 24)])
    rows = []
    for rings, az in samplings:
        rows.append([f"{rings} × {az} (+ axis) = {1 + rings * az}",
                     f"{volume(s.d1, s.h_sweep, 20, rings=rings, azimuths=az):g}",
                     f"{volume(s.d3, s.h_sweep, 20, rings=rings, azimuths=az):g}"])
    rows.append(["2 × 8, spin first-feasible",
                 f"{volume(s.d1, s.h_sweep, 20, spin_policy='first-feasible'):g}",
                 f"{volume(s.d3, s.h_sweep, 20, spin_policy='first-feasible'):g}"])
    return ["### Orientation sampling and spin policy (home axes, cone 20°)", "",
            md_table(["rings × azimuths", "Table 1", "Table 3"], rows), "",
            "Denser sampling removes points that slip between the sampled axes, so the volume "
            "falls slowly towards the continuous-cone volume; allowing other spins when spin 0 "
            "fails adds a few points.", ""]


def spacing_section(s: Setup) -> list[str]:
    """Both volumes against the grid spacing."""
    spacings = [4.0, 2.0] if s.quick else [4.0, 2.0, 1.0, 0.5]
    rows = [[h, f"{volume(s.d1, h, 20):g}", f"{volume(s.d3, h, 20):g}"] for h in spacings]
    return ["### Grid spacing (home axes, cone 20°, 17 axes)", "",
            md_table(["spacing", "Table 1", "Table 3"], rows), ""]


def table3_readings_section(s: Setup) -> list[str]:
    """Table 3's volume under other readings of the paper's Fig. 2 (rails, root, joint axes)."""
    d3 = s.d3
    base = dict(strut_length=70.0, platform_joints=d3.platform_joints, joint_cone_deg=45.0,
                joint_axes="home")
    readings = {
        "outer circle low, inner high; low root (ours)": d3,
        "same rails, high root": dataclasses.replace(d3, branch="high"),
        "outer circle high (z = h), inner low": Guideway(parallel_rail_pairs(75, 5, 45.0),
                                                         parallel_rail_pairs(10, 5, 0.0), **base),
        "outer high, inner low; high root": Guideway(parallel_rail_pairs(75, 5, 45.0),
                                                     parallel_rail_pairs(10, 5, 0.0),
                                                     branch="high", **base),
        "ours, vertical joint axes": dataclasses.replace(d3, joint_axes="vertical"),
    }
    rows = []
    for name, g in readings.items():
        vs = [volume(g, s.h_sweep, c) for c in (10, 15, 20)]
        rows.append([name] + [f"{v:g}" for v in vs])
    return ["### Table 3: other readings of Fig. 2 (spacing "
            f"{s.h_sweep:g}, 17 axes)", "",
            md_table(["reading", "cone 10°", "cone 15°", "cone 20°"], rows), ""]


def reading_used_section(s: Setup, sweep: ConeSweep) -> list[str]:
    """Both volumes under the reading kept, against the paper's, and why it is kept."""
    v1 = hc.workspace(s.d1, s.h_final, 20.0)
    v3 = hc.workspace(s.d3, s.h_final, 20.0)
    cross = {k: sweep.crossing["home", k] for k in (1, 3)}
    return ["### The reading used", "",
            md_table(["", "paper",
                      f"hexcert (cone 20°, home axes, 17 axes, spacing {s.h_final:g})",
                      "difference"],
                     [["Table 1 volume", "31858", f"{v1.volume:g}", pct(v1.volume, 31858)],
                      ["Table 3 volume", "108060", f"{v3.volume:g}", pct(v3.volume, 108060)]]),
            "",
            "One reading — a 20° orientation cone sampled by 17 axes with spin 0, joint cones "
            f"centred on the home struts — gives Table 1's volume to {pct(v1.volume, 31858)}. No "
            "single cone reproduces both: with the same axes the sweep crosses Table 1's volume "
            f"at a cone of {cross[1]:.1f}° and Table 3's at {cross[3]:.1f}°. The best "
            "compromise for both volumes in the sweep is "
            + "; ".join(f"{a} axes at {c:g}° ({pct(v1_, 31858)}, {pct(v3_, 108060)})"
                        for a, (c, v1_, v3_) in sweep.compromise.items())
            + ". The text cannot decide between the readings; we keep the home axes, which "
            "reproduce Table 1, and report the other. Fig. 2 is not in "
            "the text, and the readings above (which end of the "
            "rails is high, which root) move its volume by far more than the cone does, so we "
            "keep the reading that the text supports best (rails from the outer base circle "
            "up to the inner one, struts leaning inwards) and one cone for both models, and "
            "say that Table 3's volume is not reproduced.", ""]


def error_statistics_section(s: Setup) -> tuple[list[str], dict]:
    """Tables 2 and 4: exact statistics of both certified workspaces against the paper's;
    returns the certified tables too (name → table)."""
    stats_rows, tables = [], {}
    for d in (s.d1, s.d3):
        t = hc.certify_workspace(d, TOL, spacing=s.h_final, cone_deg=20.0)
        tables[d.name] = t
        summary = hc.summarize(t)
        paper = PAPER_STATS[d.name]
        for k, stat in enumerate(("avg", "min", "max", "stdev")):
            stats_rows.append([d.name, stat, f"{paper[k]:.4f}",
                               f"{summary.loc['lower', stat]:.4f}",
                               f"{summary.loc['upper', stat]:.4f}",
                               pct(summary.loc["upper", stat], paper[k])])
        stats_rows.append([d.name, "status", "", "", ", ".join(
            f"{k} {v}" for k, v in t["status"].value_counts().items()),
            f"max rel. gap {t['relative_gap'].max():.1e}"])
    lines = ["## Error statistics (Tables 2 and 4)", "",
             "Per point, the error is the mean over the orientations of the worst-case position "
             "error (the paper's section IV); avg / min / max / stdev are over the points. The "
             "paper's values come from a coordinate search, so they are lower bounds of its "
             "model's worst case. hexcert's lower and upper bounds are equal here (status "
             "exact): each number is the worst case itself.", "",
             md_table(["model", "statistic", "paper", "hexcert lower", "hexcert upper",
                       "exact vs paper"], stats_rows), "",
             _stats_comment(tables, s.d1.name, s.d3.name), ""]
    return lines, tables


def table4_readings_section(s: Setup, sweep: ConeSweep) -> list[str]:
    """Table 4 at the cone that gives Table 3's volume, for each reading of the joint axes."""
    rows, stats = [], []
    for axes in ("home", "vertical"):
        cone = sweep.crossing[axes, 3]
        t3 = hc.certify_workspace(dataclasses.replace(s.d3, joint_axes=axes), TOL,
                                  spacing=s.h_sweep, cone_deg=cone)
        s3 = hc.summarize(t3).loc["upper"]
        stats.append(s3)
        rows.append([f"{axes} axes, cone {cone:.1f}°", f"{t3.attrs['volume']:g}"]
                    + [f"{s3[k]:.4f}" for k in ("avg", "min", "max", "stdev")])
    rows.append(["paper (Tables 3, 4)", "108060"] + [f"{v:.4f}" for v in PAPER_STATS[s.d3.name]])
    return ["### Table 4 under readings that match Table 3's volume", "",
            f"The cone that gives Table 3's volume, for each reading of the joint axes (spacing "
            f"{s.h_sweep:g}), and the exact statistics there:", "",
            md_table(["reading", "volume", "avg", "min", "max", "stdev"], rows), "",
            _between(stats, PAPER_STATS[s.d3.name]) + " Table 4 depends on the unknowns as "
            "strongly as the volume does; without Fig. 2 and the paper's cone it cannot be "
            "pinned down.", ""]


def coordinate_search_section(s: Setup, tables: dict) -> list[str]:
    """The paper's coordinate search against the exact maximum on random Table 1 poses."""
    rng = np.random.default_rng(0)
    t = tables[s.d1.name]
    idx = rng.choice(len(t), size=100 if s.quick else 400, replace=False)
    ratios = []
    for i in idx:
        row = t.iloc[i]
        R = hc.rotations.tilt_azimuth(np.radians(row.tilt_deg), np.radians(row.azimuth_deg),
                                      np.radians(row.spin_deg))
        P = hc.error_problem(s.d1, [row.x, row.y, row.z], R, TOL)
        val, _ = coordinate_search(P.G * P.t)
        ratios.append(np.sqrt(val) / row.upper)
    ratios = np.array(ratios)
    return ["### The paper's coordinate search on the same poses (Table 1 model)", "",
            f"On {idx.size} random poses of the workspace, a coordinate search over all 78 "
            "error sources from the corner x = +t (our reading of the paper's method) "
            f"reaches the exact maximum at {np.mean(ratios > 1 - 1e-9):.0%} of them; "
            f"on average it finds {ratios.mean():.1%} of it, at worst {ratios.min():.1%}. "
            "That shortfall matches the paper's own explanation of its \"abnormality … of "
            "numeric algorithm who didn't find maximum in all points\", and is a likely reason "
            "its table sits below ours.", ""]


def search_spaces_section(s: Setup) -> list[str]:
    """Error variables before and after presolve, against the paper's pairing of sources."""
    d1, d3, d63 = s.d1, s.d3, hc.designs.load("wang-xu-6-3")
    red = {}
    for d in (d1, d3, d63):
        p, R = d.nominal_pose()
        pp = p + np.array([0.013, -0.021, 0.007]) * d.size
        P = hc.error_problem(d, pp, hc.euler_zyx(0.1, 0.05, -0.08), TOL)
        red[d.name] = (P.n, hc.presolve(P).n_after)
    return ["## Search spaces", "",
            md_table(["model", "paper: variables → corners after pairing",
                      "hexcert: variables", "after presolve", "corners examined"],
                     [[d1.name, "78 → 2⁷⁷ → 2⁴¹", red[d1.name][0], red[d1.name][1],
                       f"2^{red[d1.name][1] - 1} = {2 ** (red[d1.name][1] - 1)}"],
                      [d3.name, "60 → 2⁵⁹ → 2⁴¹", red[d3.name][0], red[d3.name][1],
                       f"2^{red[d3.name][1] - 1} = {2 ** (red[d3.name][1] - 1)}"],
                      [d63.name, "—", red[d63.name][0], red[d63.name][1],
                       f"≤ 4·C({red[d63.name][1]}, 2) = "
                       f"{4 * red[d63.name][1] * (red[d63.name][1] - 1) // 2} (zonotope)"]]),
            "",
            "The paper merges δb with c and δa with d (a factor 2³ per pair). Every per-strut "
            "source enters only through column i of J⁻¹, so all of them merge: six variables, "
            "32 sign patterns up to symmetry, and the maximum is exact. For the 6-3 design "
            "the shared platform joints keep one variable per coordinate; with rank G = 3 the "
            "zonotope vertices give the exact maximum in O(m²).", ""]


def figures_section(s: Setup, tables: dict) -> list[str]:
    """Figs. 6 and 7 redrawn: the exact error on the cross-section x = 0 of each workspace."""
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    lines = []
    for d, fname, fig_no in ((s.d1, "fig6_table1.png", 6), (s.d3, "fig7_table3.png", 7)):
        pts = hc.per_point(tables[d.name])
        sec = pts[np.abs(pts["x"]) < s.h_final / 2]
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        lo, hi = pts["upper_mean"].min(), pts["upper_mean"].max()
        sc = ax.scatter(sec["y"], sec["z"], c=sec["upper_mean"], cmap="Greys", marker="s",
                        s=12 if s.h_final < 2 else 30, vmin=lo - 0.15 * (hi - lo), vmax=hi)
        fig.colorbar(sc, ax=ax, label="exact worst-case position error (mean over axes)")
        ax.set_aspect("equal"), ax.set_xlabel("y"), ax.set_ylabel("z")
        ax.set_title(f"{d.name}: cross-section x = 0 (paper Fig. {fig_no})")
        save_figure(fig, s.out / fname)
        lines += [f"![Fig. {fig_no}]({fname})", "",
                  f"{d.name}: {_trend(pts)} of the whole workspace.", ""]
    return lines + ["Darker is larger, as in the paper, which reports errors growing towards the "
                    "upper boundary of the working area and falling towards the base; the numbers "
                    "above say whether the exact maps agree. They are computed exactly at every "
                    "point, so they carry no search \"abnormality\".", ""]


def assumptions_section() -> list[str]:
    return ["## Assumptions", "",
            "- Table 1 layout: base pairs at 0°, 120°, 240° with spread α, platform pairs at "
            "60°, 180°, 300° with spread β, each strut joining neighbouring pairs "
            "(`hexcert/designs/gough_stewart.py`).",
            "- Table 3 layout: rails in parallel pairs d apart, from the circle r11 in the base "
            "plane to the circle r12 at height h; platform as Table 1 "
            "(`hexcert/designs/guideway.py`).",
            "- Joint cones γ = 45° about the strut direction at the home pose (mid-stroke, on "
            "the z axis, no rotation), at the base and at the platform.",
            "- Orientation cone 20°, sampled by the tool axis along z and two rings of eight "
            "axes (the last ring on the cone), spin 0; platform joints above the base plane; "
            "no strut-collision or singularity limit.",
            "- Error sources: every coordinate of δb, c, δa, d and the actuator errors, each "
            "±0.01, independent (the paper's \"all errors 0.01\").", ""]


def main():
    s = Setup.from_args(parse_args(__doc__, Path(__file__).parent))
    start = time.perf_counter()
    out = header_section(s)
    volume_lines, sweep = volume_section(s)
    out += volume_lines
    out += sampling_section(s)
    out += spacing_section(s)
    out += table3_readings_section(s)
    out += reading_used_section(s, sweep)
    stats_lines, tables = error_statistics_section(s)
    out += stats_lines
    out += table4_readings_section(s, sweep)
    out += coordinate_search_section(s, tables)
    out += search_spaces_section(s)
    out += figures_section(s, tables)
    out += assumptions_section()
    out += [f"Run time: {time.perf_counter() - start:.0f} s."]
    write(s.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

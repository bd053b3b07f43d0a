"""Design comparison: workspace volume against certified worst-case error.

    python studies/design_comparison/run.py [--quick] [--out DIR]

Sweeps α, β, r2/r1 and l_tool of the first model (one at a time around Table 1, then a seeded
random sample of all four together) and h, d of the second, certifies each candidate's
workspace (all errors ±0.01, cone 20°), and names the candidates no other beats on both volume
and error (the Pareto front). Writes ``results.md`` and ``tradeoff.png``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert.designs import GoughStewart, Guideway  # noqa: E402

TOL = hc.Tolerances.uniform(0.01)
T1 = dict(r_base=50.0, r_platform=25.0, alpha_deg=30.0, beta_deg=30.0, l_min=50.0,
          l_max=90.0, joint_cone_deg=45.0, l_tool=10.0, joint_axes="home")
T3 = dict(r11=75.0, r12=10.0, h=45.0, d=10.0, r_platform=10.0, strut_length=70.0,
          beta_deg=30.0, joint_cone_deg=45.0, l_tool=10.0, joint_axes="home")


def gs(**kw):
    p = dict(T1, **kw)
    name = (f"GS a{p['alpha_deg']:.0f} b{p['beta_deg']:.0f} r{p['r_platform'] / p['r_base']:.2f} "
            f"lt{p['l_tool']:.0f}")
    return GoughStewart.from_radii(**p, name=name)


def gw(**kw):
    p = dict(T3, **kw)
    return Guideway.from_params(**p, name=f"GW h{p['h']:g} d{p['d']:g}")


def pareto(df):
    """Rows no other row beats on both volume (larger) and worst error (smaller)."""
    keep = []
    for _, r in df.iterrows():
        dominated = ((df["volume"] >= r["volume"]) & (df["upper_worst"] <= r["upper_worst"])
                     & ((df["volume"] > r["volume"]) | (df["upper_worst"] < r["upper_worst"])))
        keep.append(not dominated.any())
    return df[np.array(keep) & (df["volume"] > 0)]


COLS = ["design", "volume", "upper_avg", "upper_worst", "max_relative_gap"]


def fmt(df):
    """The table rows of a comparison (columns ``COLS``)."""
    return [[r.design, f"{r.volume:g}", f"{r.upper_avg:.4f}", f"{r.upper_worst:.4f}",
             f"{r.max_relative_gap:.0e}"] for r in df.itertuples()]


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every section reads: the quick/full settings."""

    quick: bool
    """The smaller run (``--quick``)."""
    out: Path
    """The output folder (results.md and the figure)."""
    h: float
    """Grid spacing of every workspace."""

    @classmethod
    def from_args(cls, args) -> Setup:
        return cls(quick=args.quick, out=args.out, h=6.0 if args.quick else 3.0)


def gough_stewart_candidates(s: Setup) -> list:
    """Table 1, one parameter at a time around it, then a seeded random sample of all four."""
    cands = [gs()]
    sweeps = {"alpha_deg": [10, 20, 40, 50], "beta_deg": [10, 20, 40, 50],
              "r_platform": [15.0, 20.0, 30.0, 35.0], "l_tool": [0.0, 5.0, 20.0, 30.0]}
    if s.quick:
        sweeps = {k: v[::3] for k, v in sweeps.items()}
    for key, vals in sweeps.items():
        cands += [gs(**{key: v}) for v in vals]
    rng = np.random.default_rng(7)
    for _ in range(4 if s.quick else 24):
        cands.append(gs(alpha_deg=float(rng.uniform(10, 50)), beta_deg=float(rng.uniform(10, 50)),
                        r_platform=float(50 * rng.uniform(0.3, 0.7)),
                        l_tool=float(rng.uniform(0, 30))))
    return cands


def guideway_candidates(s: Setup) -> list:
    """Table 3, then h and d one at a time around it."""
    return [gw()] + [gw(h=v) for v in ([35, 55] if s.quick else [25, 35, 55, 65])] + \
        [gw(d=v) for v in ([5, 15] if s.quick else [5, 15, 18])]


def header_section(s: Setup) -> list[str]:
    return ["# Design comparison: workspace volume against certified worst error", "",
            f"Produced by `{command_line('design_comparison/run.py', s.quick)}`. All errors ±0.01, "
            f"orientation cone 20° (17 axes), grid spacing {s.h:g}; `upper_avg` is the mean over "
            "points of the per-point mean certified error (the paper's δr_avg), `upper_worst` the "
            "largest certified error at any single pose. Every value is exact (relative gap "
            "shown).", ""]


def first_model_section(s: Setup):
    """The Gough-Stewart candidates certified and their Pareto front; returns the comparison
    and the front too."""
    df1 = hc.compare(gough_stewart_candidates(s), TOL, spacing=s.h, cone_deg=20.0)
    best1 = pareto(df1)
    lines = ["## First model (Gough-Stewart): α, β, r2/r1, l_tool", "",
             "One parameter at a time around Table 1 (first row), then a seeded random sample.",
             "", md_table(COLS, fmt(df1)), "",
             "### Pareto front (no candidate has both a larger volume and a smaller worst error)",
             "", md_table(COLS, fmt(best1.sort_values("volume"))), ""]
    return lines, df1, best1


def second_model_section(s: Setup):
    """The guideway candidates certified and their Pareto front; returns the comparison and
    the front too."""
    df2 = hc.compare(guideway_candidates(s), TOL, spacing=s.h, cone_deg=20.0)
    best2 = pareto(df2)
    lines = ["## Second model (guideway): h, d", "", md_table(COLS, fmt(df2)), "",
             "### Pareto front", "", md_table(COLS, fmt(best2.sort_values("volume"))), ""]
    return lines, df2, best2


def against_table1_section(df1) -> list[str]:
    """The candidates better than Table 1 on both volume and worst error."""
    base = df1.iloc[0]
    bigger = df1[(df1.volume > base.volume) & (df1.upper_worst < base.upper_worst)]
    return [f"Against Table 1 itself (volume {base.volume:g}, worst error "
            f"{base.upper_worst:.4f}), {len(bigger)} candidates are better on both counts"
            + (": " + ", ".join(bigger.design) if len(bigger) else "") + ".", ""]


def figures_section(s: Setup, df1, best1, df2, best2) -> list[str]:
    """Volume against worst error for every candidate of both models, the fronts marked."""
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, df, best, title in ((axes[0], df1, best1, "Gough-Stewart (α, β, r2/r1, l_tool)"),
                                (axes[1], df2, best2, "guideway (h, d)")):
        ok = df[df.volume > 0]
        ax.scatter(ok.volume, ok.upper_worst, c="#9bb", label="candidates")
        ax.scatter(best.volume, best.upper_worst, c="#c33", label="Pareto front")
        ax.scatter([df.iloc[0].volume], [df.iloc[0].upper_worst], marker="*", s=160,
                   c="k", label="the paper's design")
        ax.set_xlabel("workspace volume"), ax.set_ylabel("certified worst error")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    save_figure(fig, s.out / "tradeoff.png")
    return ["![trade-off](tradeoff.png)", ""]


def main():
    s = Setup.from_args(parse_args(__doc__, Path(__file__).parent))
    first_lines, df1, best1 = first_model_section(s)
    second_lines, df2, best2 = second_model_section(s)
    out = header_section(s) + first_lines + second_lines + against_table1_section(df1)
    out += figures_section(s, df1, best1, df2, best2)
    write(s.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

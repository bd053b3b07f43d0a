"""Tolerance allocation for half the current worst case: Table 1 and the 6-3 design.

    python studies/tolerance_allocation/run.py [--quick] [--out DIR]

For each built-in (all errors ±0.01 today) the limit is half the certified worst case of its
map. The allocation (``hexcert.allocate``, cost ``Σ c_k / t_k``, equal weights and a weighted
example) is set against the best uniform scaling (every tolerance halved, always feasible): the
half-widths, what each costs, the tolerance budget before and after, and the statistical view
(errors uniform on their boxes) of both. Writes ``results.md``, ``widths.png`` and
``budget.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402

T0 = 0.01
CASES = [("jelenkovic2004-table1", 2.0, 20.0), ("wang-xu-6-3", 0.5, 20.0)]
QUICK = [("jelenkovic2004-table1", 6.0, 20.0), ("wang-xu-6-3", 1.0, 20.0)]
WEIGHTED = {"strut_length": 4.0, "base_joint": 1.0, "base_joint_centre": 2.0,
            "platform_joint": 1.0, "platform_joint_centre": 2.0}
"""An example cost file: a strut-length tolerance four times dearer than a joint's, a joint
centre twice as dear as the joint."""
SHORT = {"strut_length": "dq", "base_joint": "db", "base_joint_centre": "c",
         "platform_joint": "da", "platform_joint_centre": "d"}


def cost_of(widths: dict, weights: dict) -> float:
    return float(sum(weights[k] / widths[k] for k in weights))


def statistics_row(label, table):
    return [label, f"{table['upper'].max():.5g}", f"{table['rms'].mean():.4g}",
            f"{table['rms'].max():.4g}",
            f"{table['q9973'].max():.4g} ± {table['q9973_err'].max():.2g}"]


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).parent)
    cases = QUICK if args.quick else CASES
    samples = 1024 if args.quick else 4096
    out = ["# Tolerance allocation: half the worst case, at the least cost", "",
           f"Produced by `{command_line('tolerance_allocation/run.py', args.quick)}`.", "",
           "Today every tolerance is ±0.01 (the first paper's \"all errors t\"). The limit E is "
           "half the certified worst case of the map; the allocation minimises "
           "`Σ c_k / t_k` over the tolerance fields (one half-width per field), subject to "
           "the certified first-order worst case ≤ E at every pose of the map, and is "
           "re-certified with `certify_workspace`. Uniform scaling (every tolerance ±0.005) "
           "is always feasible and is what it is measured against. Costs: *equal* weights "
           "(all 1), and *weighted* (dq 4, db 1, c 2, da 1, d 2).", ""]
    fig_data = []
    opts = hc.StatisticsOptions(samples=samples)
    for name, spacing, cone in cases:
        d = hc.designs.load(name)
        fields = [k.field for k in d.source_kinds]
        tol0 = hc.Tolerances.uniform(T0)
        before = hc.certify_workspace(d, tol0, spacing, cone, statistics="uniform",
                                      statistics_options=opts)
        W0 = float(before["upper"].max())
        E = 0.5 * W0
        uni = tol0.scaled(0.5)
        uniform_widths = dict.fromkeys(fields, 0.5 * T0)
        rows, allocs = [], {}
        for label, weights in (("equal", dict.fromkeys(fields, 1.0)), ("weighted", WEIGHTED)):
            a = hc.allocate(d, E, spacing, cone, cost=weights)
            allocs[label] = a
            uc = cost_of(uniform_widths, weights)
            rows.append([label, *(f"{a.widths[k]:.5f}" for k in fields), f"{a.cost:.2f}",
                         f"{uc:.2f}", f"{100 * (1 - a.cost / uc):.1f} %",
                         f"{a.worst / E:.6f}", str(a.rounds), str(a.constraints),
                         f"{a.seconds['total']:.1f}"])
        out += [f"## {name} (spacing {spacing:g}, cone {cone:g}°, {len(before)} poses)", "",
                f"Worst case today {W0:.6g}; limit E = {E:.6g}. Uniform scaling: every "
                f"half-width {0.5 * T0:g}.", "",
                md_table(["cost", *(SHORT[k] for k in fields), "cost", "uniform's cost",
                          "saved", "worst / E", "rounds", "cones", "seconds"], rows), ""]
        # budget before / after at the worst pose
        b0 = hc.budget_table(d, tol0, before)
        after = hc.certify_workspace(d, allocs["equal"].tolerances, spacing, cone,
                                     statistics="uniform", statistics_options=opts)
        b1 = hc.budget_table(d, allocs["equal"].tolerances, after)
        uni_t = hc.certify_workspace(d, uni, spacing, cone, statistics="uniform",
                                     statistics_options=opts)
        brows = [[k, f"{b0.loc[k, 'share']:.3f}", f"{b0.loc[k, 'sensitivity']:.4g}",
                  f"{b0.loc[k, 'mean_share']:.3f}", f"{b1.loc[k, 'share']:.3f}",
                  f"{b1.loc[k, 'sensitivity']:.4g}", f"{b1.loc[k, 'mean_share']:.3f}"]
                 for k in fields]
        out += ["Budget (share of the worst case at the witness of the worst pose, "
                "sensitivity ∂upper/∂t there, mean share over the map), today and after the "
                "equal-weight allocation:", "",
                md_table(["field", "share today", "∂upper/∂t today", "mean share today",
                          "share allocated", "∂upper/∂t allocated", "mean share allocated"],
                         brows), "",
                "Statistical view (not certified: errors independent, uniform on their boxes; "
                f"99.73 % quantile from {samples} draws per pose, error bar at 99 % "
                "confidence):", "",
                md_table(["tolerances", "certified worst", "RMS mean", "RMS max",
                          "99.73 % quantile max"],
                         [statistics_row("today (±0.01)", before),
                          statistics_row("uniform ±0.005", uni_t),
                          statistics_row("allocated (equal)", after)]), ""]
        fig_data.append((name, fields, uniform_widths, allocs, b0, b1))
    out += ["## Reading", "",
            "- The allocation re-certifies at the limit (worst / E within 1e-6 of 1) and costs "
            "less than uniform scaling; the gain is small where the worst case is spread "
            "evenly over the fields (Table 1: shares 14-22 % each at the worst pose) and "
            "larger when costs differ (the weighted cost loosens what is dear).",
            "- The optimum is reached where, at the active pose, `c_k / t_k²` is proportional "
            "to each field's sensitivity (the KKT condition): fields with identical columns "
            "(a joint and its centre) share their sum in the ratio `sqrt(c)`.",
            "- The 6-3 map contains near-singular poses whose worst case dwarfs the rest; the "
            "limit, half of it, is set by those few poses.", ""]
    plt = pyplot()
    if plt is None:
        out.append(NO_FIGURES)
    else:
        fig, axes = plt.subplots(1, len(fig_data), figsize=(6 * len(fig_data), 3.6))
        for ax, (name, fields, uw, allocs, _, _) in zip(np.atleast_1d(axes), fig_data):
            x = np.arange(len(fields))
            ax.bar(x - 0.27, [uw[k] for k in fields], 0.27, label="uniform ±0.005")
            for off, label in ((0.0, "equal"), (0.27, "weighted")):
                ax.bar(x + off, [allocs[label].widths[k] for k in fields], 0.27,
                       label=f"allocated ({label})")
            ax.set_xticks(x, [SHORT[k] for k in fields]), ax.set_title(name)
            ax.set_ylabel("half-width"), ax.legend(fontsize=8)
        out += [save_figure(fig, args.out / "widths.png")]
        fig, axes = plt.subplots(1, len(fig_data), figsize=(6 * len(fig_data), 3.6))
        for ax, (name, fields, _, _, b0, b1) in zip(np.atleast_1d(axes), fig_data):
            x = np.arange(len(fields))
            ax.bar(x - 0.2, b0.loc[fields, "share"], 0.4, label="today")
            ax.bar(x + 0.2, b1.loc[fields, "share"], 0.4, label="allocated (equal)")
            ax.set_xticks(x, [SHORT[k] for k in fields]), ax.set_title(name)
            ax.set_ylabel("share of the worst case"), ax.legend(fontsize=8)
        out += [save_figure(fig, args.out / "budget.png")]
    write(args.out / "results.md", "\n".join(out) + "\n")


if __name__ == "__main__":
    main()

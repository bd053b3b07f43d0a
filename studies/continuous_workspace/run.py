"""The grid map against the certified continuous workspace, for the three built-in designs.

    python studies/continuous_workspace/run.py [--quick] [--out DIR]

For each built-in at ±0.01 (every source), a 20° cone, first order: the grid map's maximum,
volume and cost as the grid refines (spacing 4, 2, 1, 0.5 mm for the two designs of the first
paper; a fifth of that, 0.8 to 0.1, for the 6-3 design, whose size is 2), against the certified
interval ``[L, U]`` of :func:`hexcert.certify_region` over every pose of the proved-inside
cells and its volume bracket ``[V_inside, V_outside]``, under a wall-clock budget. Says where
the grid misses the maximum: ``L`` is reached at a proved pose of the workspace, so a grid
maximum below ``L`` misses the continuous maximum by at least ``L − grid max`` (and by at most
``U − grid max``). Then the same for the real robot (``model="nonlinear"``, Theorem R of
``docs/continuous.md``) under half the budget, against the first-order ``U``. Writes
``results.md`` and ``cells.png`` (the cells of Table 1 at x = 0).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]
TOL = hc.Tolerances.uniform(0.01)
SPACINGS = (4.0, 2.0, 1.0, 0.5)


UNIT = {"jelenkovic2004-table1": 1.0, "jelenkovic2004-table3": 1.0, "wang-xu-6-3": 0.2}
"""The grid spacing's unit per design (the 6-3 design is 25 times smaller than Table 1)."""
BIG = hc.WorkspaceOptions(max_poses=20_000_000)


def grid_levels(d, spacings):
    """Grid maximum, volume, poses and time at each spacing (in the design's unit)."""
    rows = []
    for s in spacings:
        h = s * UNIT[d.name]
        t0 = time.perf_counter()
        table = hc.certify_workspace(d, TOL, spacing=h, cone_deg=20.0, quiet=True,
                                     workspace_options=BIG)
        dt = time.perf_counter() - t0
        vol = float(table.attrs["volume"])
        gmax = float(table["upper"].max()) if len(table) else float("nan")
        rows.append((s, h, gmax, vol, len(table), dt))
        print(f"{d.name} grid {h:g}: max {gmax:.6g} volume {vol:.6g} ({dt:.1f} s)",
              file=sys.stderr, flush=True)
    return rows


def cells_figure(r, d, path):
    plt = pyplot()
    if plt is None:
        return NO_FIGURES
    from matplotlib.patches import Rectangle

    sec = r.section("x", 0.0)
    colours = {"inside": "#3b8c4a", "undecided": "#e0b040", "outside": "#d9d9d9"}
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    for name in ("outside", "undecided", "inside"):
        part = sec[sec.status == name].to_numpy()[:, :4].astype(float)
        for a0, a1, b0, b1 in part:
            ax.add_patch(Rectangle((a0, b0), a1 - a0, b1 - b0, facecolor=colours[name],
                                   edgecolor="white", linewidth=0.1))
    live = sec[sec.status != "outside"].to_numpy()[:, :4].astype(float)
    if len(live):
        ax.set_xlim(live[:, 0].min(), live[:, 1].max())
        ax.set_ylim(live[:, 2].min(), live[:, 3].max())
    ax.set_aspect("equal")
    ax.set_xlabel(f"y ({d.units})"), ax.set_ylabel(f"z ({d.units})")
    ax.set_title(f"{d.name}: cells at x = 0")
    ax.legend(handles=[Rectangle((0, 0), 1, 1, color=c) for c in colours.values()],
              labels=["proved inside", "undecided", "proved outside"], fontsize=8)
    return save_figure(fig, path)


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).resolve().parent)
    spacings = SPACINGS[:2] if args.quick else SPACINGS
    seconds = 10.0 if args.quick else 150.0
    grid_rows, region_rows, misses, real_rows = [], [], [], []
    figure = ""
    for name in DESIGNS:
        d = hc.designs.load(name)
        levels = grid_levels(d, spacings)
        opts = hc.RegionOptions(volume_gap=0.15, max_seconds=seconds, max_cells=10**9)
        t0 = time.perf_counter()
        r = hc.certify_region(d, TOL, cone_deg=20.0, rel_gap=0.01, options=opts)
        t_reg = time.perf_counter() - t0
        print(f"{name} region: {r.status} [{r.lower:.6g}, {r.upper:.6g}] volume "
              f"[{r.volume_inside:.6g}, {r.volume_outside:.6g}] ({t_reg:.1f} s)",
              file=sys.stderr, flush=True)
        for _s, h, gmax, vol, poses, dt in levels:
            inside = "yes" if r.volume_inside <= vol <= r.volume_outside else "no"
            grid_rows.append([name, f"{h:g} {d.units}", f"{gmax:.5g}", f"{vol:.5g}",
                              inside, f"{poses:,}", f"{dt:.1f} s"])
        region_rows.append([name, r.status, f"{r.lower:.5g}", f"{r.upper:.5g}",
                            f"{100 * r.gap:.3g} %", f"{r.volume_inside:.5g}",
                            f"{r.volume_outside:.5g}", f"{r.volume_gap:.3g}",
                            f"{r.cells_evaluated:,}", f"{t_reg:.0f} s",
                            ", ".join(f"{v:.3g}" for v in r.worst_position),
                            f"{np.degrees(np.arccos(np.clip(r.worst_rotation[2, 2], -1, 1))):.1f}°"])
        t0 = time.perf_counter()
        half = hc.RegionOptions(volume_gap=0.15, max_seconds=seconds / 2, max_cells=10**9)
        rn = hc.certify_region(d, TOL, cone_deg=20.0, rel_gap=0.01, options=half,
                               model="nonlinear")
        t_nl = time.perf_counter() - t0
        print(f"{name} real robot: {rn.status} [{rn.lower:.6g}, {rn.upper:.6g}] "
              f"({t_nl:.1f} s)", file=sys.stderr, flush=True)
        real_rows.append([name, rn.status, f"{rn.lower:.5g}", f"{rn.upper:.5g}",
                          f"{100 * rn.gap:.3g} %",
                          f"{rn.upper / r.upper:.4f}" if np.isfinite(rn.upper / r.upper)
                          else "-", f"{rn.lower / r.lower:.4f}", f"{t_nl:.0f} s"])
        finest = levels[-1][2]
        if np.isfinite(r.lower) and finest < r.lower:
            misses.append(f"- **{name}**: the finest grid's maximum {finest:.5g} is below the "
                          f"certified lower bound {r.lower:.5g} at a proved pose: the grid "
                          f"misses the continuous maximum by at least {r.lower - finest:.3g} "
                          f"({100 * (r.lower - finest) / r.lower:.2g} %), at most "
                          f"{r.upper - finest:.3g}.")
        elif np.isfinite(r.upper):
            misses.append(f"- **{name}**: the finest grid's maximum {finest:.5g} is not below "
                          f"L = {r.lower:.5g}; the continuous maximum over the proved cells "
                          f"is at most U = {r.upper:.5g}, so the grid misses it by at most "
                          f"{max(r.upper - finest, 0):.3g} "
                          f"({100 * max(r.upper - finest, 0) / r.upper:.2g} % of U).")
        else:
            misses.append(f"- **{name}**: some cells of the proved workspace may contain a "
                          f"singular pose (U unbounded when the budget ran out; "
                          f"{r.singular_cells} such cells); the certified lower bound "
                          f"{r.lower:.5g} against the finest grid's {finest:.5g}.")
        if name == DESIGNS[0]:
            figure = cells_figure(r, d, args.out / "cells.png")
    text = f"""# The grid map against the certified continuous workspace

Produced by `{command_line('continuous_workspace/run.py', args.quick)}` on this project's
2-core machine (other work shares it: times are indicative, ratios hold). Tolerances ±0.01
(every source), a 20° cone of tool axes (spin 0), first order, position error; lengths in each
design's units. `certify_region` ran with `rel_gap` 0.01 and a volume bracket of
0.15 requested, under a budget of {seconds:.0f} s per design: `status = budget` means the
budget ran out first, the bounds shown hold and the gaps are those reached.

## Grid maps

The grid certifies its nodes at 17 tool axes. "in bracket": the grid volume (points ×
spacing³) lies in the proved `[V_inside, V_outside]`.

{md_table(["design", "spacing", "grid max", "grid volume", "in bracket", "poses", "time"],
          grid_rows)}

## The continuous workspace

`[L, U]` holds over every pose of the proved-inside cells and every tool axis of the cone;
`L` is certified at the worst pose found (a pose of a proved-inside cell), with its witness.

{md_table(["design", "status", "L", "U", "(U−L)/U", "V_inside", "V_outside",
           "(V_out−V_in)/V_in", "cells", "time", "worst pose", "tilt"], region_rows)}

## The real robot

The same certificate for the real robot (`model="nonlinear"`): every cell's bound adds the
proved excess of the exact closure over first order (Theorem R of `docs/continuous.md`), and
`L` is a true error of the assembly continued from the nominal pose. Budget {seconds / 2:.0f} s;
"U / U₁" and "L / L₁" against the first-order row above (its larger budget).

{md_table(["design", "status", "L", "U", "(U−L)/U", "U / U₁", "L / L₁", "time"], real_rows)}

## Where the grid misses the maximum

{chr(10).join(misses)}

## Reading

The grid maximum is a lower bound only for the grid's nodes and sampled tool axes; between the
nodes nothing is certified. The continuous certificate's `U` covers every pose of the proved
cells, so the grid's shortfall is bounded by `U − grid max`. A cell's bound in `hexcert.region`
is the smaller of a first-order (Lipschitz-type) bound and a centred, second-order form whose
slack falls about four times per halving of the cell (`docs/continuous.md`); with the 150 s
budgets of this study Table 1 comes within about 1 % in one process (the 300 s benchmark,
`studies/performance/region.md`, converges to 1 % with two), and the 6-3 design's proved workspace holds a
singular pose, so no finite maximum exists there.

{figure}
"""
    write(args.out / "results.md", text)


if __name__ == "__main__":
    main()

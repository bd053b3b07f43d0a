"""The cell error bound of certify_region against the true maximum over the cell, by cell size.

    python studies/performance/region_cells.py [--quick] [--out DIR]

Table 1 at ±0.01, position error: cells about random workspace points (grid spacing 2, 20°
cone), position half-widths ``side/2`` and orientation boxes of tilt width ``side/60`` rad (so
``ρ‖a‖ ≈ ‖h‖/2``), 60 cells a size (20 with ``--quick``). For each cell the certified worst case
at 200 random poses of the cell (its sampled maximum, below the true one) against the first
bound (the Theorem of ``docs/continuous.md``) and the centred form (Lemma 4 and Theorem 2), as
``upper / sampled max − 1``: medians and maxima. Every bound is also checked to lie above every
sample (a violation would stop the script). Writes ``region_cells.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert import region as rg  # noqa: E402
from hexcert.rotations import tilt_azimuth  # noqa: E402

SIDES = (4.0, 2.0, 1.0, 0.5, 0.25)
TOL = hc.Tolerances.uniform(0.01)


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).resolve().parent)
    n = 20 if args.quick else 60
    d = hc.designs.load("jelenkovic2004-table1")
    pts = hc.workspace(d, 2.0, 20.0).points
    rng = np.random.default_rng(0)
    rows = []
    for side in SIDES:
        c = pts[rng.integers(0, len(pts), n)]
        h = np.full((n, 3), side / 2)
        ta = rng.uniform(0, np.radians(20) - 0.02, n)
        dt = side / 2 / 60
        ob = np.stack([ta, ta + 2 * dt, rng.uniform(0, 6, n), np.zeros(n)], 1)
        ob[:, 3] = ob[:, 2] + 2 * dt / np.maximum(np.sin(ob[:, 1]), 0.05)
        R0, rho = rg.orientation_centres(ob), rg.orientation_radius(ob)
        t0 = time.process_time()
        first = rg.cell_errors(d, TOL, c, h, R0, rho)
        t1 = time.process_time()
        both = rg.cell_errors(d, TOL, c, h, R0, rho, ob=ob)
        t2 = time.process_time()
        sampled = np.empty(n)
        for i in range(n):
            u = rng.uniform(-1, 1, (200, 3))
            th = rng.uniform(ob[i, 0], ob[i, 1], 200)
            ph = rng.uniform(ob[i, 2], ob[i, 3], 200)
            sampled[i] = np.nanmax(hc.certify_poses(d, c[i] + u * h[i],
                                                    tilt_azimuth(th, ph, 0.0), TOL).upper)
        ok = np.isfinite(first.upper) & np.isfinite(both.upper)
        if (both.upper < sampled).any() or (first.upper < sampled).any():
            raise SystemExit(f"side {side}: a bound below a sampled pose")
        r1 = first.upper[ok] / sampled[ok] - 1
        r2 = both.upper[ok] / sampled[ok] - 1
        rows.append([f"{side:g} mm", f"{ok.sum()}/{n}", f"{100 * np.median(r1):.3g} %",
                     f"{100 * r1.max():.3g} %", f"{100 * np.median(r2):.3g} %",
                     f"{100 * r2.max():.3g} %", f"{1e6 * (t1 - t0) / n:.0f} µs",
                     f"{1e6 * (t2 - t1) / n:.0f} µs"])
        print(rows[-1], file=sys.stderr, flush=True)
    text = f"""# The cell error bound against the sampled maximum, by cell size

Produced by `{command_line('performance/region_cells.py', args.quick)}`. Table 1, ±0.01,
position error; cells about random workspace points, position side as shown, orientation
boxes with `ρ‖a‖ ≈ ‖h‖/2`; `upper / (max over 200 sampled poses) − 1` (the sampled maximum is
below the true one, so these overstate the slack a little). First bound: the Theorem of
`docs/continuous.md`; centred: the smaller of it and the centred form (Lemma 4, Theorem 2).
CPU time per cell in a batch of {n} (small batches: overhead included).

{md_table(["cell side", "finite", "first: median", "first: max", "centred: median",
           "centred: max", "first: CPU/cell", "centred: CPU/cell"], rows)}
"""
    write(args.out / "region_cells.md", text)


if __name__ == "__main__":
    main()

"""The real robot's cell bound (Theorem R of docs/continuous.md) against the per-pose one.

    python studies/performance/region_real_robot.py [--quick] [--out DIR]

Table 1 at ±0.01, position error, one cell at the workspace's centre column: position
``(0, 0, 60) ± 0.1`` and tool axes tilted 0.10–0.11 rad at azimuth 0.50–0.52 rad. The cell's
bound for the real robot (``cell_errors(..., model="nonlinear")``) over its first-order bound,
against the per-pose certificate at the cell's centre (``certify_poses(..., model="nonlinear")``,
``upper / upper_first_order``). Writes ``region_real_robot.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert import region as rg  # noqa: E402

TOL = hc.Tolerances.uniform(0.01)


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).resolve().parent)
    d = hc.designs.load("jelenkovic2004-table1")
    c, h = np.array([[0.0, 0.0, 60.0]]), np.full((1, 3), 0.1)
    ob = np.array([[0.10, 0.11, 0.50, 0.52]])
    cell = (d, TOL, c, h, rg.orientation_centres(ob), rg.orientation_radius(ob), "position")
    real = rg.cell_errors(*cell, ob=ob, model="nonlinear").upper[0]
    first = rg.cell_errors(*cell, ob=ob).upper[0]
    pose = hc.certify_poses(d, c, rg.orientation_centres(ob), TOL, model="nonlinear")
    rows = [["the cell (Theorem R)", f"{first:.5g}", f"{real:.5g}", f"{real / first:.4f}"],
            ["its centre pose (per-pose bound)", f"{pose.upper_first_order[0]:.5g}",
             f"{pose.upper[0]:.5g}", f"{pose.upper[0] / pose.upper_first_order[0]:.4f}"]]
    text = f"""# The real robot over a cell against the per-pose bound

Produced by `{command_line('performance/region_real_robot.py', args.quick)}`. Table 1 at ±0.01,
position error; the cell `(0, 0, 60) ± 0.1` mm, tilt 0.10–0.11 rad, azimuth 0.50–0.52 rad.

{md_table(["bound", "first order", "real robot", "ratio"], rows)}

The cell's excess is a strut-by-strut norm bound; the per-pose bound keeps the directions of the
second-order term (docs/nonlinear.md), so it sits much closer to first order.
"""
    write(args.out / "region_real_robot.md", text)


if __name__ == "__main__":
    main()

"""Where no finite certificate can exist: folds of the perturbed robot on the default map.

    python studies/nonlinear_validation/folds.py [--quick] [--out DIR]

On the main job's map (``jelenkovic2004-table1``, spacing 2, 20° cone, 17 orientations: every
one of its poses, not a sample) at t/size = 1e-2 (±0.5 on every source), each pose's
first-order witness (position target), its opposite and 20 random corners (seed 2024) are
followed from the nominal pose (:func:`hexcert.nonlinear.continuation_limit`, 20 steps halved
down to 1e-9 where Newton fails). Where the path ends before the corner with the perturbed
robot's Jacobian becoming singular (its smallest singular value below 10⁻³ of the nominal one),
the assembly continued from the nominal pose does not exist at that corner, and the issue's
own rule makes the pose ``nonlinear-unbounded``: one minus the share of such poses is the most
that any sound certificate can prove there (more corners can only lower it). ``--quick`` takes
every 20th pose. Writes ``results-folds.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert import nonlinear as nl  # noqa: E402
from hexcert.errors import source_widths  # noqa: E402
from hexcert.workspace import workspace  # noqa: E402

FRACTION = 1e-2
RANDOM_CORNERS = 20


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).resolve().parent)
    rng = np.random.default_rng(2024)
    d = hc.designs.load("jelenkovic2004-table1")
    p, R, *_ = workspace(d, 2.0, 20.0).poses()
    if args.quick:
        p, R = p[::20], R[::20]
    tol = hc.Tolerances.uniform(FRACTION * d.size)
    ts = source_widths(d, tol)
    t0 = time.perf_counter()
    w = hc.certify_poses(d, p, R, tol).witness
    tries = [("witness", w), ("opposite", -w)]
    tries += [(f"random {k + 1}", rng.choice([-1.0, 1.0], w.shape) * ts)
              for k in range(RANDOM_CORNERS)]
    meets = np.zeros(len(p), dtype=bool)
    rows = []
    for name, x in tries:
        lim = nl.continuation_limit(d, p, R, x, steps=20)
        fold = lim.meets_singularity
        meets |= fold
        rows.append([name, f"{fold.mean():.4f}", f"{meets.mean():.4f}",
                     f"{np.median(lim.reached[fold]):.2f}" if fold.any() else "–"])
        print(f"{name}: {fold.mean():.4f} (so far {meets.mean():.4f})", file=sys.stderr)
    nonl = hc.certify_poses(d, p, R, tol, model="nonlinear")
    proved = np.isfinite(nonl.upper)
    secs = time.perf_counter() - t0
    text = f"""# Folds of the perturbed robot on the default map at t/size = 1e-2

`{command_line("nonlinear_validation/folds.py", args.quick)}` ({secs:.0f} s)

`jelenkovic2004-table1`, spacing 2, 20° cone: {len(p)} poses; tolerances ±{FRACTION * d.size:g}
on every source. A pose counts once one tried corner's continuation from the nominal pose
meets a singularity of the perturbed robot (`hexcert.nonlinear.continuation_limit`, 20 steps).

{md_table(["corner", "poses whose path meets a fold", "any corner so far",
           "median s reached there"], rows)}

- **{meets.mean():.1%} of the map's poses** have a corner whose continued assembly ends at a
  fold before the corner: there the issue's rule ("a pose whose continuation meets a
  singularity inside the box is not given a finite `upper_nl`") leaves
  `nonlinear-unbounded` the only sound answer, so at most **{1 - meets.mean():.1%}** of the
  map can carry a finite bound, whatever the method (more corners can only lower this).
- The certificate proves {proved.mean():.1%} of the map at this tolerance; proved poses
  among those with a fold: {int((proved & meets).sum())} (a proved pose there would be a bug).
"""
    write(args.out / ("results-folds-quick.md" if args.quick else "results-folds.md"), text)


if __name__ == "__main__":
    main()

"""Where the branch and bound over pose boxes stops at t/size 1e-2: faces or cover.

    python studies/nonlinear_validation/start_boxes.py [--quick] [--out DIR]

Ten map poses of ``jelenkovic2004-table1`` (spacing size/75·4, 20° cone, seed 0) at t/size
1e-2 (±0.5 on every source), the position target, 100,000 box tests a pose, for several start
boxes ``[−c⁻ τ, c⁺ τ]`` (docs/nonlinear.md §4b): how many poses are proved, and where the
others run out of tests — on the faces of the start box (step 1: a face holds solutions, or
boxes that cannot be told from them) or before a regular cover (step 2). The refinement
(step 3) is not run (the lower bound passed is 0, so a proof ends it at the budget).

Then the certificate itself at 1e-2 with a budget of 100,000 tests a pose
(``CertifyOptions(pose_boxes=100_000)``) on 40 map poses of Table 1 and of the 6-3 design, both
targets: the share proved, the median relative gap over them, and the adversarial search of
``certificate.py`` (corners, interior points, 1-flip ascent on the exact closure) against the
bound at the poses proved. ``--quick``: three poses, 20,000 tests, 6 poses a design in the
second table. Writes ``results-start-boxes.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402, I001
from certificate import adversarial, map_poses  # noqa: E402

import hexcert as hc  # noqa: E402
from hexcert import nonlinear as nl  # noqa: E402
from hexcert import pose_boxes as pb  # noqa: E402
from hexcert._box_kernels import COVER, FACES  # noqa: E402
from hexcert.errors import source_widths  # noqa: E402
from hexcert.kinematics import legs  # noqa: E402
from hexcert.workspace import workspace  # noqa: E402

FRACTION = 1e-2
STARTS = ((2.0, 1.2), (2.5, 1.3), (3.0, 1.3))
PROOF_BUDGET = 100_000
PROOF_DESIGNS = ("jelenkovic2004-table1", "wang-xu-6-3")
PROOF_SEED = 7


def proofs(n, budget):
    """Rows of the certificate at 1e-2 with the boxes: design, target, proved, median gap,
    found/upper max, violations, seconds a pose."""
    from hexcert.bounds.core import CertifyOptions

    rows = []
    for k, name in enumerate(PROOF_DESIGNS):
        rng = np.random.default_rng([PROOF_SEED, k])
        d = hc.designs.load(name)
        p, R = map_poses(d, n, rng)
        tol = hc.Tolerances.uniform(FRACTION * d.size)
        for target in ("position", "orientation"):
            t0 = time.perf_counter()
            c = hc.certify_poses(d, p, R, tol, target=target, model="nonlinear",
                                 options=CertifyOptions(pose_boxes=budget))
            secs = time.perf_counter() - t0
            ok = np.isfinite(c.upper)
            found = adversarial(d, p[ok], R[ok], tol, target, c.witness[ok], rng) \
                if ok.any() else np.zeros(0)
            rows.append([name, target, f"{ok.mean():.0%} ({ok.sum()} of {len(p)})",
                         f"{np.median(c.relative_gap[ok]):.1%}" if ok.any() else "–",
                         f"{np.max(found / c.upper[ok]):.4f}" if ok.any() else "–",
                         str(int((found > c.upper[ok]).sum())), f"{secs / len(p):.2f}"])
            print(f"{name} {target}: {rows[-1][2:]}", file=sys.stderr)
    return rows


def main() -> None:
    args = parse_args(__doc__, Path(__file__).parent)
    n, budget = (3, 20_000) if args.quick else (10, 100_000)
    n_proofs, proof_budget = (6, 20_000) if args.quick else (40, PROOF_BUDGET)
    d = hc.designs.load("jelenkovic2004-table1")
    P, Rs, *_ = workspace(d, d.size / 75 * 4, 20.0).poses()
    idx = np.random.default_rng(0).choice(len(P), n, replace=False)
    p, R = P[idx], Rs[idx]
    pm = nl.PartsMap.of(d, source_widths(d, hc.Tolerances.uniform(FRACTION * d.size)))
    lg = legs(d, p, R)
    Jinv = np.linalg.inv(lg.J)
    tau = np.abs(nl.loop_matrix(pm, lg.w, R)) @ pm.t
    rows = []
    t0 = time.perf_counter()
    for start in STARTS:
        bb = pb.bound_by_boxes(pm, p, R, lg.B, lg.Ra, lg.q, Jinv, tau, slice(0, 3),
                               np.zeros(n), budget, start=start)
        rows.append([f"({start[0]}, {start[1]})", str(int((bb.code == 0).sum())),
                     str(int((bb.code == FACES).sum())), str(int((bb.code == COVER).sum()))])
        print(f"start {start}: codes {np.bincount(bb.code, minlength=4)}", file=sys.stderr)
    table = proofs(n_proofs, proof_budget)
    secs = time.perf_counter() - t0
    text = f"""# Where the pose boxes stop at t/size = 1e-2

`{command_line("nonlinear_validation/start_boxes.py", args.quick)}` ({secs:.0f} s)

`jelenkovic2004-table1`, {n} map poses (spacing {d.size / 75 * 4:.3g}, 20° cone, seed 0),
±{FRACTION * d.size:g} on every source, position target, {budget:,} box tests a pose.

{md_table(["start box (c⁻, c⁺)", "proved", "out of tests on the faces",
           "out of tests before a regular cover"], rows)}

A face that stays unexcluded holds solutions of some perturbed robot, or boxes too close to them
to tell apart; the start box must then grow on that side, and beyond about (3.5, 1.5) its
corners rotate the platform past 1 rad (docs/nonlinear.md §4b, *At 1e-2*).

## The certificate at t/size = 1e-2 with {proof_budget:,} tests a pose

{n_proofs} map poses a design (their own generator), ±{FRACTION:g}·size on every source,
`CertifyOptions(pose_boxes={proof_budget:_})`; *gap*: the median relative gap over the poses
proved; *found/upper*: the adversarial search on the exact closure (corners, interior points,
1-flip ascent, each followed from the nominal pose) against the bound at the poses proved.

{md_table(["design", "target", "proved", "median gap", "found/upper max", "violations",
           "s a pose"], table)}

At most 83.5 % of the main job's map can carry a finite bound at this tolerance
(`folds.py`). On Table 1 the boxes prove a share of it with the gap they reach at smaller
tolerances (the refinement's 5 %); on the 6-3 design they prove none at this tolerance (its
proofs end between 5e-3 and 7e-3 with the study's 20,000 tests, `results.md`).
"""
    write(args.out / ("results-start-boxes-quick.md" if args.quick else
                      "results-start-boxes.md"), text)


if __name__ == "__main__":
    main()

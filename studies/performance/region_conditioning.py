"""The conditioning bound over cells (Lemma 6 and 6b of docs/continuous.md) on the 6-3 design.

    python studies/performance/region_conditioning.py [--quick] [--out DIR]

On 6-3 cells about map poses where cond(J) is 30–90 at the centre: the share whose bound proves
``cond ≤ 100`` by the first form (``cell_reach``, row bounds and Weyl's inequality), by the
centred form with Weyl's inequality alone, and by the centred form with Lemma 6b (the frame of
``J0⁻¹``, as ``certify_region`` runs it), at half-widths 0.01–0.2. Then an adversary: on cells
with cond 5–200 at the centre, Nelder–Mead over each cell (position and tool-axis box) from
three starts and the box's 32 corners; the largest cond found over the cell's bound must stay
≤ 1. Writes ``region_conditioning.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert import region as rg  # noqa: E402
from hexcert.kinematics import legs  # noqa: E402
from hexcert.rotations import tilt_azimuth  # noqa: E402

CONE = np.radians(20.0)
NO_FRAME = rg.preconditioned_cond


def centred(d, c, h, ob, frame: bool = True):
    """``(first form, centred form)`` of the cells' cond bounds; without ``frame``, the centred
    form with Weyl's inequality alone (Lemma 6b switched off)."""
    R0 = rg.orientation_centres(ob)
    cr = rg.cell_reach(d, c, h, R0, rg.orientation_radius(ob), hc.WorkspaceOptions(max_cond=1e9))
    lg = legs(d, c, R0, jacobian=False)
    width = np.concatenate([h, 0.5 * (ob[:, 1:2] - ob[:, 0:1]), 0.5 * (ob[:, 3:4] - ob[:, 2:3])],
                           axis=1)
    sb = rg.segment_bounds(d, np.zeros(len(d.error_sources)), h, ob, cr.v_lo, cr.wl_lo)
    if not frame:
        rg.preconditioned_cond = lambda inv, s1, eta: np.full(s1.shape, np.inf)
    try:
        hi = rg.centred_cond(d, lg.w, lg.Ra, lg.q, R0, ob, width, sb.W2, sb.M2)
    finally:
        rg.preconditioned_cond = NO_FRAME
    return cr.cond_hi, hi


def main() -> None:
    args = parse_args(__doc__.splitlines()[0], Path(__file__).resolve().parent)
    d = hc.designs.load("wang-xu-6-3")
    rng = np.random.default_rng(0)
    p, R, *_ = hc.workspace(d, 0.2, 20.0).poses()
    sv = np.linalg.svd(legs(d, p, R).J, compute_uv=False)
    cond = sv[:, 0] / sv[:, -1]
    n = 100 if args.quick else 400
    c = p[rng.choice(np.flatnonzero((cond > 30) & (cond < 90)), n, replace=False)]
    rows = []
    for hh in (0.01, 0.02, 0.05, 0.1, 0.2):
        th = rng.uniform(0, CONE - 0.05, n)
        ph = rng.uniform(0, 2 * np.pi, n)
        ob = np.stack([th, th + hh / 2, ph, ph + hh], axis=1)
        h = np.full((n, 3), hh)
        first, weyl = centred(d, c, h, ob, frame=False)
        _, both = centred(d, c, h, ob)
        rows.append([f"{hh:g}", f"{hh / 2:g} × {hh:g}", f"{np.mean(first <= 100):.0%}",
                     f"{np.mean(weyl <= 100):.0%}", f"{np.mean(both <= 100):.0%}"])
    # the adversary
    attacked, worst = 0, 0.0
    per = 15 if args.quick else 60
    for lo_c, hi_c in ((5, 20), (20, 60), (60, 95), (95, 200)):
        idx = rng.choice(np.flatnonzero((cond > lo_c) & (cond < hi_c)), per, replace=False)
        for hh in (0.01, 0.03, 0.08):
            cc = p[idx] + rng.normal(0, 0.02, (per, 3))
            h = rng.uniform(0.3, 1.0, (per, 3)) * hh
            th = rng.uniform(0, CONE - 0.06, per)
            ph = rng.uniform(0, 2 * np.pi, per)
            ob = np.stack([th, th + rng.uniform(0, 0.05, per) * hh / 0.05, ph,
                           ph + rng.uniform(0, 0.1, per) * hh / 0.05], axis=1)
            _, hi = centred(d, cc, h, ob)
            for k in np.flatnonzero(np.isfinite(hi)):
                attacked += 1
                lo = np.r_[cc[k] - h[k], ob[k, 0], ob[k, 2]]
                up = np.r_[cc[k] + h[k], ob[k, 1], ob[k, 3]]

                def neg_cond(u, lo=lo, up=up):
                    x = lo + (np.tanh(u) + 1) / 2 * (up - lo)
                    J = d.jacobian(x[None, :3], tilt_azimuth(x[3:4], x[4:5], 0.0))
                    return -np.linalg.cond(J[0]) if np.isfinite(J).all() else 0.0

                found = max(-neg_cond(s * 20.0) for s in rg._CORNERS)
                for _ in range(3):
                    res = minimize(neg_cond, rng.normal(0, 1.5, 5), method="Nelder-Mead",
                                   options={"maxiter": 300, "xatol": 1e-6, "fatol": 1e-9})
                    found = max(found, -res.fun)
                worst = max(worst, found / hi[k])
    text = f"""# The conditioning bound over cells on the 6-3 design

Produced by `{command_line('performance/region_conditioning.py', args.quick)}`. {n} cells about
6-3 map poses with cond(J) 30–90 at the centre (position half-width as given, tool-axis box
tilt × azimuth in rad): the share proved `cond ≤ 100` by Lemma 6's first form (row bounds), by
its centred form with Weyl's inequality alone, and by the centred form with Lemma 6b (the frame
of `J0⁻¹`), as `certify_region` runs it.

{md_table(["half-width", "tool-axis box", "first form", "centred, Weyl", "centred, Lemma 6b"], rows)}

The adversary: {attacked} cells with a finite bound (cond 5–200 at the centre, half-widths
0.003–0.08), Nelder–Mead over each cell from three starts and its 32 corners: the largest cond
found is **{worst:.4f}** of the cell's bound (must stay ≤ 1).
"""
    write(args.out / "region_conditioning.md", text)


if __name__ == "__main__":
    main()

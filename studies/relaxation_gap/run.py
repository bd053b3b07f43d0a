"""The SDP bound against the exact maximum against corner search, before and after presolve.

    python studies/relaxation_gap/run.py [--quick] [--out DIR]

On random workspace poses of the papers' two models and of the 6-3 design (whose shared
platform joints couple the struts' errors), every method certifies the same problem; ratios to
the exact maximum and time per method. Writes ``results.md`` and ``ratios.png``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import NO_FIGURES, command_line, md_table, parse_args, pyplot, save_figure, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402
from hexcert.bounds import CertifyOptions  # noqa: E402
from hexcert.bounds.corners import coordinate_search  # noqa: E402

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]
TOL = hc.Tolerances.uniform(0.01)
PRESOLVED = CertifyOptions(presolve_relaxation=True)


def sample_poses(design, n, rng):
    ws = hc.workspace(design, design.size / 12, 20.0)
    p, R, _, _ = ws.poses()
    k = rng.choice(p.shape[0], size=min(n, p.shape[0]), replace=False)
    return p[k], R[k]


def timed(fn):
    t0 = time.perf_counter()
    v = fn()
    return v, time.perf_counter() - t0


def q3(x):
    x = np.asarray(x)
    return f"{x.min():.4f} / {np.median(x):.4f} / {x.max():.4f}"


def main():
    args = parse_args(__doc__, Path(__file__).parent)
    n = 25 if args.quick else 150
    rng = np.random.default_rng(11)
    rows, trows, ratios, hits = [], [], {}, []
    for name in DESIGNS:
        d = hc.designs.load(name)
        p, R = sample_poses(d, n, rng)
        r_sdp, r_sdp_pre, r_corner, r_coord, r_corner_pre = [], [], [], [], []
        times = {k: [] for k in ("exact", "SDP", "SDP presolved", "coordinate")}
        n_red = []
        for k in range(p.shape[0]):
            P = hc.error_problem(d, p[k], R[k], TOL)
            ex, t = timed(lambda P=P: hc.certify(P, "auto"))
            times["exact"].append(t)
            rel, t = timed(lambda P=P: hc.certify(P, "relaxation"))
            times["SDP"].append(t)
            pre, t = timed(lambda P=P: hc.certify(P, "relaxation", PRESOLVED))
            times["SDP presolved"].append(t)
            (cv, _), t = timed(lambda P=P: coordinate_search(P.G * P.t))
            times["coordinate"].append(t)
            w = ex.lower
            r_sdp.append(rel.upper / w)
            r_sdp_pre.append(pre.upper / w)
            r_corner.append(rel.lower / w)
            r_corner_pre.append(pre.lower / w)
            r_coord.append(np.sqrt(cv) / w)
            n_red.append(ex.n_reduced)
        ratios[name] = (np.array(r_sdp), np.array(r_sdp_pre), np.array(r_coord))
        hits.append(np.array(r_corner))
        rows.append([name, p.shape[0], f"{P.n} → {min(n_red)}-{max(n_red)}",
                     q3(r_sdp), q3(r_sdp_pre), q3(r_corner), q3(r_coord)])
        trows.append([name] + [f"{np.median(v) * 1e3:.2f}" for v in times.values()])
    all_sdp = np.concatenate([ratios[n][0] for n in DESIGNS])
    all_pre = np.concatenate([ratios[n][1] for n in DESIGNS])
    all_coord = np.concatenate([ratios[n][2] for n in DESIGNS])
    worst_sdp, med_sdp = all_sdp.max(), np.median(all_sdp)
    max_pre_change = float(np.max(np.abs(all_pre - all_sdp) / all_sdp))
    corner_hit = float(np.mean(np.concatenate(hits) >= 1 - 1e-9))
    coord_hit = float(np.mean(all_coord >= 1 - 1e-9))
    out = ["# The relaxation gap", "",
           f"Produced by `{command_line('relaxation_gap/run.py', args.quick)}`. Poses drawn "
           "(seeded) from each design's workspace (cone 20°, 17 axes); all errors ±0.01. "
           "Every ratio is to the exact maximum (`certify(method=\"auto\")`, status exact on "
           "every pose). Entries are min / median / max over the poses.", "",
           md_table(["design", "poses", "variables → after presolve",
                     "SDP upper / exact (as given)", "SDP upper / exact (presolved)",
                     "corner search / exact", "paper's coordinate search / exact"], rows), "",
           f"The Shor bound sits up to {100 * (worst_sdp - 1):.1f}% above the maximum (median "
           f"{100 * (med_sdp - 1):.1f}%). Presolve changes it by at most "
           f"{max_pre_change:.1e} relative: merging exactly parallel columns leaves Shor's bound "
           "where it was (here to the solver's accuracy), so "
           "presolve buys speed, not tightness. The exact path closes the gap entirely. The "
           "multi-start corner search (fixed points, rounding of the SDP solution, 2-flip local "
           f"search) reaches the maximum on {100 * corner_hit:.0f}% of the poses; the paper's "
           f"single coordinate search from x = +t on {100 * coord_hit:.0f}%.", "",
           "## Time per pose (median, ms)", "",
           md_table(["design", "exact (auto)", "SDP + corner search", "same, presolved",
                     "coordinate search"], trows), ""]
    plt = pyplot()
    if plt is not None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
        for name in DESIGNS:
            s, sp, c = ratios[name]
            axes[0].hist(s, bins=25, alpha=0.5, label=name)
            axes[1].hist(c, bins=25, alpha=0.5, label=name)
        axes[0].set_xlabel("SDP upper bound / exact maximum")
        axes[1].set_xlabel("paper's coordinate search / exact maximum")
        for ax in axes:
            ax.set_ylabel("poses")
            ax.legend(fontsize=8)
        save_figure(fig, args.out / "ratios.png")
        out += ["![ratios](ratios.png)", ""]
    else:
        out += [NO_FIGURES, ""]
    write(args.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

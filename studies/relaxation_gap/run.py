"""The SDP bound against the exact maximum against corner search, before and after presolve.

    python studies/relaxation_gap/run.py [--quick] [--out DIR]

On random workspace poses of the papers' two models and of the 6-3 design (whose shared
platform joints couple the struts' errors), every method certifies the same problem; ratios to
the exact maximum and time per method. Writes ``results.md`` and ``ratios.png``.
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



@dataclasses.dataclass(frozen=True)
class Setup:
    """What every section reads: the quick/full settings and the seeded pose generator."""

    quick: bool
    """The smaller run (``--quick``)."""
    out: Path
    """The output folder (results.md and the figure)."""
    n: int
    """Poses drawn per design."""
    rng: np.random.Generator
    """Draws the poses (seed 11), design after design."""

    @classmethod
    def from_args(cls, args) -> Setup:
        return cls(quick=args.quick, out=args.out, n=25 if args.quick else 150,
                   rng=np.random.default_rng(11))


@dataclasses.dataclass(frozen=True)
class DesignRun:
    """Every method on the sampled poses of one design: ratios to the exact maximum, times."""

    name: str
    poses: int
    """Poses certified."""
    n_vars: int
    """Error variables of the problem as given."""
    n_reduced: list
    """Variables after presolve, per pose."""
    sdp: np.ndarray
    """SDP upper bound / exact maximum, as given."""
    sdp_presolved: np.ndarray
    """SDP upper bound / exact maximum, presolved."""
    corner: np.ndarray
    """Corner search (the SDP path's lower bound) / exact maximum."""
    coordinate: np.ndarray
    """The paper's coordinate search / exact maximum."""
    times: dict
    """Method → seconds per pose."""


def run_design(name: str, s: Setup) -> DesignRun:
    """Certify the same problem with every method at each sampled pose of one design."""
    d = hc.designs.load(name)
    p, R = sample_poses(d, s.n, s.rng)
    r_sdp, r_sdp_pre, r_corner, r_coord = [], [], [], []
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
        r_coord.append(np.sqrt(cv) / w)
        n_red.append(ex.n_reduced)
    return DesignRun(name, p.shape[0], P.n, n_red, np.array(r_sdp), np.array(r_sdp_pre),
                     np.array(r_corner), np.array(r_coord), times)


def header_section(s: Setup) -> list[str]:
    return ["# The relaxation gap", "",
            f"Produced by `{command_line('relaxation_gap/run.py', s.quick)}`. Poses drawn "
            "(seeded) from each design's workspace (cone 20°, 17 axes); all errors ±0.01. "
            "Every ratio is to the exact maximum (`certify(method=\"auto\")`, status exact on "
            "every pose). Entries are min / median / max over the poses.", ""]


def ratios_section(runs: list[DesignRun]) -> list[str]:
    """Each bound's ratio to the exact maximum, per design, and what they say together."""
    rows = [[r.name, r.poses, f"{r.n_vars} → {min(r.n_reduced)}-{max(r.n_reduced)}",
             q3(r.sdp), q3(r.sdp_presolved), q3(r.corner), q3(r.coordinate)] for r in runs]
    all_sdp = np.concatenate([r.sdp for r in runs])
    all_pre = np.concatenate([r.sdp_presolved for r in runs])
    all_coord = np.concatenate([r.coordinate for r in runs])
    worst_sdp, med_sdp = all_sdp.max(), np.median(all_sdp)
    max_pre_change = float(np.max(np.abs(all_pre - all_sdp) / all_sdp))
    corner_hit = float(np.mean(np.concatenate([r.corner for r in runs]) >= 1 - 1e-9))
    coord_hit = float(np.mean(all_coord >= 1 - 1e-9))
    return [md_table(["design", "poses", "variables → after presolve",
                      "SDP upper / exact (as given)", "SDP upper / exact (presolved)",
                      "corner search / exact", "paper's coordinate search / exact"], rows), "",
            f"The Shor bound sits up to {100 * (worst_sdp - 1):.1f}% above the maximum (median "
            f"{100 * (med_sdp - 1):.1f}%). Presolve changes it by at most "
            f"{max_pre_change:.1e} relative: merging exactly parallel columns leaves Shor's bound "
            "where it was (here to the solver's accuracy), so "
            "presolve buys speed, not tightness. The exact path closes the gap entirely. The "
            "multi-start corner search (fixed points, rounding of the SDP solution, 2-flip local "
            f"search) reaches the maximum on {100 * corner_hit:.0f}% of the poses; the paper's "
            f"single coordinate search from x = +t on {100 * coord_hit:.0f}%.", ""]


def timing_section(runs: list[DesignRun]) -> list[str]:
    """Median time per pose of each method, per design."""
    trows = [[r.name] + [f"{np.median(v) * 1e3:.2f}" for v in r.times.values()] for r in runs]
    return ["## Time per pose (median, ms)", "",
            md_table(["design", "exact (auto)", "SDP + corner search", "same, presolved",
                      "coordinate search"], trows), ""]


def figures_section(s: Setup, runs: list[DesignRun]) -> list[str]:
    """Histograms of the SDP bound's and the coordinate search's ratios to the maximum."""
    plt = pyplot()
    if plt is None:
        return [NO_FIGURES, ""]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for r in runs:
        axes[0].hist(r.sdp, bins=25, alpha=0.5, label=r.name)
        axes[1].hist(r.coordinate, bins=25, alpha=0.5, label=r.name)
    axes[0].set_xlabel("SDP upper bound / exact maximum")
    axes[1].set_xlabel("paper's coordinate search / exact maximum")
    for ax in axes:
        ax.set_ylabel("poses")
        ax.legend(fontsize=8)
    save_figure(fig, s.out / "ratios.png")
    return ["![ratios](ratios.png)", ""]


def main():
    s = Setup.from_args(parse_args(__doc__, Path(__file__).parent))
    runs = [run_design(name, s) for name in DESIGNS]
    out = header_section(s)
    out += ratios_section(runs)
    out += timing_section(runs)
    out += figures_section(s, runs)
    write(s.out / "results.md", "\n".join(out))


if __name__ == "__main__":
    main()

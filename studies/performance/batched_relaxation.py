"""Benchmark: the batched SDP bound and corner search against Clarabel pose by pose.

    python studies/performance/batched_relaxation.py [--quick]

On poses of the workspace maps of the 6-3 built-in (m = 15, spacing 0.5) and of the Table 1
design (m = 6, spacing 2): times ``sdp_bound_batch`` + ``corner_search_batch`` against
``sdp_bound`` + ``corner_search`` pose by pose (medians over repeats, 2 shared cores: read
the ratios), the largest relative difference to Clarabel's bound, and the fraction of poses
where the lower bound equals the exact maximum (``core.solve(Gh, "exact")``). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time
from math import radians

import numpy as np

import hexcert as hc
from hexcert.bounds import core
from hexcert.bounds.corners import corner_search, corner_search_batch
from hexcert.bounds.relaxation import sdp_bound, sdp_bound_batch
from hexcert.errors import reduced_error_matrices
from hexcert.rotations import tilt_azimuth

TOL = hc.Tolerances.uniform(0.01)
CASES = (("wang-xu-6-3", 0.5), ("jelenkovic2004-table1", 2.0))


def map_problems(name: str, spacing: float, n: int, seed: int = 0) -> np.ndarray:
    """Ĝ ``(n, 3, m)`` at n poses drawn from the design's workspace map."""
    design = hc.designs.load(name)
    table = hc.certify_workspace(design, TOL, spacing=spacing)
    rng = np.random.default_rng(seed)
    rows = table.iloc[np.sort(rng.choice(len(table), size=min(n, len(table)), replace=False))]
    p = rows[["x", "y", "z"]].to_numpy()
    R = np.stack([tilt_azimuth(radians(a), radians(b), radians(c)) for a, b, c in
                  rows[["tilt_deg", "azimuth_deg", "spin_deg"]].to_numpy()])
    red = reduced_error_matrices(design, p, R, TOL)
    return red.G * red.t[:, None, :], len(table)


def run(n: int = 5000, n_single: int = 300, repeats: int = 3) -> list[list]:
    rows = []
    for name, spacing in CASES:
        Gh, n_map = map_problems(name, spacing, n)
        sdp_bound(Gh[0])  # compile once
        t_batch = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = sdp_bound_batch(Gh)
            vals, _ = corner_search_batch(Gh, res.Y)
            t_batch.append(time.perf_counter() - t0)
        t_sdp = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sdp_bound_batch(Gh)
            t_sdp.append(time.perf_counter() - t0)
        t_one, ref = [], []
        for g in Gh[:n_single]:
            t0 = time.perf_counter()
            rel = sdp_bound(g)
            corner_search(g, Y=rel.Y)
            t_one.append(time.perf_counter() - t0)
            ref.append(rel.upper)
        ref = np.array(ref)
        diff = (res.upper[:n_single] - ref) / ref  # < 0: the batched bound is tighter
        V = np.einsum("nrm,nm->nr", Gh, core.solve(Gh, "exact").sigma)
        exact = np.einsum("nr,nr->n", V, V)
        at_max = np.mean(vals >= exact * (1 - 1e-12))
        above = np.sum(vals > exact * (1 + 1e-12))
        below_exact = np.sum(res.upper < np.sqrt(exact) * (1 - 1e-12))
        rate_b = Gh.shape[0] / np.median(t_batch)
        rate_1 = 1 / np.median(t_one)
        rows.append([name, Gh.shape[2], f"{Gh.shape[0]:,} of {n_map:,}",
                     f"{Gh.shape[0] / np.median(t_sdp):,.0f}", f"{rate_b:,.0f}",
                     f"{rate_1:,.0f}", f"{rate_b / rate_1:.0f}×",
                     f"{np.abs(diff).max():.1e} ({diff.min():.1e} … {diff.max():.1e})",
                     f"{np.mean(res.converged):.2%}", f"{np.median(res.iterations):.0f} / "
                     f"{res.iterations.max()}", f"{at_max:.2%}", int(above), int(below_exact)])
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="1,000 poses instead of 5,000")
    args = ap.parse_args()
    rows = run(1000 if args.quick else 5000, 100 if args.quick else 300)
    header = ["design", "m", "poses", "SDP batched (poses/s)", "SDP + corners batched (poses/s)",
              "SDP + corners pose by pose (poses/s)", "speed-up", "max rel. diff. to Clarabel",
              "converged", "iterations median / max", "lower = exact max",
              "lower above exact", "upper below exact"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(c) for c in r) + " |")
    print(f"\nPose by pose and the difference to Clarabel (batched - Clarabel, relative; < 0 "
          f"where the batched bound is tighter): the first {100 if args.quick else 300} poses, "
          "median per-pose time. Batched rates: medians of 3 runs.")


if __name__ == "__main__":
    main()

"""The batched exact bound on the workspace maps' own poses, against the previous ``exact.py``.

    python studies/performance/exact_batch.py [--repeats K]

``certify_poses`` on 5,000 poses of the 6-3 design's map (spacing 0.5, both targets; the grid's
symmetric poses make many circles of the zonotope arrangement meet at one corner) and 20,000 of
Table 1's (spacing 2), with this checkout's ``exact.py`` and with the one before the batched tie
handling (commit ``BASELINE``, loaded from git into a temporary module). Prints a Markdown table:
medians over repeats (2 shared cores: read the ratios), the share of ``exact_max`` in the time,
and how many poses fell back to the per-pose solver.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import hexcert as hc
import hexcert.poses as poses_module
from hexcert.bounds import exact

BASELINE = "9235114"
TOL = hc.Tolerances.uniform(0.01)
CASES = [("wang-xu-6-3", 0.5, 5000), ("jelenkovic2004-table1", 2.0, 20000)]


def baseline_module():
    """The ``exact.py`` of ``BASELINE`` as a module."""
    root = Path(__file__).resolve().parents[2]
    src = subprocess.run(["git", "show", f"{BASELINE}:hexcert/bounds/exact.py"], cwd=root,
                         check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "exact_baseline.py"
    path.write_text(src, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("exact_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def map_poses(name, spacing, n):
    """``n`` poses spread evenly over the design's workspace map (the poses certify_workspace
    certifies, in its order)."""
    d = hc.designs.load(name)
    p, R, _, _ = hc.workspace(d, spacing, 20.0).poses()
    idx = np.linspace(0, p.shape[0] - 1, min(n, p.shape[0])).astype(int)
    return d, p[idx], R[idx]


def timed_run(module, d, p, R, target, repeats):
    """Median seconds of certify_poses and of its exact_max calls, with ``module`` as exact."""
    spent = [0.0]
    inner = module.exact_max

    def exact_max(*args, **kwargs):
        t0 = time.perf_counter()
        out = inner(*args, **kwargs)
        spent[0] += time.perf_counter() - t0
        return out

    shim = type(sys)("exact_shim")
    shim.exact_max = exact_max
    saved = poses_module.exact
    poses_module.exact = shim
    try:
        total, inside = [], []
        for _ in range(repeats):
            spent[0] = 0.0
            t0 = time.perf_counter()
            res = hc.certify_poses(d, p, R, TOL, target=target)
            total.append(time.perf_counter() - t0)
            inside.append(spent[0])
    finally:
        poses_module.exact = saved
    return float(np.median(total)), float(np.median(inside)), res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    old = baseline_module()
    rows = []
    for name, spacing, n in CASES:
        d, p, R = map_poses(name, spacing, n)
        for target in ("position", "orientation"):
            before = dict(exact.FALLBACKS)
            t_new, x_new, r_new = timed_run(exact, d, p, R, target, args.repeats)
            falls = (exact.FALLBACKS["per_pose"] - before["per_pose"]) // args.repeats
            t_old, x_old, r_old = timed_run(old, d, p, R, target, max(1, args.repeats // 2))
            same = np.allclose(r_new.lower, r_old.lower, rtol=1e-12) and \
                np.allclose(r_new.upper, r_old.upper, rtol=1e-12)
            N = p.shape[0]
            rows.append([name, target, N, f"{N / t_old:,.0f}", f"{N / t_new:,.0f}",
                         f"{t_old / t_new:.1f}×", f"{100 * x_old / t_old:.0f}%",
                         f"{100 * x_new / t_new:.0f}%", f"{1e6 * (t_new - x_new) / N:.1f}",
                         falls, "yes" if same else "NO"])
    header = ["design", "target", "poses", "before (poses/s)", "after (poses/s)", "speed-up",
              "exact_max share before", "after", "rest (µs/pose)", "per-pose fallbacks",
              "same bounds"]
    print(f"Medians of {args.repeats} runs (baseline: {max(1, args.repeats // 2)}); "
          f"baseline exact.py from commit {BASELINE}.\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(c) for c in r) + " |")


if __name__ == "__main__":
    main()

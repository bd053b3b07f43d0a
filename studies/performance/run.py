"""Benchmarks of the bounds and the kinematics, each against a baseline in the same run.

    python studies/performance/run.py [--quick] [--out DIR]

Writes ``results.md``. Times are medians over repeats on this machine (2 cores, noisy):
read the ratios, not the digits.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, parse_args, write  # noqa: E402

import hexcert as hc  # noqa: E402
from hexcert.bounds.corners import coordinate_search, corner_search  # noqa: E402
from hexcert.bounds.relaxation import naive_shor, sdp_bound  # noqa: E402
from hexcert.poses import certify_poses  # noqa: E402

TOL = hc.Tolerances.uniform(0.01)


def poses(design, n, seed=0):
    """Reachable poses near the design's nominal pose."""
    rng = np.random.default_rng(seed)
    p0, _ = design.nominal_pose()
    p = p0 + rng.normal(size=(4 * n, 3)) * 0.06 * design.size
    R = hc.exp_so3(rng.normal(size=(4 * n, 3)) * 0.12)
    ok = design.inverse_kinematics(p, R).reachable
    return p[ok][:n], R[ok][:n]


def problems(m, k):
    """k problems of size m from the papers' models: 78 (Table 1, every source), 42 (the
    paper's pairing of δb with c and δa with d), 15 (the 6-3 design, merged per strut and
    shared joint), 6 (Table 1 merged per strut)."""
    if m == 15:
        d = hc.designs.load("wang-xu-6-3")
        p, R = poses(d, k)
        from hexcert.errors import reduced_error_matrices

        red = reduced_error_matrices(d, p, R, TOL)
        return [hc.BoxQP(red.G[i], red.t[i]) for i in range(k)]
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = poses(d, k)
    out = []
    for i in range(k):
        P = hc.error_problem(d, p[i], R[i], TOL)
        if m == 78:
            out.append(P)
        elif m == 42:
            keep = [j for j, lab in enumerate(P.labels) if not lab.startswith(("c[", "d["))]
            out.append(hc.BoxQP(P.G[:, keep], 2 * P.t[keep]))
        elif m == 6:
            out.append(hc.presolve(P).problem)
    return out


def median_time(fn, items):
    ts = []
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    args = parse_args(__doc__, Path(__file__).parent)
    k_sdp = 20 if args.quick else 60
    k_naive = 1 if args.quick else 3
    out = ["# Performance", "", f"Produced by `{command_line('performance/run.py', args.quick)}`"
           " on a 2-core machine; medians over the poses timed.", ""]

    rows = []
    for m in (6, 15, 42, 78):
        probs = problems(m, k_sdp + k_naive + 1)
        sdp_bound(probs[0].G * probs[0].t)  # compile once for this size
        t_sdp = median_time(lambda P: sdp_bound(P.G * P.t), probs[1:k_sdp + 1])
        t_relax = median_time(lambda P: hc.certify(P, "relaxation"), probs[1:k_sdp + 1])
        t_exact = median_time(lambda P: hc.certify(P, "auto"), probs[1:k_sdp + 1])
        t_corner = median_time(lambda P: corner_search(P.G * P.t), probs[1:k_sdp + 1])
        t_coord = median_time(lambda P: coordinate_search(P.G * P.t), probs[1:k_sdp + 1])
        t_naive = median_time(lambda P: naive_shor(P.A, P.t), probs[k_sdp + 1:])
        rows.append([m, f"{t_naive * 1e3:.0f}", f"{t_sdp * 1e3:.2f}", f"{t_naive / t_sdp:.0f}×",
                     f"{t_corner * 1e3:.2f}", f"{t_coord * 1e3:.2f}", f"{t_relax * 1e3:.2f}",
                     f"{t_exact * 1e3:.2f}", f"{t_sdp / t_exact:.1f}"])
        print(m, rows[-1], file=sys.stderr)
    out += ["## Bounds, one pose at a time", "",
            "`naive`: a new cvxpy problem `Maximize(trace(A @ X))`, X ⪰ 0 (n × n), per pose. "
            "`SDP bound`: the compiled r × r form re-solved with new data, plus the numpy "
            "certificate. `corner search`: the multi-start lower bound alone (without the "
            "relaxation's rounding); `coordinate`: the paper's single coordinate search. "
            "`certify relaxation`: SDP bound plus corner search with rounding. `certify auto`: "
            "presolve plus the exact path.", "",
            md_table(["m", "naive (ms)", "SDP bound (ms)", "naive / SDP", "corner search (ms)",
                      "coordinate (ms)", "certify relaxation (ms)", "certify auto, exact (ms)",
                      "SDP / exact"], rows), ""]

    rows = []
    for name in ("jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"):
        d = hc.designs.load(name)
        n = 5000 if args.quick else 20000
        p, R = poses(d, n, seed=1)
        certify_poses(d, p[:100], R[:100], TOL)
        reps = []
        for _ in range(3):
            t0 = time.perf_counter()
            certify_poses(d, p, R, TOL)
            reps.append(time.perf_counter() - t0)
        t_batch = float(np.median(reps))
        k = 50
        t_single = median_time(
            lambda i, d=d, p=p, R=R: hc.certify(hc.error_problem(d, p[i], R[i], TOL)), range(k))
        rows.append([name, p.shape[0], f"{p.shape[0] / t_batch:,.0f}",
                     f"{1 / t_single:,.0f}", f"{t_single * p.shape[0] / t_batch:.0f}×"])
        print(rows[-1], file=sys.stderr)
    out += ["## Exact path, batched over poses", "",
            "`certify_poses`: the structural presolve, then enumeration (6-6) or zonotope vertices "
            "(6-3) for all poses at once, witnesses re-evaluated with the full G. Baseline: "
            "`certify(error_problem(...))` pose by pose.", "",
            md_table(["design", "poses", "batched (poses/s)", "one by one (poses/s)", "speed-up"],
                     rows), ""]

    d = hc.designs.load("jelenkovic2004-table1")
    rng = np.random.default_rng(0)
    N = 100_000
    p = d.nominal_pose()[0] + rng.normal(size=(N, 3)) * 4
    R = hc.exp_so3(rng.normal(size=(N, 3)) * 0.1)
    reps = []
    for _ in range(5):
        t0 = time.perf_counter()
        ik = d.inverse_kinematics(p, R)
        reps.append(time.perf_counter() - t0)
    t_ik = float(np.median(reps))
    k = 2000
    t0 = time.perf_counter()
    for i in range(k):
        d.inverse_kinematics(p[i], R[i])
    t_loop = (time.perf_counter() - t0) / k
    ok = ik.reachable
    q = ik.actuators[ok][:10000]
    t0 = time.perf_counter()
    fk = d.forward_kinematics(q)
    t_fk = time.perf_counter() - t0
    out += ["## Kinematics (Table 1 design)", "",
            md_table(["what", "time", "baseline", "ratio"], [
                [f"IK of {N:,} poses, batched", f"{t_ik * 1e3:.0f} ms",
                 f"{t_loop * N:.1f} s as a Python loop (extrapolated from {k:,})",
                 f"{t_loop * N / t_ik:.0f}×"],
                [f"FK (Newton) of {q.shape[0]:,} poses from the nominal pose",
                 f"{t_fk * 1e3:.0f} ms", f"{fk.converged.mean():.1%} converged, median "
                 f"{np.median(fk.iterations):.0f} iterations", ""],
            ]), ""]
    out += workspace_section(args.quick)
    out += end_to_end_section(args.quick)
    write(args.out / "results.md", "\n".join(out))


def workspace_section(quick):
    """Workspace of Table 1 at spacing 1 with the default orientation set, against a plain loop
    over the orientations that tests every grid point of the same box at every orientation."""
    from hexcert.rotations import cone_orientations, tilt_azimuth
    from hexcert.workspace import WorkspaceOptions, pose_flags, workspace

    d = hc.designs.load("jelenkovic2004-table1")
    h = 2.0 if quick else 1.0
    reps = []
    for _ in range(3):
        t0 = time.perf_counter()
        ws = workspace(d, h, 20.0)
        reps.append(time.perf_counter() - t0)
    t_ws = float(np.median(reps))
    lo, hi = ws.box
    axes = [np.arange(lo[i], hi[i] + h / 2, h) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    t0 = time.perf_counter()
    keep = np.ones(pts.shape[0], dtype=bool)
    for tilt, az in cone_orientations(20.0):
        R = tilt_azimuth(tilt, az)
        for a in range(0, pts.shape[0], 400_000):
            keep[a:a + 400_000] &= pose_flags(d, pts[a:a + 400_000], R, WorkspaceOptions()) == 0
    t_loop = time.perf_counter() - t0
    assert keep.sum() == ws.points.shape[0]
    return ["## Workspace (Table 1 design, cone 20°, 17 orientations)", "",
            md_table(["spacing", "grid points in the box", "workspace points", "volume",
                      "hexcert (s)", "plain loop over orientations (s)", "ratio"],
                     [[h, f"{ws.grid_points:,}", f"{ws.points.shape[0]:,}", f"{ws.volume:g}",
                       f"{t_ws:.2f}", f"{t_loop:.2f}", f"{t_loop / t_ws:.1f}×"]]), "",
            "hexcert finds the box with a coarse pass, tests the cone's boundary orientations "
            "first and each further orientation only on the points still alive. The plain loop "
            "tests all orientations on every point of the same (already tight) box and gives "
            "the same points.", ""]


def end_to_end_section(quick):
    """The main job from the command line, and where its time goes."""
    import json
    import subprocess
    import tempfile

    h = "4" if quick else "2"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "t.parquet"
        cmd = [sys.executable, "-m", "hexcert.cli", "certify", "jelenkovic2004-table1",
               "--tolerance", "0.01", "--spacing", h, "--out", str(out), "--quiet"]
        reps, metas = [], []
        for jobs in ("1", "2"):
            ts = []
            for _ in range(1 if quick else 3):
                t0 = time.perf_counter()
                subprocess.run(cmd + ["--jobs", jobs], check=True, capture_output=True)
                ts.append(time.perf_counter() - t0)
                metas.append(json.loads(Path(str(out) + ".json").read_text()))
            reps.append(float(np.median(ts)))
        tm = metas[0]["timings"]
    d = hc.designs.load("jelenkovic2004-table1")
    p, R = poses(d, 200, seed=3)
    t_single = median_time(lambda i: hc.certify(hc.error_problem(d, p[i], R[i], TOL)),
                           range(200))
    rest = reps[0] - tm["workspace"] - tm["bounds"] - tm["io"]
    return ["## The main job end to end", "",
            f"`hexcert certify jelenkovic2004-table1 --tolerance 0.01 --spacing {h} --out "
            f"t.parquet` ({tm['poses']:,} poses), wall time of the whole command:", "",
            md_table(["--jobs", "wall time (s)"], [["1", f"{reps[0]:.2f}"],
                                                   ["2", f"{reps[1]:.2f}"]]), "",
            "Where the time goes (--jobs 1): " + ", ".join([
                f"workspace {tm['workspace']:.2f} s", f"bounds {tm['bounds']:.2f} s",
                f"I/O {tm['io']:.2f} s", f"start-up and imports {rest:.2f} s"]) +
            f". Certifying the same poses one by one would take about "
            f"{t_single * tm['poses']:.0f} s ({t_single * tm['poses'] / reps[0]:.0f}× the "
            "command).", ""]


if __name__ == "__main__":
    main()

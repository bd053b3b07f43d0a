"""Benchmarks of the bounds and the kinematics, each against a baseline in the same run.

    python studies/performance/run.py [--quick] [--out DIR] [--only SECTION]

Writes ``results.md``; ``--only SECTION`` runs one section of :data:`SECTIONS` alone and writes
``results-SECTION.md``. Times are medians over repeats on this machine (2 cores, noisy):
read the ratios, not the digits.
"""

from __future__ import annotations

import sys
import time
from functools import partial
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
    out += exact_pipeline_section(args.quick)
    out += relaxation_section(args.quick)
    out += main_job_section(args.quick)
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


# --- The exact pipeline before it was sped up, kept as the baseline of the pipeline sections ---

def _inverse_jacobian_previous(J):
    """``np.linalg.cond`` (an SVD) on a masked copy, then ``np.linalg.inv`` on another."""
    from hexcert.kinematics import SINGULAR_COND

    finite = np.isfinite(J).all(axis=(1, 2))
    cond = np.full(J.shape[0], np.inf)
    if finite.any():
        cond[finite] = np.linalg.cond(J[finite])
    singular = ~(cond < SINGULAR_COND)
    Jinv = np.full(J.shape, np.nan)
    if (~singular).any():
        Jinv[~singular] = np.linalg.inv(J[~singular])
    return Jinv, cond, singular


def _loop_matrix_previous(design, w, R):
    """A Python loop over the 60-78 columns."""
    from hexcert.geometry import in_platform_frame

    wh = in_platform_frame(R, w)
    sources = design.error_sources
    coef = {rule.name: rule.coefficient(design, w, wh) for rule in {s.kind.rule for s in sources}}
    K = np.zeros((w.shape[0], 6, len(sources)))
    for col, s in enumerate(sources):
        c = coef[s.kind.rule.name]
        for i in s.struts:
            K[:, i, col] = c[:, i] if s.axis < 0 else c[:, i, s.axis]
    return K


def _solve_error_previous(J, Jinv, K, t, rows):
    eps = np.finfo(float).eps
    gamma = 8 * J.shape[-1] * eps
    E = J @ Jinv - np.eye(J.shape[-1])
    e = np.linalg.norm(E, axis=(1, 2)) + gamma * np.linalg.norm(np.abs(J) @ np.abs(Jinv),
                                                                axis=(1, 2))
    nJi = np.linalg.norm(Jinv, axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(e < 0.5, nJi * e / (1 - e), np.inf)
    T = np.einsum("nik,k->ni", np.abs(K), t)
    rounding = gamma * np.linalg.norm(np.einsum("nri,ni->nr", np.abs(Jinv[:, rows]), T), axis=1)
    return (delta * np.linalg.norm(T, axis=1) + rounding) * (1 + gamma)


def _merge_previous(Gh, parallel_rtol=1e-10):
    """Every pair of columns tested on the whole batch (a Python double loop)."""
    from hexcert.bounds.presolve import BatchReduction

    N, r, m = Gh.shape
    norms = np.linalg.norm(Gh, axis=1)
    U = Gh / np.where(norms > 0, norms, 1.0)[:, None, :]
    group = np.full(m, -1)
    refs = []
    for j in range(m):
        for k, i in enumerate(refs):
            alpha = np.einsum("nr,nr->n", U[:, :, i], Gh[:, :, j])
            resid = np.linalg.norm(Gh[:, :, j] - alpha[:, None] * U[:, :, i], axis=1)
            if np.all((resid <= parallel_rtol * norms[:, j]) & (norms[:, i] > 0)):
                group[j] = k
                break
        else:
            group[j] = len(refs)
            refs.append(j)
    out = np.zeros((N, r, len(refs)))
    sign = np.ones((N, m))
    widening = np.zeros(N)
    for j in range(m):
        i = refs[group[j]]
        alpha = np.einsum("nr,nr->n", U[:, :, i], Gh[:, :, j])
        widening += np.linalg.norm(Gh[:, :, j] - alpha[:, None] * U[:, :, i], axis=1)
        sign[:, j] = np.where(alpha >= 0, 1.0, -1.0)
        out[:, :, group[j]] += np.abs(alpha)[:, None] * U[:, :, i]
    return BatchReduction(out, group, sign, widening)


def certify_poses_previous(design, positions, rotations, tolerances, target="position",
                           method="auto"):
    """``certify_poses`` as it was: the functions above, masked copies of K for the witness's
    value, a full argsort for the top contributors. Same results, for the timing baseline."""
    from dataclasses import replace

    from hexcert._checks import as_poses
    from hexcert.bounds.core import CertifyOptions, Widening, solve, status_of
    from hexcert.errors import check_target, reduced_from_legs, source_widths
    from hexcert.kinematics import legs
    from hexcert.sources import merged_layout

    rows = check_target(target)
    p, R, _ = as_poses(positions, rotations)
    opts = CertifyOptions()
    labels = tuple(s.label for s in design.error_sources)
    N, n = p.shape[0], len(labels)
    lower, upper = np.zeros(N), np.full(N, np.inf)
    status = np.full(N, "singular", dtype=object)
    path = np.full(N, "exact-enumeration", dtype=object)
    cond, witness = np.full(N, np.inf), np.zeros((N, n))
    top = np.full((N, 3), "", dtype=object)
    lab = np.array(labels, dtype=object)
    for a in range(0, N, 4096):
        sl = slice(a, a + 4096)
        lg = legs(design, p[sl], R[sl])
        inv = _inverse_jacobian_previous(lg.J)
        red = reduced_from_legs(design, lg, R[sl], inv, tolerances, rows)
        K = _loop_matrix_previous(design, lg.w, R[sl])
        t_src = source_widths(design, tolerances)
        red = replace(red, merged=merged_layout(design).merged, K=K, Jinv_rows=inv[0][:, rows],
                      t_sources=t_src,
                      model_error=_solve_error_previous(lg.J, inv[0], K, t_src, rows))
        idx = np.arange(N)[sl]
        cond[sl] = red.cond
        status[idx[red.unassembled]] = "unreachable"
        ok = ~red.singular
        if not ok.any():
            continue
        merged = _merge_previous(red.G[ok] * red.t[ok][:, None, :])
        planes = [g for g in merged.merged_groups(red.planes) if len(g) > 2]
        bound = solve(merged.Gh, method, opts, planes)
        x = red.expand(merged.expand(bound.sigma), ok)
        value, contributions = red.value(x, ok)
        widening = Widening(merge=merged.widening, model=red.model_error[ok])
        lo, up = widening.lower(value), widening.upper(bound.upper)
        idx = idx[ok]
        lower[idx], upper[idx], witness[idx] = lo, up, x
        status[idx] = status_of(lo, up, bound.certified, opts.exact_rtol)
        path[idx] = bound.path
        order = np.argsort(-contributions, axis=1)[:, :3]
        sign = np.where(np.take_along_axis(x, order, axis=1) >= 0, "+", "-").astype(object)
        top[idx] = sign + lab[order]
    return lower, upper, status, witness, top


def map_poses(name, spacing, n=None):
    """The poses of the design's workspace map (cone 20°), the first ``n`` of them."""
    d = hc.designs.load(name)
    p, R, _, _ = hc.workspace(d, spacing, 20.0).poses()
    return d, p[:n], R[:n]


def _alternating(fns, reps, clock=time.perf_counter):
    """Median seconds of each function, run in turn ``reps`` times (so that the load of the
    shared machine falls on all of them alike), by ``clock``."""
    return [t[0] for t in _alternating_clocks(fns, reps, (clock,))]


def _alternating_clocks(fns, reps, clocks=(time.perf_counter, time.process_time)):
    """:func:`_alternating` read on several clocks at once: for each function, the median of
    each clock (wall time, and this process's CPU time, which other work on the machine
    inflates far less)."""
    ts = [[[] for _ in clocks] for _ in fns]
    for _ in range(reps):
        for k, fn in enumerate(fns):
            t0 = [c() for c in clocks]
            fn()
            for c, (clock, start) in enumerate(zip(clocks, t0)):
                ts[k][c].append(clock() - start)
    return [tuple(float(np.median(t)) for t in per) for per in ts]


def _check_same(d, p, R, target):
    """The new pipeline gives the previous one's results (before timing them): bounds to
    1e-15 relative (the core now moves every upper bound up one float, ``cover_underflow``,
    which the previous implementation did not), statuses and witnesses exactly."""
    pc = certify_poses(d, p, R, TOL, target)
    lo, up, status, witness, top = certify_poses_previous(d, p, R, TOL, target)
    assert np.all(np.abs(pc.lower - lo) <= 1e-15 * np.abs(lo))
    assert np.all(np.abs(pc.upper - up) <= 1e-15 * np.abs(up))
    assert (pc.status == status).all() and np.array_equal(pc.witness, witness)


def exact_pipeline_section(quick):
    """``certify_poses`` (method auto, the exact path) on workspace-map poses, against the
    previous implementation in the same run: the Table 1 map at spacing 2 (Gough-Stewart,
    enumeration of 32 corners), and 5,000 poses of each built-in's map (Table 1 and Table 3 at
    spacing 2, the 6-3 map at spacing 0.5: zonotope), the measure of the issue's targets."""
    h = 4.0 if quick else 2.0
    cases = [(name, spacing, n, target)
             for name, spacing, n in (("jelenkovic2004-table1", h, None),
                                      ("jelenkovic2004-table1", h, 5000),
                                      ("jelenkovic2004-table3", h, 5000),
                                      ("wang-xu-6-3", 0.5, 5000))
             for target in ("position", "orientation")]
    rows = []
    reps = 3 if quick else 7
    for name, h, n, target in cases:
        d, p, R = map_poses(name, h, n)
        _check_same(d, p, R, target)
        (t_new, c_new), (t_old, c_old) = _alternating_clocks(
            [partial(certify_poses, d, p, R, TOL, target),
             partial(certify_poses_previous, d, p, R, TOL, target)], reps)
        k = p.shape[0]
        rows.append([name, f"{h:g}", target, f"{k:,}", f"{k / t_old:,.0f}", f"{k / t_new:,.0f}",
                     f"{t_old / t_new:.2f}×", f"{k / c_old:,.0f}", f"{k / c_new:,.0f}",
                     f"{c_old / c_new:.2f}×"])
        print(rows[-1], file=sys.stderr)
    return ["## Exact pipeline on workspace-map poses", "",
            "`certify_poses(design, p, R, Tolerances.uniform(0.01))`, method auto, on the poses of "
            "the workspace map (cone 20°), witnesses re-evaluated with every source and the model "
            "error pad included. Baseline: the previous implementation (`certify_poses_previous` "
            "in this script: masked copies of K, `np.linalg.cond` on a copy, the loop matrix "
            "column by column, the merge testing every pair of columns on the whole batch, a "
            "full argsort), checked to give the same bounds, statuses and witnesses before it "
            f"is timed. Medians of {reps} runs taken in turn, in wall time and in this process's "
            "CPU time (poses per CPU second: other work sharing the two cores slows the wall "
            "clock far more).", "",
            md_table(["design", "spacing", "target", "poses", "previous (poses/s)",
                      "now (poses/s)", "ratio", "previous (poses/CPU s)", "now (poses/CPU s)",
                      "ratio (CPU)"], rows), ""]


def relaxation_section(quick):
    """``method="relaxation"`` batched over map poses (numpy interior-point SDP bound and the
    batched corner search) against cvxpy + Clarabel pose by pose."""
    rows = []
    n_batch, n_single = (500, 40) if quick else (3000, 200)
    for name, h in (("wang-xu-6-3", 0.5), ("jelenkovic2004-table1", 2.0)):
        d, p, R = map_poses(name, h)
        step = max(1, p.shape[0] // n_batch)
        pb, Rb = p[::step][:n_batch], R[::step][:n_batch]
        for target in ("position", "orientation"):
            certify_poses(d, pb[:50], Rb[:50], TOL, target, method="relaxation")
            t_batch = _alternating([partial(certify_poses, d, pb, Rb, TOL, target,
                                            method="relaxation")], 3)[0]
            ps, Rs = pb[:n_single], Rb[:n_single]
            hc.certify(hc.error_problem(d, ps[0], Rs[0], TOL, target), "relaxation")
            t0 = time.perf_counter()
            for i in range(ps.shape[0]):
                hc.certify(hc.error_problem(d, ps[i], Rs[i], TOL, target), "relaxation")
            t_single = (time.perf_counter() - t0) / ps.shape[0]
            rate = pb.shape[0] / t_batch
            rows.append([name, target, f"{pb.shape[0]:,}", f"{rate:,.0f}", ps.shape[0],
                         f"{1 / t_single:,.0f}", f"{rate * t_single:.0f}×"])
            print(rows[-1], file=sys.stderr)
    return ["## Relaxation path, batched over map poses", "",
            "`certify_poses(..., method=\"relaxation\")` on poses spread over the workspace map "
            "(6-3 at spacing 0.5, Table 1 at spacing 2), against `certify(error_problem(...), "
            "\"relaxation\")` pose by pose (cvxpy + Clarabel).", "",
            md_table(["design", "target", "poses (batched)", "batched (poses/s)",
                      "poses (one by one)", "one by one (poses/s)", "ratio"], rows), ""]


def main_job_section(quick):
    """The main job at spacing 1 from the command line, --jobs 1 and --jobs 2 taken in turn."""
    import json
    import subprocess
    import tempfile

    h = "2" if quick else "1"
    reps = 1 if quick else 3
    ts = {"1": [], "2": []}
    meta = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(reps):
            for jobs in ("1", "2"):
                out = Path(tmp) / f"t{jobs}.parquet"
                cmd = [sys.executable, "-m", "hexcert.cli", "certify", "jelenkovic2004-table1",
                       "--tolerance", "0.01", "--spacing", h, "--out", str(out), "--quiet",
                       "--jobs", jobs]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                ts[jobs].append(time.perf_counter() - t0)
                meta[jobs] = json.loads(Path(str(out) + ".json").read_text())["timings"]
        import pandas as pd

        same = pd.read_parquet(Path(tmp) / "t1.parquet").equals(
            pd.read_parquet(Path(tmp) / "t2.parquet"))
    med = {j: float(np.median(v)) for j, v in ts.items()}
    rows = [[j, f"{med[j]:.2f}", f"{min(ts[j]):.2f}", f"{meta[j]['workspace']:.2f}",
             f"{meta[j]['bounds']:.2f}", f"{meta[j]['io']:.2f}"] for j in ("1", "2")]
    print(rows, file=sys.stderr)
    return ["## The main job at spacing 1, --jobs 1 and --jobs 2", "",
            f"`hexcert certify jelenkovic2004-table1 --tolerance 0.01 --spacing {h} --out "
            f"t.parquet --jobs N` ({meta['1']['poses']:,} poses), wall time of the whole command, "
            f"median of {reps} runs taken in turn; the two tables are "
            f"{'identical' if same else 'DIFFERENT'}. With --jobs 2 the workers start while "
            "the workspace is computed, get the design once, and are sent the poses of each "
            "chunk. Finished chunks are written to the run store by a writer thread while the "
            "next ones are certified, so `I/O` (the writer's time) overlaps `bounds`.", "",
            md_table(["--jobs", "wall time (s), median", "best", "workspace (s, last run)",
                      "bounds (s, last run)", "I/O (s, last run)"], rows), "",
            f"--jobs 2 against --jobs 1: {med['1'] / med['2']:.2f}×.", ""]


def nonlinear_section(quick):
    """The main job's map (Table 1, spacing 2, 17 orientations) for the real robot against the
    first-order map, end to end through ``certify_workspace``, taken in turn."""
    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances.uniform(0.01)
    h = 4.0 if quick else 2.0
    reps = 1 if quick else 7    # the ratio sits at the target: more runs, a steadier median
    tables = {}

    def run(model):
        def go():
            tables[model] = hc.certify_workspace(d, tol, spacing=h, model=model)
        return go

    t_fo, t_nl = _alternating([run("first-order"), run("nonlinear")], reps)
    nl_table = tables["nonlinear"]
    proved = np.isfinite(nl_table["upper"])
    ratio = (nl_table["upper"] / nl_table["upper_first_order"])[proved]
    poses = len(nl_table)
    print(t_fo, t_nl, file=sys.stderr)
    # beyond the paper's tolerance the sharper existence test of docs/nonlinear.md §4a runs:
    # one run each, wall time (CPU time would count the first-order map's idle BLAS thread,
    # which spins on the second core: twice its wall time)
    rows = []
    for frac in (3.5e-3, 1e-2):
        t = hc.Tolerances.uniform(frac * d.size)
        c_fo, c_nl = _alternating(
            [lambda t=t: hc.certify_workspace(d, t, spacing=h),
             lambda t=t: tables.__setitem__("large", hc.certify_workspace(
                 d, t, spacing=h, model="nonlinear"))], 1)
        big = tables["large"]
        ok = np.isfinite(big["upper"])
        gap = ((big["upper"] - big["lower"]) / big["upper"])[ok]
        rows.append([f"{frac:g} (±{frac * d.size:g})", f"{c_fo:.2f}", f"{c_nl:.1f}",
                     f"{c_nl / c_fo:.0f}×", f"{ok.mean():.0%}",
                     f"{np.median(gap):.1%}" if ok.any() else "–"])
    return ["## The map for the real robot (`model=\"nonlinear\"`)", "",
            f"`certify_workspace(jelenkovic2004-table1, ±0.01, spacing={h:g})` ({poses:,} poses, "
            f"17 orientations), first-order and nonlinear taken in turn, median of {reps}.", "",
            md_table(["model", "time (s)", "poses/s"],
                     [["first-order", f"{t_fo:.2f}", f"{poses / t_fo:,.0f}"],
                      ["nonlinear", f"{t_nl:.2f}", f"{poses / t_nl:,.0f}"]]), "",
            f"nonlinear against first-order: {t_nl / t_fo:.2f}× the time (the issue's target: "
            f"at most 3×). Proved at {proved.mean():.1%} of the poses; `upper / "
            f"upper_first_order` median {np.median(ratio):.4f}, max {ratio.max():.4f}.", "",
            "The same map at larger tolerances, where the sharper existence test (docs/"
            "nonlinear.md §4a) runs at the poses the first one leaves unproved (seconds, one "
            "run each):", "",
            md_table(["t/size", "first-order (s)", "nonlinear (s)", "ratio", "proved",
                      "median gap (proved)"], rows), ""]


def pose_boxes_section(quick):
    """The branch and bound over pose boxes (opt-in, docs/nonlinear.md §4b) on a coarser Table 1
    map at larger tolerances, against the nonlinear map without it in the same run."""
    from hexcert.pose_boxes import MAX_BOXES

    d = hc.designs.load("jelenkovic2004-table1")
    h = 16.0 if quick else 8.0
    rows = []
    for frac in (3.5e-3, 5e-3):
        t = hc.Tolerances.uniform(frac * d.size)
        out = {}
        c_plain, c_boxes = _alternating(
            [lambda t=t, out=out: out.__setitem__("plain", hc.certify_workspace(
                d, t, spacing=h, model="nonlinear")),
             lambda t=t, out=out: out.__setitem__("boxes", hc.certify_workspace(
                 d, t, spacing=h, model="nonlinear", pose_boxes=MAX_BOXES))], 1)
        cells = []
        for key in ("plain", "boxes"):
            tab = out[key]
            ok = np.isfinite(tab["upper"])
            gap = ((tab["upper"] - tab["lower"]) / tab["upper"])[ok]
            cells += [f"{ok.mean():.0%}", f"{np.median(gap):.1%}" if ok.any() else "–",
                      f"{tab['upper'][ok].max():.4g}" if ok.any() else "–"]
        rows.append([f"{frac:g} (±{frac * d.size:g})", f"{c_plain:.1f}", f"{c_boxes:.1f}",
                     f"{c_boxes / c_plain:.0f}×", *cells])
    poses = len(out["plain"])
    return ["## Boxes of the pose space (`pose_boxes`, opt-in)", "",
            f"`certify_workspace(jelenkovic2004-table1, spacing={h:g}, model=\"nonlinear\")` "
            f"({poses:,} poses) without and with `pose_boxes={MAX_BOXES:_}` (the branch and "
            "bound at the poses the enclosure leaves unproved or with a gap above 5 %), one "
            "run each, wall seconds; *worst*: the largest proved `upper` of the map (mm).", "",
            md_table(["t/size", "without (s)", "with boxes (s)", "ratio", "proved", "median gap",
                      "worst", "proved with boxes", "median gap with boxes",
                      "worst with boxes"], rows), ""]


SECTIONS = {"exact-pipeline": exact_pipeline_section, "relaxation": relaxation_section,
            "main-job": main_job_section, "workspace": workspace_section,
            "end-to-end": end_to_end_section, "nonlinear": nonlinear_section,
            "pose-boxes": pose_boxes_section}
"""Sections that ``--only`` runs alone."""


def _only():
    """``--only SECTION`` taken off the command line (``_common.parse_args`` knows no more)."""
    if "--only" not in sys.argv:
        return None
    k = sys.argv.index("--only")
    name = sys.argv[k + 1] if k + 1 < len(sys.argv) else ""
    del sys.argv[k:k + 2]
    if name not in SECTIONS:
        raise SystemExit(f"--only: expected one of {', '.join(SECTIONS)}, got {name!r}")
    return name


def run_only(name):
    args = parse_args(__doc__, Path(__file__).parent)
    text = ["# Performance: " + name, "",
            f"Produced by `{command_line('performance/run.py', args.quick)} --only {name}` on a "
            "2-core machine shared with other work; read the ratios.", ""]
    write(args.out / f"results-{name}.md", "\n".join(text + SECTIONS[name](args.quick)))


if __name__ == "__main__":
    only = _only()
    if only is None:
        main()
    else:
        run_only(only)

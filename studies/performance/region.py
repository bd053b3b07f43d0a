"""Benchmark of the continuous-workspace certificate (hexcert.certify_region) against the grid map.

    python studies/performance/region.py [--quick] [--out DIR] [--design NAME ...] [--jobs N]
    python studies/performance/region.py --speedup [--repeat K]

For each built-in at ±0.01, a 20° cone, first order: certify_region with the issue's targets
(``rel_gap`` 0.01, volume bracket 0.15) under a wall-clock budget (5 minutes for Table 1, 10
for Table 3 and the 6-3 design; a tenth with ``--quick``), the gaps it reached, its cells and
time, and the grid map (``certify_workspace`` with 17 tool axes at the main job's spacing 2,
0.2 for the 6-3 design) for the ratio of times. Each design's row is kept in
``region.json`` (``--design`` reruns some); ``region.md`` is written from all of them.
``--jobs`` (default 2, the machine's cores) is the backend of both (a local process pool).

``--speedup``: the Table 1 certificate with a fixed cell budget (the same rounds whatever the
backend) with ``jobs=1`` and ``jobs=2`` in turn, ``--repeat`` times each: the medians of the
wall times, their ratio, and a check that the two certificates are the same bit for bit.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import command_line, md_table, write  # noqa: E402, I001

import hexcert as hc  # noqa: E402

TOL = hc.Tolerances.uniform(0.01)
BUDGETS = {"jelenkovic2004-table1": 300.0, "jelenkovic2004-table3": 600.0, "wang-xu-6-3": 600.0}
GRID = {"jelenkovic2004-table1": 2.0, "jelenkovic2004-table3": 2.0, "wang-xu-6-3": 0.2}
MAX_COND = {"wang-xu-6-3": 100.0}
"""Conditioning limits (``WorkspaceOptions.max_cond``) of the designs whose workspace holds a
singular pose: without one their U is unbounded (``--no-max-cond`` runs them without)."""
SPEEDUP_CELLS = 1_000_000
"""Cell budget of the ``--speedup`` runs (both phases; half each)."""
HEADER = ["design", "jobs", "status", "L", "U", "(U−L)/U", "V_inside", "V_outside",
          "(V_out−V_in)/V_in", "cells", "time (reach + error)", "grid max", "grid volume",
          "grid map time", "time ratio"]


def run(name: str, scale: float, jobs: int, max_cond: float | None,
        model: str = "first-order") -> list:
    d = hc.designs.load(name)
    wo = hc.WorkspaceOptions(max_cond=max_cond)
    t0 = time.perf_counter()
    table = hc.certify_workspace(d, TOL, spacing=GRID[name], cone_deg=20.0, quiet=True,
                                 jobs=jobs, workspace_options=wo)
    t_grid = time.perf_counter() - t0
    opts = hc.RegionOptions(volume_gap=0.15, max_seconds=BUDGETS[name] * scale,
                            max_cells=10**9)
    t0 = time.perf_counter()
    r = hc.certify_region(d, TOL, cone_deg=20.0, rel_gap=0.01, options=opts, jobs=jobs,
                          workspace_options=wo, model=model)
    t_reg = time.perf_counter() - t0
    label = _label(name, max_cond, model)
    return [label, str(jobs), r.status, f"{r.lower:.5g}", f"{r.upper:.5g}", f"{100 * r.gap:.3g} %",
            f"{r.volume_inside:.5g}", f"{r.volume_outside:.5g}", f"{r.volume_gap:.3g}",
            f"{r.cells_evaluated:,}", f"{r.timings['reach']:.0f} + {r.timings['error']:.0f} s",
            f"{table['upper'].max():.5g}", f"{table.attrs['volume']:.5g}",
            f"{t_grid:.1f} s (spacing {GRID[name]:g})", f"{t_reg / t_grid:.0f}×"]


def _label(name: str, max_cond: float | None, model: str) -> str:
    """A row's name: the design, its conditioning limit, the real robot."""
    label = name if max_cond is None else f"{name}, max_cond {max_cond:g}"
    return label if model == "first-order" else f"{label}, real robot"


def _row(row: list) -> list:
    """A row of the table; rows of the run before ``jobs`` was a column ran in one process."""
    return row if len(row) == len(HEADER) else [row[0], "1 (earlier run)", *row[1:]]


def speedup(repeat: int) -> dict:
    """Table 1 with a fixed cell budget on ``jobs=1`` and ``jobs=2`` in turn."""
    d = hc.designs.load("jelenkovic2004-table1")
    opts = hc.RegionOptions(volume_gap=0.15, max_cells=SPEEDUP_CELLS)
    times: dict = {1: [], 2: []}
    phases: dict = {1: [], 2: []}
    first: dict = {}
    for _ in range(repeat):
        for jobs in (1, 2):
            t0 = time.perf_counter()
            r = hc.certify_region(d, TOL, cone_deg=20.0, rel_gap=0.01, options=opts, jobs=jobs)
            times[jobs].append(time.perf_counter() - t0)
            phases[jobs].append((r.timings["reach"], r.timings["error"]))
            key = (r.lower, r.upper, r.volume_inside, r.volume_outside, r.cells_evaluated,
                   int((r.cells.status == "inside").sum()))
            first.setdefault(jobs, key)
            assert key == first[jobs] == first.get(1, key), "the backends disagree"
            print(jobs, f"{times[jobs][-1]:.1f} s", key, file=sys.stderr, flush=True)
    med = {j: statistics.median(times[j]) for j in times}
    med_r = {j: statistics.median(p[0] for p in phases[j]) for j in phases}
    med_e = {j: statistics.median(p[1] for p in phases[j]) for j in phases}
    def keyed(x):
        return {str(j): v for j, v in x.items()}
    return {"cells": SPEEDUP_CELLS, "repeat": repeat, "times": keyed(times),
            "median": keyed(med), "median_reach": keyed(med_r), "median_error": keyed(med_e),
            "ratio": med[1] / med[2], "ratio_reach": med_r[1] / med_r[2],
            "ratio_error": med_e[1] / med_e[2], "certificate": list(first[1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a tenth of the budgets")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    ap.add_argument("--design", action="append", choices=list(BUDGETS),
                    help="rerun only these designs (default: all)")
    ap.add_argument("--jobs", type=int, default=2, help="local worker processes (default 2)")
    ap.add_argument("--no-max-cond", action="store_true",
                    help="run the designs of MAX_COND without their conditioning limit")
    ap.add_argument("--model", choices=["first-order", "nonlinear"], default="first-order",
                    help="the real robot (nonlinear) instead of the first-order model")
    ap.add_argument("--speedup", action="store_true",
                    help="only the jobs=2 / jobs=1 ratio on Table 1 (fixed cell budget)")
    ap.add_argument("--repeat", type=int, default=3, help="--speedup: runs of each (default 3)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scale = 0.1 if args.quick else 1.0
    stem = "region-quick" if args.quick else "region"
    store = args.out / f"{stem}.json"
    rows = json.loads(store.read_text()) if store.exists() else {}
    if args.speedup:
        rows["speedup"] = speedup(args.repeat)
        store.write_text(json.dumps(rows, indent=1))
    else:
        for name in args.design or list(BUDGETS):
            mc = None if args.no_max_cond else MAX_COND.get(name)
            key = _label(name, mc, args.model)
            rows[key] = run(name, scale, args.jobs, mc, args.model)
            print(rows[key], file=sys.stderr, flush=True)
            store.write_text(json.dumps(rows, indent=1))
    sp = rows.get("speedup")
    sp_text = "" if sp is None else f"""
## Speed-up of the backends

Table 1 with a fixed budget of {sp['cells']:,} cells (the same rounds on every backend; the
two certificates were checked equal), `jobs=1` and `jobs=2` in turn, {sp['repeat']} runs
each (`python studies/performance/region.py --speedup`): medians {sp['median']['1']:.1f} s
(jobs=1) and {sp['median']['2']:.1f} s (jobs=2), **{sp['ratio']:.2f}×**; reachability
{sp['median_reach']['1']:.1f} / {sp['median_reach']['2']:.1f} s ({sp['ratio_reach']:.2f}×),
error {sp['median_error']['1']:.1f} / {sp['median_error']['2']:.1f} s
({sp['ratio_error']:.2f}×). All runs (s): jobs=1 {', '.join(f'{t:.1f}' for t in sp['times']['1'])};
jobs=2 {', '.join(f'{t:.1f}' for t in sp['times']['2'])}.
"""
    text = f"""# Continuous workspace: certify_region against the grid map

Produced by `{command_line('performance/region.py', args.quick)}` (rows may come from
separate runs with `--design NAME`; `{stem}.json` keeps them) on this project's 2-core machine,
with other work sharing it: read the ratios. Tolerances ±0.01 (every source), 20° cone, first
order; requested `rel_gap` 0.01 and volume bracket 0.15, under a wall-clock budget of
{', '.join(f'{n} {s * scale:.0f} s' for n, s in BUDGETS.items())} (phase 1, reachability, may
use half of it; it looks at the clock between slices of a round, and what a round had not
evaluated when the half ran out stays undecided). `status = budget`: the
budget was spent first; the bounds shown hold, the gaps are what was reached. Lengths in each
design's units. `jobs`: the local worker processes of both the region and the grid map
(`--jobs`). A design named with `max_cond C` is certified over the poses with `cond(J) ≤ C`
only (`WorkspaceOptions.max_cond`, the grid map with the same limit): its workspace holds a
singular pose, where no finite U exists. U holds over the proved-inside cells only; a grid
maximum above it lies at grid nodes outside them (there, near the limit's surface, the
conditioning bound has not proved the cells inside). A row marked `real robot` certifies the
real robot (`--model nonlinear`, Theorem R of docs/continuous.md) instead of first order.

{md_table(HEADER, [_row(rows[k]) for k in rows if k != "speedup"])}
{sp_text}"""
    write(args.out / f"{stem}.md", text)


if __name__ == "__main__":
    main()

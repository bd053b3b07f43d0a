"""Benchmark: tolerance allocation on the main job's map (Table 1, spacing 2, cone 20°).

    python studies/performance/allocation.py

The limit is half the certified worst case at ±0.01; ``hexcert.allocate`` with equal weights
and with a weighted cost. Prints a Markdown table: wall time (and its parts), cutting-plane
rounds, cone constraints, re-certified worst case over the limit, cost against uniform scaling.
The promise: under 60 s on 2 shared cores.
"""

from __future__ import annotations

import time

import hexcert as hc

DESIGN, SPACING, CONE = "jelenkovic2004-table1", 2.0, 20.0
WEIGHTED = {"strut_length": 4.0, "base_joint": 1.0, "base_joint_centre": 2.0,
            "platform_joint": 1.0, "platform_joint_centre": 2.0}


def main() -> None:
    d = hc.designs.load(DESIGN)
    t0 = time.perf_counter()
    table = hc.certify_workspace(d, hc.Tolerances.uniform(0.01), SPACING, CONE)
    certify_s = time.perf_counter() - t0
    E = 0.5 * float(table["upper"].max())
    fields = [k.field for k in d.source_kinds]
    print("Produced by `python studies/performance/allocation.py > "
          "studies/performance/allocation.md` on a 2-core machine shared with other work.\n")
    print(f"{DESIGN}, spacing {SPACING:g}, cone {CONE:g}°: {len(table)} poses; worst case at "
          f"±0.01 {2 * E:.6g} (certify_workspace {certify_s:.1f} s); limit E = {E:.6g}\n")
    print("| cost | seconds | map | solve | screen | re-certify | rounds | cones | worst / E "
          "| cost | uniform's cost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for label, weights in (("equal", dict.fromkeys(fields, 1.0)), ("weighted", WEIGHTED)):
        t = time.perf_counter()
        a = hc.allocate(d, E, SPACING, CONE, cost=weights)
        wall = time.perf_counter() - t
        uniform = sum(w / 0.005 for w in weights.values())
        s = a.seconds
        print(f"| {label} | {wall:.1f} | {s['map']:.1f} | {s['solve']:.2f} | {s['screen']:.1f} "
              f"| {s['certify']:.1f} | {a.rounds} | {a.constraints} | {a.worst / E:.9f} "
              f"| {a.cost:.2f} | {uniform:.2f} |")
        assert wall < 60 and a.worst <= E and a.worst >= 0.99 * E and a.cost <= uniform


if __name__ == "__main__":
    main()

"""The built-in designs' maps against reference tables written before the certification core
was unified (``tests/data/map-*.csv``: small grids, both targets, uniform ±0.01).

Values agree to 5e-14 relative, or 16 cond(J) u where that is larger (the unified core adds
the widening parts in one order, uses one formula for a slider's coefficient where two stood
before, and computes ``Rᵀw`` and ``J⁻¹K`` by matmul rather than einsum: a few ulps of each
entry, which the orientation rows, whose terms cancel by a factor ~100, turn into up to 2e-14,
and an ill-conditioned J into cond(J) u, whose digits differ between numpy / OpenBLAS builds;
the bounds' own rounding pads are larger),
statuses and paths exactly. Witnesses and top contributors agree exactly, except where two
are tied to rounding: two corners of equal value (the 6-3 design's mirror-symmetric poses,
where the batched zonotope path may pick the other one) or two contributions of
mirror-symmetric struts; there either is right, and the test checks that the two values agree.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import hexcert as hc
from hexcert.rotations import tilt_azimuth

DATA = Path(__file__).parent / "data"
GRIDS = {"jelenkovic2004-table1": 10.0, "jelenkovic2004-table3": 10.0, "wang-xu-6-3": 1.5}
TOL = hc.Tolerances.uniform(0.01)


@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("name", sorted(GRIDS))
def test_map_matches_reference(name, target):
    ref = pd.read_csv(DATA / f"map-{name}-{target}.csv", keep_default_na=False)
    d = hc.designs.load(name)
    t = hc.certify_workspace(d, TOL, spacing=GRIDS[name], target=target)
    assert len(t) == len(ref)
    for col in ("x", "y", "z", "tilt_deg", "azimuth_deg", "spin_deg"):
        assert np.array_equal(t[col].to_numpy(), ref[col].to_numpy()), col
    # at ill-conditioned poses the entries of J⁻¹ carry cond(J) u of relative rounding, which
    # another numpy / OpenBLAS build moves (seen: 1.7 cond u at cond 1374 on the 6-3 map)
    rtol = np.maximum(5e-14, 16 * t["cond_J"].to_numpy() * np.finfo(float).eps)
    for col in ("lower", "upper"):
        a, b = t[col].to_numpy(), ref[col].to_numpy()
        assert np.all(np.abs(a - b) <= rtol * np.abs(b)), col
    for col in ("status", "method"):
        assert (t[col].to_numpy() == ref[col].to_numpy()).all(), col
    R = tilt_azimuth(*(np.radians(t[c].to_numpy()) for c in ("tilt_deg", "azimuth_deg",
                                                             "spin_deg")))
    pc = hc.certify_poses(d, t[["x", "y", "z"]].to_numpy(), R, TOL, target=target)
    signs = np.array(["".join("+" if v > 0 else "-" for v in w) for w in pc.witness])
    t_src = np.abs(pc.witness[0]) if len(pc.witness) else None
    same_witness = signs == ref["witness"].to_numpy()
    for i in np.flatnonzero(~same_witness):
        P = hc.error_problem(d, t[["x", "y", "z"]].to_numpy()[i], R[i], TOL, target)
        old = np.array([1.0 if c == "+" else -1.0 for c in ref["witness"][i]]) * t_src
        assert abs(P.value(pc.witness[i]) - P.value(old)) <= 1e-14 * P.value(old)
    differ = np.flatnonzero((t[["top1", "top2", "top3"]].to_numpy()
                             != ref[["top1", "top2", "top3"]].to_numpy()).any(axis=1)
                            & same_witness)
    for i in differ:  # only at ties: the contributions of both orders agree to rounding
        P = hc.error_problem(d, t[["x", "y", "z"]].to_numpy()[i], R[i], TOL, target)
        c = hc.Certificate(0.0, 0.0, pc.witness[i], "exact", "", P.n, P.n, 0.0)
        contrib = dict(zip(P.labels, c.contributions(P)))
        new = [contrib[s[1:]] for s in t.loc[i, ["top1", "top2", "top3"]]]
        old = [contrib[s[1:]] for s in ref.loc[i, ["top1", "top2", "top3"]]]
        assert np.allclose(new, old, rtol=1e-12, atol=0)

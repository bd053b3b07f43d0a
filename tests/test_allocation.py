"""Tolerance allocation: the certified worst case of the answer meets the limit, the cost beats
uniform scaling and a brute-force grid, and bad input gives one clear error each."""

import numpy as np
import pytest

import hexcert as hc
from hexcert.allocation import uniform_scale
from hexcert.cli import main
from hexcert.workspace import workspace

T1 = "jelenkovic2004-table1"
SPACING = 8.0


@pytest.fixture(scope="module")
def table1():
    return hc.designs.load(T1)


@pytest.fixture(scope="module")
def half_limit(table1):
    t = hc.certify_workspace(table1, hc.Tolerances.uniform(0.01), spacing=SPACING)
    return 0.5 * float(t["upper"].max())


def test_allocation_meets_the_limit_and_beats_uniform_scaling(table1, half_limit):
    E = half_limit
    cost = {"strut_length": 4.0, "base_joint": 1.0, "platform_joint": 2.0}
    a = hc.allocate(table1, E, spacing=SPACING, cost=cost)
    assert 0.99 * E <= a.worst <= E * (1 + 1e-12)  # re-certified, and the limit is active
    check = hc.certify_workspace(table1, a.tolerances, spacing=SPACING)
    assert check["upper"].max() == pytest.approx(a.worst, rel=1e-12)
    alpha, _ = uniform_scale(table1, E, hc.Tolerances.uniform(1.0), spacing=SPACING)
    c = np.array([a.weights[k] for k in a.free])
    uniform_cost = float(np.sum(c / alpha))
    assert a.cost <= uniform_cost
    assert a.cost == pytest.approx(sum(a.weights[k] / a.widths[k] for k in a.free))
    assert a.rounds >= 1 and a.constraints >= 1
    # the dearer field gets the looser tolerance
    assert a.widths["strut_length"] > a.widths["base_joint_centre"]


def test_scale_cost_is_the_largest_common_scale(table1, half_limit):
    a = hc.allocate(table1, half_limit, spacing=SPACING, cost="scale")
    alpha, _ = uniform_scale(table1, half_limit, hc.Tolerances.uniform(1.0), spacing=SPACING)
    widths = np.array([a.widths[k] for k in a.free])
    np.testing.assert_allclose(widths, alpha, rtol=1e-6)


def test_two_fields_against_a_brute_force_grid(table1, half_limit):
    """Two free fields (the others fixed at 0): the worst case is 1-homogeneous, so the feasible
    boundary along each direction of the (τ_q, τ_b) plane is ``E / W(direction)``."""
    E = half_limit
    zero = dict.fromkeys(["base_joint_centre", "platform_joint", "platform_joint_centre"], 0.0)
    weights = {"strut_length": 1.0, "base_joint": 3.0}
    a = hc.allocate(table1, E, spacing=SPACING, cost=weights, fixed=zero)
    ws = workspace(table1, SPACING, 20.0)
    p, R, _, _ = ws.poses()

    def cost_along(theta):
        tq, tb = np.cos(theta), np.sin(theta)
        W = hc.certify_poses(table1, p, R, hc.Tolerances(strut_length=tq, base_joint=tb)).upper.max()
        r = E / W
        return weights["strut_length"] / (r * tq) + weights["base_joint"] / (r * tb)

    grid = np.linspace(0.02, np.pi / 2 - 0.02, 25)
    costs = [cost_along(th) for th in grid]
    k = int(np.argmin(costs))
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)], 25)
    brute = min(min(costs), min(cost_along(th) for th in fine))
    assert a.cost <= brute * 1.01
    assert a.cost >= brute * (1 - 1e-3)  # brute-force points are feasible: nothing beats them
    assert a.widths["platform_joint"] == 0.0


def test_limits_and_fixed_fields_are_kept(table1, half_limit):
    a = hc.allocate(table1, half_limit, spacing=SPACING, fixed={"strut_length": 0.002},
                    limits={"base_joint": (0.004, 0.0045), "platform_joint": (None, 0.003)})
    assert a.widths["strut_length"] == pytest.approx(0.002)
    assert 0.004 * (1 - 1e-9) <= a.widths["base_joint"] <= 0.0045 * (1 + 1e-9)
    assert a.widths["platform_joint"] <= 0.003 * (1 + 1e-9)
    assert a.worst <= half_limit and "strut_length" not in a.free


def test_six_three_design():
    d = hc.designs.load("wang-xu-6-3")
    t = hc.certify_workspace(d, hc.Tolerances.uniform(0.001), spacing=1.0, cone_deg=10.0)
    E = 0.5 * float(t["upper"].max())
    a = hc.allocate(d, E, spacing=1.0, cone_deg=10.0)
    assert 0.99 * E <= a.worst <= E


def test_bad_input(table1, half_limit):
    E = half_limit
    with pytest.raises(ValueError, match="max_error: expected a positive"):
        hc.allocate(table1, 0.0, spacing=SPACING)
    with pytest.raises(ValueError, match="max_error: expected a positive"):
        hc.allocate(table1, -1.0, spacing=SPACING)
    with pytest.raises(ValueError, match=r"infeasible: strut_length fixed at ±1"):
        hc.allocate(table1, E, spacing=SPACING, fixed={"strut_length": 1.0})
    with pytest.raises(ValueError, match="unknown tolerance field 'strut'"):
        hc.allocate(table1, E, spacing=SPACING, cost={"strut": 1.0})
    with pytest.raises(ValueError, match="not an error source"):
        hc.allocate(table1, E, spacing=SPACING, cost={"slider": 1.0})
    with pytest.raises(ValueError, match="must be positive"):
        hc.allocate(table1, E, spacing=SPACING, cost={"base_joint": -2.0})
    with pytest.raises(ValueError, match="lower limit"):
        hc.allocate(table1, E, spacing=SPACING, limits={"base_joint": (0.01, 0.001)})


def test_cli_allocate(capsys, tmp_path, half_limit):
    cost = tmp_path / "cost.toml"
    cost.write_text("strut_length = 2.0\nbase_joint = 1\n")
    out = tmp_path / "tol.toml"
    code = main(["allocate", T1, "--max-error", f"{half_limit}", "--spacing", str(SPACING),
                 "--cost", str(cost), "--fix", "platform_joint_centre=0.001", "--out", str(out)])
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "rounds" in text and "re-certified worst case" in text and out.exists()
    code = main(["certify", T1, "--tolerances", str(out), "--spacing", str(SPACING),
                 "--out", str(tmp_path / "c.csv"), "--quiet", "--distribution", "uniform",
                 "--spec", "0.01"])
    text, err = capsys.readouterr()
    # --spec is the limit: the certified worst case fails it (exit 3), and the statistical
    # view gives the chance of exceeding it
    assert code == 3, err
    assert "statistical" in text and "budget" in text
    for content, message in (("strut = 1\n", "unknown field 'strut'"),
                             ("base_joint = -1\n", "must be positive")):
        cost.write_text(content)
        code = main(["allocate", T1, "--max-error", "0.1", "--spacing", str(SPACING),
                     "--cost", str(cost)])
        _, err = capsys.readouterr()
        assert code == 2 and message in err and err.count("\n") == 1
    code = main(["allocate", T1, "--max-error", "0", "--spacing", str(SPACING)])
    _, err = capsys.readouterr()
    assert code == 2 and "--max-error" in err
    code = main(["allocate", T1, "--max-error", "0.01", "--spacing", str(SPACING),
                 "--fix", "strut_length=1"])
    _, err = capsys.readouterr()
    assert code == 2 and "infeasible" in err and "strut_length" in err


def _uniform_cost(design, E, weights, free, **grid):
    alpha, _ = uniform_scale(design, E, hc.Tolerances.uniform(1.0), **grid)
    return float(sum(weights.get(k, 1.0) / alpha for k in free))


def test_cutting_planes_over_several_rounds(table1):
    """Seeded with the worst pose only and one cut a round, on a map whose worst pose moves
    once the dear strut lengths are loosened (orientation error, strut lengths 100 times the
    weight of the joints): every round adds only cones its answer violates, the rounds' costs
    are lower bounds that rise, and the answer is the one-round answer."""
    from hexcert.allocation import AllocationOptions

    t = hc.certify_workspace(table1, hc.Tolerances.uniform(0.01), spacing=SPACING,
                             target="orientation")
    E = 0.5 * float(t["upper"].max())
    cost = {"strut_length": 100.0}
    opts = AllocationOptions(initial_cuts=1, cuts_per_round=1)
    a = hc.allocate(table1, E, spacing=SPACING, target="orientation", cost=cost, options=opts)
    assert a.rounds >= 2 and len(a.history) == a.rounds and a.seed.size == 1
    assert a.constraints == a.seed.size + sum(r.added.size for r in a.history)
    seen = {(int(a.seed[0]), None)}
    for r in a.history[:-1]:
        assert r.violated >= 1 and 1 <= r.added.size <= opts.cuts_per_round
        assert (r.added_worst > E * (1 + opts.rtol)).all()  # only violated cones are added
        assert r.added_worst.max() == pytest.approx(r.worst)  # the most violated first
        for pose, sigma in zip(r.added, r.added_sigma):
            assert (int(pose), sigma.tobytes()) not in seen  # a new (pose, pattern) each time
            seen.add((int(pose), sigma.tobytes()))
    last = a.history[-1]
    assert last.violated == 0 and last.added.size == 0 and last.worst <= E * (1 + opts.rtol)
    bounds = [r.cost for r in a.history]
    assert all(b1 <= b2 * (1 + 1e-7) for b1, b2 in zip(bounds, bounds[1:]))  # more cones
    assert bounds[-1] <= a.cost * (1 + 1e-7)  # each round's optimum bounds the answer below
    assert 0.99 * E <= a.worst <= E * (1 + 1e-12)
    check = hc.certify_workspace(table1, a.tolerances, spacing=SPACING, target="orientation")
    assert check["upper"].max() == pytest.approx(a.worst, rel=1e-12)
    one = hc.allocate(table1, E, spacing=SPACING, target="orientation", cost=cost)
    assert one.rounds == 1
    assert a.cost <= one.cost * (1 + 1e-6)  # no worse than the one-round answer
    assert a.cost <= _uniform_cost(table1, E, cost, a.free, spacing=SPACING,
                                   target="orientation")


def test_guideway_design():
    """The guideway hexapod (fixed struts on sliding rails: a ``slider`` field, no base
    joint), on a coarse map: the limit is met and active, and the cost beats uniform
    scaling; the dear slider gets the loosest tolerance."""
    d = hc.designs.load("jelenkovic2004-table3")
    t = hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=10.0)
    E = 0.5 * float(t["upper"].max())
    cost = {"slider": 10.0}
    a = hc.allocate(d, E, spacing=10.0, cost=cost)
    assert "slider" in a.free and "base_joint" not in a.widths
    assert 0.99 * E <= a.worst <= E * (1 + 1e-12)
    check = hc.certify_workspace(d, a.tolerances, spacing=10.0)
    assert check["upper"].max() == pytest.approx(a.worst, rel=1e-12)
    assert a.cost <= _uniform_cost(d, E, cost, a.free, spacing=10.0)
    assert a.widths["slider"] == max(a.widths[k] for k in a.free)
    fixed = hc.allocate(d, E, spacing=10.0, cost=cost, fixed={"slider": 0.002})
    assert fixed.widths["slider"] == pytest.approx(0.002) and fixed.worst <= E

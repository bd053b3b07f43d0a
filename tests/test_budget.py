"""The tolerance budget: shares add up to the worst case, sensitivities are the derivatives."""

import numpy as np
import pytest

import hexcert as hc
from hexcert.budget import SHARE_COLUMNS, map_budget, pose_budget
from hexcert.errors import error_problem
from hexcert.sources import FIELDS

from .conftest import random_poses


def test_shares_add_up_to_the_worst_case_at_the_witness(design):
    p, R = random_poses(design, 40, np.random.default_rng(1))
    tol = hc.Tolerances(0.01, 0.02, 0.005, 0.01, 0.015, 0.002)
    pc = hc.certify_poses(design, p, R, tol)
    for by in ("field", "strut", "source"):
        b = pose_budget(design, p, R, tol, by=by, certificates=pc)
        np.testing.assert_allclose(b.contribution.sum(axis=1), b.worst, rtol=1e-12, atol=1e-15)
        # the witness's value is the certified lower bound (up to the model error)
        np.testing.assert_allclose(b.worst, pc.lower, rtol=1e-9)
        assert (b.contribution >= -1e-12).all()  # the maximising corner: no source works against
        np.testing.assert_allclose(b.share.sum(axis=1), 1.0, rtol=1e-12)


def test_budget_matches_a_single_problem_loop(design):
    p, R = random_poses(design, 5, np.random.default_rng(2))
    tol = hc.Tolerances.uniform(0.01)
    b = pose_budget(design, p, R, tol, by="source")
    for k in range(len(p)):
        prob = error_problem(design, p[k], R[k], tol)
        cert = hc.certify(prob, "exact")
        np.testing.assert_allclose(b.worst[k], cert.lower, rtol=1e-9)
        np.testing.assert_allclose(np.sort(b.contribution[k]), np.sort(cert.contributions(prob)),
                                   atol=1e-12)


def test_sensitivity_is_the_derivative_of_the_worst_case(design):
    p, R = random_poses(design, 3, np.random.default_rng(3))
    base = dict.fromkeys(FIELDS, 0.01)
    tol = hc.Tolerances(**base)
    b = pose_budget(design, p, R, tol)
    up0 = hc.certify_poses(design, p, R, tol).upper
    h = 1e-7
    for k, f in enumerate(FIELDS):
        if f not in {s.field for s in design.source_kinds}:
            continue
        up = hc.certify_poses(design, p, R, hc.Tolerances(**dict(base, **{f: 0.01 + h}))).upper
        np.testing.assert_allclose((up - up0) / h, b.sensitivity[:, k], rtol=1e-4, atol=1e-6)


def test_table1_worst_pose_budget_is_spread_over_the_joints():
    """Regression of the issue: ``top1`` names a strut length everywhere, yet the strut lengths
    carry about 14 % of the worst case and each joint field 21-22 %."""
    d = hc.designs.load("jelenkovic2004-table1")
    b = pose_budget(d, [0.0, 0.0, 35.0], np.eye(3), hc.Tolerances.uniform(0.01))
    share = dict(zip(b.groups, b.share[0]))
    assert share["strut_length"] < share["base_joint"] and share["slider"] == 0
    assert sum(share.values()) == pytest.approx(1.0)


def test_table_has_share_columns_and_map_budget():
    d = hc.designs.load("jelenkovic2004-table1")
    t = hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=8)
    assert all(c in t.columns for c in SHARE_COLUMNS)
    np.testing.assert_allclose(t[list(SHARE_COLUMNS)].sum(axis=1), 1.0, rtol=1e-10)
    mb = map_budget(t)
    assert "slider" not in mb.index and mb.loc["strut_length", "at_worst"] < 0.2
    bt = hc.budget_table(d, hc.Tolerances.uniform(0.01), t)
    assert bt["share"].sum() == pytest.approx(1.0)


def test_bad_grouping():
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(ValueError, match="by"):
        pose_budget(d, [0, 0, 35.0], np.eye(3), hc.Tolerances.uniform(0.01), by="kind")


@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("name", ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"])
def test_share_columns_from_the_certificates_equal_the_budget(name, target):
    # the table's share columns come from the contributions certify_poses already computed;
    # they must be the budget's shares, computed again from the witnesses
    from hexcert.budget import pose_budget, share_columns

    d = hc.designs.load(name)
    rng = np.random.default_rng(11)
    p, R = random_poses(d, 40, rng)
    tol = hc.Tolerances(strut_length=0.01, base_joint=0.02, slider=0.004,
                        platform_joint_centre=[0.01, 0.02, 0.005])
    pc = hc.certify_poses(d, p, R, tol, target=target)
    fast = share_columns(d, p, R, tol, target, pc)
    slow = pose_budget(d, p, R, tol, target, "field", pc).share
    for k, col in enumerate(fast):
        np.testing.assert_allclose(fast[col], slow[:, k], rtol=0, atol=1e-14)
    np.testing.assert_allclose(pc.field_contribution.sum(axis=1), pc.value, rtol=1e-13)


@pytest.mark.parametrize("name, position, target", [
    ("wang-xu-6-3", None, "position"),  # the 6-3 platform at its home pose
    ("jelenkovic2004-table1", [0.0, 0.0, 35.0], "orientation"),  # Table 1 on its axis
])
def test_sensitivity_at_a_tie_is_the_right_derivative(name, position, target):
    """At a symmetric pose two corners tie for the worst case: ``W`` has a kink, and the
    sensitivity is the one-sided derivative for a looser tolerance (``t + h``), the largest
    over the tied corners; the witness's own corner gives less for some struts."""
    from hexcert.bounds.problem import BoxQP
    from hexcert.budget import _group_of
    from hexcert.errors import source_widths

    d = hc.designs.load(name)
    p = d.home_position if position is None else np.array(position)
    tol = hc.Tolerances.uniform(0.01)
    prob = error_problem(d, p, np.eye(3), tol, target)
    np.testing.assert_array_equal(prob.t, source_widths(d, tol))  # the budget's source order
    W0 = hc.certify(prob, "exact").lower
    h = 1e-6
    kinks = 0
    for by in ("field", "strut"):
        b = pose_budget(d, p, np.eye(3), tol, target, by)
        assert b.tied[0] == 2
        _, group = _group_of(d, by)
        for k in range(len(b.groups)):
            mask = group == k
            if not mask.any():
                continue
            tau = prob.t[mask].max()
            step = h * np.where(mask, prob.t, 0.0)  # τ_k → τ_k (1 + h), ratios kept
            right = (hc.certify(BoxQP(prob.G, prob.t + step), "exact").lower - W0) / (h * tau)
            left = (W0 - hc.certify(BoxQP(prob.G, prob.t - step), "exact").lower) / (h * tau)
            np.testing.assert_allclose(b.sensitivity[0, k], right, rtol=1e-4)
            assert b.sensitivity[0, k] >= b.contribution[0, k] / tau * (1 - 1e-12)
            kinks += right > left * (1 + 1e-3)
    assert kinks >= 2  # a real tie: the one-sided derivatives differ for some struts


def test_without_enumeration_the_sensitivity_is_the_witness_subgradient(monkeypatch):
    from hexcert import budget

    d = hc.designs.load("wang-xu-6-3")
    t = hc.certify_workspace(d, hc.Tolerances.uniform(0.01), spacing=1.0, cone_deg=10.0)
    assert budget.budget_table(d, hc.Tolerances.uniform(0.01), t).attrs["tied"] >= 1
    monkeypatch.setattr(budget, "TIE_CORNERS", 0)
    b = pose_budget(d, d.home_position, np.eye(3), hc.Tolerances.uniform(0.01), by="strut")
    assert b.tied[0] == 0
    np.testing.assert_allclose(b.sensitivity[0], b.contribution[0] / 0.01, rtol=1e-12)
    bt = budget.budget_table(d, hc.Tolerances.uniform(0.01), t)
    assert bt.attrs["tied"] == 0 and "subgradient" in bt.attrs["sensitivity_note"]

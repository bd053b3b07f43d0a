import numpy as np
import pandas as pd
import pytest

import hexcert as hc
from hexcert import tables
from hexcert.testing import assert_certified, assert_error_below

TOL = hc.Tolerances.uniform(0.01)
D1 = hc.designs.load("jelenkovic2004-table1")


@pytest.fixture(scope="module")
def table():
    return hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0)


def test_columns_and_bounds(table):
    assert list(table.columns) == tables.COLUMNS
    assert len(table) == table["point"].nunique() * 17
    assert (table["lower"] <= table["upper"]).all()
    assert (table["status"] == "exact").all()
    assert (table["relative_gap"] < 1e-12).all()
    assert table["top1"].str.match(r"^[+-](dq|db|c|da|d)\[").all()


def test_rows_match_single_pose_certificates(table):
    for _, row in table.sample(8, random_state=0).iterrows():
        R = hc.rotations.tilt_azimuth(np.radians(row.tilt_deg), np.radians(row.azimuth_deg),
                                      np.radians(row.spin_deg))
        c = hc.certify(hc.error_problem(D1, [row.x, row.y, row.z], R, TOL))
        assert c.lower == pytest.approx(row.lower, rel=1e-12)
        assert c.upper == pytest.approx(row.upper, rel=1e-12)


def test_per_point_and_summary(table):
    pts = hc.per_point(table)
    assert len(pts) == table["point"].nunique()
    assert (pts["lower_mean"] <= pts["lower_max"]).all()
    s = hc.summarize(table)
    assert list(s.index) == ["lower", "upper"] and list(s.columns) == ["avg", "min", "max",
                                                                        "stdev"]
    assert s.loc["upper", "avg"] == pytest.approx(pts["upper_mean"].mean())
    assert s.loc["upper", "min"] <= s.loc["upper", "avg"] <= s.loc["upper", "max"]


def test_backends_give_identical_tables(table, monkeypatch):
    monkeypatch.setattr(tables, "CHUNK_ROWS", 500)
    one = hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0)
    pool = hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, jobs=2)
    pd.testing.assert_frame_equal(one, table)
    pd.testing.assert_frame_equal(pool, table)


def test_dask_local_cluster_gives_the_same_table(table, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(tables, "CHUNK_ROWS", 700)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        out = hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, scheduler=client)
    pd.testing.assert_frame_equal(out, table)


def test_resume_after_interruption_loses_nothing(table, monkeypatch, tmp_path):
    from ._workers import interrupt_on_call

    monkeypatch.setattr(tables, "CHUNK_ROWS", 400)
    chunk, calls = interrupt_on_call(4)
    monkeypatch.setattr(tables, "_chunk_table", chunk)
    parts = tmp_path / "parts"
    with pytest.raises(KeyboardInterrupt):
        hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, parts=parts)
    saved = sorted(parts.glob("chunk-*"))
    assert len(saved) == 3
    calls["off"], calls["n"] = True, 0
    n_chunks = -(-len(table) // 400)
    out = hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, parts=parts, resume=True)
    assert calls["n"] == n_chunks - 3  # finished chunks were not recomputed
    pd.testing.assert_frame_equal(out, table, check_dtype=False)


def test_killed_worker_loses_no_finished_chunk(table, monkeypatch, tmp_path):
    import multiprocessing
    from concurrent.futures.process import BrokenProcessPool

    if multiprocessing.get_start_method() != "fork":
        pytest.skip("the patched worker reaches the pool only with the fork start method")
    from ._workers import dying_chunk

    monkeypatch.setattr(tables, "CHUNK_ROWS", 400)
    flag = tmp_path / "kill"
    flag.write_text("")
    monkeypatch.setenv("HEXCERT_TEST_KILL_FLAG", str(flag))
    monkeypatch.setattr(tables, "_chunk_table", dying_chunk)
    parts = tmp_path / "parts"
    with pytest.raises(BrokenProcessPool):
        hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, parts=parts, jobs=2)
    kept = len(list(parts.glob("chunk-*")))
    assert kept >= 1  # chunks finished before the kill are on disk
    flag.unlink()
    out = hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, parts=parts, resume=True,
                               jobs=2)
    pd.testing.assert_frame_equal(out, table, check_dtype=False)


def test_resume_with_other_settings_is_refused(monkeypatch, tmp_path):
    monkeypatch.setattr(tables, "CHUNK_ROWS", 400)
    parts = tmp_path / "parts"
    hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=20.0, parts=parts)
    with pytest.raises(ValueError, match="different tolerances"):
        hc.certify_workspace(D1, hc.Tolerances.uniform(0.02), spacing=6.0, cone_deg=20.0,
                             parts=parts, resume=True)
    with pytest.raises(ValueError, match="different cone_deg"):
        hc.certify_workspace(D1, TOL, spacing=6.0, cone_deg=15.0, parts=parts, resume=True)


def test_compare_two_designs():
    df = hc.compare([D1, hc.designs.load("jelenkovic2004-table3")], TOL, spacing=8.0)
    assert df["design"].tolist() == ["jelenkovic2004-table1", "jelenkovic2004-table3"]
    assert (df["volume"] > 0).all() and (df["upper_avg"] > 0).all()
    assert (df["upper_worst"] >= df["upper_max"]).all()  # a pose's worst ≥ any point's mean


def test_orientation_and_relaxation_maps():
    t = hc.certify_workspace(D1, TOL, spacing=12.0, cone_deg=10.0, target="orientation",
                             method="relaxation")
    assert (t["method"] == "relaxation").all() and (t["lower"] <= t["upper"]).all()
    e = hc.certify_workspace(D1, TOL, spacing=12.0, cone_deg=10.0, target="orientation")
    assert (t["upper"] >= e["lower"] * (1 - 1e-12)).all()
    assert (t["lower"] <= e["upper"] * (1 + 1e-12)).all()


def test_assert_certified_and_error_below(table):
    assert_certified(table, max_relative_gap=1e-9)
    assert_error_below(table, 1.0)
    with pytest.raises(AssertionError, match=r"worst: point \d+ at \("):
        assert_error_below(table, 0.2)
    loose = table.copy()
    loose.loc[5, "relative_gap"] = 0.3
    with pytest.raises(AssertionError, match=r"1 of \d+ poses have a relative gap above"):
        assert_certified(loose, max_relative_gap=0.1)
    loose.loc[7, "status"] = "fallback"
    with pytest.raises(AssertionError, match="not certified"):
        assert_certified(loose)


def test_bad_run_input():
    with pytest.raises(TypeError, match="tolerances"):
        hc.certify_workspace(D1, 0.01)
    with pytest.raises(TypeError, match="target"):
        hc.certify_workspace(D1, TOL, target=3)
    with pytest.raises(ValueError, match="method"):
        hc.certify_workspace(D1, TOL, method="guess")
    with pytest.raises(ValueError, match="jobs"):
        hc.certify_workspace(D1, TOL, jobs=0)

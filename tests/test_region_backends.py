"""certify_region on the local process pool and on a Dask cluster: the same certificate as in
this process, and a worker that dies or a cluster without workers ends the run with a clear
error in bounded time (every cluster here listens on 127.0.0.1 only)."""

from __future__ import annotations

import multiprocessing
import time

import numpy as np
import pandas as pd
import pytest

import hexcert as hc
from hexcert import region as rg
from hexcert.exceptions import ClusterLostError
from hexcert.runs import DaskOptions

TOL = hc.Tolerances.uniform(0.01)
# a cell budget, not a time budget: the rounds, and so the cells, are the same on every run;
# small pieces so that every round is spread over the workers
OPTS = hc.RegionOptions(volume_gap=2.0, min_cell=4.0, max_cells=150_000, task_cells=700,
                        chunk=2000)


def same_certificate(a, b):
    """Every field of two certificates equal, bit for bit (timings aside)."""
    pd.testing.assert_frame_equal(a.cells, b.cells, check_exact=True)
    for f in ("lower", "upper", "volume_inside", "volume_outside", "status",
              "cells_evaluated", "singular_cells"):
        assert getattr(a, f) == getattr(b, f), f
    for f in ("worst_position", "worst_rotation", "witness"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@pytest.fixture(scope="module")
def here():
    d = hc.designs.load("jelenkovic2004-table1")
    r = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS)
    # both phases ran several rounds of several pieces, the centred form included
    assert r.timings["error"] > 0 and (r.cells.status == "inside").sum() > 10
    return d, r


def test_a_local_pool_gives_the_same_certificate(here):
    d, r = here
    same_certificate(hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS,
                                       jobs=2), r)


def test_a_dask_cluster_gives_the_same_certificate(here):
    distributed = pytest.importorskip("distributed")
    d, r = here
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        out = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS,
                                scheduler=client)
    same_certificate(out, r)


def test_a_dying_local_worker_ends_the_run_with_a_clear_error(monkeypatch):
    if multiprocessing.get_start_method() != "fork":
        pytest.skip("the patched task reaches the pool only with the fork start method")
    from ._workers import dying_region_task

    monkeypatch.setattr(rg, "_reach_task", dying_region_task)
    d = hc.designs.load("jelenkovic2004-table1")
    t0 = time.monotonic()
    with pytest.raises(ClusterLostError, match=r"local pool \(jobs=2\).*reachability phase"):
        hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.5, options=OPTS, jobs=2)
    assert time.monotonic() - t0 < 30


def test_a_cluster_without_workers_fails_after_the_worker_timeout():
    distributed = pytest.importorskip("distributed")
    d = hc.designs.load("jelenkovic2004-table1")
    timeout = 2.0
    with distributed.LocalCluster(n_workers=0, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        t0 = time.monotonic()
        with pytest.raises(ClusterLostError, match="no worker.*reachability phase"):
            hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.5, options=OPTS,
                              scheduler=client,
                              dask_options=DaskOptions(worker_timeout=timeout, poll=0.2))
        assert time.monotonic() - t0 < timeout + 15


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True, "2"])
def test_bad_jobs_are_refused_naming_the_field(jobs):
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(ValueError, match="jobs"):
        hc.certify_region(d, TOL, cone_deg=20, options=OPTS, jobs=jobs)


def test_a_bad_task_size_is_refused_naming_the_field():
    d = hc.designs.load("jelenkovic2004-table1")
    with pytest.raises(ValueError, match="task_cells"):
        hc.certify_region(d, TOL, options=hc.RegionOptions(task_cells=0))


def test_cli_continuous_with_jobs_gives_the_same_region(tmp_path, capsys):
    """``certify --continuous --jobs 2``: the region of the table is the one-process run's,
    and the output says where it ran."""
    from hexcert.cli import main
    from hexcert.store import read_table

    regions = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"r{jobs}.parquet"
        code = main(["certify", "jelenkovic2004-table1", "--tolerance", "0.01", "--spacing", "4",
                     "--out", str(out), "--continuous", "--rel-gap", "0.9", "--volume-gap", "3",
                     "--max-cells", "200000", "--quiet", "--jobs", jobs])
        text = capsys.readouterr().out
        assert code == 0
        assert ("2 worker processes" if jobs == "2" else "in this process") in text
        regions[jobs] = read_table(out).attrs["region"]
    for k in ("lower", "upper", "volume_inside", "volume_outside", "counts", "section",
              "cells_evaluated"):
        assert regions["1"][k] == regions["2"][k], k


def test_the_real_robot_region_is_the_same_on_a_local_pool():
    """``model="nonlinear"`` reaches the workers with every piece of the error phase."""
    d = hc.designs.load("jelenkovic2004-table1")
    one = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS, model="nonlinear")
    two = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS, model="nonlinear",
                            jobs=2)
    same_certificate(one, two)
    first = hc.certify_region(d, TOL, cone_deg=20, rel_gap=0.2, options=OPTS)
    assert one.model == "nonlinear" and one.upper != first.upper

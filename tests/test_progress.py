"""The progress bar: finer than a chunk in this process, and after ``--resume`` it starts at
the finished count with a rate of this run's work only."""

import numpy as np
import pandas as pd

import hexcert as hc
from hexcert import tables
from hexcert.runs import Progress
from hexcert.statistics import StatisticsOptions
from hexcert.workspace import workspace

from ._workers import interrupt_on_call


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_rate_and_time_left_count_only_this_runs_steps():
    clock = FakeClock()
    p = Progress(1000, "certify", quiet=True, initial=600, unit="pose", clock=clock)
    assert p.done == 600 and p.rate is None and p.eta is None  # nothing done in this run yet
    clock.now += 10.0
    p.update(200)
    assert p.done == 800
    assert p.rate == 20.0  # 200 poses in 10 s; the 600 kept ones are not this run's work
    assert p.eta == 10.0  # 200 left at 20 a second
    clock.now += 10.0
    p.update(200)
    assert p.rate == 20.0 and p.eta == 0.0


def test_the_bar_starts_at_the_kept_count(monkeypatch):
    import tqdm.auto

    made = {}

    class Bar:
        def __init__(self, **kw):
            made.update(kw, updates=[])

        def update(self, n):
            made["updates"].append(n)

        def close(self):
            made["closed"] = True

    monkeypatch.setattr(tqdm.auto, "tqdm", Bar)
    p = Progress(10, "certify", initial=4, unit="pose")
    p.update(6)
    assert made["initial"] == 4 and made["total"] == 10 and made["unit"] == "pose"
    assert made["updates"] == [6] and made["closed"]


class Recording(Progress):
    made: list = []

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        Recording.made.append(self)
        self.steps = []

    def update(self, n=1):
        self.steps.append(n)
        super().update(n)


def test_resume_starts_the_progress_at_the_finished_count(tmp_path, monkeypatch):
    d = hc.designs.load("jelenkovic2004-table1")
    tol = hc.Tolerances.uniform(0.01)
    monkeypatch.setattr(tables, "CHUNK_ROWS", 300)
    monkeypatch.setattr(tables, "Progress", Recording)
    chunk, calls = interrupt_on_call(3)
    monkeypatch.setattr(tables, "_chunk_table", chunk)
    parts = tmp_path / "parts"
    try:
        hc.certify_workspace(d, tol, spacing=6, parts=parts)
    except KeyboardInterrupt:
        pass
    calls["off"] = True
    Recording.made.clear()
    t = hc.certify_workspace(d, tol, spacing=6, parts=parts, resume=True)
    (p,) = Recording.made
    assert p.initial == 600 and p.total == len(t)  # two chunks of 300 poses kept
    assert p.initial + sum(p.steps) == len(t) and all(s > 0 for s in p.steps)


def test_a_chunk_in_this_process_reports_its_pieces_and_gives_the_same_rows(monkeypatch):
    d = hc.designs.load("jelenkovic2004-table1")
    poses = tables._Poses.of(workspace(d, 4.0, 20.0))
    n = min(poses.p.shape[0], 2 * tables.PROGRESS_ROWS + 500)
    assert n > 2 * tables.PROGRESS_ROWS
    args = (d, hc.Tolerances.uniform(0.01), "position", "auto",
            {"distribution": "uniform", "spec": 0.3, "options": StatisticsOptions()},
            "first-order", 0, *poses.chunk(0, n))
    whole = tables._chunk_table(*args)
    pieces = []
    monkeypatch.setattr(tables, "_ROWS_DONE", pieces.append)
    cut = tables._chunk_table(*args)
    step = tables.PROGRESS_ROWS
    assert pieces == [step, step, n - 2 * step]
    pd.testing.assert_frame_equal(cut, whole)  # the pieces are certify_poses' own batches
    assert np.isfinite(cut["upper"]).all()

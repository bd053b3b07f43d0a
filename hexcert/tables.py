"""Certified error maps as pandas tables: ``certify_workspace``, ``per_point``, ``summarize``,
``compare``.

``certify_workspace`` finds the workspace (:func:`hexcert.workspace.workspace`), certifies every
(point, orientation) pose (:func:`hexcert.poses.certify_poses`) in fixed chunks of rows, and
returns one row per pose. The chunks are the unit of parallel work (:mod:`hexcert.runs`: a
local process pool, or a Dask cluster) and of resumption (:mod:`hexcert.store`): with a
``parts`` folder each finished chunk is written there atomically, and a rerun with
``resume=True`` skips the chunks already on disk. Chunks do not depend on the backend, so every
backend gives the same table.

The paper's statistics (Tables 2 and 4) are over points: the error of a point is the mean over
its orientations (section IV); ``summarize`` reports avg, min, max and stdev of that mean.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ._checks import check_instance, check_option
from .bounds.core import METHODS, CertifyOptions
from .budget import SHARE_COLUMNS, share_columns
from .errors import TARGETS, Tolerances
from .exceptions import ClusterLostError, InputError
from .nonlinear import MODELS
from .pose_boxes import check_pose_boxes
from .poses import CHUNK as POSE_BATCH
from .poses import certify_poses
from .runs import DaskOptions, LocalPool, Progress, close_client, dask_client, run_chunks
from .store import PartStore, read_table, write_table
from .workspace import Workspace, WorkspaceOptions, workspace

if TYPE_CHECKING:
    from .designs.base import Design

__all__ = ["COLUMNS", "certify_workspace", "compare", "per_point", "read_table", "run_config",
           "summarize", "write_table"]

COLUMNS = ["x", "y", "z", "point", "orientation", "tilt_deg", "azimuth_deg", "spin_deg",
           "lower", "upper", "gap", "relative_gap", "status", "method", "model",
           "upper_first_order", "cond_J", "top1", "top2", "top3", *SHARE_COLUMNS]
"""The columns of a certified table, in order (with ``statistics=``, also the statistical
columns of :data:`hexcert.statistics.STAT_COLUMNS`). ``lower``, ``upper``, ``status`` are for
the table's ``model``; ``upper_first_order`` is the first-order bound beside them."""
CHUNK_ROWS = 8192
"""Rows of one chunk: the unit of parallel work and of resumption."""
BOX_CHUNK_ROWS = 256
"""Rows of one chunk where the branch and bound over pose boxes runs (``pose_boxes > 0``): at
0.1-0.3 s a pose there, an interrupted run loses at most about a minute of work."""


def chunk_rows(pose_boxes: int = 0) -> int:
    """The rows of one chunk of a run (:data:`CHUNK_ROWS`, or :data:`BOX_CHUNK_ROWS` with the
    branch and bound over pose boxes)."""
    return BOX_CHUNK_ROWS if pose_boxes else CHUNK_ROWS


PROGRESS_ROWS = POSE_BATCH
"""Rows after which a chunk computed in this process reports progress: the batch
:func:`hexcert.poses.certify_poses` cuts its poses into anyway, so that cutting a chunk there
changes no bound (a slow path, the relaxation or the statistics, then shows its progress
within a chunk)."""
_ROWS_DONE: Callable[[int], None] | None = None
"""While :func:`certify_workspace` computes chunks in this process: told the rows of each
:data:`PROGRESS_ROWS` piece as it finishes (None in workers and on other backends)."""


def _chunk_table(design, tolerances, target, method, stats, model, pose_boxes, points, R, pi, oi,
                 tilt, az, spin):
    """Certify one chunk of poses and return its rows (runs in a worker); ``stats`` (a dict of
    :func:`hexcert.statistics.pose_statistics` arguments) adds the statistical columns. In
    this process, with :data:`_ROWS_DONE` set, in pieces of :data:`PROGRESS_ROWS` rows, each
    reported when done."""
    n, step = points.shape[0], PROGRESS_ROWS
    if _ROWS_DONE is not None and n > step:
        parts = [_chunk_table(design, tolerances, target, method, stats, model, pose_boxes,
                              *(v[a:a + step] for v in (points, R, pi, oi, tilt, az, spin)))
                 for a in range(0, n, step)]
        return pd.concat(parts, ignore_index=True)
    df = _chunk_rows(design, tolerances, target, method, stats, model, pose_boxes, points, R, pi,
                     oi, tilt, az, spin)
    if _ROWS_DONE is not None:
        _ROWS_DONE(n)
    return df


def _chunk_rows(design, tolerances, target, method, stats, model, pose_boxes, points, R, pi, oi,
                tilt, az, spin):
    options = CertifyOptions(pose_boxes=pose_boxes) if pose_boxes else None
    pc = certify_poses(design, points, R, tolerances, target, method, options, model=model)
    df = pd.DataFrame({
        "x": points[:, 0], "y": points[:, 1], "z": points[:, 2],
        "point": pi, "orientation": oi,
        "tilt_deg": np.degrees(tilt), "azimuth_deg": np.degrees(az), "spin_deg": np.degrees(spin),
        "lower": pc.lower, "upper": pc.upper, "gap": pc.gap, "relative_gap": pc.relative_gap,
        # object arrays of str: pandas makes them its string columns without a round trip
        # through fixed-width numpy strings
        "status": pc.status, "method": pc.method,
        "model": np.full(points.shape[0], pc.model, dtype=object),
        "upper_first_order": pc.upper_first_order, "cond_J": pc.cond,
        "top1": pc.top[:, 0], "top2": pc.top[:, 1], "top3": pc.top[:, 2],
        **share_columns(design, points, R, tolerances, target, pc),
    })
    if stats is not None:
        from .statistics import pose_statistics

        st = pose_statistics(design, points, R, tolerances, target, **stats)
        for name, col in st.columns().items():
            df[name] = col
    return df


def run_config(design: Design, tolerances: Tolerances, spacing: float, cone_deg: float,
               target: str, method: str, ws_options: WorkspaceOptions,
               model: str = "first-order", pose_boxes: int = 0) -> dict:
    """Everything that determines a result, for resumption checks and reports (the budget of
    the branch and bound over pose boxes and the gap its refinement stops at only where it is
    used)."""
    from . import __version__
    from .designs.files import toml_text
    from .pose_boxes import GAP

    extra = {"pose_boxes": int(pose_boxes), "pose_box_gap": GAP} if pose_boxes else {}
    return {**extra, "hexcert": __version__, "design": design.name, "design_toml": toml_text(design),
            "tolerances": tolerances.to_dict(), "spacing": float(spacing),
            "cone_deg": float(cone_deg), "target": target, "method": method, "model": model,
            "workspace_options": {k: (list(v) if isinstance(v, tuple) else v)
                                  for k, v in asdict(ws_options).items()},
            "chunk_rows": chunk_rows(pose_boxes)}


def units_of(design: Design, target: str) -> dict:
    """The units of a table: ``length`` (the design's, of ``x, y, z`` and the tolerances),
    ``angle`` (of the ``*_deg`` columns), ``error`` (of ``lower``, ``upper``, ``gap``: the
    design's length for the position, ``rad`` for the orientation) and the ``target``."""
    return {"length": design.units, "angle": "deg", "target": target,
            "error": design.units if TARGETS[target].unit == "length" else TARGETS[target].unit}


@dataclass(frozen=True)
class _Poses:
    """The flattened (point, orientation) poses of a workspace, cut into chunks."""

    p: np.ndarray
    R: np.ndarray
    point: np.ndarray
    orientation: np.ndarray
    tilt: np.ndarray
    azimuth: np.ndarray
    spin: np.ndarray

    @classmethod
    def of(cls, ws: Workspace) -> _Poses:
        p, R, pi, oi = ws.poses()
        return cls(p, R, pi, oi, ws.orientations[oi, 0], ws.orientations[oi, 1],
                   ws.spins[pi, oi])

    def chunks(self, rows: int) -> list[tuple[int, int]]:
        n = self.p.shape[0]
        return [(a, min(a + rows, n)) for a in range(0, n, rows)]

    def chunk(self, a: int, b: int) -> tuple:
        return (self.p[a:b], self.R[a:b], self.point[a:b], self.orientation[a:b],
                self.tilt[a:b], self.azimuth[a:b], self.spin[a:b])


def certify_workspace(design: Design, tolerances: Tolerances, spacing: float = 2.0,
                      cone_deg: float = 20.0, target: str = "position", method: str = "auto",
                      workspace_options: WorkspaceOptions | None = None, jobs: int = 1,
                      scheduler: Any = None, parts=None, resume: bool = False,
                      quiet: bool = True, timings: dict | None = None,
                      statistics: str | None = None, spec: float | None = None,
                      statistics_options=None, dask_options: DaskOptions | None = None,
                      model: str = "first-order", pose_boxes: int = 0) -> pd.DataFrame:
    """One row per (workspace point, orientation) with the certified interval.

    Parameters
    ----------
    design : Design
        The hexapod.
    tolerances : Tolerances
        Half-widths of every error source.
    spacing : float
        Grid spacing of the workspace (length units).
    cone_deg : float
        Half-angle of the cone of tool axes, degrees (below 90).
    target : {"position", "orientation"}
        ``δr`` (length units) or ``δΩ`` (radians).
    method : {"auto", "relaxation", "exact"}
        A registered method of :data:`hexcert.bounds.core.METHODS`.
    workspace_options : WorkspaceOptions, optional
        Orientation set, spin policy, constraints (:func:`hexcert.workspace`).
    jobs : int
        Worker processes on this machine.
    scheduler : str or distributed.Client, optional
        A Dask ``distributed`` scheduler, for runs beyond one machine.
    parts : path, optional
        A folder for finished chunks (:class:`hexcert.store.PartStore`), which hexcert owns:
        created by it, locked against other runs while this one works, refused if it is a
        symbolic link or holds files hexcert did not write.
    resume : bool
        Keep the chunks already in ``parts`` that belong to this run identity and verify (a
        chunk that does not is named on stderr and recomputed); another configuration's
        folder is refused.
    quiet : bool
        No progress line on stderr.
    timings : dict, optional
        Receives the seconds spent in the workspace, the bounds and I/O, and the volume,
        point and pose counts.
    statistics : {"uniform", "normal"}, optional
        Also the statistical view (:mod:`hexcert.statistics`): ``rms`` (exact), ``q95``,
        ``q9973`` and their error bars ``q95_err``, ``q9973_err``, with every source uniform
        on its box or normal with ``±t = k σ``. Statistical, not certified.
    spec : float, optional
        With ``statistics``: also ``p_exceed`` (and ``p_exceed_hi``), the chance that the
        error exceeds ``spec``.
    statistics_options : hexcert.statistics.StatisticsOptions, optional
        Draws, confidence, seed and ``k`` of the statistical view.
    dask_options : hexcert.runs.DaskOptions, optional
        With ``scheduler``: how long to wait for the scheduler (10 s) and for a worker when
        the cluster has none (60 s).
    model : {"first-order", "nonlinear"}
        What the intervals hold for: the first-order model ``G x``, or the real robot
        (:mod:`hexcert.nonlinear`; ``status`` ``"nonlinear-unbounded"`` and ``upper = inf``
        where no proof is possible). ``upper_first_order`` is the first-order bound either way.
    pose_boxes : int
        With ``model="nonlinear"``: the budget of box tests a pose of the branch and bound
        over pose boxes (:mod:`hexcert.pose_boxes`, ``CertifyOptions.pose_boxes``) where the
        enclosure leaves a pose unproved or its gap above 5 %; 0 (default) leaves it off.

    Returns
    -------
    pandas.DataFrame
        The columns of :data:`COLUMNS` (the budget ``share_<field>``: each tolerance field's
        fraction of ``lower`` at the witness); ``attrs["config"]`` (:func:`run_config`),
        ``attrs["volume"]``, ``attrs["units"]`` (:func:`units_of`) and, with ``statistics``,
        ``attrs["statistics"]``.

    Raises
    ------
    TypeError
        ``tolerances`` is not a :class:`Tolerances`, or an option is not a string.
    ValueError
        A misspelt option, ``jobs`` not a positive integer, a bad grid, ``resume`` with
        chunks of another configuration, ``parts`` in use by another run, or a ``parts``
        that is not hexcert's own.
    hexcert.exceptions.SchedulerError
        A ``ValueError``: the scheduler cannot be reached, does not answer in time, or does
        not speak the Dask protocol.
    hexcert.exceptions.ClusterLostError
        The cluster stopped working mid-run (no worker, no answer, killed workers); the
        finished chunks are kept in ``parts``, and ``resume=True`` continues on any backend.
    """
    check_instance(tolerances, "tolerances", Tolerances)
    check_option(target, "target", TARGETS)
    check_option(method, "method", METHODS)
    check_option(model, "model", MODELS)
    check_pose_boxes(pose_boxes, model)
    if int(jobs) != jobs or jobs < 1:
        raise InputError(f"jobs: expected a positive integer, got {jobs}")
    ws_opts = workspace_options or WorkspaceOptions()
    timings = {} if timings is None else timings
    config = run_config(design, tolerances, spacing, cone_deg, target, method, ws_opts, model,
                        pose_boxes)
    stats = None
    if statistics is not None:
        from .statistics import DISTRIBUTIONS, StatisticsOptions

        check_option(statistics, "statistics", DISTRIBUTIONS)
        st_opts = statistics_options or StatisticsOptions()
        stats = {"distribution": statistics, "spec": spec, "options": st_opts}
        config["statistics"] = {"distribution": statistics, "spec": spec, **asdict(st_opts)}
    elif spec is not None:
        raise InputError("spec: needs statistics='uniform' or 'normal'")
    store = PartStore(parts, config, resume) if parts is not None else None

    # the workers start (and receive the design once) while the workspace is computed; a
    # scheduler is reached (or refused) before it
    shared = (design, tolerances, target, method, stats, model, int(pose_boxes))
    pool = client = None
    try:
        if jobs > 1 and scheduler is None:
            pool = LocalPool(jobs, shared)
        elif scheduler is not None:
            client = dask_client(scheduler, dask_options)
        t0 = time.perf_counter()
        ws = workspace(design, spacing, cone_deg, ws_opts)
        poses = _Poses.of(ws)
        timings.update(workspace=time.perf_counter() - t0, volume=ws.volume,
                       points=int(ws.points.shape[0]), poses=int(poses.p.shape[0]))
        frames = _certify_chunks(shared, poses, chunk_rows(pose_boxes), store, jobs, client,
                                 pool, quiet, timings, dask_options)
    except ClusterLostError as exc:
        if store is None:
            raise
        raise ClusterLostError(f"{exc}; the finished chunks are kept in {parts}: rerun with "
                               "--resume (resume=True) to continue, on any backend") from exc
    finally:
        if pool is not None:
            pool.close()
        if client is not None and client is not scheduler:
            close_client(client, dask_options)
        if store is not None:
            store.close()  # the output's lock; the chunks stay
    t2 = time.perf_counter()
    table = pd.concat(frames, ignore_index=True) if frames else _empty_table()
    timings["io"] += time.perf_counter() - t2
    table.attrs["config"] = config
    table.attrs["volume"] = ws.volume
    table.attrs["units"] = units_of(design, target)
    if stats is not None:
        table.attrs["statistics"] = config["statistics"]
    return table


def _certify_chunks(shared, poses: _Poses, rows: int, store, jobs, scheduler, pool, quiet,
                    timings, dask_options=None) -> list[pd.DataFrame]:
    """Every chunk's rows, computed on the chosen backend (or read back from the store): the
    workers get ``shared`` (design, tolerances, target, method, statistics, model, pose boxes)
    once and each chunk's poses, in chunks of ``rows`` (:func:`chunk_rows`)."""
    global _ROWS_DONE
    bounds = poses.chunks(rows)
    todo = [k for k, (a, b) in enumerate(bounds) if store is None or not store.has(k, b - a)]
    pending = set(todo)
    kept = sum(b - a for k, (a, b) in enumerate(bounds) if k not in pending)
    progress = Progress(poses.p.shape[0], "certify", quiet, initial=kept, unit="pose")
    reported = [0]  # rows of the current chunk already reported by its pieces

    def rows_done(n: int) -> None:
        reported[0] += n
        progress.update(n)

    results: dict[int, pd.DataFrame] = {}
    t1 = time.perf_counter()
    io_time = 0.0

    def args(k):
        return poses.chunk(*bounds[k])

    def put(k: int, df: pd.DataFrame) -> float:
        t = time.perf_counter()
        store.put(k, df)
        return time.perf_counter() - t

    here = jobs == 1 and scheduler is None and pool is None
    _ROWS_DONE = rows_done if here else None
    # finished chunks are written by one writer thread (the store's only user until the end),
    # so that their Parquet encoding and checksums overlap the next chunks' bounds
    writer = ThreadPoolExecutor(max_workers=1) if store is not None else None
    writes = []
    try:
        for k, df in run_chunks(_chunk_table, todo, args, jobs, scheduler, shared, pool,
                                dask_options):
            if writer is not None:
                writes.append(writer.submit(put, k, df))
            results[k] = df  # kept: only the chunks of an earlier run are read back
            a, b = bounds[k]
            if b - a > reported[0]:  # a chunk computed elsewhere: at once
                progress.update(b - a - reported[0])
            reported[0] = 0
    finally:
        _ROWS_DONE = None
        if writer is not None:  # every finished chunk is on disk before we go on, or stop
            writer.shutdown(wait=True)
    t_wait = time.perf_counter()
    io_time = sum(w.result() for w in writes)  # a failed write raises here
    timings["bounds"] = t_wait - t1
    t2 = time.perf_counter()
    frames = [results[k] if k in results else store.get(k) for k in range(len(bounds))]
    timings["io"] = io_time + time.perf_counter() - t2
    return frames


def _empty_table() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=float) for c in COLUMNS})


def per_point(table: pd.DataFrame) -> pd.DataFrame:
    """One row per workspace point: the mean over orientations (as the paper) and the max."""
    g = table.groupby("point", sort=True)
    out = g[["x", "y", "z"]].first()
    for col in ("lower", "upper"):
        out[f"{col}_mean"] = g[col].mean()
        out[f"{col}_max"] = g[col].max()
    out["gap_max"] = g["gap"].max()
    return out.reset_index()


def summarize(table: pd.DataFrame) -> pd.DataFrame:
    """The paper's Tables 2 / 4: avg, min, max, stdev over points of the per-point mean error,
    for the lower bound (witnessed) and the upper bound (certified); ``attrs["model"]`` says
    which model they are for (``"nonlinear"``: the real robot; a point with an unbounded pose
    has an infinite upper mean)."""
    pts = per_point(table)
    rows = {}
    for col in ("lower", "upper"):
        v = pts[f"{col}_mean"]
        with np.errstate(invalid="ignore"):   # inf - inf in the stdev of unbounded points
            rows[col] = {"avg": v.mean(), "min": v.min(), "max": v.max(),
                         "stdev": v.std(ddof=0)}
    out = pd.DataFrame(rows).T[["avg", "min", "max", "stdev"]]
    out.attrs["model"] = model_of(table)
    return out


def model_of(table: pd.DataFrame) -> str:
    """The model a table certifies (``"first-order"`` for tables written before the column)."""
    if "model" in table.columns and len(table):
        return str(table["model"].iloc[0])
    return str(table.attrs.get("config", {}).get("model", "first-order"))


def compare(designs, tolerances: Tolerances, spacing: float = 2.0, cone_deg: float = 20.0,
            target: str = "position", method: str = "auto",
            workspace_options: WorkspaceOptions | None = None, jobs: int = 1,
            model: str = "first-order") -> pd.DataFrame:
    """One row per design: workspace volume, the statistics of :func:`summarize` over points
    (``lower_avg`` … ``upper_stdev``), and ``upper_worst``, the largest certified error at any
    single pose."""
    rows = []
    for d in designs:
        t = certify_workspace(d, tolerances, spacing, cone_deg, target, method,
                              workspace_options, jobs=jobs, model=model)
        s = summarize(t) if len(t) else None
        row = {"design": d.name, "volume": t.attrs["volume"],
               "points": int(t["point"].nunique()) if len(t) else 0, "poses": len(t)}
        for col in ("lower", "upper"):
            for stat in ("avg", "min", "max", "stdev"):
                row[f"{col}_{stat}"] = float(s.loc[col, stat]) if s is not None else np.nan
        row["upper_worst"] = float(t["upper"].max()) if len(t) else np.nan
        row["max_relative_gap"] = float(t["relative_gap"].max()) if len(t) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)

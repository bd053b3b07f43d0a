"""Certified error maps as pandas tables: ``certify_workspace``, ``per_point``, ``summarize``,
``compare``.

``certify_workspace`` finds the workspace (:func:`hexcert.workspace.workspace`), certifies every
(point, orientation) pose (:func:`hexcert.poses.certify_poses`) in fixed chunks of rows, and
returns one row per pose. The chunks are the unit of parallel work (a local process pool, or a
Dask cluster) and of resumption: with a ``parts`` folder each finished chunk is written there
atomically, and a rerun with ``resume=True`` skips the chunks already on disk. Chunks do not
depend on the backend, so every backend gives the same table.

The paper's statistics (Tables 2 and 4) are over points: the error of a point is the mean over
its orientations (section IV); ``summarize`` reports avg, min, max and stdev of that mean.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from .bounds.certify import METHODS
from .errors import TARGETS, Tolerances
from .poses import certify_poses
from .workspace import WorkspaceOptions, workspace

COLUMNS = ["x", "y", "z", "point", "orientation", "tilt_deg", "azimuth_deg", "spin_deg",
           "lower", "upper", "gap", "relative_gap", "status", "method", "cond_J",
           "top1", "top2", "top3"]
CHUNK_ROWS = 8192


def _check_run(tolerances, target, method):
    if not isinstance(tolerances, Tolerances):
        raise ValueError(f"tolerances: expected a Tolerances, got {type(tolerances).__name__}")
    if target not in TARGETS:
        raise ValueError(f"target: expected 'position' or 'orientation', got {target!r}")
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")


def _chunk_table(design, tolerances, target, method, points, R, pi, oi, tilt, az, spin):
    """Certify one chunk of poses and return its rows (runs in a worker)."""
    pc = certify_poses(design, points, R, tolerances, target, method)
    df = pd.DataFrame({
        "x": points[:, 0], "y": points[:, 1], "z": points[:, 2],
        "point": pi, "orientation": oi,
        "tilt_deg": np.degrees(tilt), "azimuth_deg": np.degrees(az), "spin_deg": np.degrees(spin),
        "lower": pc.lower, "upper": pc.upper, "gap": pc.gap, "relative_gap": pc.relative_gap,
        "status": pc.status.astype(str), "method": pc.method.astype(str), "cond_J": pc.cond,
        "top1": pc.top[:, 0].astype(str), "top2": pc.top[:, 1].astype(str),
        "top3": pc.top[:, 2].astype(str),
    })
    return df


def run_config(design, tolerances, spacing, cone_deg, target, method, ws_options) -> dict:
    """Everything that determines a result, for resumption checks and reports."""
    from . import __version__
    from .designs.files import toml_text

    return {"hexcert": __version__, "design": design.name, "design_toml": toml_text(design),
            "tolerances": tolerances.to_dict(), "spacing": float(spacing),
            "cone_deg": float(cone_deg), "target": target, "method": method,
            "workspace_options": {k: (list(v) if isinstance(v, tuple) else v)
                                  for k, v in asdict(ws_options).items()},
            "chunk_rows": CHUNK_ROWS}


def _suffix() -> str:
    try:
        import pyarrow  # noqa: F401

        return ".parquet"
    except ImportError:
        return ".csv"


def read_table(path) -> pd.DataFrame:
    """Read a result table (``.parquet`` or ``.csv``) written by hexcert."""
    path = Path(path)
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    if path.suffix == ".csv":
        return pd.read_csv(path, keep_default_na=False, na_values=[""])
    raise ValueError(f"{path}: expected a .parquet or .csv file")


def write_table(df: pd.DataFrame, path) -> None:
    """Write ``df`` atomically (a temporary file, then a rename) as Parquet or CSV."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".parquet":
        df.to_parquet(tmp, index=False)
    elif path.suffix == ".csv":
        df.to_csv(tmp, index=False)
    else:
        raise ValueError(f"{path}: expected a .parquet or .csv file")
    os.replace(tmp, path)


class Progress:
    """A one-line progress bar on stderr (nothing when quiet)."""

    def __init__(self, total: int, label: str, quiet: bool = False):
        self.total, self.label, self.quiet = total, label, quiet
        self.done, self.start = 0, time.perf_counter()

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.quiet:
            return
        frac = self.done / max(self.total, 1)
        el = time.perf_counter() - self.start
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} "
                         f"{el:5.1f}s elapsed, {eta:5.1f}s left")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def certify_workspace(design, tolerances, spacing=2.0, cone_deg=20.0, target="position",
                      method="auto", workspace_options: WorkspaceOptions | None = None,
                      jobs: int = 1, scheduler=None, parts=None, resume: bool = False,
                      quiet: bool = True, timings: dict | None = None) -> pd.DataFrame:
    """One row per (workspace point, orientation) with the certified interval (``COLUMNS``).

    ``jobs``: worker processes on this machine; ``scheduler``: a Dask ``distributed`` scheduler
    address (or a ``Client``) for runs beyond one machine. ``parts``: a folder for finished
    chunks; with ``resume=True`` chunks already there are kept (the folder's configuration must
    match, else ``ValueError`` says which setting differs). ``timings``, if a dict, receives the
    seconds spent in the workspace, the bounds and I/O.
    """
    _check_run(tolerances, target, method)
    if int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {jobs}")
    ws_opts = workspace_options or WorkspaceOptions()
    timings = {} if timings is None else timings
    config = run_config(design, tolerances, spacing, cone_deg, target, method, ws_opts)
    store = _PartStore(parts, config, resume) if parts is not None else None

    t0 = time.perf_counter()
    ws = workspace(design, spacing, cone_deg, ws_opts)
    p, R, pi, oi = ws.poses()
    tilt = ws.orientations[oi, 0]
    az = ws.orientations[oi, 1]
    spin = ws.spins[pi, oi]
    timings["workspace"] = time.perf_counter() - t0
    timings["volume"] = ws.volume
    timings["points"] = int(ws.points.shape[0])
    timings["poses"] = int(p.shape[0])

    n = p.shape[0]
    bounds = [(a, min(a + CHUNK_ROWS, n)) for a in range(0, n, CHUNK_ROWS)]
    todo = [k for k in range(len(bounds)) if store is None or not store.has(k)]
    progress = Progress(len(bounds), "certify", quiet)
    progress.update(len(bounds) - len(todo))
    results: dict[int, pd.DataFrame] = {}
    t1 = time.perf_counter()
    io_time = 0.0

    def args(k):
        a, b = bounds[k]
        return (design, tolerances, target, method, p[a:b], R[a:b], pi[a:b], oi[a:b],
                tilt[a:b], az[a:b], spin[a:b])

    def finished(k, df):
        nonlocal io_time
        if store is not None:
            t = time.perf_counter()
            store.put(k, df)
            io_time += time.perf_counter() - t
        else:
            results[k] = df
        progress.update()

    for k, df in _run_chunks(todo, args, jobs, scheduler):
        finished(k, df)
    timings["bounds"] = time.perf_counter() - t1 - io_time
    t2 = time.perf_counter()
    if store is not None:
        frames = [store.get(k) for k in range(len(bounds))]
    else:
        frames = [results[k] for k in range(len(bounds))]
    table = pd.concat(frames, ignore_index=True) if frames else _empty_table()
    timings["io"] = io_time + time.perf_counter() - t2
    table.attrs["config"] = config
    table.attrs["volume"] = ws.volume
    return table


def _empty_table() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=float) for c in COLUMNS})


def _run_chunks(todo, args, jobs, scheduler):
    """Yield ``(k, table)`` as chunks finish, on the chosen backend."""
    if not todo:
        return
    if scheduler is not None:
        from distributed import Client, as_completed

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            futures = {client.submit(_chunk_table, *args(k), pure=False): k for k in todo}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            if client is not scheduler:
                client.close()
        return
    if jobs == 1:
        for k in todo:
            yield k, _chunk_table(*args(k))
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_chunk_table, *args(k)): k for k in todo}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


class _PartStore:
    """Finished chunks in a folder, with the run's configuration beside them."""

    def __init__(self, folder, config: dict, resume: bool):
        self.folder = Path(folder)
        self.suffix = _suffix()
        manifest = self.folder / "config.json"
        if self.folder.exists() and manifest.exists():
            old = json.loads(manifest.read_text())
            if not resume:
                for f in self.folder.glob("chunk-*"):
                    f.unlink()
            elif old != config:
                diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
                raise ValueError(f"resume: the finished chunks in {self.folder} were computed "
                                 f"with a different {', '.join(diff)}; rerun without --resume "
                                 "or with the same settings")
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = manifest.with_suffix(".tmp")
        tmp.write_text(json.dumps(config, sort_keys=True, indent=1))
        os.replace(tmp, manifest)

    def _path(self, k: int) -> Path:
        return self.folder / f"chunk-{k:06d}{self.suffix}"

    def has(self, k: int) -> bool:
        return self._path(k).exists()

    def put(self, k: int, df: pd.DataFrame) -> None:
        write_table(df, self._path(k))

    def get(self, k: int) -> pd.DataFrame:
        return read_table(self._path(k))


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
    for the lower bound (witnessed) and the upper bound (certified)."""
    pts = per_point(table)
    rows = {}
    for col in ("lower", "upper"):
        v = pts[f"{col}_mean"]
        rows[col] = {"avg": v.mean(), "min": v.min(), "max": v.max(), "stdev": v.std(ddof=0)}
    return pd.DataFrame(rows).T[["avg", "min", "max", "stdev"]]


def compare(designs, tolerances, spacing=2.0, cone_deg=20.0, target="position", method="auto",
            workspace_options=None, jobs=1) -> pd.DataFrame:
    """One row per design: workspace volume, the statistics of :func:`summarize` over points
    (``lower_avg`` … ``upper_stdev``), and ``upper_worst``, the largest certified error at any
    single pose."""
    rows = []
    for d in designs:
        t = certify_workspace(d, tolerances, spacing, cone_deg, target, method,
                              workspace_options, jobs=jobs)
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

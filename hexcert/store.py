"""Result tables on disk, and the run store that keeps a long run's finished chunks.

Tables (:func:`write_table`, :func:`read_table`)
    A result table carries what made it: the run's configuration (:func:`hexcert.tables.run_config`),
    its run identity, the workspace volume, the row count and a SHA-256 of the rows
    (:func:`rows_sha256`). In Parquet these are key-value metadata of the schema (keys
    ``hexcert.<name>``, JSON values); a CSV starts with a header block of ``# name: value``
    comment lines (JSON values, one line each) before its column names. :func:`read_table` parses
    them into ``attrs`` and raises ``ValueError`` naming the file when the rows are not the ones
    written (a truncated or edited file). Files are written atomically (a temporary file, then a
    rename).

The run store (:class:`PartStore`)
    The folder ``OUT.parts`` holds the chunks of one run and nothing else: a marker file
    (:data:`MARKER`), a manifest (``config.json``: the configuration, the run identity, and per
    chunk its row count, the SHA-256 of its rows and of its file), and chunk files named
    ``chunk-<k>-<run id>.<suffix>`` whose own metadata repeat the run identity, the chunk index,
    the row count and the row checksum. A lock file beside the folder (``OUT.parts.lock``,
    created with ``O_CREAT | O_EXCL``, holding pid, host, start time and run identity) keeps a
    second run off the same output. On resume every chunk is verified; a bad, truncated,
    duplicated or foreign chunk is named on stderr and recomputed. The store deletes only files
    it wrote: a folder that is a symbolic link or holds any other file is refused.

The run identity (:func:`run_id`) is the SHA-256 of the canonical JSON (sorted keys, no spaces)
of the configuration and the hexcert version.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .exceptions import InputError

TABLE_SUFFIXES = (".parquet", ".csv")
"""File endings a result table may have."""
TABLE_FORMAT = "hexcert-table/1"
"""The ``format`` entry of a table's metadata."""
META_PREFIX = "hexcert."
"""Prefix of hexcert's keys in a Parquet file's key-value metadata."""
MARKER = ".hexcert-parts"
"""The marker file of a run store's folder."""
MARKER_TEXT = "hexcert run store: chunks of one run; hexcert deletes the files it wrote here\n"
MANIFEST = "config.json"
"""The manifest of a run store's folder."""
STORE_FORMAT = "hexcert-parts/1"
_OWN_NAMES = re.compile(r"^(\.hexcert-parts(\.tmp)?|config\.json(\.tmp)?"
                        r"|chunk-\d{6}-[0-9a-f]{16}\.(parquet|csv)(\.tmp)?)$")
"""Every name the store writes in its folder; anything else there is not the store's."""
LOCK_WAIT = 1.0
"""Seconds to wait for a lock file just created by another run to get its content."""


def chunk_suffix() -> str:
    """``.parquet`` where pyarrow is installed, else ``.csv``."""
    try:
        import pyarrow  # noqa: F401

        return ".parquet"
    except ImportError:
        return ".csv"


def _warn(message: str) -> None:
    """A warning on stderr (``warnings.warn`` would be an error under the test settings)."""
    print(f"hexcert: warning: {message}", file=sys.stderr, flush=True)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


# --- run identity and row checksums ------------------------------------------------------------

def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no spaces: one text for one value."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def run_id(config: dict) -> str:
    """The run identity: SHA-256 of the canonical JSON of ``config``, which holds the hexcert
    version that computed it (``config["hexcert"]``; the running version if it has none)."""
    from . import __version__

    full = config if "hexcert" in config else dict(config, hexcert=__version__)
    return hashlib.sha256(canonical_json(full).encode()).hexdigest()


def rows_sha256(df: pd.DataFrame) -> str:
    """SHA-256 of a table's rows in a canonical form that Parquet and CSV both preserve.

    Per column in order: its name, then its values — integers and booleans as little-endian
    int64, other numbers as float64 (one NaN), text as UTF-8 with each value's length (a
    missing text value counts as ``""``, which is how a CSV gives it back).
    """
    h = hashlib.sha256()
    h.update(f"rows {len(df)} columns {len(df.columns)}\n".encode())
    for name in df.columns:
        data = _canonical_bytes(df[name])
        h.update(f"column {name} {len(data)}\n".encode())
        h.update(data)
    return h.hexdigest()


def _canonical_bytes(col: pd.Series) -> bytes:
    kind = col.dtype.kind if isinstance(col.dtype, np.dtype) else "O"
    if kind in ("i", "u", "b"):
        return col.to_numpy(dtype="<i8").tobytes()
    if kind == "f":
        v = col.to_numpy(dtype="<f8").copy()
        v[np.isnan(v)] = np.nan
        return v.tobytes()
    text = _text_bytes(col)
    if text is not None:
        return text
    enc = [b"" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v).encode()
           for v in col.tolist()]
    return np.array([len(b) for b in enc], dtype="<i8").tobytes() + b"".join(enc)


def _text_bytes(col: pd.Series) -> bytes | None:
    """:func:`_canonical_bytes` of a column of text read from Arrow's buffers (its offsets and
    UTF-8 data are the lengths and bytes of the canonical form; a missing value is a null of
    length 0, i.e. ``""``), ten times faster than value by value; ``None`` where pyarrow is
    missing or a value is not text (then the values are converted one by one with ``str``)."""
    try:
        import pyarrow as pa
    except ImportError:   # pragma: no cover - pyarrow is a dependency of the Parquet tables
        return None
    try:
        arr = pa.array(col, type=pa.large_string(), from_pandas=True)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    arr = arr.fill_null("")
    _, offsets_buf, data_buf = arr.buffers()
    offsets = np.frombuffer(offsets_buf, dtype="<i8")[arr.offset:arr.offset + len(arr) + 1]
    data = b"" if data_buf is None else data_buf.to_pybytes()[offsets[0]:offsets[-1]]
    return np.diff(offsets).astype("<i8").tobytes() + data


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --- tables ------------------------------------------------------------------------------------

def table_meta(table: pd.DataFrame) -> dict:
    """The metadata a result table carries into its file: configuration, run id, volume, units
    and, where the command line added it, the run's provenance (command, versions, date, input
    checksums, the specification)."""
    meta: dict[str, Any] = {}
    if "config" in table.attrs:
        meta["config"] = table.attrs["config"]
        meta["run_id"] = run_id(table.attrs["config"])
    if "volume" in table.attrs:
        meta["volume"] = float(table.attrs["volume"])
    for key in ("units", "provenance", "region"):
        if key in table.attrs:
            meta[key] = table.attrs[key]
    return meta


def write_table(df: pd.DataFrame, path, meta: dict | None = None) -> dict | None:
    """Write ``df`` atomically (a temporary file, then a rename) as Parquet or CSV.

    With ``meta`` (JSON values), the file carries them, the row count and :func:`rows_sha256`
    (Parquet key-value metadata, or a CSV header block of ``# key: value`` lines), and
    :func:`read_table` verifies them; returns those entries. Without it, a plain file.
    """
    path = Path(path)
    if path.suffix not in TABLE_SUFFIXES:
        raise InputError(f"{path}: expected a .parquet or .csv file")
    tmp = path.with_name(path.name + ".tmp")
    entries = None
    if meta is not None:
        entries = {"format": TABLE_FORMAT, **meta, "rows": len(df), "rows_sha256": rows_sha256(df)}
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        t = pa.Table.from_pandas(df, preserve_index=False)
        if entries is not None:
            kv = dict(t.schema.metadata or {})
            kv.update({(META_PREFIX + k).encode(): canonical_json(v).encode()
                       for k, v in entries.items()})
            t = t.replace_schema_metadata(kv)
        pq.write_table(t, tmp)
    else:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            if entries is not None:
                for k, v in entries.items():
                    f.write(f"# {k}: {canonical_json(v)}\n")
            df.to_csv(f, index=False)
    os.replace(tmp, path)
    return entries


def _read_parquet(path: Path) -> tuple[pd.DataFrame, dict | None]:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    kv = t.schema.metadata or {}
    entries = {k.decode()[len(META_PREFIX):]: json.loads(v) for k, v in kv.items()
               if k.decode(errors="replace").startswith(META_PREFIX)}
    return t.to_pandas(), (entries or None)


def _read_csv(path: Path) -> tuple[pd.DataFrame, dict | None]:
    text = path.read_text(encoding="utf-8")
    entries: dict[str, Any] = {}
    lines = text.split("\n")
    n = 0
    while n < len(lines) and lines[n].startswith("# "):
        key, sep, value = lines[n][2:].partition(": ")
        if not sep:
            raise InputError(f"line {n + 1} of the header block is not '# key: value'")
        entries[key] = json.loads(value)
        n += 1
    exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    df = pd.read_csv(io.StringIO(text), skiprows=n, keep_default_na=False, na_values=[""],
                     **exact)  # pandas 3 parses floats exactly by default
    return df, (entries or None)


def _read(path: Path) -> tuple[pd.DataFrame, dict | None]:
    """The rows and hexcert's metadata of a table file, checked against each other."""
    if path.suffix not in TABLE_SUFFIXES:
        raise InputError(f"{path}: expected a .parquet or .csv file")
    try:
        df, entries = _read_parquet(path) if path.suffix == ".parquet" else _read_csv(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such result file") from None
    except Exception as exc:  # any damage: pyarrow, pandas and json each raise their own
        raise InputError(f"{path}: cannot read the table, the file is damaged or truncated "
                         f"({_one_line(exc)})") from exc
    if entries is None:
        return df, None
    if entries.get("format") != TABLE_FORMAT or "rows" not in entries \
            or "rows_sha256" not in entries:
        raise InputError(f"{path}: its hexcert metadata is incomplete (format, rows and "
                         "rows_sha256 expected); the file is damaged or was not written by hexcert")
    if len(df) != entries["rows"]:
        raise InputError(f"{path}: holds {len(df)} rows, but {entries['rows']} were written "
                         "(a truncated or edited file)")
    if rows_sha256(df) != entries["rows_sha256"]:
        raise InputError(f"{path}: its rows differ from those written (row checksum mismatch; "
                         "an edited or damaged file)")
    return df, entries


def read_table(path) -> pd.DataFrame:
    """Read a result table written by hexcert and verify it.

    Returns the table with ``attrs["config"]`` (the run's configuration), ``attrs["run_id"]``,
    ``attrs["volume"]``, ``attrs["units"]``, ``attrs["provenance"]`` and
    ``attrs["rows_sha256"]`` where the file holds them.

    Raises
    ------
    ValueError
        Naming the file: not ``.parquet`` / ``.csv``, unreadable, no hexcert metadata, or rows
        that are not the ones written (row count or checksum differ: truncated or edited).
    """
    path = Path(path)
    df, entries = _read(path)
    if entries is None:
        raise InputError(f"{path}: carries no hexcert metadata (row count, checksum, "
                         "configuration); not a result table written by this hexcert")
    for key in ("config", "run_id", "volume", "units", "provenance", "region", "rows_sha256"):
        if key in entries:
            df.attrs[key] = entries[key]
    if "config" in entries and entries.get("run_id") != run_id(entries["config"]):
        raise InputError(f"{path}: its configuration does not match its run identity "
                         "(an edited file)")
    return df


# --- the lock ----------------------------------------------------------------------------------

_HELD: dict[str, str] = {}
"""Locks this process holds: path → token, so that nested users of one output share it."""


def lock_path(parts) -> Path:
    """The lock file of the run store at ``parts``: ``parts`` + ``.lock``, beside the folder."""
    parts = Path(parts)
    return parts.with_name(parts.name + ".lock")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (one we may not signal counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_lock(path: Path) -> dict | None:
    """The lock's content; ``None`` if it vanished. Waits briefly for a lock being written."""
    deadline = time.monotonic() + LOCK_WAIT
    while True:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            info = json.loads(text)
            if isinstance(info, dict) and info.get("hexcert_lock") == 1:
                return info
        except json.JSONDecodeError:
            pass
        if time.monotonic() > deadline:
            raise InputError(f"{path}: exists but is not a hexcert lock file; it is left "
                             "alone: remove it yourself if it is not needed, or choose "
                             "another output")
        time.sleep(0.05)


def _describe_lock(info: dict) -> str:
    rid = info.get("run_id") or "not yet known"
    return (f"pid {info.get('pid')} on {info.get('host')}, started {info.get('started')}, "
            f"run {rid[:16]}")


def _write_lock_info(path: Path, info: dict) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(info), encoding="utf-8")
    os.replace(tmp, path)


@contextlib.contextmanager
def run_lock(parts, rid: str | None = None) -> Iterator[None]:
    """Hold the exclusive lock of the output whose chunks go to ``parts``.

    The lock file is created atomically (``O_CREAT | O_EXCL``) with this process's pid, host,
    start time and run identity. Another live run's lock: ``ValueError`` naming it. A lock
    whose process is gone (same host, pid dead) is stale and taken over, said on stderr.
    Nested use in one process shares the lock (the inner one only records ``rid``).
    """
    path = lock_path(parts)
    key = str(path.absolute())
    if key in _HELD:
        if rid is not None:
            info = _read_lock(path)
            if info is not None and info.get("token") == _HELD[key]:
                _write_lock_info(path, dict(info, run_id=rid))
        yield
        return
    token = f"{os.getpid()}-{time.time_ns()}"
    info = {"hexcert_lock": 1, "pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S %z"), "run_id": rid,
            "output": str(parts), "token": token}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if path.is_symlink() or not path.is_file():
                raise InputError(f"{path}: exists and is not a hexcert lock file; it is left "
                                 "alone") from None
            other = _read_lock(path)
            if other is None:
                continue
            same_host = other.get("host") == socket.gethostname()
            pid = other.get("pid")
            if same_host and isinstance(pid, int) and not pid_alive(pid):
                _warn(f"{path}: taking over the lock of a run that is no longer running "
                      f"({_describe_lock(other)})")
                if _read_lock(path) == other:
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                continue
            raise InputError(f"{parts}: another hexcert run is using this output "
                             f"({_describe_lock(other)}); wait for it to finish or choose "
                             "another output") from None
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(json.dumps(info))
        break
    else:
        raise InputError(f"{path}: could not take the lock (other runs keep taking it)")
    _HELD[key] = token
    try:
        yield
    finally:
        del _HELD[key]
        with contextlib.suppress(ValueError):
            mine = _read_lock(path)
            if mine is not None and mine.get("token") == token:
                path.unlink()


# --- the run store -----------------------------------------------------------------------------

def _check_own_folder(folder: Path) -> list[str]:
    """The entries of ``folder``, if it is the store's own; else ``ValueError`` naming it."""
    if folder.is_symlink():
        raise InputError(f"{folder}: is a symbolic link; hexcert keeps a run's chunks only in a "
                         "folder it creates, and leaves this one alone (remove it or choose "
                         "another output)")
    if not folder.is_dir():
        raise InputError(f"{folder}: exists and is not a folder; hexcert leaves it alone "
                         "(remove it or choose another output)")
    names = sorted(os.listdir(folder))
    if not names:
        return names
    foreign = [n for n in names if not _OWN_NAMES.match(n)
               or not (folder / n).is_file() or (folder / n).is_symlink()]
    if MARKER not in names:
        raise InputError(f"{folder}: is not a hexcert run store (no {MARKER} marker) and is not "
                         f"empty ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''}); "
                         "hexcert deletes nothing it did not write: move it away or choose "
                         "another output")
    if foreign:
        raise InputError(f"{folder}: holds files that are not hexcert's "
                         f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); "
                         "hexcert deletes nothing it did not write: move them away or choose "
                         "another output")
    return names


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class PartStore:
    """The finished chunks of one run, in a folder the store owns (see the module docstring).

    ``resume=False`` drops the chunks of any earlier run; ``resume=True`` keeps those of the
    same run identity that verify, and raises ``ValueError`` naming what differs when the
    folder belongs to a run of another configuration. Holds the output's lock (:func:`run_lock`)
    until :meth:`close`.
    """

    def __init__(self, folder, config: dict, resume: bool):
        self.folder = Path(folder)
        self.config = config
        self.run_id = run_id(config)
        self.suffix = chunk_suffix()
        self.manifest_path = self.folder / MANIFEST
        self._records: dict[str, dict] = {}
        self._verified: dict[int, pd.DataFrame] = {}
        if self.folder.is_symlink() or (self.folder.exists() and not self.folder.is_dir()):
            _check_own_folder(self.folder)
        self._lock: contextlib.AbstractContextManager | None = run_lock(self.folder, self.run_id)
        self._lock.__enter__()
        try:
            self._open(resume)
        except BaseException:
            self.close()
            raise

    def _open(self, resume: bool) -> None:
        if self.folder.exists():
            names = _check_own_folder(self.folder)
        else:
            self.folder.mkdir(parents=True)
            names = []
        old = self._read_manifest(resume) if MANIFEST in names else None
        if old is not None and old["run_id"] != self.run_id:
            if resume:
                prev = old.get("config", {})
                diff = sorted(k for k in set(prev) | set(self.config)
                              if prev.get(k) != self.config.get(k))
                raise InputError(f"resume: the finished chunks in {self.folder} were computed "
                                 f"with a different {', '.join(diff) or 'run identity'}; rerun "
                                 "without --resume or with the same settings")
            old = None
        if old is not None and resume:
            self._records = dict(old.get("chunks", {}))
        elif resume and names and MANIFEST not in names:
            _warn(f"{self.manifest_path}: missing; each chunk is checked against its own "
                  "metadata")
        for name in names:  # what this run cannot use: chunks of other runs, or all of them
            if name.startswith("chunk-") and (not resume or self.run_id[:16] not in name
                                              or name.endswith(".tmp")):
                (self.folder / name).unlink()
            elif name.endswith(".tmp"):
                (self.folder / name).unlink()
        _write_text(self.folder / MARKER, MARKER_TEXT)
        self._write_manifest()

    def _read_manifest(self, resume: bool) -> dict | None:
        try:
            m = json.loads(self.manifest_path.read_text(encoding="utf-8"))
            if not isinstance(m, dict) or m.get("format") != STORE_FORMAT \
                    or not isinstance(m.get("run_id"), str) \
                    or not isinstance(m.get("chunks", {}), dict):
                raise InputError("not a manifest of this hexcert version")
        except (ValueError, UnicodeDecodeError) as exc:
            if resume:
                raise InputError(f"{self.manifest_path}: the run store's manifest is corrupt "
                                 f"({_one_line(exc)}); rerun without --resume to start "
                                 "afresh") from exc
            _warn(f"{self.manifest_path}: corrupt ({_one_line(exc)}); starting afresh")
            return None
        return m

    def _write_manifest(self) -> None:
        m = {"format": STORE_FORMAT, "run_id": self.run_id, "config": self.config,
             "chunks": dict(sorted(self._records.items()))}
        _write_text(self.manifest_path, json.dumps(m, indent=1, sort_keys=True))

    def _path(self, k: int) -> Path:
        return self.folder / f"chunk-{k:06d}-{self.run_id[:16]}{self.suffix}"

    def _load(self, k: int, rows: int | None) -> pd.DataFrame:
        """Chunk ``k`` verified, or ``ValueError`` saying what is wrong with it."""
        path = self._path(k)
        rec = self._records.get(f"{k:06d}")
        if rec is not None and file_sha256(path) != rec.get("file_sha256"):
            raise InputError("its bytes differ from those written (file checksum)")
        df, meta = _read(path)
        if meta is None:
            raise InputError("it carries no hexcert metadata")
        if meta.get("run_id") != self.run_id:
            raise InputError("it belongs to another run")
        if meta.get("chunk") != k:
            raise InputError(f"it holds chunk {meta.get('chunk')}, not chunk {k}")
        if rows is not None and len(df) != rows:
            raise InputError(f"it holds {len(df)} rows, {rows} expected")
        if rec is not None and (rec.get("rows") != len(df)
                                or rec.get("rows_sha256") != meta.get("rows_sha256")):
            raise InputError("it does not match the manifest")
        return df

    def has(self, k: int, rows: int | None = None) -> bool:
        """Whether chunk ``k`` (of ``rows`` rows) is finished and verifies; a chunk on disk that
        does not is named on stderr, removed, and will be recomputed."""
        path = self._path(k)
        if not path.exists():
            self._records.pop(f"{k:06d}", None)
            return False
        try:
            self._verified[k] = self._load(k, rows)
            return True
        except ValueError as exc:
            _warn(f"{path}: not used, recomputing it: {str(exc).removeprefix(f'{path}: ')}")
            path.unlink()
            self._records.pop(f"{k:06d}", None)
            return False

    def put(self, k: int, df: pd.DataFrame) -> None:
        """Keep chunk ``k`` (atomically), and record it in the manifest."""
        path = self._path(k)
        entries = write_table(df, path, {"run_id": self.run_id, "chunk": k})
        assert entries is not None
        self._records[f"{k:06d}"] = {"rows": len(df), "rows_sha256": entries["rows_sha256"],
                                     "file_sha256": file_sha256(path), "file": path.name}
        self._write_manifest()

    def get(self, k: int) -> pd.DataFrame:
        """Chunk ``k``, verified (``ValueError`` naming the file if it does not verify)."""
        if k in self._verified:
            return self._verified.pop(k)
        try:
            return self._load(k, None)
        except ValueError as exc:
            path = self._path(k)
            raise InputError(f"{path}: the chunk changed during the run: "
                             f"{str(exc).removeprefix(f'{path}: ')}") from exc

    def close(self) -> None:
        """Release the output's lock (the chunks stay)."""
        lock, self._lock = getattr(self, "_lock", None), None
        if lock is not None:
            lock.__exit__(None, None, None)

    @staticmethod
    def remove_folder(folder) -> None:
        """Delete a run's chunk folder once its table is written: only the files the store
        wrote (chunks, manifest, then the marker); the folder itself if nothing else is left."""
        folder = Path(folder)
        if folder.is_symlink() or not folder.is_dir() or not (folder / MARKER).is_file():
            return
        names = os.listdir(folder)
        own = [n for n in names if _OWN_NAMES.match(n) and n != MARKER
               and (folder / n).is_file() and not (folder / n).is_symlink()]
        for n in sorted(own, key=lambda n: n == MANIFEST):
            (folder / n).unlink()
        if len(own) + 1 == len(names):
            (folder / MARKER).unlink()
            folder.rmdir()
        else:
            _warn(f"{folder}: left in place, it holds files hexcert did not write")

"""Result tables on disk: Parquet / CSV files written atomically, and the folder of finished
chunks a long run keeps so that an interrupted run loses nothing (``--resume``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

TABLE_SUFFIXES = (".parquet", ".csv")
"""File endings a result table may have."""


def chunk_suffix() -> str:
    """``.parquet`` where pyarrow is installed, else ``.csv``."""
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


class PartStore:
    """Finished chunks in a folder, with the run's configuration beside them (``config.json``).

    A rerun with ``resume=False`` drops the chunks of an earlier run; with ``resume=True`` it
    keeps them if the configuration is the same, else raises ``ValueError`` naming what differs.
    """

    def __init__(self, folder, config: dict, resume: bool):
        self.folder = Path(folder)
        self.suffix = chunk_suffix()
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
        """Whether chunk ``k`` is finished."""
        return self._path(k).exists()

    def put(self, k: int, df: pd.DataFrame) -> None:
        """Keep chunk ``k`` (atomically)."""
        write_table(df, self._path(k))

    def get(self, k: int) -> pd.DataFrame:
        """Read chunk ``k`` back."""
        return read_table(self._path(k))

    @staticmethod
    def remove_folder(folder) -> None:
        """Delete a run's chunk folder once its table is written."""
        folder = Path(folder)
        for f in folder.glob("*"):
            f.unlink()
        folder.rmdir()

"""Regression tests of the run store: runs on one output cannot mix, lose or fake results.

Each test names the defect it holds off (found on the first version, see docs/reliability.md):
two runs mixing their chunks in one folder, stale chunks used without ``--resume``, foreign files
deleted, chunk contents trusted on ``--resume``, and reports of truncated tables or of another
run's configuration.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexcert as hc
from hexcert import store, tables
from hexcert.cli import main
from hexcert.store import read_table, rows_sha256, table_meta, write_table

from . import _processes
from ._workers import interrupt_on_call

D1 = hc.designs.load("jelenkovic2004-table1")
TOL = hc.Tolerances.uniform(0.01)
ROWS = 400
"""Chunk rows of these tests: the spacing-6 workspace (2618 poses) in 7 chunks."""
N_CHUNKS = 7
WAIT = 60.0
"""Longest wait for a command-line run in a subprocess (seconds)."""


def finish(proc, timeout=WAIT):
    return _processes.finish(proc, timeout)


def wait_for(predicate, timeout):
    return _processes.wait_for(predicate, timeout, poll=0.02)


RUNNER = """
import sys, time
from hexcert import tables
tables.CHUNK_ROWS = int(sys.argv[1])
delay, real = float(sys.argv[2]), tables._chunk_table
def slow(*args):
    time.sleep(delay)
    return real(*args)
tables._chunk_table = slow
from hexcert.cli import main
sys.exit(main(sys.argv[3:]))
"""
"""A ``hexcert`` command in a subprocess with small chunks, each ``delay`` seconds slower."""


def certify(parts=None, resume=False, tol=TOL):
    return hc.certify_workspace(D1, tol, spacing=6.0, cone_deg=20.0, parts=parts, resume=resume)


@pytest.fixture(scope="module")
def clean():
    """The table of an uninterrupted run with the tests' chunk size."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tables, "CHUNK_ROWS", ROWS)
        return certify()


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(tables, "CHUNK_ROWS", ROWS)


def interrupted(monkeypatch, parts, tol=TOL, on_call=4):
    """A run stopped by Ctrl-C on its ``on_call``-th chunk (the chunks before it are kept);
    returns the call counter of the chunk function, interrupting no more."""
    chunk, calls = interrupt_on_call(on_call)
    monkeypatch.setattr(tables, "_chunk_table", chunk)
    with pytest.raises(KeyboardInterrupt):
        certify(parts, tol=tol)
    calls["off"], calls["n"] = True, 0
    return calls


def chunk_files(parts):
    return sorted(parts.glob("chunk-*"))


def assert_identical(a, b):
    """Same rows, bit for bit (the row checksum), and the same frame."""
    assert rows_sha256(a) == rows_sha256(b)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def spawn(tmp_path, argv, rows=ROWS, delay=0.0):
    return subprocess.Popen([sys.executable, "-c", RUNNER, str(rows), str(delay), *argv],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)






# --- 1. two runs on one output -----------------------------------------------------------------

def test_second_run_on_one_output_refuses_naming_the_first(tmp_path):
    """Defect 1: a second run on the same ``--out`` mixed its rows with the first's, exit 0."""
    argv = ["certify", "jelenkovic2004-table1", "--spacing", "6", "--out", "c.parquet",
            "--quiet"]
    first = spawn(tmp_path, argv + ["--tolerance", "0.01"], delay=0.6)
    try:
        lock = tmp_path / "c.parquet.parts.lock"
        assert wait_for(lock.exists, WAIT), "the first run never took its lock"
        second = spawn(tmp_path, argv + ["--tolerance", "0.02"])
        code, _, err = finish(second)
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "another hexcert run is using this output" in lines[0]
        assert f"pid {first.pid}" in lines[0] and "started" in lines[0]
        assert first.poll() is None  # refused before the first run finished
    finally:
        code, _, err = finish(first)
    assert code == 0, err
    t = read_table(tmp_path / "c.parquet")
    assert t.attrs["config"]["tolerances"]["strut_length"] == [0.01] * 6
    assert not lock.exists() and not (tmp_path / "c.parquet.parts").exists()


def test_live_lock_refuses_and_stale_lock_is_taken_over(tmp_path, small_chunks, capsys):
    parts = tmp_path / "x.parts"
    lock = store.lock_path(parts)
    info = {"hexcert_lock": 1, "pid": os.getppid(), "host": store.socket.gethostname(),
            "started": "yesterday", "run_id": "f" * 64, "token": "t"}
    lock.write_text(json.dumps(info))
    with pytest.raises(ValueError, match=rf"another hexcert run .*pid {os.getppid()} .*yesterday"):
        certify(parts)
    assert json.loads(lock.read_text()) == info  # a live run's lock is left alone
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait(timeout=WAIT)
    lock.write_text(json.dumps(dict(info, pid=gone.pid)))
    certify(parts)
    assert f"taking over the lock of a run that is no longer running (pid {gone.pid}" \
        in capsys.readouterr().err
    assert not lock.exists()


def test_a_foreign_lock_file_is_refused_and_kept(tmp_path, small_chunks):
    parts = tmp_path / "x.parts"
    lock = store.lock_path(parts)
    lock.write_text("my notes\n")
    with pytest.raises(ValueError, match="x.parts.lock: exists but is not a hexcert lock"):
        certify(parts)
    assert lock.read_text() == "my notes\n"


# --- 2. stale chunks without --resume ----------------------------------------------------------

def test_no_stale_chunk_without_resume_after_the_manifest_is_deleted(tmp_path, monkeypatch,
                                                                     small_chunks, clean):
    """Defect 2: interrupted at 0.02, config.json deleted, rerun at 0.01 without --resume: the
    rows carried the 0.02 values."""
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts, tol=hc.Tolerances.uniform(0.02))
    (parts / "config.json").unlink()
    assert_identical(certify(parts), clean)
    assert calls["n"] == N_CHUNKS  # every chunk computed afresh


def test_resume_uses_no_chunk_of_another_run(tmp_path, monkeypatch, small_chunks, clean):
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts, tol=hc.Tolerances.uniform(0.02))
    (parts / "config.json").unlink()
    assert_identical(certify(parts, resume=True), clean)
    assert calls["n"] == N_CHUNKS
    assert all(store.run_id(clean.attrs["config"])[:16] in p.name for p in chunk_files(parts))


def test_without_resume_the_chunks_of_the_same_run_are_dropped(tmp_path, monkeypatch,
                                                               small_chunks, clean):
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts)
    assert_identical(certify(parts), clean)
    assert calls["n"] == N_CHUNKS


# --- 3. files hexcert does not own -------------------------------------------------------------

def _plant(folder):
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    (folder / ".hidden").write_text("mine too")
    (folder / "chunk-000000.parquet").write_text("an older hexcert's chunk, or mine")


def _planted(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("kind", ["symlink", "folder", "hidden-only", "marker-and-foreign",
                                  "file"])
def test_a_parts_path_hexcert_does_not_own_is_refused_and_kept(capsys, tmp_path, small_chunks,
                                                               kind):
    """Defect 3: a ``.parts`` symlink, or a folder of the user's files, was emptied."""
    out = tmp_path / "x.parquet"
    parts = tmp_path / "x.parquet.parts"
    mine = tmp_path / "mine"
    if kind == "symlink":
        _plant(mine)
        parts.symlink_to(mine, target_is_directory=True)
    elif kind == "folder":
        _plant(parts)
    elif kind == "hidden-only":
        parts.mkdir()
        (parts / ".keep").write_text("")
    elif kind == "marker-and-foreign":
        parts.mkdir()
        (parts / store.MARKER).write_text(store.MARKER_TEXT)
        (parts / ".DS_Store").write_text("")
        (parts / "config.json").write_text("{}")
    else:
        parts.write_text("a file of mine")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    for resume in ([], ["--resume"]):
        code = main(["certify", "jelenkovic2004-table1", "--spacing", "6", "--out", str(out),
                     "--quiet", *resume])
        err = capsys.readouterr().err
        assert code == 2
        assert len(err.strip().splitlines()) == 1 and str(parts) in err
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    assert parts.is_symlink() == (kind == "symlink") and not out.exists()
    assert not store.lock_path(parts).exists()


def test_an_empty_folder_is_used_and_only_own_files_are_removed(tmp_path, small_chunks):
    out = tmp_path / "x.csv"
    parts = tmp_path / "x.csv.parts"
    parts.mkdir()
    assert main(["certify", "jelenkovic2004-table1", "--spacing", "6", "--out", str(out),
                 "--quiet"]) == 0
    assert not parts.exists()
    # a file dropped in during the run stays, and so does its folder
    parts.mkdir()
    (parts / store.MARKER).write_text(store.MARKER_TEXT)
    (parts / "config.json").write_text("{}")
    (parts / "late.txt").write_text("mine")
    store.PartStore.remove_folder(parts)
    assert _planted(parts) == [store.MARKER, "late.txt"]


# --- 4. chunk contents on --resume -------------------------------------------------------------

def _edit_upper(path, rid, k):
    """A chunk rewritten by hexcert's own writer, consistent in itself, with other values."""
    df = store._read(path)[0]
    df["upper"] = df["upper"] * 1.5
    write_table(df, path, {"run_id": rid, "chunk": k})


def _flip_bit(path, rng):
    data = bytearray(path.read_bytes())
    i = int(rng.integers(len(data)))
    data[i] ^= 1 << int(rng.integers(8))
    path.write_bytes(bytes(data))


def _damage(kind, parts, files, rid, rng, tmp_path):
    """Damage chunk files; returns how many chunks must now be recomputed beyond the missing."""
    if kind == "edited":
        _edit_upper(files[1], rid, 1)
    elif kind == "edited-no-manifest":
        df = store._read(files[1])[0]
        df.loc[3, "upper"] += 1e-9
        df.to_parquet(files[1], index=False)  # another writer: no hexcert metadata
        (parts / "config.json").unlink()
    elif kind == "duplicate":
        shutil.copyfile(files[0], files[2])  # chunk 0 over chunk 2: rows twice, rows missing
    elif kind == "truncated":
        files[0].write_bytes(files[0].read_bytes()[: files[0].stat().st_size // 2])
    elif kind == "empty":
        files[2].write_bytes(b"")
    elif kind == "foreign":  # chunk 1 of a run at another tolerance, under this run's name
        shutil.copyfile(chunk_files(tmp_path / "other.parts")[1], files[1])
    elif kind == "bit-flip":
        for f in files:
            _flip_bit(f, rng)
        return 3
    elif kind == "all":
        _edit_upper(files[0], rid, 0)
        shutil.copyfile(files[0], files[1])
        _flip_bit(files[2], rng)
        return 3
    return 1


DAMAGE = ["edited", "edited-no-manifest", "duplicate", "truncated", "empty", "foreign",
          "bit-flip", "all"]


@pytest.mark.parametrize("kind", DAMAGE)
def test_resume_recomputes_every_damaged_chunk(tmp_path, monkeypatch, small_chunks, clean,
                                               capsys, kind):
    """Defect 4: --resume used edited, duplicated, bit-flipped chunks silently, and found a
    truncated one only at the end, every later --resume failing the same way."""
    if kind == "foreign":
        interrupted(monkeypatch, tmp_path / "other.parts", tol=hc.Tolerances.uniform(0.02))
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts)
    files = chunk_files(parts)
    assert len(files) == 3
    capsys.readouterr()
    rid = store.run_id(clean.attrs["config"])
    damaged = _damage(kind, parts, files, rid, np.random.default_rng(DAMAGE.index(kind)),
                      tmp_path)
    out = certify(parts, resume=True)
    assert_identical(out, clean)
    assert calls["n"] == N_CHUNKS - 3 + damaged
    err = capsys.readouterr().err
    warned = [line for line in err.splitlines() if "not used, recomputing it" in line]
    assert len(warned) == damaged and all(str(parts) in line for line in warned)
    calls["n"] = 0
    assert_identical(certify(parts, resume=True), clean)  # the next resume uses them all
    assert calls["n"] == 0


def test_csv_chunks_without_pyarrow_are_verified_too(tmp_path, monkeypatch, small_chunks,
                                                     capsys):
    monkeypatch.setattr(store, "chunk_suffix", lambda: ".csv")
    reference = certify(tmp_path / "clean.parts")
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts)
    files = chunk_files(parts)
    assert [f.suffix for f in files] == [".csv"] * 3
    files[0].write_bytes(files[0].read_bytes()[:-300])  # the last rows cut
    files[1].write_bytes(files[1].read_bytes().replace(b",exact,", b",certified,", 1))
    capsys.readouterr()
    assert_identical(certify(parts, resume=True), reference)
    assert calls["n"] == N_CHUNKS - 3 + 2
    assert capsys.readouterr().err.count("not used, recomputing it") == 2


@pytest.mark.slow
def test_resume_after_many_bit_flips(tmp_path, monkeypatch, small_chunks, clean, capsys):
    rng = np.random.default_rng(2024)
    parts = tmp_path / "x.parts"
    calls = interrupted(monkeypatch, parts)
    certify(parts, resume=True)  # every chunk on disk
    for _ in range(25):
        files = chunk_files(parts)
        victim = files[int(rng.integers(len(files)))]
        _flip_bit(victim, rng)
        calls["n"] = 0
        assert_identical(certify(parts, resume=True), clean)
        assert calls["n"] == 1
        assert str(victim) in capsys.readouterr().err


def test_a_corrupt_manifest_is_named(tmp_path, monkeypatch, small_chunks, clean, capsys):
    """Defect 4: a corrupt config.json blocked even a fresh run, without naming the file."""
    parts = tmp_path / "x.parts"
    interrupted(monkeypatch, parts)
    (parts / "config.json").write_text('{"format": "hexcert-parts/1", "run_')
    with pytest.raises(ValueError, match=r"x.parts/config.json: the run store's manifest is "
                                         "corrupt.*without --resume"):
        certify(parts, resume=True)
    capsys.readouterr()
    assert_identical(certify(parts), clean)  # a fresh run replaces the store's own folder
    assert "config.json: corrupt" in capsys.readouterr().err
    (parts / "config.json").write_text("not json")
    (parts / "results-by-hand.csv").write_text("x\n1\n")
    with pytest.raises(ValueError, match="results-by-hand.csv"):
        certify(parts)
    assert (parts / "results-by-hand.csv").read_text() == "x\n1\n"


def test_resume_with_a_changed_configuration_is_refused(tmp_path, monkeypatch, small_chunks):
    parts = tmp_path / "x.parts"
    interrupted(monkeypatch, parts)
    with pytest.raises(ValueError, match="different tolerances"):
        certify(parts, resume=True, tol=hc.Tolerances.uniform(0.02))


# --- interrupted at a random moment ------------------------------------------------------------

def _sigint_then_resume(tmp_path, reference, rng, n, sig=signal.SIGINT):
    """``n`` runs stopped by ``sig`` at seeded random moments, each followed by ``--resume``:
    the table is the uninterrupted run's. SIGKILL leaves the lock of a dead process, which the
    resumed run takes over."""
    argv = ["certify", "jelenkovic2004-table1", "--spacing", "4", "--out", "r.parquet",
            "--quiet"]
    out = tmp_path / "r.parquet"
    lock = tmp_path / "r.parquet.parts.lock"
    for i in range(n):
        for p in (out, tmp_path / "r.parquet.json"):
            p.unlink(missing_ok=True)
        proc = spawn(tmp_path, argv, delay=0.02)
        if rng.random() < 0.2:  # while Python starts
            time.sleep(float(rng.uniform(0.0, 0.5)))
        else:  # while the run works: its chunks, its table, its clean-up
            assert wait_for(lambda p=proc: lock.exists() or p.poll() is not None, WAIT)
            time.sleep(float(rng.uniform(0.0, 1.6)))
        proc.send_signal(sig)
        code, _, err = finish(proc)
        assert code in (0, 130, 1, -signal.SIGINT, -signal.SIGKILL), err  # 1, -2: while starting
        proc = spawn(tmp_path, argv + ["--resume"])
        code, _, err = finish(proc)
        assert code == 0, f"attempt {i}: {err}"
        assert same_result(out, reference), f"attempt {i}: the table differs"
        assert not (tmp_path / "r.parquet.parts").exists()
        assert not lock.exists()


def same_result(path, reference) -> bool:
    """The table file at ``path`` holds the rows, configuration, run identity, units and row
    checksum of the ``reference`` file: everything but its provenance (date, command line)."""
    a, b = read_table(path), read_table(reference)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    drop = {"provenance"}
    return ({k: v for k, v in a.attrs.items() if k not in drop}
            == {k: v for k, v in b.attrs.items() if k not in drop})


@pytest.fixture(scope="module")
def cli_reference(tmp_path_factory):
    """The table of an uninterrupted command-line run (spacing 4, chunks of 400 rows)."""
    folder = tmp_path_factory.mktemp("reference")
    proc = spawn(folder, ["certify", "jelenkovic2004-table1", "--spacing", "4", "--out",
                          "r.parquet", "--quiet"])
    code, _, err = finish(proc)
    assert code == 0, err
    return folder / "r.parquet"


def test_sigint_at_a_random_moment_then_resume_gives_the_same_table(tmp_path, cli_reference):
    _sigint_then_resume(tmp_path, cli_reference, np.random.default_rng(7), 2)


@pytest.mark.slow
def test_sigint_at_many_random_moments(tmp_path, cli_reference):
    _sigint_then_resume(tmp_path, cli_reference, np.random.default_rng(11), 15)


def test_sigkill_at_a_random_moment_then_resume_gives_the_same_table(tmp_path, cli_reference):
    _sigint_then_resume(tmp_path, cli_reference, np.random.default_rng(3), 2, signal.SIGKILL)


@pytest.mark.slow
def test_sigkill_at_many_random_moments(tmp_path, cli_reference):
    _sigint_then_resume(tmp_path, cli_reference, np.random.default_rng(13), 12, signal.SIGKILL)


# --- 5. tables carry their configuration; reports read it from them ----------------------------

@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_the_configuration_round_trips_in_the_table(tmp_path, clean, suffix):
    path = tmp_path / f"t{suffix}"
    write_table(clean, path, table_meta(clean))
    back = read_table(path)
    assert back.attrs["config"] == clean.attrs["config"]
    assert back.attrs["volume"] == clean.attrs["volume"]
    assert back.attrs["run_id"] == store.run_id(clean.attrs["config"])
    pd.testing.assert_frame_equal(back, clean, check_exact=True, check_dtype=suffix == ".parquet")
    assert rows_sha256(back) == rows_sha256(clean)
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        kv = pq.read_schema(path).metadata
        assert json.loads(kv[b"hexcert.config"]) == clean.attrs["config"]
        assert json.loads(kv[b"hexcert.rows"]) == len(clean)
    else:
        head = path.read_text().splitlines()[:6]
        assert head[0] == '# format: "hexcert-table/1"' and any(
            h.startswith("# config: {") for h in head)


def _certified(capsys, tmp_path, name, tol="0.01"):
    out = tmp_path / name
    assert main(["certify", "jelenkovic2004-table1", "--tolerance", tol, "--spacing", "6",
                 "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    return out


def _edit_parquet(path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    i = t.schema.get_field_index("upper")
    upper = pa.array(np.asarray(t.column("upper")) * 0.5)
    pq.write_table(t.set_column(i, "upper", upper).replace_schema_metadata(t.schema.metadata),
                   path)


@pytest.mark.parametrize("damage", ["truncated-csv", "cut-header-csv", "edited-csv",
                                    "edited-parquet", "truncated-parquet", "plain-csv"])
def test_report_of_a_damaged_table_exits_2_naming_it(capsys, tmp_path, damage):
    """Defect 5: ``hexcert report`` rendered a truncated CSV with exit 0."""
    out = _certified(capsys, tmp_path, "r.parquet" if "parquet" in damage else "r.csv")
    data = out.read_bytes()
    if damage == "truncated-csv":
        out.write_bytes(data[: int(len(data) * 0.6)])
    elif damage == "cut-header-csv":
        out.write_bytes(b"".join(line for line in data.splitlines(keepends=True)
                                 if not line.startswith(b"# rows_sha256:")))
    elif damage == "edited-csv":
        out.write_bytes(data.replace(b",exact,", b",fallback,", 1))
    elif damage == "edited-parquet":
        _edit_parquet(out)
    elif damage == "truncated-parquet":
        out.write_bytes(data[: len(data) // 2])
    else:  # the header block dropped: a plain CSV of the same rows
        out.write_bytes(b"".join(line for line in data.splitlines(keepends=True)
                                 if not line.startswith(b"# ")))
    code = main(["report", str(out), "-o", str(tmp_path / "r.html")])
    err = capsys.readouterr().err
    assert code == 2 and str(out) in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()


def test_report_reads_the_configuration_from_the_table_not_a_sidecar(capsys, tmp_path):
    """Defect 5: the report mixed a ``.json`` sidecar of another run with the table."""
    a = _certified(capsys, tmp_path, "a.parquet", tol="0.01")
    b = _certified(capsys, tmp_path, "b.parquet", tol="0.03")
    shutil.copyfile(b.with_name("b.parquet.json"), a.with_name("a.parquet.json"))
    assert main(["report", str(a), "-o", str(tmp_path / "a.html")]) == 0
    text = (tmp_path / "a.html").read_text()
    assert "±0.01" in text and "±0.03" not in text
    a.with_name("a.parquet.json").unlink()
    assert main(["report", str(a), "-o", str(tmp_path / "again.html")]) == 0
    assert (tmp_path / "again.html").read_text() == text


def _text_bytes_one_by_one(col):
    """The canonical form of a text column value by value (``store._canonical_bytes``'s
    fallback, and its definition)."""
    enc = [b"" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v).encode()
           for v in col.tolist()]
    return np.array([len(b) for b in enc], dtype="<i8").tobytes() + b"".join(enc)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.one_of(st.none(), st.just(float("nan")), st.text(max_size=6)), max_size=30),
       st.integers(0, 3), st.booleans())
def test_text_checksum_from_arrow_buffers_is_the_canonical_form(values, start, as_str):
    """Text columns hashed from Arrow's offsets and data give the bytes of the value-by-value
    form, with missing values, non-ASCII text, slices and both pandas text dtypes; columns
    that are not all text take the value-by-value path."""
    col = pd.Series(values, dtype=object)
    if as_str:
        col = col.astype("str") if all(isinstance(v, str) for v in values) else col
    col = col.iloc[start:]
    assert store._canonical_bytes(col) == _text_bytes_one_by_one(col)
    mixed = pd.Series([*values, 7, True], dtype=object)
    assert store._canonical_bytes(mixed) == _text_bytes_one_by_one(mixed)

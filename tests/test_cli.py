import json

import pandas as pd
import pytest

from hexcert import tables
from hexcert.cli import main
from hexcert.store import read_table


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_designs_ik_fk(capsys):
    code, out, _ = run(capsys, "designs")
    assert code == 0 and "wang-xu-6-3" in out
    code, out, _ = run(capsys, "ik", "wang-xu-6-3", "--position", "2", "3", "1",
                       "--euler-deg", "60", "45", "30")
    assert code == 0 and "3.940607" in out and "reachable" in out
    code, out, _ = run(capsys, "fk", "wang-xu-6-3", "--actuators", *["2.352849"] * 6)
    assert code == 0 and "converged: True" in out


def test_workspace_command(capsys, tmp_path):
    code, out, _ = run(capsys, "workspace", "jelenkovic2004-table1", "--spacing", "6",
                       "--out", str(tmp_path / "pts.csv"))
    assert code == 0 and "volume" in out
    assert len(pd.read_csv(tmp_path / "pts.csv")) > 0


def test_certify_writes_table_summary_and_report(capsys, tmp_path):
    out_file = tmp_path / "r.csv"
    code, out, err = run(capsys, "certify", "jelenkovic2004-table1", "--tolerance", "0.01",
                         "--spacing", "6", "--out", str(out_file), "--report",
                         str(tmp_path / "r.html"), "--quiet")
    assert code == 0, err
    assert "avg" in out and "upper" in out and "exact" in out
    t = read_table(out_file)
    assert len(t) > 0 and set(tables.COLUMNS) <= set(t.columns)
    meta = json.loads((tmp_path / "r.csv.json").read_text())
    assert meta["spacing"] == 6.0 and meta["design"] == "jelenkovic2004-table1"
    html = (tmp_path / "r.html").read_text()
    assert "Cross-section x = 0" in html and "data:image/png;base64" in html
    assert "What is certified" in html and "Worst pose" in html
    assert not (tmp_path / "r.csv.parts").exists()
    code, out, _ = run(capsys, "report", str(out_file), "-o", str(tmp_path / "again.html"))
    assert code == 0 and (tmp_path / "again.html").exists()


def test_certify_with_tolerance_file(capsys, tmp_path):
    tol = tmp_path / "tol.toml"
    tol.write_text("all = 0.005\nstrut_length = 0.02\n")
    code, out, err = run(capsys, "certify", "jelenkovic2004-table3", "--tolerances", str(tol),
                         "--spacing", "8", "--out", str(tmp_path / "r.csv"), "--quiet")
    assert code == 0, err


@pytest.mark.parametrize("argv, match", [
    (["certify", "no-such-design", "--out", "x.csv"], "unknown design 'no-such-design'"),
    (["certify", "jelenkovic2004-table1", "--tolerance", "-0.01", "--out", "x.csv"],
     "--tolerance"),
    (["certify", "jelenkovic2004-table1", "--out", "/no/such/folder/x.csv"], "does not exist"),
    (["certify", "jelenkovic2004-table1", "--out", "x.txt"], "expected a file ending"),
    (["certify", "jelenkovic2004-table1", "--spacing", "0", "--out", "x.csv"], "spacing"),
    (["certify", "jelenkovic2004-table1", "--cone-deg", "95", "--out", "x.csv"], "cone_deg"),
    (["report", "missing.parquet", "-o", "r.html"], "no such result file"),
    (["certify", "jelenkovic2004-table1"], "the following arguments are required: --out"),
    (["certify", "jelenkovic2004-table1", "--spacing", "wide", "--out", "x.csv"],
     "invalid float value"),
    (["ik", "wang-xu-6-3", "--position", "nan", "0", "2"], "positions: expected finite"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, monkeypatch, argv, match):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in err


@pytest.mark.parametrize("text, match", [
    ("stiffness = 3\n", "unknown key 'stiffness'"),
    ("strut_length = -1\n", "strut_length: expected non-negative"),
    ("strut_length = [1, 2]\n", "strut_length"),
    ("strut_length = \n", "not a valid TOML"),
    ('__import__("os").system("true")\n', "not a valid TOML"),
])
def test_bad_tolerance_files(capsys, tmp_path, text, match):
    tol = tmp_path / "tol.toml"
    tol.write_text(text)
    code, _, err = run(capsys, "certify", "jelenkovic2004-table1", "--tolerances", str(tol),
                       "--out", str(tmp_path / "x.csv"))
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1


def test_unwritable_output_fails_before_computing(capsys, tmp_path, monkeypatch):
    called = []
    monkeypatch.setattr("hexcert.cli.certify_workspace", lambda *a, **k: called.append(1))
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        import os
        if os.access(ro, os.W_OK):  # running as root: make the target a directory instead
            target = tmp_path / "dir.csv"
            target.mkdir()
            target.chmod(0o500)
            code, _, err = run(capsys, "certify", "jelenkovic2004-table1", "--out", str(target))
            assert code == 2 and "is a folder" in err
        else:
            code, _, err = run(capsys, "certify", "jelenkovic2004-table1", "--out",
                               str(ro / "x.csv"))
            assert code == 2 and "cannot write" in err
    finally:
        ro.chmod(0o700)
    assert called == []


def test_interrupt_exits_130_and_keeps_chunks(capsys, tmp_path, monkeypatch):
    from ._workers import interrupt_on_call

    monkeypatch.setattr(tables, "CHUNK_ROWS", 300)
    chunk, calls = interrupt_on_call(3)
    monkeypatch.setattr(tables, "_chunk_table", chunk)
    out_file = tmp_path / "r.csv"
    argv = ["certify", "jelenkovic2004-table1", "--spacing", "6", "--out", str(out_file),
            "--quiet"]
    code, _, err = run(capsys, *argv)
    assert code == 130 and "--resume" in err
    assert len(list((tmp_path / "r.csv.parts").glob("chunk-*"))) == 2
    calls["off"] = True
    code, out, err = run(capsys, *argv, "--resume")
    assert code == 0, err
    assert len(read_table(out_file)) > 0


def test_compare_command(capsys):
    code, out, _ = run(capsys, "compare", "jelenkovic2004-table1", "jelenkovic2004-table3",
                       "--spacing", "10")
    assert code == 0 and "jelenkovic2004-table3" in out and "upper_avg" in out


def test_certify_on_a_dask_scheduler(capsys, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        code, out, err = run(capsys, "certify", "jelenkovic2004-table1", "--spacing", "8",
                             "--scheduler", cluster.scheduler_address, "--quiet",
                             "--out", str(tmp_path / "d.csv"))
    assert code == 0, err
    local = tmp_path / "l.csv"
    assert main(["certify", "jelenkovic2004-table1", "--spacing", "8", "--quiet",
                 "--out", str(local)]) == 0
    pd.testing.assert_frame_equal(read_table(tmp_path / "d.csv"), read_table(local))


def test_readme_python_example_runs():
    """The README's Python example, as written."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    exec(compile(block, "README.md", "exec"), {})


def test_a_closed_pipe_stops_quietly(tmp_path):
    # `hexcert ... | head` closed our stdout: exit 141 as on SIGPIPE, no "failed" traceback
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "hexcert", "designs"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before anything is printed
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (141, 0), err  # 0: everything fitted in the pipe's buffer
    assert b"failed" not in err and b"Traceback" not in err

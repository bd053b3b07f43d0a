"""The report and the command line as a new user meets them: units, the headline, a table that
describes itself, help on every option, and the report in a real browser (slow)."""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile

import pytest

import hexcert as hc
from hexcert import report
from hexcert.cli import _parser, main
from hexcert.store import read_table
from hexcert.testing import assert_error_below


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    """A Parquet table and its report, as the main job writes them (spacing 4, spec 0.4)."""
    folder = tmp_path_factory.mktemp("run")
    argv = ["certify", "jelenkovic2004-table1", "--tolerance", "0.01", "--spacing", "4",
            "--out", str(folder / "t.parquet"), "--report", str(folder / "r.html"),
            "--spec", "0.4"]
    proc = subprocess.run([sys.executable, "-m", "hexcert", *argv], capture_output=True,
                          text=True, cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return folder, proc.stdout, proc.stderr


def _walk(parser, path="hexcert"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, f"{path} {name}")
        if action.dest != "help":
            yield path, action


def test_every_option_of_every_command_has_help_and_lengths_name_their_unit():
    missing = [f"{p}: {a.option_strings or a.dest}" for p, a in _walk(_parser())
               if not (a.help and a.help.strip())]
    assert missing == []
    for p, a in _walk(_parser()):
        if any(s in a.option_strings for s in ("--spacing", "--tolerance", "--position")):
            assert "length unit" in a.help, (p, a.option_strings)
        if any(s.endswith("-deg") for s in a.option_strings):
            assert "degrees" in a.help, (p, a.option_strings)


def test_python_m_hexcert_and_subcommand_help():
    for argv in (["--help"], ["certify", "--help"], ["report", "--help"]):
        proc = subprocess.run([sys.executable, "-m", "hexcert", *argv], capture_output=True,
                              text=True)
        assert proc.returncode == 0 and "usage: hexcert" in proc.stdout


def test_designs_show_prints_a_file_to_start_from(capsys, tmp_path):
    code, out, _ = run(capsys, "designs", "--show", "jelenkovic2004-table3")
    assert code == 0 and 'units = "mm"' in out
    (tmp_path / "mine.toml").write_text(out)
    mine, builtin = hc.designs.load(tmp_path / "mine.toml"), hc.designs.load("jelenkovic2004-table3")
    assert (mine.rail_start == builtin.rail_start).all() and mine.units == "mm"


def test_design_files_round_trip_their_units(tmp_path):
    d = hc.designs.load("wang-xu-6-3")
    inch = hc.GoughStewart(d.base_joints, d.platform_joints, d.l_min, d.l_max, units="in")
    inch.to_toml(tmp_path / "in.toml")
    assert hc.designs.load(tmp_path / "in.toml").units == "in"
    with pytest.raises(ValueError, match="units"):
        hc.GoughStewart(d.base_joints, d.platform_joints, d.l_min, d.l_max, units="")


def test_ik_of_an_unreachable_pose_exits_1_and_fk_speaks_degrees(capsys):
    code, out, _ = run(capsys, "ik", "jelenkovic2004-table1", "--position", "0", "0", "500")
    assert code == 1 and "not reachable" in out
    code, out, _ = run(capsys, "ik", "wang-xu-6-3", "--position", "2", "3", "1",
                       "--euler-deg", "60", "45", "30")
    lengths = out.split(":")[1].split()[:6]
    code, out, err = run(capsys, "fk", "wang-xu-6-3", "--actuators", *lengths)
    assert code == 0 and "euler zyx (deg):" in out and "position (mm)" in out
    code, out, err = run(capsys, "fk", "jelenkovic2004-table1", "--actuators",
                         *["95"] * 6)
    assert "outside the stroke" in err


def test_certify_prints_units_and_the_worst_case_first(certified):
    folder, out, err = certified
    lines = out.splitlines()
    assert lines[0].startswith("worst case: position error ") and " mm " in lines[0]
    assert lines[1] == "specification 0.4 mm: PASS"
    assert "e+0" not in out and "mm³" in out


def test_the_table_describes_itself_and_its_metadata_round_trips(certified):
    import pyarrow.parquet as pq

    folder, _, _ = certified
    t = read_table(folder / "t.parquet")
    kv = pq.read_schema(folder / "t.parquet").metadata
    meta = {k.decode()[8:]: json.loads(v) for k, v in kv.items() if k.startswith(b"hexcert.")}
    assert meta["config"] == t.attrs["config"] and meta["units"] == t.attrs["units"]
    assert t.attrs["units"] == {"length": "mm", "angle": "deg", "error": "mm",
                                "target": "position"}
    prov = t.attrs["provenance"]
    assert prov["command"].startswith("hexcert certify jelenkovic2004-table1")
    assert {"hexcert", "numpy", "pandas", "cvxpy"} <= set(prov["versions"])
    assert len(prov["inputs_sha256"]["design file"]) == 64 and prov["spec"] == 0.4
    assert "T" in prov["date"] and len(meta["rows_sha256"]) == 64
    assert hc.designs.from_dict(__import__("tomllib").loads(t.attrs["config"]["design_toml"]))


def test_report_of_a_moved_copy_is_the_same_report(certified, tmp_path, capsys):
    folder, _, _ = certified
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.move(str(shutil.copy(folder / "t.parquet", tmp_path / "t.parquet")),
                elsewhere / "t.parquet")
    code, out, err = run(capsys, "report", str(elsewhere / "t.parquet"))
    assert code == 0, err
    assert (elsewhere / "t.html").read_text() == (folder / "r.html").read_text()


def test_report_reads_as_a_document(certified):
    html = (certified[0] / "r.html").read_text()
    assert 'id="worst-case">0.3' in html and "PASS" in html
    assert "strut length 3" in html or "strut length" in html
    assert "dq[" not in html and "lower_mean" not in html and "length units" not in html
    assert "The design" in html and "Provenance" in html and "@media print" in html
    assert "interactive-view" in html and "plotly" in html
    assert "studies/" not in html and "hexcert/" not in html  # no repository paths
    assert "<script src=\"http" not in html  # offline: plotly.js inlined


def test_report_without_plotly_says_what_the_view_needs(certified, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    report.write_report(certified[0] / "t.parquet", tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert 'id="interactive-missing"' in html and "hexcert[interactive]" in html


def test_json_summary_and_a_failed_spec(certified, capsys, tmp_path):
    code, out, _ = run(capsys, "report", str(certified[0] / "t.parquet"), "-o",
                       str(tmp_path / "x.html"), "--spec", "0.3", "--json")
    data = json.loads(out)
    assert code == 3 and data["passed"] is False and data["unit"] == "mm"
    assert 0.3 < data["worst_upper"] < 0.4


def test_orientation_errors_in_degrees_or_microradians(capsys, tmp_path):
    code, out, err = run(capsys, "certify", "jelenkovic2004-table1", "--spacing", "8",
                         "--target", "orientation", "--angle-unit", "urad", "--json",
                         "--out", str(tmp_path / "o.csv"))
    assert code == 0, err
    assert "fewer than 300" in err  # spacing 8 gives a coarse map
    data = json.loads(out)
    assert data["unit"] == "µrad"
    t = read_table(tmp_path / "o.csv")
    assert abs(t["upper"].max() * 1e6 - data["worst_upper"]) < 1e-6
    assert_error_below(t, data["worst_upper"] * 1.01, unit="urad")
    with pytest.raises(AssertionError, match="refusing"):
        assert_error_below(t, 0.4, unit="mm")
    with pytest.raises(AssertionError, match="orientation errors, not position"):
        assert_error_below(t, 1.0, target="position")


def test_compare_writes_its_table_with_units(capsys, tmp_path):
    code, out, err = run(capsys, "compare", "jelenkovic2004-table1", "jelenkovic2004-table3",
                         "--spacing", "10", "--out", str(tmp_path / "c.csv"))
    assert code == 0, err
    assert out.startswith("units: lengths mm") and "e+0" not in out
    t = read_table(tmp_path / "c.csv")
    assert t.attrs["units"]["length"] == "mm" and len(t) == 2


@pytest.mark.slow
def test_report_in_headless_chromium(certified):
    """The report opened by real Chromium, offline: no console error, the interactive view
    drawn, and a screenshot written (``apt-get install chromium``)."""
    exe = report.chromium()
    if exe is None:
        pytest.skip("the chromium binary is not installed (apt-get install chromium)")
    folder = certified[0]
    html = (folder / "r.html").read_text()
    probe = folder / "probe.html"  # a copy that records errors where --dump-dom shows them
    hook = ("<script>window.__errors=[];window.addEventListener('error',e=>__errors.push("
            "String(e.message)));const _e=console.error;console.error=(...a)=>{__errors.push("
            "a.join(' '));_e(...a)};window.addEventListener('load',()=>setTimeout(()=>{"
            "const p=document.createElement('pre');p.id='console-errors';p.textContent="
            "JSON.stringify(__errors);document.body.appendChild(p)},3000));</script>")
    probe.write_text(html.replace("<head>", "<head>" + hook, 1))
    with tempfile.TemporaryDirectory() as profile:
        common = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                  "--enable-unsafe-swiftshader", "--disable-background-networking",
                  "--disable-component-update", f"--user-data-dir={profile}",
                  "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000"]
        dom = subprocess.run(common + ["--dump-dom", probe.as_uri()], capture_output=True,
                             text=True, timeout=180)
        shot = folder / "report.png"
        subprocess.run(common + ["--window-size=1200,3000", f"--screenshot={shot}",
                                 (folder / "r.html").as_uri()], capture_output=True,
                       timeout=180)
    errors = [line for line in dom.stderr.splitlines()
              if "CONSOLE" in line and ("Uncaught" in line or "Error" in line)]
    assert errors == []
    assert '<pre id="console-errors">[]</pre>' in dom.stdout
    assert "plot-container" in dom.stdout and "<canvas" in dom.stdout  # plotly drew the view
    assert shot.is_file() and shot.stat().st_size > 50_000


def _pages(pdf) -> int:
    """``/Type /Page`` objects of a PDF (not ``/Type /Pages``, the page tree)."""
    import re

    return len(re.findall(rb"/Type\s*/Page(?![a-zA-Z])", pdf.read_bytes()))


@pytest.mark.slow
def test_report_to_pdf_with_headless_chromium(certified, tmp_path, capsys):
    """``hexcert report FILE --pdf``: a real PDF of several pages (``apt-get install
    chromium``)."""
    if report.chromium() is None:
        pytest.skip("no chromium binary found on PATH (tried "
                    f"{', '.join(report.CHROMIUM_NAMES)}); apt-get install chromium")
    pdf = tmp_path / "r.pdf"
    code, out, err = run(capsys, "report", str(certified[0] / "t.parquet"), "-o",
                         str(tmp_path / "r.html"), "--pdf", str(pdf))
    assert code == 0, err
    assert f"and {pdf}" in out
    assert pdf.read_bytes().startswith(b"%PDF") and _pages(pdf) >= 2


def _fake_chromium(tmp_path, script: str):
    exe = tmp_path / "chromium"
    exe.write_text("#!/bin/sh\n" + script)
    exe.chmod(0o755)
    return str(exe)


def test_a_failed_chromium_run_exits_1_with_one_line(certified, tmp_path, capsys, monkeypatch):
    exe = _fake_chromium(tmp_path, "echo 'crashed: no display' >&2\necho 'second line' >&2\n"
                         "exit 5\n")
    monkeypatch.setattr(report, "chromium", lambda: exe)
    code, _, err = run(capsys, "report", str(certified[0] / "t.parquet"), "-o",
                       str(tmp_path / "r.html"), "--pdf")
    assert code == 1 and err.startswith("hexcert: failed: RuntimeError: chromium could not")
    assert len(err.strip().splitlines()) == 1 and "exit 5" in err and "crashed" in err
    monkeypatch.setattr(report, "chromium", lambda: None)
    code, _, err = run(capsys, "report", str(certified[0] / "t.parquet"), "-o",
                       str(tmp_path / "other.html"), "--pdf")
    assert code == 2 and "needs Chromium" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "other.html").exists()  # refused before any work


def test_certify_report_pdf(tmp_path, capsys, monkeypatch):
    """``certify --report r.html --pdf``: the PDF printed from the report, beside it (a stand-in
    browser that writes what it is asked to); ``--pdf`` without ``--report`` is bad input."""
    exe = _fake_chromium(tmp_path, 'for a in "$@"; do case "$a" in --print-to-pdf=*) '
                         'printf "%%PDF-1.4 stand-in" > "${a#--print-to-pdf=}";; esac; done\n')
    monkeypatch.setattr(report, "chromium", lambda: exe)
    argv = ["certify", "jelenkovic2004-table1", "--spacing", "8", "--quiet",
            "--out", str(tmp_path / "t.csv")]
    code, _, err = run(capsys, *argv, "--report", str(tmp_path / "r.html"), "--pdf")
    assert code == 0, err
    assert (tmp_path / "r.pdf").read_bytes().startswith(b"%PDF")
    code, _, err = run(capsys, *argv, "--pdf")
    assert code == 2 and "--pdf: needs --report" in err

"""Bad input is a clear error, and resources are bounded (regression tests, and a property
test over random bad design and tolerance files through ``hexcert.cli.main``)."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hexcert import GoughStewart, Tolerances, designs
from hexcert._checks import as_array, as_scalar
from hexcert.cli import main
from hexcert.exceptions import InputError, InputTypeError

TABLE1 = designs.load("jelenkovic2004-table1")
GOOD = """type = "gough-stewart"
name = "mine"
[from_radii]
r_base = 50.0
r_platform = 30.0
alpha_deg = 50.0
beta_deg = 20.0
l_min = 40.0
l_max = 60.0
joint_cone_deg = 40.0
l_tool = 10.0
"""


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def certify_args(tmp_path, design="jelenkovic2004-table1", *extra):
    return ["certify", design, "--spacing", "20", "--out", tmp_path / "r.csv", "--quiet",
            *extra]


def one_error_line(code, err, match=""):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and match in lines[0], err
    return lines[0]


# --- strings and booleans are not numbers ----------------------------------------------------

@pytest.mark.parametrize("value", ["50", True, np.bool_(True), b"5"])
def test_strings_and_booleans_are_not_numbers(value):
    with pytest.raises(TypeError, match="r: expected a number"):
        as_scalar(value, "r")
    with pytest.raises(TypeError, match="a: expected numbers"):
        as_array([1.0, value], "a")
    with pytest.raises(TypeError):
        Tolerances(strut_length=value)


def test_input_errors_keep_the_api_contract():
    assert issubclass(InputError, ValueError) and issubclass(InputTypeError, TypeError)
    with pytest.raises(ValueError):
        as_scalar(float("nan"), "x")
    with pytest.raises(TypeError):
        GoughStewart.from_radii("50", 30, 50, 20, 40, 60, 40, 10)


@pytest.mark.parametrize("edit, match", [
    (("r_base = 50.0", 'r_base = "50"'), "r_base"),
    (("r_base = 50.0", "r_base = true"), "r_base"),
    (("joint_cone_deg = 40.0", "joint_cone_deg = [1, 2]"), "joint_cone_deg"),
    (("l_max = 60.0", "l_max = nan"), "l_max"),
    (("l_max = 60.0", "l_max = 1e308"), "reach"),
    (('name = "mine"', 'name = 5'), "name"),
])
def test_bad_design_files_exit_2(capsys, tmp_path, edit, match):
    f = tmp_path / "d.toml"
    f.write_text(GOOD.replace(*edit))
    code, _, err = run(capsys, *certify_args(tmp_path, f))
    one_error_line(code, err, match)


def test_long_values_are_cut_and_escapes_escaped(capsys, tmp_path):
    f = tmp_path / "d.toml"
    f.write_text(GOOD.replace("r_base = 50.0", "r_base = [" + "1," * 500_000 + "1]"))
    code, _, err = run(capsys, *certify_args(tmp_path, f))
    assert len(one_error_line(code, err, "r_base")) < 500
    f.write_text(GOOD.replace('name = "mine"', 'name = "\\u001b[31mred"'))
    code, out, err = run(capsys, "workspace", f, "--spacing", "20")
    assert code == 0 and "\x1b" not in out and "\\x1b[31mred" in out
    f.write_text(GOOD + '"\\u001b[2J" = 1\n')
    code, _, err = run(capsys, *certify_args(tmp_path, f))
    assert "\x1b" not in one_error_line(code, err, "unknown key")


# --- tolerance files -------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("", "empty tolerance file"),
    ("# nothing\n", "empty tolerance file"),
    ("all = true\n", "all"),
    ('strut_length = "0.01"\n', "strut_length"),
    ("base_joint = [[1, 2], [3]]\n", "base_joint"),
    ("all = inf\n", "all"),
])
def test_bad_tolerance_files_exit_2(capsys, tmp_path, text, match):
    f = tmp_path / "t.toml"
    f.write_text(text)
    code, _, err = run(capsys, *certify_args(tmp_path, "jelenkovic2004-table1",
                                             "--tolerances", f))
    one_error_line(code, err, match)


def test_slider_on_a_gough_stewart_design_warns(capsys, tmp_path):
    f = tmp_path / "t.toml"
    f.write_text("slider = 0.01\nstrut_length = 0.01\n")
    code, _, err = run(capsys, *certify_args(tmp_path, "jelenkovic2004-table1",
                                             "--tolerances", f))
    assert code == 0 and "slider is not an error source of this design" in err
    f.write_text("slider = 0.01\n")
    code, _, err = run(capsys, *certify_args(tmp_path, "jelenkovic2004-table1",
                                             "--tolerances", f))
    assert code == 0 and "is zero; every bound will be 0" in err


# --- exit codes ------------------------------------------------------------------------------

@pytest.mark.parametrize("exc", [ValueError("internal"), RuntimeError("internal"),
                                 TypeError("internal")])
def test_internal_errors_exit_1(capsys, tmp_path, monkeypatch, exc):
    def boom(*a, **k):
        raise exc

    monkeypatch.setattr("hexcert.cli.certify_workspace", boom)
    code, _, err = run(capsys, *certify_args(tmp_path))
    assert code == 1 and err.startswith("hexcert: failed:") and len(err.splitlines()) == 1


def test_existing_output_is_overwritten_with_notice(capsys, tmp_path):
    (tmp_path / "r.csv").write_text("old")
    code, _, err = run(capsys, *certify_args(tmp_path))
    assert code == 0 and "overwriting the existing file" in err
    assert (tmp_path / "r.csv").read_text() != "old"


# --- resources -------------------------------------------------------------------------------

def test_fine_spacing_is_refused_before_computing(capsys, tmp_path):
    import time
    t0 = time.perf_counter()
    code, _, err = run(capsys, "certify", "jelenkovic2004-table1", "--spacing", "0.2",
                       "--out", tmp_path / "r.csv")
    line = one_error_line(code, err, "--spacing")
    assert "poses" in line and "GiB" in line and "--max-poses" in line
    assert time.perf_counter() - t0 < 20
    for spacing in ("1e-300", "inf", "nan", "-1"):
        code, _, err = run(capsys, "certify", "jelenkovic2004-table1", "--spacing", spacing,
                           "--out", tmp_path / "r.csv")
        one_error_line(code, err, "spacing")


def test_jobs_are_capped_at_the_cores(capsys, tmp_path):
    code, _, err = run(capsys, *certify_args(tmp_path), "--jobs", "64")
    assert code == 0 and f"this machine has {os.cpu_count()} cores" in err


@pytest.mark.parametrize("argv", [["--rings", "100000"], ["--azimuths", "0"],
                                  ["--rings", "-1"], ["--rings", "40", "--azimuths", "40"],
                                  ["--jobs", "0"], ["--max-poses", "0"]])
def test_orientation_counts_are_bounded(capsys, tmp_path, argv):
    code, _, err = run(capsys, *certify_args(tmp_path), *argv)
    one_error_line(code, err)


@pytest.mark.parametrize("text, match", [
    ("a" + ".a" * 100_000 + " = 1\n", "dotted key"),
    ("x = " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper"),
    ("x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n", "nested deeper"),
    ("".join(f"k{i} = 1\n" for i in range(20_000)), "keys"),
    ("# " + "x" * (1 << 20) + "\n", "larger than"),
])
def test_file_limits(capsys, tmp_path, text, match):
    f = tmp_path / "d.toml"
    f.write_text(text)
    code, _, err = run(capsys, *certify_args(tmp_path, f))
    one_error_line(code, err, match)
    code, _, err = run(capsys, *certify_args(tmp_path, "jelenkovic2004-table1",
                                             "--tolerances", f))
    one_error_line(code, err, match)


# --- property: random bad files --------------------------------------------------------------

DESIGN_KEYS = ["r_base", "r_platform", "alpha_deg", "beta_deg", "l_min", "l_max",
               "joint_cone_deg", "l_tool"]
TOLERANCE_KEYS = ["all", "strut_length", "slider", "base_joint", "base_joint_centre",
                  "platform_joint", "platform_joint_centre"]
BAD_VALUES = st.sampled_from([
    '"50"', "true", "false", "nan", "inf", "-inf", "[1, 2]", "[]", "[[1]]", '["a"]',
    "{a = 1}", "1979-05-27", "[true, 1.0]", "-1.0", "[" * 40 + "]" * 40, "1e400",
])


@st.composite
def bad_design(draw):
    kind = draw(st.sampled_from(["value", "unknown", "missing", "raw"]))
    lines = dict(line.split(" = ", 1) for line in GOOD.splitlines() if " = " in line)
    if kind == "value":
        key = draw(st.sampled_from(DESIGN_KEYS))
        lines[key] = draw(BAD_VALUES)
        return _design_text(lines), key
    if kind == "unknown":
        key = draw(st.sampled_from(["stiffness", "r_bse", "mass"]))
        lines[key] = "1.0"
        return _design_text(lines), key
    if kind == "missing":
        key = draw(st.sampled_from(DESIGN_KEYS[:6]))
        del lines[key]
        return _design_text(lines), key
    raw = draw(st.sampled_from([b"", b"\xff\xfe\x00", b"type = ", b"a" + b".a" * 50 + b"=1",
                                b"x = " + b"[" * 100 + b"]" * 100, b'type = "hexapod"']))
    return raw, ""


def _design_text(lines: dict) -> bytes:
    head = [f"{k} = {v}" for k, v in lines.items() if k in ("type", "name")]
    body = [f"{k} = {v}" for k, v in lines.items() if k not in ("type", "name")]
    return "\n".join(head + ["[from_radii]"] + body).encode() + b"\n"


@st.composite
def bad_tolerances(draw):
    kind = draw(st.sampled_from(["value", "unknown", "raw"]))
    if kind == "value":
        key = draw(st.sampled_from(TOLERANCE_KEYS))
        value = draw(st.one_of(BAD_VALUES, st.sampled_from(["[1, 2, 3, 4]", "[[1, 2]]"])))
        if key != "all" and value in ("[1, 2]", "[]"):
            value = "[[[1]]]"
        good = draw(st.sampled_from(["", "strut_length = 0.01\n" if key == "all"
                                     else "all = 0.01\n"]))
        return f"{good}{key} = {value}\n".encode(), key
    if kind == "unknown":
        key = draw(st.sampled_from(["stiffness", "strut", "ALL"]))
        return f"{key} = 0.01\n".encode(), key
    raw = draw(st.sampled_from([b"", b"\n\n# comment\n", b"\xc3\x28 = 1", b"all = ",
                                b"x" + b".x" * 60 + b" = 1"]))
    return raw, ""


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.one_of(bad_design().map(lambda c: ("design",) + c),
                      bad_tolerances().map(lambda c: ("tolerances",) + c)))
def test_random_bad_files_exit_2_with_one_line(capsys, tmp_path, case):
    which, data, field = case
    f = tmp_path / "input.toml"
    f.write_bytes(data)
    if which == "design":
        argv = certify_args(tmp_path, f)
    else:
        argv = certify_args(tmp_path, "jelenkovic2004-table1", "--tolerances", f)
    code, out, err = run(capsys, *argv)
    line = one_error_line(code, err, field)
    assert str(f) in line or "input.toml" in line


def test_tolerance_beyond_the_float_range_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, *certify_args(tmp_path), "--tolerance", "1e308")
    one_error_line(code, err, "outside the range")

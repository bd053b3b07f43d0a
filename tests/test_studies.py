"""The studies' quick runs (slow: `python -m pytest -m slow`)."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["wang_xu_6_3", "jelenkovic2004", "nonlinear_validation", "design_comparison",
         "relaxation_gap", "tolerance_allocation"]


@pytest.mark.slow
def test_quick_studies_run_and_write_results(tmp_path):
    start = time.perf_counter()
    for name in QUICK:
        out = tmp_path / name
        subprocess.run([sys.executable, str(ROOT / "studies" / name / "run.py"), "--quick",
                        "--out", str(out)], check=True, capture_output=True)
        text = (out / "results.md").read_text()
        assert "Produced by `python studies/" in text and "nan" not in text.split("|")[0]
    # the four studies of the paper reproduction together, as promised in the README
    assert time.perf_counter() - start < 240


@pytest.mark.slow
def test_quick_fold_census_runs(tmp_path):
    """``folds.py --quick`` (every 20th pose of the main job's map at t/size 1e-2)."""
    subprocess.run([sys.executable, str(ROOT / "studies" / "nonlinear_validation" / "folds.py"),
                    "--quick", "--out", str(tmp_path)], check=True, capture_output=True)
    text = (tmp_path / "results-folds-quick.md").read_text()
    assert "can carry a finite bound" in text and "among those with a fold: 0 " in text


@pytest.mark.slow
def test_quick_start_boxes_run(tmp_path):
    """``start_boxes.py --quick`` (three map poses at t/size 1e-2, where the pose boxes stop)."""
    subprocess.run([sys.executable, str(ROOT / "studies" / "nonlinear_validation" /
                                        "start_boxes.py"), "--quick", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    text = (tmp_path / "results-start-boxes-quick.md").read_text()
    assert "out of tests on the faces" in text and "(2.5, 1.3)" in text
    assert "| wang-xu-6-3 | orientation |" in text

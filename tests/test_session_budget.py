"""The error budget in sessions: a digital twin posed with an estimated camera, results.csv and
summary.json per term, the reference instruments of session.toml and the acceptance margins."""

import json
import math

import pandas as pd
import pytest

from workbench.analysis import analyse_session
from workbench.analysis.acceptance import _criterion
from workbench.camera import load_camera
from workbench.cli import main
from workbench.errors import UserError
from workbench.sessions.config import load_session_config, save_session_config
from workbench.sessions.instruments import PAPER_INSTRUMENTS
from workbench.sessions.results import TERM_SIGMA_COLUMNS, read_results_csv


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """The smoke preset, the camera calibrated from 4 simulated yard views, run once."""
    out = tmp_path_factory.mktemp("twin") / "yard"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--calibrate-views", "4"]) == 0
    cfg = load_session_config(out)
    cfg.truth = PAPER_INSTRUMENTS
    save_session_config(cfg, force=True)
    assert main(["run", str(out), "--workers", "2"]) == 0
    return out


def test_the_twin_is_posed_with_the_estimated_camera(twin):
    est, true = load_camera(twin / "camera.yaml"), load_camera(twin / "camera_true.yaml")
    assert est.intrinsics_covariance() is not None and true.intrinsics_covariance() is None
    assert est.fx != true.fx and abs(est.fx / true.fx - 1) < 0.01
    assert "calibrated from 4 simulated yard views" in load_session_config(twin).notes


def test_results_and_summary_carry_every_term(twin):
    df = read_results_csv(twin / "results.csv")
    ok = df[df["ok"] == 1]
    assert set(TERM_SIGMA_COLUMNS) <= set(df.columns) and len(ok) == len(df)
    assert ok["sigma_camera_depth_mm"].gt(0).all() and ok["sigma_print_depth_mm"].isna().all()
    total = (ok["sigma_corners_depth_mm"] ** 2 + ok["sigma_camera_depth_mm"] ** 2) ** 0.5
    assert (abs(ok["sigma_depth_mm"] - total) < 1e-9 * total).all()
    s = json.loads((twin / "summary.json").read_text())
    assert s["unknown_terms"] == ["print"] and "marker measured" in s["unknown_term_notes"][0]
    assert s["sigma_terms"]["print"] is None and s["sigma_terms"]["camera"]["depth_mm"] > 0
    assert s["error_budget"]["instruments"]["depth_sigma_mm"] == 1.0
    fused = s["configs"][0]["fused"]
    # the camera term is common to the frames: fusing them does not shrink it
    cam = ok[ok["config"] == s["configs"][0]["config"]]["sigma_camera_depth_mm"]
    assert fused["sigma_terms"]["camera"]["depth_mm"] == pytest.approx(math.sqrt((cam ** 2).mean()))
    assert fused["sigma"]["depth_mm"] >= fused["sigma_terms"]["camera"]["depth_mm"]


def test_analysis_budget_and_instrument_allowance(twin):
    a = analyse_session(twin)
    assert a.instruments == PAPER_INSTRUMENTS and a.budget is not None
    depth = next(c for c in a.criteria if c.name == "max |depth error|")
    assert depth.allowance == pytest.approx(2.0) and "2 sigma" in depth.note
    assert a.summary()["error_budget"]["rows"][0]["dominant"] in ("corners", "camera", "truth")
    # a margin inside the instrument's allowance is not conclusive, whatever the verdict
    c = _criterion("max |depth error|", 21.0, 22.0, "<=", "mm", allowance=2.0)
    assert c.passed and not c.conclusive and "cannot tell" in c.note
    assert _criterion("max |depth error|", 15.0, 22.0, "<=", "mm", allowance=2.0).conclusive


def test_truth_table_is_checked(twin, tmp_path):
    toml = (twin / "session.toml").read_text()
    assert "[truth]" in toml and "laser rangefinder" in toml
    bad = tmp_path / "s"
    bad.mkdir()
    (bad / "session.toml").write_text(toml.replace("depth_sigma_mm = 1.0", "depth_sigma_mm = -1"))
    with pytest.raises(UserError, match="depth_sigma_mm must be a positive number"):
        load_session_config(bad)
    (bad / "session.toml").write_text(toml.replace("depth_sigma_mm = 1.0", "depth_sigma = 1.0"))
    with pytest.raises(UserError, match="not a \\[truth\\] key"):
        load_session_config(bad)


def test_old_results_without_term_columns_ask_for_a_rerun(twin, tmp_path):
    df = pd.read_csv(twin / "results.csv", comment="#").drop(columns=list(TERM_SIGMA_COLUMNS))
    path = tmp_path / "results.csv"
    df.to_csv(path, index=False)
    with pytest.raises(UserError, match="--force"):
        read_results_csv(path)


def test_the_report_shows_the_budget(twin, tmp_path):
    import pypdfium2 as pdfium

    out = tmp_path / "acceptance.pdf"
    assert main(["report", str(twin), "--out", str(out)]) == 0
    doc = pdfium.PdfDocument(str(out))
    text = "".join(doc[i].get_textpage().get_text_range() for i in range(len(doc)))
    assert "Error budget" in text and "near (" in text and "print term unknown" in text
    assert "reference instrument explains up to 2 mm" in text   # the [truth] rangefinder's allowance

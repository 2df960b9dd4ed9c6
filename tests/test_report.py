"""The acceptance report: pages, headings, figures, summary.json against
results.csv, no overwrite without force, no partial PDF on bad input."""

import json

import pandas as pd
import pypdfium2 as pdfium
import pytest

from workbench.analysis.synthetic import synthetic_results, write_synthetic_session
from workbench.camera import paper_camera, save_camera
from workbench.cli import main
from workbench.errors import UserError
from workbench.reports.acceptance import FIGURES, HEADINGS, write_session_report
from workbench.sessions.results import read_results_csv


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    df = synthetic_results(limits_mm={0.0: 6100, 45.0: 4600}, failure={0.0: "detection", 45.0: "jump"},
                           frames_per_config=6, seed=11)
    folder = write_synthetic_session(tmp_path_factory.mktemp("s") / "yard-1", df)
    cam = paper_camera().with_(rms_px=0.21, std={"fx": 4.5, "fy": 4.4, "cx": 1.5, "cy": 1.2},
                               extra={"verdict": "GOOD", "verdict_reasons": ""})
    save_camera(cam, folder / "camera.yaml")
    return folder


@pytest.fixture(scope="module")
def report(session):
    return write_session_report(session)


def test_pdf_pages_headings_and_figures(report):
    analysis, files = report
    doc = pdfium.PdfDocument(str(files.pdf))
    assert len(doc) == 8
    text = "\n".join(doc[i].get_textpage().get_text_range() for i in range(len(doc)))
    for heading in HEADINGS:
        assert heading in text
    assert "Overall result: FAIL" in text and "d6541_p0" in text and "d5015_p45" in text
    assert "3172.2" in text  # part 6: fx from the camera file, with its sigma
    bitmap = doc[2].render(scale=0.5).to_numpy()  # the box-plot page carries ink, not a blank page
    assert bitmap.shape[0] > 300 and (bitmap[..., :3] < 128).mean() > 0.005
    for name in FIGURES:
        png = files.figures[name].read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_summary_json_agrees_with_results_csv(session, report):
    _, files = report
    summary = json.loads(files.acceptance_json.read_text())
    df = read_results_csv(session / "results.csv")
    ok = df[df.ok == 1]
    assert summary["frames"] == len(df) and summary["detected"] == len(ok)
    errs = (ok.true_depth_mm - ok.depth_mm).abs()
    assert summary["errors_all_detected"]["depth_mm"]["max"] == pytest.approx(errs.max(), rel=1e-5)
    assert summary["errors_all_detected"]["pitch_deg"]["mean"] == pytest.approx(
        (ok.true_pitch_deg - ok.pitch_deg).abs().mean(), rel=1e-5)
    md = {m["pitch_group_deg"]: m for m in summary["max_detectable_depth"]}
    assert md[0.0]["depth_mm"] == 6032 and md[45.0]["depth_mm"] == 4506 and md[45.0]["first_failing_config"] == "d5015_p45"
    inside = ok[ok.true_depth_mm <= 7000]
    row = next(c for c in summary["criteria"] if c["name"] == "max |depth error|")
    assert row["measured"] == pytest.approx((inside.true_depth_mm - inside.depth_mm).abs().max(), rel=1e-5)
    assert summary["overall"] == "FAIL" and summary["camera"]["rms_px"] == pytest.approx(0.21)
    configs = pd.read_csv(files.configurations_csv)
    assert len(configs) == 24 and configs.frames.sum() == len(df)
    assert configs.set_index("config").at["d6541_p0", "detection_rate"] == pytest.approx(
        ok.config.eq("d6541_p0").sum() / df.config.eq("d6541_p0").sum())


def test_no_overwrite_without_force_then_force(session, report):
    _, files = report
    before = files.pdf.read_bytes()
    with pytest.raises(UserError, match="--force"):
        write_session_report(session)
    assert files.pdf.read_bytes() == before
    _, again = write_session_report(session, force=True)
    assert again.pdf.stat().st_size > 20_000


def test_thresholds_file_flips_verdict(session, tmp_path):
    th = tmp_path / "loose.toml"
    th.write_text("max_depth_error_mm = 1000\nrequired_depth_mm = 4000\n")
    analysis, files = write_session_report(session, tmp_path / "loose.pdf", thresholds=th)
    assert analysis.passed and json.loads(files.acceptance_json.read_text())["overall"] == "PASS"
    th.write_text("max_depth_error_mm = 1000\nrequired_depth_mm = 4000\nmax_pitch_error_deg = 0.5\n")
    analysis, _ = write_session_report(session, tmp_path / "tight" / "r.pdf", thresholds=th)
    assert not analysis.passed


def test_bad_input_leaves_no_pdf(tmp_path, session):
    df = synthetic_results(frames_per_config=2, seed=1)
    s = write_synthetic_session(tmp_path / "s", df)
    (s / "results.csv").unlink()
    for args, words in (([str(s)], "run the session first"),):
        with pytest.raises(UserError, match=words):
            write_session_report(*args)
    (s / "results.csv").write_text("# workbench results\nframe,image,config\n0,a.png,d1")
    with pytest.raises(UserError, match="results.csv"):
        write_session_report(s)
    bad = tmp_path / "bad.toml"
    bad.write_text("max_depth_error_mm = [")
    out = tmp_path / "out" / "r.pdf"
    assert main(["report", str(session), "--out", str(out), "--thresholds", str(bad)]) == 2
    assert not out.exists() and not (s / "report").exists()
    assert not any(p.suffix == ".pdf" for p in tmp_path.rglob("*"))


def test_cli_report_json(session, tmp_path, capsys):
    out = tmp_path / "cli" / "acceptance.pdf"
    assert main(["report", str(session), "--out", str(out), "--json"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["overall"] == "FAIL" and line["files"]["pdf"] == str(out) and out.is_file()
    assert main(["report", str(session), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err


def test_two_named_reports_in_one_folder_keep_their_own_files(session, tmp_path):
    """--out yard-1.pdf then --out yard-2.pdf into one folder: neither needs --force and each
    summary names its own PDF (a fixed acceptance.json would be refused, or with --force the
    first report's summary silently replaced)."""
    out = tmp_path / "reports"
    for name in ("yard-1", "yard-2"):
        assert main(["report", str(session), "--out", str(out / f"{name}.pdf"), "--json"]) == 0
    one, two = (json.loads((out / f"{n}.json").read_text()) for n in ("yard-1", "yard-2"))
    assert one["files"]["pdf"] == str(out / "yard-1.pdf") and two["files"]["pdf"] == str(out / "yard-2.pdf")
    assert (out / "yard-1-configurations.csv").is_file() and (out / "yard-2-fig-sigma.png").is_file()
    assert not (out / "acceptance.json").exists()


def test_a_report_never_replaces_the_session_s_own_files(session, tmp_path, capsys):
    """--out SESSION/summary.pdf names its summary SESSION/summary.json: the run record. Refused
    with and without --force (--force replaced it, and the session then read as never run); and
    the text output names the figures a named report really wrote (STEM-fig-*.png)."""
    import shutil

    work = tmp_path / "s"
    shutil.copytree(session, work)
    record = (work / "summary.json").read_bytes()
    for force in ([], ["--force"]):
        assert main(["report", str(work), "--out", str(work / "summary.pdf"), *force]) == 2
        err = capsys.readouterr().err
        assert "the session's own file" in err and len(err.strip().splitlines()) == 1
    assert (work / "summary.json").read_bytes() == record and not (work / "summary.pdf").exists()
    assert main(["report", str(work), "--out", str(work / "r" / "yard-3.pdf")]) == 0
    out = capsys.readouterr().out
    assert f"figures:  {work / 'r' / 'yard-3-fig-*.png'}\n" in out and (work / "r" / "yard-3-fig-sigma.png").is_file()


def test_overrides_mapping_applies_after_file(session, tmp_path):
    analysis, _ = write_session_report(session, tmp_path / "o.pdf",
                                       overrides={"max_depth_error_mm": 1000, "required_depth_mm": "none"})
    assert analysis.thresholds.max_depth_error_mm == 1000 and analysis.thresholds.required_depth_mm is None
    assert not any(c.name.startswith("max detectable depth") for c in analysis.criteria)
    with pytest.raises(UserError, match="unknown threshold"):
        write_session_report(session, tmp_path / "p.pdf", overrides={"depth_err": 3})
    assert not (tmp_path / "p.pdf").exists()


def test_long_configuration_names_stay_on_the_page(tmp_path):
    """A long configuration label in the maximum-depth findings wraps inside the page."""
    from pdfcheck import page_texts

    long = "range_d5015_p45_yard_north_gate_camera_2"
    df = synthetic_results(limits_mm={0.0: 6100, 45.0: 4600}, failure={0.0: "detection", 45.0: "jump"},
                           frames_per_config=3, seed=11)
    df["config"] = df["config"].replace({"d5015_p45": long})
    _, files = write_session_report(write_synthetic_session(tmp_path / "s", df))
    pages = page_texts(files.pdf)
    assert "the next configuration (5.0 m) failed" in pages[1].text
    for page in pages:
        assert not len(page.outside(margin_pt=12))


# ---- the PDF as a client reads it ---------------------------------------------------
def _texts(pdf):
    from pdfcheck import page_texts
    return page_texts(pdf)


def test_every_page_has_its_footer_and_no_text_runs_off_the_page(report):
    _, files = report
    pages = _texts(files.pdf)
    n = len(pages)
    for i, page in enumerate(pages, start=1):
        assert f"page {i} of {n}" in page.text
        assert "site-acceptance report — yard-1" in page.text
        assert not len(page.outside(margin_pt=12)), (i, page.outside(12)[:3])
        assert "SIMULATED DATA" not in page.text  # a measured session carries no watermark


def test_page_one_has_verdict_headline_figures_limits_margins_and_sign_off(report):
    analysis, files = report
    first = _texts(files.pdf)[0].text
    for needle in ("Overall result: FAIL", "1 of 4 acceptance criteria met",
                   "max detectable depth, pitch 0° 6.0 m ≥ 7 m -1.0 m FAIL",
                   "max detectable depth, pitch 45° 4.5 m ≥ 7 m -2.5 m FAIL",
                   "max |pitch error|", "≤ 8.5°", "max |depth error|", "≤ 22 mm",
                   "frames used (with a pose, in the working range)",
                   "Required working depth 7 m: from the workbench default",
                   "configurations with true depth up to 7.0 m",
                   "Calibration GOOD: RMS 0.210 px", "no frame was ambiguous",
                   "What to do next", "Use a marker 1.16x larger", "place the camera within 6.0 m",
                   "Prepared by", "Checked by", "Accepted by (client)", "signature"):
        assert needle in first, needle
    # units: ranges in m, errors in mm and degrees; no paths a client does not have
    assert "results.csv" not in first and str(analysis.info["session_dir"]) not in first
    whole = " ".join(p.text for p in _texts(files.pdf))
    assert "docs/reports.md" not in whole and "Results file" not in whole
    assert "6.0 m; the next configuration (6.5 m) failed: detection rate 33% < 80%" in whole


def test_a_simulated_session_is_watermarked_on_every_page(session, tmp_path):
    from workbench.analysis import analyse_session
    from workbench.reports.acceptance import build_acceptance_report

    analysis = analyse_session(session)
    analysis.info.update(operator="workbench simulate", notes="synthetic: smoke; 1 frame per configuration")
    files = build_acceptance_report(analysis, tmp_path / "sim" / "acceptance.pdf")
    pages = _texts(files.pdf)
    assert all("SIMULATED DATA" in p.text for p in pages)
    assert all("not a measurement on site" in p.text for p in pages)
    from pdfcheck import render_grey
    grey = render_grey(files.pdf, page=len(pages) - 1, dpi=40)  # the watermark is drawn, not only text
    assert (grey < 250).mean() > 0.01


def test_box_plots_are_scaled_to_the_errors_not_to_the_limit(session):
    """A pitch limit far above every error must not squash the boxes: the axis ends
    near the largest error and the limit is a note, not a line at the top."""
    from workbench.analysis import analyse_session
    from workbench.reports import figures

    a = analyse_session(session)
    fig = figures.error_boxes(a.frames, a.configs, "err_pitch_deg", "pitch", "°", 500.0, 7000.0)
    top = fig.axes[0].get_ylim()[1]
    assert top < 20  # errors of a few degrees; a 0..500 axis would make every box flat
    notes = [t.get_text() for t in fig.axes[0].texts]
    assert any("limit 500° (above the scale" in t for t in notes)
    assert {"6", "2"} <= set(notes)  # n per box (6 frames; 2 detected beyond the range)


def test_cli_report_summary_names_the_working_range(session, tmp_path, capsys):
    assert main(["report", str(session), "--out", str(tmp_path / "r" / "acceptance.pdf")]) == 0
    out = capsys.readouterr().out
    assert "accuracy figures: configurations with true depth up to 7.0 m (the required working depth)" in out
    assert "max detectable depth at pitch 0 deg: 6.0 m; the next configuration (6.5 m) failed" in out

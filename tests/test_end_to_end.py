"""One site job through the real CLI: marker -> camera -> session -> run -> report.

The marker and camera file the engineer makes with ``marker create`` and
``camera from-values`` (the paper's Table 1, MATLAB's 1-based principal point)
replace the session's own copies, so the pose of every simulated frame comes
from the files the chain produced: a wrong code set, scale or principal point
would show up as missed frames or large errors.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from workbench.cli import main

PAPER_CAMERA = ["--fx", "3172.2", "--fy", "3144.8", "--cx", "590.0959", "--cy", "485.6238",
                "--k1", "0.0353", "--k2", "-0.7045", "--k3", "-0.7541", "--p1", "-0.0015",
                "--p2", "-0.0043", "--width", "1280", "--height", "960", "--one-based"]


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def _numbers(obj):
    if isinstance(obj, bool) or obj is None:
        return
    if isinstance(obj, (int, float)):
        yield float(obj)
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)


def _point_session_at(session: Path, camera: Path, marker: Path) -> None:
    """Make session.toml use the chain's own camera and marker files."""
    toml = session / "session.toml"
    text = toml.read_text()
    assert 'camera = "camera.yaml"' in text and 'marker = "marker.json"' in text
    text = text.replace('camera = "camera.yaml"', f'camera = "{camera.as_posix()}"')
    text = text.replace('marker = "marker.json"', f'marker = "{marker.as_posix()}"')
    toml.write_text(text)
    (session / "camera.yaml").unlink()
    (session / "marker.json").unlink()


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e")
    marker, camera, session = d / "markers" / "m228", d / "calib" / "site.yaml", d / "site"
    assert main(["marker", "create", "--rows", "4", "--cols", "4", "--square-mm", "45.6",
                 "--out", str(marker)]) == 0
    assert main(["camera", "from-values", *PAPER_CAMERA, "--out", str(camera)]) == 0
    assert main(["simulate", "session", "--preset", "smoke", "--frames-per-config", "1",
                 "--out", str(session), "--workers", "2"]) == 0
    _point_session_at(session, camera, marker.with_suffix(".json"))
    assert main(["run", str(session), "--workers", "2"]) == 0
    assert main(["report", str(session)]) == 0
    return session


def test_report_pdf_is_written(job):
    pdf = job / "report" / "acceptance.pdf"
    assert pdf.read_bytes()[:5] == b"%PDF-"
    assert pdf.stat().st_size > 10_000
    for name in ["acceptance.json", "configurations.csv", "fig-pitch-error-boxes.png"]:
        assert (job / "report" / name).stat().st_size > 0
    assert not list(job.rglob("*.part*"))


def test_summary_is_finite_and_matches_results(job):
    summary = json.loads((job / "report" / "acceptance.json").read_text())
    assert all(math.isfinite(x) for x in _numbers(summary))
    rows = _rows(job / "results.csv")
    ok = [r for r in rows if r["ok"] == "1"]
    assert summary["frames"] == len(rows) == 3
    assert summary["detected"] == len(ok) == 3
    assert summary["configurations"] == len({r["config"] for r in rows}) == 3
    for key, tol in [("pitch_deg", 1e-6), ("depth_mm", 1e-3)]:
        errors = [float(r[f"err_{key}"]) for r in ok]
        stats = summary["errors_all_detected"][key]
        assert stats["n"] == len(errors)
        assert stats["max"] == pytest.approx(max(errors), abs=tol)
        assert stats["mean"] == pytest.approx(sum(errors) / len(errors), abs=tol)
    # The chain's own marker and camera give the paper-beating accuracy of a clean render.
    assert summary["errors_all_detected"]["pitch_deg"]["max"] < 0.5
    assert summary["errors_all_detected"]["depth_mm"]["max"] < 5.0
    assert summary["overall"] == "PASS"
    assert len(_rows(job / "report" / "configurations.csv")) == 3


def test_rerun_resumes_and_report_refuses_to_overwrite(job, capsys):
    before_rows = _rows(job / "results.csv")
    assert main(["run", str(job), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["n_new"] == 0
    after_rows = _rows(job / "results.csv")
    # Kept rows get their errors recomputed from the stored estimate (8 digits): equal to ~1e-4.
    for a, b in zip(before_rows, after_rows, strict=True):
        assert (a["frame"], a["ok"], a["depth_mm"], a["pitch_deg"]) == \
            (b["frame"], b["ok"], b["depth_mm"], b["pitch_deg"])
        assert float(a["err_depth_mm"]) == pytest.approx(float(b["err_depth_mm"]), abs=1e-3)
    pdf = job / "report" / "acceptance.pdf"
    before, mtime = pdf.read_bytes(), pdf.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["report", str(job)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "acceptance.pdf" in err[0] and "--force" in err[0]
    assert pdf.read_bytes() == before and pdf.stat().st_mtime_ns == mtime
    assert not list(job.rglob("*.part*"))

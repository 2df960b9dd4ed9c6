"""The demo pipeline end to end on a small set-up: marker PDF, camera,
simulated session, real detection + pose, report; headline figures agree
with the report's summary and the planted range limit is found."""

import json
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.demo import run_demo
from workbench.errors import UserError
from workbench.simulate.presets import ConfigSpec, preset


def small_spec():
    spec = preset("smoke")
    spec.configs = [ConfigSpec("near_p00", 2000.0), ConfigSpec("mid_p00", 3000.0),
                    ConfigSpec("far_p00", 4000.0), ConfigSpec("moon_p00", 60000.0)]  # 60 m: 0.5 px per square
    return spec


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    calls = []
    result = run_demo(out, frames_per_config=1, spec=small_spec(), progress=lambda d, t: calls.append((d, t)))
    return result, out, calls


def test_demo_outputs_and_headline(demo):
    result, out, calls = demo
    for path in (result.marker_pdf, result.marker_json, result.camera_file, result.results_csv, result.report_pdf):
        assert Path(path).is_file() and Path(path).is_relative_to(out)
    # the yard first: the session is posed with a camera calibrated from simulated views (issue 11)
    session = Path(result.results_csv).parent
    assert (session / "camera_true.yaml").is_file() and "simulated yard views" in (session / "session.toml").read_text()
    summary = json.loads(open(result.report_summary).read())
    md = {m["pitch_group_deg"]: m for m in summary["max_detectable_depth"]}
    assert result.max_depth_0_mm == md[0.0]["depth_mm"] == 4000 and md[0.0]["ended_by"] == "detection-rate"
    assert result.mean_depth_error_mm == pytest.approx(summary["errors_in_range"]["depth_mm"]["mean"])
    assert result.max_pitch_error_deg == pytest.approx(summary["errors_in_range"]["pitch_deg"]["max"])
    assert result.max_depth_error_mm < 22 and result.frames == 4  # the real pipeline at 2-4 m
    assert calls[-1][0] == calls[-1][1] and all(d <= t for d, t in calls)
    saved = json.loads((out / "demo.json").read_text())
    assert saved["max_depth_0_mm"] == 4000 and saved["overall"] == result.overall
    assert "max detectable depth: pitch 0 deg 4.00 m" in result.headline_text()


def test_demo_refuses_to_overwrite(demo):
    _, out, _ = demo
    with pytest.raises(UserError, match="--force"):
        run_demo(out, frames_per_config=1, spec=small_spec())
    with pytest.raises(UserError, match="frames-per-config"):
        run_demo(out.parent / "other", frames_per_config=-1, spec=small_spec())


def test_cli_demo_help_has_example(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "workbench demo --frames-per-config" in capsys.readouterr().out


def test_demo_frames_per_config_zero_is_refused_not_defaulted(tmp_path):
    for bad in (0, -2):
        with pytest.raises(UserError, match="frames-per-config must be at least 1"):
            run_demo(tmp_path / "d", frames_per_config=bad, spec=small_spec())
    assert not (tmp_path / "d").exists()


def test_cli_demo_out_is_a_file_exits_2_with_one_line(tmp_path, capsys):
    target = tmp_path / "report.pdf"
    target.write_text("keep me")
    for out in (target, target / "sub"):
        assert main(["demo", "--out", str(out), "--frames-per-config", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert str(target) in err and "--out" in err and len(err.splitlines()) == 1
    assert target.read_text() == "keep me"
    assert main(["demo", "--out", str(tmp_path / "d"), "--frames-per-config", "0"]) == 2
    assert "--frames-per-config" in capsys.readouterr().err and not (tmp_path / "d").exists()

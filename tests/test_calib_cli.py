"""`workbench calibrate`: JSON, camera file, report, and every bad input -> exit 2, no file."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pypdfium2 as pdfium
import pytest

from workbench.camera import load_camera, save_camera
from workbench.cli import main
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene

FLAGS = ["--fix-aspect-ratio", "--fix-principal-point", "--zero-tangent"]
SPEC = "acircles:4x11:20"


@pytest.fixture(scope="module")
def photos(shared):
    return sorted(str(p) for p in (shared / "reference" / "circles-ximea").glob("*.jpg"))


def test_json_camera_file_and_report(photos, tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((512, 640), 120, np.uint8))
    out, report = tmp_path / "cam.yaml", tmp_path / "calib.pdf"
    rc = main(["calibrate", *photos, str(blank), "--target", SPEC, "--out", str(out), "--report", str(report),
               "--json", *FLAGS])
    captured = capsys.readouterr()
    assert rc == 0
    summary = json.loads(captured.out)
    assert list(summary) == ["verdict", "reasons", "model", "rms_px", "camera_matrix", "dist", "std", "white_noise_std",
                             "design_effect", "covariance_scale", "views_used",
                             "views_dropped", "duplicates", "cross_validation_px", "coverage",
                             "projection_uncertainty_px", "poorly_determined", "recommendations", "next_views"]
    assert summary["verdict"] == "MARGINAL" and any("corner" in r for r in summary["reasons"])
    assert summary["model"] == "pinhole" and summary["next_views"]
    assert summary["rms_px"] < 0.15 and summary["views_used"] == 25 and summary["views_dropped"] == []
    assert set(summary["cross_validation_px"]) == {"max", "rms"} and 0 < summary["coverage"] < 1
    assert f"target not found in {blank}" in captured.err
    cam = load_camera(out)
    np.testing.assert_allclose(cam.K, summary["camera_matrix"])
    assert cam.rms_px == pytest.approx(summary["rms_px"]) and len(cam.per_view_rms_px) == 25
    assert cam.target == SPEC and cam.std["fx"] == pytest.approx(summary["std"]["fx"])
    assert cam.flags == cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_ZERO_TANGENT_DIST
    pdf = pdfium.PdfDocument(str(report))
    assert len(pdf) >= 3
    text = " ".join(pdf[i].get_textpage().get_text_range() for i in range(len(pdf)))
    assert "Recommendations" in text and "Cover the right border" in text and "blank.png" in text
    assert f"σ are {summary['covariance_scale'] ** 0.5:.2f}x the white-noise ones: design effect" in " ".join(text.split())
    assert summary["design_effect"] > 3 and any(r.startswith("Design effect") for r in summary["recommendations"])
    assert "Design effect" in text  # the report's recommendations are the same core list
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blank.png", "calib.pdf", "cam.yaml"]
    # the camera file is written last: a Ctrl-C while the report (seconds of figures) was built left
    # the camera without its report, and the rerun was refused ("cam.yaml already exists")
    assert report.stat().st_mtime_ns < out.stat().st_mtime_ns
    # a guess from that file, principal point held at the guess: the same camera again
    again = tmp_path / "again.yaml"
    assert main(["calibrate", *photos, "--target", SPEC, "--out", str(again), "--guess", str(out), *FLAGS]) == 0
    np.testing.assert_allclose(load_camera(again).K, cam.K, rtol=1e-6)
    assert main(["calibrate", *photos[:3], "--target", SPEC, "--out", str(out)]) == 2  # exists, no --force


def _fails(args, capsys, words):
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2 and words in err, err
    return err


def test_bad_input_exits_2_without_writing(photos, tmp_path, capsys):
    out = tmp_path / "cam.yaml"
    base = ["--out", str(out)]
    _fails(["calibrate", *photos[:2], "--target", SPEC, *base], capsys, "at least 3")
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((512, 640), 120, np.uint8))
    _fails(["calibrate", photos[0], photos[1], str(blank), "--target", SPEC, *base], capsys, "at least 3")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(photos[0]), (320, 256)))
    _fails(["calibrate", *photos[:4], str(small), "--target", SPEC, *base], capsys, "one resolution")
    _fails(["calibrate", *photos[:4], "--target", "acircles:4x11", *base], capsys, "target spec")
    bad = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(bad), cv2.FILE_STORAGE_WRITE)
    for key, value in (("image_width", 640), ("image_height", 512), ("camera_matrix", np.eye(3)[:2]),
                       ("distortion_coefficients", np.zeros((1, 5)))):
        fs.write(key, value)
    fs.release()
    _fails(["calibrate", *photos[:4], "--target", SPEC, "--guess", str(bad), *base], capsys, "3 x 3")
    other = save_camera(_camera(1280, 960), tmp_path / "o.yaml")
    _fails(["calibrate", *photos[:4], "--target", SPEC, "--guess", str(other), *base], capsys, "same resolution")
    _fails(["calibrate", *photos[:2], str(tmp_path / "nope.png"), "--target", SPEC, *base], capsys, "no such image")
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    _fails(["calibrate", *photos[:2], str(junk), "--target", SPEC, *base], capsys, "not a readable image")
    junk.unlink()
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "blank.png", "o.yaml", "small.png"]


def _camera(w, h):
    from workbench.camera import from_values
    return from_values(1000, 1000, w / 2, h / 2, w, h)


def test_help_has_examples(capsys):
    for args in (["calibrate", "--help"], ["camera", "from-values", "--help"], ["camera", "export-ros", "--help"]):
        with pytest.raises(SystemExit):
            main(args)
        assert "example:" in capsys.readouterr().out


def test_caltag_target_end_to_end(tmp_path, capsys):
    """Rendered CALTag photos through the command (detection in 2 processes)."""
    from workbench.caltag.layout import create_layout, save_layout
    from workbench.pose.angles import pose_looking_at_centre

    layout = create_layout(5, 7, 30.0)
    spec = f"caltag:{save_layout(layout, tmp_path / 'board.json')}"
    truth = _camera(640, 480).with_(K=np.array([[800.0, 0, 321.0], [0, 800.0, 238.0], [0, 0, 1]]),
                                     dist=np.array([-0.15, 0.05, 0, 0, 0]))
    opts = SceneOptions(clutter=False, jpeg_quality=None, lighting=0.0)
    images = []
    for i, (pitch, yaw, dx, dy) in enumerate([(30, 0, -60, -40), (-30, 0, 60, 40), (0, 30, 60, -40),
                                              (0, -30, -60, 40), (25, 25, 0, 0), (-25, -25, 0, 0),
                                              (20, -20, -70, 0), (-20, 20, 70, 0)]):
        R, t = pose_looking_at_centre(layout.centre_mm(), 650, 10 * i, pitch, yaw, (dx, dy))
        path = tmp_path / f"v{i}.png"
        cv2.imwrite(str(path), render_scene(layout, truth, R, t, opts, seed=i).image)
        images.append(str(path))
    out = tmp_path / "cam.yaml"
    assert main(["calibrate", *images, "--target", spec, "--out", str(out), "--json", "--workers", "2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["views_used"] >= 6 and summary["rms_px"] < 0.2
    assert load_camera(out).fx == pytest.approx(800.0, rel=0.01)

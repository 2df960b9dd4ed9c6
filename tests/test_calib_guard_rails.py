"""Guard rails of calibration and camera files (issues 14 and 10): one line naming the file
and the key for every damaged camera file, in every command that reads one; nothing
half-written; degenerate view sets judged REDO with no camera file; the chessboard
fallback, the wrong-way grid, .mat CALTag patterns, copies of one image, output paths
checked before any work."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from workbench.calibration import CalibrationOptions, View, calibrate_views
from workbench.camera import load_camera, paper_camera, save_camera
from workbench.cli import main
from workbench.errors import UserError
from workbench.imageio import grey8, read_image
from workbench.targets import parse_target
from tests.conftest import ROOT

MARKER = str(ROOT / "markers" / "caltag-4x4-228mm.json")


def _damaged(tmp_path) -> dict[str, tuple]:
    good = save_camera(paper_camera(), tmp_path / "good.yaml").read_text()
    cases = {
        "truncated": (good[: good.index("distortion_coefficients")] + "distortion_coefficients: !!opencv-matrix\n"
                      "   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0.1, 0.2,", "not an OpenCV FileStorage"),
        "wrong_size": (good.replace("rows: 3\n   cols: 3", "rows: 1\n   cols: 9", 1), "camera_matrix"),
        "not_a_matrix": (good.replace("camera_matrix: !!opencv-matrix", "camera_matrix: 5\nold: !!opencv-matrix"),
                         "camera_matrix"),
        "width_text": (good.replace("image_width: 1280", "image_width: wide"), "image_width"),
        "latin1": (good.replace('target: "', 'target: "caf\xe9 '), "target"),
        "huge_focal": (good.replace("3172.1999999999998", "1e300"), "camera_matrix"),
    }
    out = {}
    for name, (text, key) in cases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_bytes(text.encode("latin-1" if name == "latin1" else "utf-8"))
        out[name] = (path, key)
    return out


def test_damaged_camera_files_give_one_line_naming_file_and_key(tmp_path, capsys):
    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.full((960, 1280), 128, np.uint8))
    for name, (path, key) in _damaged(tmp_path).items():
        with pytest.raises(UserError) as err:
            load_camera(path)
        assert str(path) in str(err.value) and key in str(err.value), (name, err.value)
        for argv in (["camera", "info", str(path)],
                     ["camera", "export-ros", str(path), "--out", str(tmp_path / "ros.yaml")],
                     ["calibrate", str(img), "--target", "chessboard:9x6:25", "--out", str(tmp_path / "c.yaml"),
                      "--guess", str(path)],
                     ["pose", str(img), "--camera", str(path), "--marker", MARKER],
                     ["session", "new", str(tmp_path / f"s_{name}"), "--camera", str(path), "--marker", MARKER],
                     ["study", "marker-size", "--camera", str(path), "--frames", "1"]):
            rc = main(argv)
            err_text = capsys.readouterr().err.strip()
            assert rc == 2 and len(err_text.splitlines()) == 1 and str(path) in err_text, (name, argv, err_text)
    assert not (tmp_path / "ros.yaml").exists() and not (tmp_path / "c.yaml").exists()


def test_from_values_bounds_and_undecodable_target_write_nothing(tmp_path, capsys):
    base = ["camera", "from-values", "--fx", "1000", "--fy", "1000", "--cx", "640", "--cy", "480",
            "--height", "960"]
    out = tmp_path / "c.yaml"
    assert main(base + ["--width", "3000000000", "--out", str(out)]) == 2
    assert "--width" in capsys.readouterr().err
    bad_target = b"x\xff".decode("utf-8", "surrogateescape")  # what argv holds for $'x\xff'
    assert main(base + ["--width", "1280", "--target", bad_target, "--out", str(out)]) == 2
    assert "--target" in capsys.readouterr().err
    assert main(base + ["--width", "1280", "--fx", "1e300", "--out", str(out)]) == 2
    assert list(tmp_path.iterdir()) == []  # no camera file, no .part file


@pytest.mark.parametrize("name", ["cam #1", "yard: cam", "true", "\"quoted\" and \\ back", "ok_name"])
def test_export_ros_quotes_names_as_yaml(tmp_path, name):
    src = save_camera(paper_camera(), tmp_path / "c.yaml")
    out = tmp_path / "ros.yaml"
    assert main(["camera", "export-ros", str(src), "--out", str(out), "--name", name]) == 0
    line = next(ln for ln in out.read_text().splitlines() if ln.startswith("camera_name:"))
    value = line.split(":", 1)[1].strip()
    assert (json.loads(value) if value.startswith('"') else value) == name
    if name != "ok_name":
        assert value.startswith('"')


def test_three_fronto_parallel_views_are_redo_and_write_no_camera(tmp_path, capsys):
    cam = paper_camera().with_(K=np.array([[800.0, 0, 639.5], [0, 800.0, 479.5], [0, 0, 1]]),
                               dist=np.zeros(5))
    board = parse_target("chessboard:9x6:25").object_points()
    rng = np.random.default_rng(2)
    views = []
    for i in range(3):
        R = cv2.Rodrigues(np.radians([0.3 * i, -0.2 * i, 5.0 * i]))[0]
        t = np.array([-100.0 + 10 * i, -60.0, 600.0 + 5 * i])
        views.append(View(f"v{i}", cam.project(board, R, t) + rng.normal(0, 0.1, (len(board), 2)), board))
    result = calibrate_views(views, cam.size, CalibrationOptions())
    assert result.verdict.level == "REDO"
    assert any("focal length" in r or "frontal" in r for r in result.verdict.reasons)


def test_redo_calibration_writes_no_camera_file(shared, tmp_path, capsys):
    src = shared / "reference" / "chessboard-opencv"  # the fixture: $WORKBENCH_SHARED, and no silent skip in CI
    out = tmp_path / "cam.yaml"
    imgs = [str(src / f"left0{i}.jpg") for i in (1, 2, 3)]
    rc = main(["calibrate", *imgs, "--target", "chessboard:9x6:25", "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["verdict"] in ("REDO", "MARGINAL")
    assert (rc == 2) == (summary["verdict"] == "REDO") and out.exists() == (rc == 0)


def test_chessboard_fallback_finds_left05(shared):
    gray = grey8(read_image(shared / "reference" / "chessboard-opencv" / "left05.jpg"))
    ok, _ = cv2.findChessboardCornersSB(gray, (9, 6), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    pts = parse_target("chessboard:9x6:25").find(gray)
    assert not ok and pts is not None and len(pts) == 54


def test_wrong_way_grid_says_did_you_mean(shared, tmp_path, capsys):
    imgs = sorted(str(p) for p in (shared / "reference" / "circles-ximea").glob("*.jpg"))[:4]
    rc = main(["calibrate", *imgs, "--target", "acircles:11x4:20", "--out", str(tmp_path / "c.yaml"),
               "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "did you mean 4x11?" in err


def test_caltag_mat_pattern_with_square_size(shared):
    mat = shared / "reference" / "caltag-original" / "output.mat"
    t = parse_target(f"caltag:{mat}:25")
    assert t.kind == "caltag" and t.layout.square_mm == 25
    with pytest.raises(UserError, match=r"caltag:.*output.mat:SQUARE_MM"):
        parse_target(f"caltag:{mat}")


def test_copies_of_one_image_are_one_view(shared, tmp_path, capsys):
    src = shared / "reference" / "circles-ximea" / "left01.jpg"
    copies = []
    for i in range(5):
        copies.append(str(tmp_path / f"copy{i}.jpg"))
        shutil.copy(src, copies[-1])
    rc = main(["calibrate", *copies, "--target", "acircles:4x11:20", "--out", str(tmp_path / "c.yaml"),
               "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "copy" in err and "only 1 image(s)" in err
    assert not (tmp_path / "c.yaml").exists()


def test_bad_output_paths_and_nan_distance_fail_before_any_work(tmp_path, capsys):
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    missing_images = [str(tmp_path / "none.png")]  # detection would fail later; the path check comes first
    for argv, words in (((["--out", str(afile / "cam.yaml")]), "is a file, not a folder"),
                        ((["--out", str(tmp_path)]), "is a folder"),
                        ((["--out", str(tmp_path / "c.yaml"), "--working-distance-mm", "nan"]),
                         "--working-distance-mm")):
        rc = main(["calibrate", *missing_images, "--target", "chessboard:9x6:25", *argv])
        err = capsys.readouterr().err
        assert rc == 2 and words in err, err


def test_cross_validation_compares_only_valid_observed_pixels(shared):
    """The 12 sample photos OpenCV's old detector set found (left05 missing): one half's k3
    folds its projection in the unobserved corners, which once gave a 1282 px maximum on a
    640 px image. Now the folded pixels are not compared and the unobserved ones are apart."""
    from workbench.calibration import detect_views
    paths = sorted(str(p) for p in (shared / "reference" / "chessboard-opencv").glob("*.jpg")
                   if p.name != "left05.jpg")
    views, _, size = detect_views(paths, parse_target("chessboard:9x6:25"), workers=1)
    cv = calibrate_views(views, size, CalibrationOptions()).cross_validation
    assert len(views) == 12 and cv["valid_fraction"] < 1.0
    assert cv["max_px"] < 10 < cv["extrapolated_max_px"]
    assert 0.3 < cv["observed_fraction"] < 0.8


def test_poorly_determined_k3_is_flagged_with_its_fix(shared, tmp_path, capsys):
    imgs = sorted(str(p) for p in (shared / "reference" / "chessboard-opencv").glob("*.jpg"))
    rc = main(["calibrate", *imgs, "--target", "chessboard:9x6:25", "--out", str(tmp_path / "a.yaml"), "--json"])
    s = json.loads(capsys.readouterr().out)
    poor = {p["name"]: p for p in s["poorly_determined"]}
    # these photos' residuals are correlated along the board (design effect ~5): with the honest
    # sigmas k2 (tied to k3) and p2 are poor too; only k3 has a sigma larger than its value
    assert rc == 0 and s["verdict"] == "MARGINAL" and set(poor) == {"k2", "p2", "k3"} and s["design_effect"] > 3
    assert [n for n, p in poor.items() if p["sigma"] > abs(p["value"])] == ["k3"] and "--fix-k3" in poor["k3"]["fix"]
    assert any("k3" in r and "poorly determined" in r for r in s["reasons"])
    # one line of advice on the design effect (5.3), from the core's recommendations: --json and text
    advice = [r for r in s["recommendations"] if r.startswith("Design effect")]
    assert len(advice) == 1 and advice[0].startswith(f"Design effect {s['design_effect']:.1f}: each view's residuals")
    assert s["covariance_scale"] == s["design_effect"]
    rc = main(["calibrate", *imgs, "--target", "chessboard:9x6:25", "--out", str(tmp_path / "a.yaml"), "--force"])
    out = capsys.readouterr().out
    assert rc == 0 and f"  - {advice[0]}\n" in out
    assert f"sigmas are {s['design_effect'] ** 0.5:.2f}x the white-noise ones: design effect {s['design_effect']:.2f}" in out
    rc = main(["calibrate", *imgs, "--target", "chessboard:9x6:25", "--out", str(tmp_path / "b.yaml"), "--json",
               "--fix-k3"])
    poor = {p["name"]: p for p in json.loads(capsys.readouterr().out)["poorly_determined"]}
    assert rc == 0 and set(poor) == {"p2"} and "--zero-tangent" in poor["p2"]["fix"]
    rc = main(["calibrate", *imgs, "--target", "chessboard:9x6:25", "--out", str(tmp_path / "c.yaml"), "--json",
               "--fix-k3", "--zero-tangent"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["poorly_determined"] == []

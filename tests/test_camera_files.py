"""Camera model files: OpenCV YAML round trip, from-values, ROS export, bad files."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest

from workbench.camera import (CameraModel, export_ros, from_values, load_camera, paper_camera,
                              ros_camera_info_text, save_camera)
from workbench.cli import main
from workbench.errors import UserError
from tests.conftest import ROOT


def _cam(**kw):
    K = np.array([[800.5, 0, 319.25], [0, 801.25, 241.75], [0, 0, 1]])
    base = dict(width=640, height=480, K=K, dist=np.array([-0.21, 0.05, 0.001, -0.002, 0.01]),
                rms_px=0.123, per_view_rms_px=np.array([0.1, 0.15, 0.11]), flags=8,
                std={"fx": 0.4, "fy": 0.41, "k1": 0.002}, target="chessboard:9x6:25", date="2026-12-14")
    base.update(kw)
    return CameraModel(**base)


def test_yaml_round_trip_is_readable_by_opencv(tmp_path):
    cam = _cam(extra={"coverage": 0.75, "view_names": "a.png b.png"})
    path = save_camera(cam, tmp_path / "cam.yaml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cam.K)
    assert fs.getNode("image_width").real() == 640 and fs.getNode("avg_reprojection_error").real() == 0.123
    fs.release()
    back = load_camera(path)
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.dist, cam.dist)
    np.testing.assert_array_equal(back.per_view_rms_px, cam.per_view_rms_px)
    assert back.std == cam.std and back.flags == 8 and back.target == cam.target
    assert back.extra["coverage"] == 0.75 and back.extra["view_names"] == "a.png b.png"
    with pytest.raises(UserError, match="--force"):
        save_camera(cam, path)


def test_intrinsics_covariance_round_trips_and_maps_to_param_names(tmp_path):
    names = ("fx", "fy", "cx", "cy", "k1")
    A = np.arange(25, dtype=float).reshape(5, 5) * 1e-3
    cov = A @ A.T + np.diag([4.0, 4.1, 1.0, 1.2, 1e-4])
    cam = _cam(covariance=cov, covariance_names=names)
    back = load_camera(save_camera(cam, tmp_path / "cam.yaml"))
    assert back.covariance_names == names
    np.testing.assert_allclose(back.covariance, cov, rtol=1e-15)
    full = back.intrinsics_covariance()
    assert full.shape == (9, 9) and back.param_names()[:5] == names
    np.testing.assert_allclose(full[:5, :5], cov, rtol=1e-15)
    assert not full[5:].any()  # k2 p1 p2 k3 were not covered
    assert load_camera(save_camera(_cam(), tmp_path / "plain.yaml")).intrinsics_covariance() is None
    with pytest.raises(UserError, match="intrinsics_covariance"):
        _cam(covariance=cov[:4, :4], covariance_names=names)


def test_from_values_one_based_shifts_the_principal_point_by_one_px():
    a = from_values(1000, 1001, 320.5, 240.5, 640, 480, one_based=True)
    assert (a.cx, a.cy) == (319.5, 239.5) and a.fx == 1000 and a.dist.size == 5
    assert from_values(1000, 1001, 320.5, 240.5, 640, 480, k4=0.1).dist.size == 8


def test_cli_from_values_ships_the_paper_camera(tmp_path):
    out = tmp_path / "p.yaml"
    rc = main(["camera", "from-values", "--fx", "3172.2", "--fy", "3144.8", "--cx", "590.0959", "--cy", "485.6238",
               "--k1", "0.0353", "--k2", "-0.7045", "--p1", "-0.0015", "--p2", "-0.0043", "--k3", "-0.7541",
               "--width", "1280", "--height", "960", "--one-based", "--out", str(out)])
    assert rc == 0
    made, ref = load_camera(out), paper_camera()
    np.testing.assert_allclose(made.K, ref.K)
    np.testing.assert_allclose(made.dist, ref.dist)
    shipped = load_camera(ROOT / "calib_data" / "paper-2021.yaml")
    np.testing.assert_allclose(shipped.K, ref.K)
    np.testing.assert_allclose(shipped.dist, ref.dist)
    assert shipped.cx == pytest.approx(589.0959) and shipped.size == (1280, 960)


def test_cli_info_json(tmp_path, capsys):
    path = save_camera(_cam(), tmp_path / "c.yaml")
    assert main(["camera", "info", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["image_width"] == 640 and out["params"]["fy"] == 801.25 and out["std"]["k1"] == 0.002


def test_ros_export(tmp_path):
    cam = _cam()
    text = ros_camera_info_text(cam, "yard_cam")
    assert "distortion_model: plumb_bob" in text and "camera_name: yard_cam" in text
    data = dict(re.findall(r"^(\w+):\n  rows: \d+\n  cols: \d+\n  data: \[(.*)\]$", text, re.M))
    P = np.array([float(v) for v in data["projection_matrix"].split(",")]).reshape(3, 4)
    np.testing.assert_allclose(P[:, :3], cam.K)
    np.testing.assert_allclose([float(v) for v in data["distortion_coefficients"].split(",")], cam.dist)
    # the file is plain YAML that OpenCV FileStorage also reads
    out = tmp_path / "ros.yaml"
    assert main(["camera", "export-ros", str(save_camera(cam, tmp_path / "c.yaml")), "--out", str(out)]) == 0
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("image_height").real() == 480 and fs.getNode("distortion_model").string() == "plumb_bob"
    fs.release()
    rational = _cam(dist=np.arange(8) * 0.01)
    assert "rational_polynomial" in ros_camera_info_text(rational)
    with pytest.raises(UserError, match="ROS"):
        export_ros(_cam(dist=np.zeros(14)), tmp_path / "x.yaml")


def test_wrong_matrix_shape_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(bad), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", np.eye(2))
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.release()
    with pytest.raises(UserError, match="3 x 3"):
        load_camera(bad)
    assert main(["camera", "info", str(bad)]) == 2
    assert "3 x 3" in capsys.readouterr().err
    out = tmp_path / "ros.yaml"
    assert main(["camera", "export-ros", str(bad), "--out", str(out)]) == 2 and not out.exists()


def test_from_values_names_the_bad_option():
    import pytest
    from workbench.camera import from_values
    from workbench.errors import UserError
    with pytest.raises(UserError, match="--width"):
        from_values(3000, 3000, 640, 480, 0, 960)
    with pytest.raises(UserError, match="--fy"):
        from_values(3000, -1, 640, 480, 1280, 960)


def test_project_jacobians_match_finite_differences():
    cam = _cam()
    X = np.array([[10.0, -20, 0], [150, 80, 0], [-60, 40, 5]])
    rvec, tvec = np.array([0.2, -0.1, 0.05]), np.array([30.0, -10, 900])
    px, J_pose, J_intr = cam.project_jacobians(X, rvec, tvec)
    np.testing.assert_allclose(px, cam.project(X, cv2.Rodrigues(rvec)[0], tvec), atol=1e-9)
    h = 1e-6
    for j in range(6):
        x = np.r_[rvec, tvec]
        x[j] += h
        num = (cam.project_jacobians(X, x[:3], x[3:])[0] - px).ravel() / h
        np.testing.assert_allclose(J_pose[:, j], num, rtol=1e-3, atol=1e-3)
    params = cam.params()
    for j, name in enumerate(cam.param_names()):
        step = 1e-4 * max(abs(params[name]), 1e-2)
        p = dict(params, **{name: params[name] + step})
        K = np.array([[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1]])
        moved = cam.with_(K=K, dist=np.array([p[n] for n in cam.param_names()[4:]]))
        num = (moved.project_jacobians(X, rvec, tvec)[0] - px).ravel() / step
        np.testing.assert_allclose(J_intr[:, j], num, rtol=2e-3, atol=2e-3 * np.abs(num).max())


# what ROS's camera_calibration (cameracalibrator) writes, as a site engineer copies it off a robot
ROS_CAMERA_INFO = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [532.1, 0.0, 342.2, 0.0, 532.3, 233.4, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.309, 0.16, 0.0009, 0.0004, -0.033]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [532.1, 0.0, 342.2, 0.0, 0.0, 532.3, 233.4, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_ros_camera_info_files_are_read(tmp_path, capsys):
    """A ROS camera_info YAML (matrices as rows/cols/data, no `dt`) was refused as "not an
    !!opencv-matrix", though `camera export-ros` writes exactly that format; it now reads, and so
    does our own export, back to the same K and distortion."""
    path = tmp_path / "ost.yaml"
    path.write_text(ROS_CAMERA_INFO, encoding="utf-8")
    cam = load_camera(path)
    assert cam.size == (640, 480) and cam.model == "pinhole"
    np.testing.assert_allclose(cam.K, [[532.1, 0, 342.2], [0, 532.3, 233.4], [0, 0, 1]])
    np.testing.assert_allclose(cam.dist, [-0.309, 0.16, 0.0009, 0.0004, -0.033])
    assert main(["camera", "info", str(path)]) == 0
    assert "fy = 532.3" in capsys.readouterr().out
    for original in (_cam(), _cam(dist=np.arange(8) * 0.01)):
        ros = export_ros(original, tmp_path / f"ros{original.dist.size}.yaml")
        back = load_camera(ros)
        np.testing.assert_allclose(back.K, original.K)
        np.testing.assert_allclose(back.dist, original.dist)


def test_a_folder_or_an_image_given_as_the_camera_file_is_named_plainly(tmp_path, capsys):
    """A folder was called "no such camera file" (it exists), and a JPEG given as the camera file
    printed its binary header into the one-line error."""
    with pytest.raises(UserError, match=r"is a folder, not a camera file; give the camera \.yaml"):
        load_camera(tmp_path)
    jpg = tmp_path / "photo.jpg"
    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8), np.uint8))
    jpg.write_bytes(buf.tobytes())
    assert main(["camera", "info", str(jpg)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.isprintable() and len(err.splitlines()) == 1
    assert "photo.jpg: not a camera file (binary data, e.g. an image)" in err

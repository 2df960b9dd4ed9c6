"""Lens models: one converged undistortion (pixel -> ray -> pixel <= 0.001 px over the whole
image), fisheye Jacobians, camera files that record the model, and the fisheye truth: a
rendered 20-view CALTag session through a 186-degree lens calibrates to the true camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.camera import CameraModel, from_values, load_camera, ros_camera_info_text, save_camera
from workbench.errors import UserError

W, H = 1280, 960
BARREL = CameraModel(W, H, np.array([[760.0, 0, 641.3], [0, 762.0, 478.2], [0, 0, 1]]),
                     np.array([-0.35, 0.12, 0.0008, -0.0005, -0.015]))
PINCUSHION = CameraModel(W, H, np.array([[1100.0, 0, 639.0], [0, 1100.0, 481.0], [0, 0, 1]]),
                         np.array([0.25, 0.15, -0.001, 0.0006, 0.08]))
FISHEYE = from_values(480, 481, 640.2, 478.9, W, H, k1=0.02, k2=-0.005, k3=0.001, k4=-0.0002, model="fisheye")


def _whole_image(step: float = 2.0) -> np.ndarray:
    xs = np.arange(-0.5, W - 0.5 + 1e-9, step)
    ys = np.arange(-0.5, H - 0.5 + 1e-9, step)
    return np.stack(np.meshgrid(np.append(xs, W - 0.5), np.append(ys, H - 0.5)), -1).reshape(-1, 2)


@pytest.mark.parametrize("cam", [BARREL, PINCUSHION, FISHEYE], ids=["barrel", "pincushion", "fisheye"])
def test_pixel_ray_pixel_round_trip_over_the_whole_image(cam):
    px = _whole_image()
    rays, valid = cam.unproject(px)
    assert valid.all()
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)
    assert np.abs(cam.project(rays) - px).max() <= 1e-3
    central = px[np.hypot(*(px - [W / 2, H / 2]).T) < 400]
    n = cam.normalize(central)
    assert np.abs(cam.project(np.column_stack([n, np.ones(len(n))])) - central).max() <= 1e-3


def test_opencv_fixed_point_undistortion_was_not_converged_at_k1_minus_035():
    cam = CameraModel(640, 480, np.array([[690.0, 0, 319.5], [0, 690.0, 239.5], [0, 0, 1]]),
                      np.array([-0.35, 0, 0, 0, 0]))
    px = np.stack(np.meshgrid(np.arange(0, 640, 4.0), np.arange(0, 480, 4.0)), -1).reshape(-1, 2)
    old = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    ones = np.ones((len(px), 1))
    old_err = np.abs(cam.project(np.hstack([old, ones])) - px).max()
    new_err = np.abs(cam.project(np.hstack([cam.normalize(px), ones])) - px).max()
    assert old_err > 0.25 and new_err < 1e-6


def test_beyond_the_fold_pixels_are_invalid_not_wrong():
    folded = CameraModel(640, 480, np.array([[300.0, 0, 319.5], [0, 300.0, 239.5], [0, 0, 1]]),
                         np.array([-0.35, 0, 0, 0, 0]))  # r_d peaks at 0.65: the corners (1.33) have no ray
    rays, valid = folded.unproject([[319.5, 239.5], [0.0, 0.0]])
    assert valid.tolist() == [True, False] and np.isnan(rays[1]).all()


def test_fisheye_projects_beyond_ninety_degrees_and_matches_opencv_inside():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3))
    X[:, 2] = np.abs(X[:, 2]) + 0.2
    ours = FISHEYE.project(X)
    cv, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), FISHEYE.K, FISHEYE.dist)
    assert np.abs(ours - cv.reshape(-1, 2)).max() < 1e-9
    corner_ray = FISHEYE.rays([[0.0, 0.0]])[0]
    assert corner_ray[2] < 0  # a 186-degree lens: the corner sees behind the image plane
    assert np.abs(FISHEYE.project(corner_ray) - [0.0, 0.0]).max() < 1e-6


@pytest.mark.parametrize("cam", [BARREL, FISHEYE], ids=["pinhole", "fisheye"])
def test_project_jacobians_match_finite_differences(cam):
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-300, 300, (30, 2)), np.zeros(30)])
    rvec, tvec = np.array([0.3, -0.2, 0.1]), np.array([20.0, -10.0, 600.0])
    px, J_pose, J_intr = cam.project_jacobians(pts, rvec, tvec)
    assert J_pose.shape == (60, 6) and J_intr.shape == (60, len(cam.param_names()))
    x0 = np.concatenate([rvec, tvec])
    for k in range(6):
        h = 1e-7 if k < 3 else 1e-5
        d = np.zeros(6)
        d[k] = h
        a = cam.project_jacobians(pts, *np.split(x0 + d, 2))[0]
        b = cam.project_jacobians(pts, *np.split(x0 - d, 2))[0]
        assert np.allclose((a - b).ravel() / (2 * h), J_pose[:, k], rtol=1e-4, atol=1e-4)
    p = np.array(list(cam.params().values()))
    for k in range(len(p)):
        h = 1e-6 * max(1.0, abs(p[k]))
        out = []
        for sgn in (1, -1):
            q = p.copy()
            q[k] += sgn * h
            K = np.array([[q[0], 0, q[2]], [0, q[1], q[3]], [0, 0, 1]])
            out.append(cam.with_(K=K, dist=q[4:]).project_jacobians(pts, rvec, tvec)[0])
        assert np.allclose((out[0] - out[1]).ravel() / (2 * h), J_intr[:, k], rtol=1e-4, atol=1e-3)


def test_camera_file_records_the_model_old_files_are_pinhole_unknown_refused(tmp_path):
    back = load_camera(save_camera(FISHEYE, tmp_path / "f.yaml"))
    assert back.model == "fisheye" and back.param_names()[4:] == ("k1", "k2", "k3", "k4")
    np.testing.assert_array_equal(back.dist, FISHEYE.dist)
    text = (tmp_path / "f.yaml").read_text()
    assert "distortion_model: fisheye" in text
    old = text.replace("distortion_model: fisheye\n", "").replace("fisheye", "x")
    pin = tmp_path / "old.yaml"
    pin.write_text(save_camera(BARREL, tmp_path / "b.yaml").read_text().replace("distortion_model: plumb_bob\n", ""))
    assert load_camera(pin).model == "pinhole"
    (tmp_path / "omni.yaml").write_text(old.replace("image_width", "distortion_model: omnidir\nimage_width"))
    with pytest.raises(UserError, match=r"omni.yaml: distortion_model: 'omnidir' is not a model"):
        load_camera(tmp_path / "omni.yaml")
    assert "distortion_model: equidistant" in ros_camera_info_text(FISHEYE)
    with pytest.raises(UserError, match="k1 k2 k3 k4"):
        CameraModel(W, H, FISHEYE.K, np.zeros(5), model="fisheye")
    assert FISHEYE.pnp_inputs([[640.2, 478.9]])[1].tolist() == np.eye(3).tolist()


@pytest.mark.parametrize("dist", [[-0.3, 0.1, 0.001, -0.002, 0.02], [-0.3, 0.1, 0.001, -0.002, 0.02, 0.1, 0.01, 0.003],
                                  [-0.3, 0.1, 0.001, -0.002, 0.02, 0.1, 0.01, 0.003, 1e-3, -2e-3, 5e-4, 1e-3]],
                         ids=["5", "8", "12"])
def test_numpy_pinhole_distortion_equals_opencv_and_its_jacobian(dist):
    from workbench.lens import pinhole_distort
    rng = np.random.default_rng(3)
    xn = rng.uniform(-0.6, 0.6, (300, 2))
    d = np.array(dist)
    ours, J = pinhole_distort(xn, d, need_jac=True)
    cv, _ = cv2.projectPoints(np.column_stack([xn, np.ones(300)]), np.zeros(3), np.zeros(3), np.eye(3), d)
    assert np.abs(ours - cv.reshape(-1, 2)).max() < 1e-13
    h = 1e-7
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        num = (pinhole_distort(xn + e, d) - pinhole_distort(xn - e, d)) / (2 * h)
        assert np.abs(num - J[:, :, k]).max() < 1e-6


def test_renderer_rays_through_the_fisheye_invert_its_projection():
    """The scene renderer's interpolated rays (unit-ray node grid) match the fisheye model
    to < 0.005 px, out to 85 degrees off axis."""
    from workbench.simulate.rays import normalized_rays, rays_to_board
    rng = np.random.default_rng(4)
    px = np.column_stack([rng.uniform(0, W - 1, 3000), rng.uniform(0, H - 1, 3000)])
    rays = FISHEYE.rays(px)
    px = px[rays[:, 2] > np.cos(np.radians(85))][:400]
    assert len(px) == 400
    R, t = np.eye(3), np.array([0.0, 0.0, 50.0])  # a plane 50 mm in front, board axes = camera axes
    xn, yn = normalized_rays(FISHEYE, px[:, 0], px[:, 1])
    bx, by, front = rays_to_board(R, t, xn, yn)
    assert front.all()
    back = FISHEYE.project(np.column_stack([bx, by, np.zeros(len(bx))]), R, t)
    assert np.abs(back - px).max() < 0.005

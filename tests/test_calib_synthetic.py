"""Synthetic truth: renders of a target from varied poses with a known camera;
the calibration must recover it within 0.5 % and 3 reported sigma, and drop a
deliberately corrupted view.

ChArUco renders are made here (ray-cast through the true distortion, 2 x 2
supersampling); the CALTag variant uses the project's scene renderer and
detector and skips until both exist.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.calibration.fit import opencv_std
from workbench.calibration import CalibrationOptions, View, calibrate_views
from workbench.calibration import diagnostics as dg
from workbench.camera import CameraModel
from workbench.pose.angles import rotation_from_euler
from workbench.targets import parse_target
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene

W, H = 640, 480
TRUE = CameraModel(W, H, np.array([[820.0, 0, 322.3], [0, 815.0, 238.7], [0, 0, 1]]),
                   np.array([-0.2, 0.08, 0.001, -0.0005, 0.0]))
SPEC = "charuco:9x7:30:22:DICT_4X4_50"
PX_PER_MM = 8
SUPERSAMPLE = 2
CORRUPT = 5  # index of the view whose points get 1.5 px noise


def _poses(n: int, centre_mm, seed: int = 1):
    """Varied poses: 550-900 mm, tilts up to 40 deg, the board centred in turn on
    the image centre and the four quadrants (every 4th view pushed over the border)."""
    rng = np.random.default_rng(seed)
    slots = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1]]) * [W / 4, H / 4]
    out = []
    for i in range(n):
        depth = rng.uniform(550, 900)
        pitch, yaw = rng.uniform(-40, 40, 2)
        roll = rng.uniform(-25, 25)
        reach = 1.6 if i % 4 == 3 else 1.0
        off_px = slots[i % 5] * reach + rng.uniform(-20, 20, 2)
        off = off_px * depth / np.array([TRUE.fx, TRUE.fy])
        R = rotation_from_euler(roll, pitch, yaw, R_ref=np.eye(3))  # ChArUco frame: y down the print
        c = np.array([centre_mm[0], centre_mm[1], 0.0])
        out.append((R, np.array([off[0], off[1], depth]) - R @ c))
    return out


def _rays(cam: CameraModel) -> np.ndarray:
    off = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    xs = (np.arange(W)[:, None] + off).ravel()
    ys = (np.arange(H)[:, None] + off).ravel()
    gx, gy = np.meshgrid(xs, ys)
    xn = cam.normalize(np.stack([gx, gy], -1).reshape(-1, 2))  # the camera model's one undistortion
    return np.column_stack([xn, np.ones(gx.size)])


def _render(texture, rays, R, t, rng, occlude: bool) -> np.ndarray:
    db = rays @ R  # rays in the board frame (R^T d, as rows)
    ob = -R.T @ t
    lam = -ob[2] / db[:, 2]
    xb = ob[:2] + lam[:, None] * db[:, :2]
    shape = (H * SUPERSAMPLE, W * SUPERSAMPLE)
    u = (xb[:, 0] * PX_PER_MM - 0.5).astype(np.float32).reshape(shape)
    v = (xb[:, 1] * PX_PER_MM - 0.5).astype(np.float32).reshape(shape)
    img = cv2.remap(texture, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=150)
    img = img.astype(np.float32).reshape(H, SUPERSAMPLE, W, SUPERSAMPLE).mean(axis=(1, 3))
    if occlude:
        cv2.circle(img, (int(rng.uniform(200, 440)), int(rng.uniform(150, 330))), 60, 90, -1)
    return np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def charuco_views():
    target = parse_target(SPEC)
    board = target._charuco_board()
    texture = board.generateImage((9 * 30 * PX_PER_MM, 7 * 30 * PX_PER_MM), marginSize=0, borderBits=1)
    rays = _rays(TRUE)
    rng = np.random.default_rng(7)
    views, cut = [], 0
    for i, (R, t) in enumerate(_poses(20, (135.0, 105.0))):
        img = _render(texture, rays, R, t, rng, occlude=(i % 5 == 2))
        pts = target.find(img)
        assert pts is not None, f"view {i} not detected"
        cut += len(pts) < 48
        px = pts.image_px + (rng.normal(0, 1.5, pts.image_px.shape) if i == CORRUPT else 0)
        views.append(View(f"view{i:02d}", px, pts.object_mm, pts.ids))
    assert cut >= 4, "the set must include partial views (cut by the border or occluded)"
    return views


def _check_truth(result, truth: CameraModel):
    cam = result.camera
    for name in ("fx", "fy", "cx", "cy"):
        got, want = cam.params()[name], truth.params()[name]
        scale = want if name.startswith("f") else truth.fx  # principal point relative to the focal length
        assert abs(got - want) < 0.005 * scale, f"{name} {got:.3f} vs {want:.3f}"
        assert abs(got - want) < 3 * result.std[name], f"{name} off by {got - want:.3f}, sigma {result.std[name]:.3f}"


def test_charuco_renders_recover_the_camera_and_drop_the_corrupted_view(charuco_views):
    result = calibrate_views(charuco_views, (W, H), CalibrationOptions(), target=SPEC)
    assert [name for name, _ in result.dropped] == [f"view{CORRUPT:02d}"]
    assert result.fit.rms_px < 0.15
    _check_truth(result, TRUE)
    assert abs(result.camera.dist[0] - TRUE.dist[0]) < 0.01
    # our white-noise covariance (full-problem Jacobian) agrees with OpenCV's own sigmas; the
    # reported ones are those scaled by the views' design effect (moved towards 1 when below it)
    std_cv = dict(zip(result.camera.param_names(), opencv_std(result.views, (W, H), CalibrationOptions())))
    for name in result.std:
        assert std_cv[name] == pytest.approx(result.white_std[name], rel=0.05), name
        assert result.std[name] == pytest.approx(result.white_std[name] * np.sqrt(result.covariance_scale), rel=1e-9)
    assert result.covariance_scale == pytest.approx(dg.shrunk_design_effect(result.design_effect, len(result.views)))
    assert result.camera.extra["covariance_design_effect"] == result.covariance_scale
    assert result.camera.extra["design_effect"] == result.design_effect
    # the camera carries the full intrinsics covariance, its diagonal the sigmas
    cov = result.camera.intrinsics_covariance()
    names = result.camera.param_names()
    for name, s in result.std.items():
        assert np.sqrt(cov[names.index(name), names.index(name)]) == pytest.approx(s, rel=1e-9), name
    # the corrupted view, when kept, costs accuracy; the rule found it
    kept = calibrate_views(charuco_views, (W, H), CalibrationOptions(drop_outliers=False))
    assert kept.fit.per_view_rms_px[CORRUPT] > 5 * np.median(kept.fit.per_view_rms_px)


def test_halves_agree_and_uncertainty_is_small_with_good_views(charuco_views):
    good = [v for i, v in enumerate(charuco_views) if i != CORRUPT]
    result = calibrate_views(good, (W, H), CalibrationOptions(), target=SPEC)
    assert not result.dropped
    cv = result.cross_validation
    assert cv["views_a"] + cv["views_b"] == len(good)
    assert cv["max_px"] < 1.0 and cv["rms_px"] < cv["max_px"]
    # mrcal-style: the board poses' uncertainty counts, so the figure is smallest near the
    # distance the boards were seen at (550-900 mm) and grows far beyond it
    near = calibrate_views(good, (W, H), CalibrationOptions(working_distance_mm=700.0)).uncertainty
    assert 0 < near["mean_px"] < 0.15 < result.uncertainty["mean_px"]
    assert near["fixed_frame_mean_px"] == pytest.approx(result.uncertainty["fixed_frame_mean_px"], rel=1e-6)
    assert result.coverage["fraction"] > 0.8


def test_caltag_renders_recover_the_camera():
    from workbench.caltag.layout import create_layout
    from workbench.targets import Target

    layout = create_layout(rows=6, cols=8, square_mm=30.0)
    target = Target("caltag (in memory)", "caltag", layout=layout)
    opts = SceneOptions(clutter=False, jpeg_quality=None, lighting=0.0, supersample=3)
    rng = np.random.default_rng(3)
    views = []
    for i, (R, t) in enumerate(_poses(20, layout.centre_mm(), seed=5)):
        R = R @ np.diag([1.0, -1.0, -1.0])  # the workbench board frame has y up the print
        render = render_scene(layout, TRUE, R, t, opts, seed=i)
        pts = target.find(render.image)
        if pts is None:
            continue
        px = pts.image_px + (rng.normal(0, 1.5, pts.image_px.shape) if i == CORRUPT else 0)
        views.append(View(f"view{i:02d}", px, pts.object_mm, pts.ids))
    assert len(views) >= 12 and f"view{CORRUPT:02d}" in [v.name for v in views]
    assert sum(len(v.ids) < layout.n_points for v in views) >= 4  # partial views are used
    result = calibrate_views(views, (W, H), CalibrationOptions(), target=target.spec)
    assert f"view{CORRUPT:02d}" in [name for name, _ in result.dropped]
    _check_truth(result, TRUE)

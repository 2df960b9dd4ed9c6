"""Fisheye truth (issue 14): 20 rendered views of a CALTag board through a known 186-degree
Kannala-Brandt camera (1280 x 960, some views cut by the image edge) calibrate with
``--model fisheye`` to the true camera within RMS 0.15 px / max 0.4 px over the image after
the aligning rotation; pose on that camera is as accurate as on the paper camera at the same
pixels per square."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.calibration import CalibrationOptions, calibrate_images
from workbench.calibration import diagnostics as dg
from workbench.camera import from_values, paper_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg
from workbench.pose.image import pose_from_image
from workbench.simulate.calibration_set import write_calibration_set
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene
from workbench.targets import parse_target

FISHEYE = from_values(480, 481, 640.2, 478.9, 1280, 960, k1=0.02, k2=-0.005, k3=0.001, k4=-0.0002,
                      model="fisheye")


@pytest.fixture(scope="module")
def fisheye_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("fisheye")
    layout = create_layout(6, 8, 60.0)
    write_calibration_set(FISHEYE, layout, 20, out, seed=0, options=SceneOptions(supersample=3))
    spec = f"caltag:{save_layout(layout, out / 'board.json', force=True)}"
    paths = sorted(str(p) for p in out.glob("view_*.png"))
    return calibrate_images(paths, parse_target(spec), CalibrationOptions(model="fisheye"))


def test_fisheye_calibration_recovers_the_true_camera(fisheye_result):
    r = fisheye_result
    assert r.camera.model == "fisheye" and len(r.views) >= 17
    diag = np.hypot(1280, 960) / 2
    assert np.degrees(np.arccos(FISHEYE.rays([[0.0, 0.0]])[0, 2])) * 2 > 150  # the diagonal FOV
    cut = sum(np.any((v.image_px[:, 0] < 40) | (v.image_px[:, 0] > 1240) | (v.image_px[:, 1] < 40)
                     | (v.image_px[:, 1] > 920)) for v in r.views)
    assert cut >= 4 and diag > 0
    truth = dg.Fit([], 0.0, FISHEYE.K, FISHEYE.dist, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                   "fisheye", FISHEYE.size)
    diff = dg.model_difference(r.fit, truth, FISHEYE.size)
    assert diff["valid_fraction"] == 1.0
    assert diff["rms_px"] <= 0.15 and diff["max_px"] <= 0.4, diff
    assert abs(r.camera.fx / FISHEYE.fx - 1) < 0.005


def _pose_errors(camera, depth_mm: float, layout, seeds) -> tuple[float, float]:
    rot, dep = [], []
    for s in seeds:
        R, t = pose_looking_at_centre(layout.centre_mm(), depth_mm, 10.0 * s, 25.0, -15.0)
        render = render_scene(layout, camera, R, t, SceneOptions(supersample=4), seed=s)
        pose = pose_from_image(render.image, layout, camera, refine="off").pose
        assert pose.ok
        rot.append(rotation_angle_deg(pose.R, R))
        dep.append(abs(pose.depth_mm - depth_mm))
    return float(np.mean(rot)), float(np.mean(dep) / depth_mm)


def test_pose_on_the_fisheye_is_as_accurate_as_on_the_paper_camera():
    layout = create_layout(4, 4, 45.6)
    # same pixels per square near the optical axis: depth scales with the focal length
    paper = paper_camera()
    r_fish, d_fish = _pose_errors(FISHEYE, 45.6 * FISHEYE.fx / 30.0, layout, range(4))
    r_pin, d_pin = _pose_errors(paper, 45.6 * paper.fx / 30.0, layout, range(4))
    assert r_fish < 1.5 * r_pin + 0.02 and d_fish < 1.5 * d_pin + 1e-4, (r_fish, r_pin, d_fish, d_pin)

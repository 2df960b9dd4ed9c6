"""The pose error budget: corner, camera and print terms (workbench.pose.estimate, .printed).

Checks the implicit-function propagation against re-solving the pose with perturbed inputs, the
camera term against a Monte Carlo over calibrations from fresh noise, and the print
measurement's scale correction, on exact projections of the paper's camera and 228 mm marker.
"""

import json

import cv2
import numpy as np
import pytest

from workbench.calibration.core import calibrate_views
from workbench.calibration.fit import CalibrationOptions, View
from workbench.caltag.layout import PrintMeasurement, create_layout, layout_from_dict, load_layout, save_layout
from workbench.camera import paper_camera
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg
from workbench.pose.estimate import (TERMS, camera_covariance, estimate_pose, parameter_sensitivity,
                                     print_sensitivity)
from workbench.pose.printed import check_measurement, print_model, reading_sigma_mm

CAM = paper_camera()
LAY = create_layout(4, 4, 45.6)
CENTRE = LAY.centre_mm()
BOARD = create_layout(7, 9, 80.0)   # the yard's calibration target


def _pose_vector(R, t):
    return np.concatenate([cv2.Rodrigues(R)[0].ravel(), t])


def _calibrated(seed: int, n_views: int = 8, noise_px: float = 0.05):
    """The paper camera calibrated from ``n_views`` exact views of BOARD plus fresh noise."""
    rng = np.random.default_rng(1000)   # the same yard poses for every calibration
    views, obj = [], BOARD.points_3d_mm()
    noise = np.random.default_rng(seed)
    for k in range(n_views):
        R, t = pose_looking_at_centre(BOARD.centre_mm(), rng.uniform(2500, 4500), rng.uniform(-20, 20),
                                      rng.uniform(-40, 40), rng.uniform(-40, 40),
                                      (rng.uniform(-250, 250), rng.uniform(-200, 200)))
        px = CAM.project(obj, R, t)
        ok = (px[:, 0] > 3) & (px[:, 0] < CAM.width - 4) & (px[:, 1] > 3) & (px[:, 1] < CAM.height - 4)
        views.append(View(f"v{k}", px[ok] + noise.normal(0, noise_px, (int(ok.sum()), 2)), obj[ok]))
    return calibrate_views(views, CAM.size, CalibrationOptions(drop_outliers=False)).camera


def test_camera_term_is_the_pose_change_of_a_perturbed_camera():
    cam = _calibrated(1)
    R, t = pose_looking_at_centre(CENTRE, 5000, 0.0, 20.0, 0.0)
    obj = LAY.points_3d_mm()
    px = CAM.project(obj, R, t)
    x = _pose_vector(R, t)
    J_theta = CAM.project_jacobians(obj, x[:3], x[3:])[2]
    A = parameter_sensitivity(x, obj, CAM, J_theta)
    # one sigma of the calibration along each eigen-direction: re-solve and compare with A delta
    w, V = np.linalg.eigh(cam.intrinsics_covariance())
    names = CAM.param_names()
    for k in np.argsort(w)[-3:]:
        delta = V[:, k] * np.sqrt(w[k])
        fx, fy, cx, cy, *dist = np.array([CAM.params()[n] for n in names]) + delta
        moved = CAM.with_(K=np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), dist=np.array(dist))
        est = estimate_pose(LAY.points_mm(), px, moved, centre_mm=CENTRE)
        assert np.allclose(_pose_vector(est.R, est.t_mm) - x, A @ delta, rtol=0.03, atol=1e-7)
    cov = camera_covariance(x, obj, cam)
    assert cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(cov) > -1e-12)


@pytest.mark.parametrize("pitch", [0.0, 30.0])
def test_yaw_camera_term_is_the_spread_of_re_solved_poses_under_the_covariance(pitch):
    """The yaw sigma's camera term (frontal: mostly the distortion, a cx shift being taken up by
    the translation; pitched: mostly cx) against the yaw of poses re-solved with intrinsics drawn
    from the calibration covariance itself: the propagation, correlations included, to 10 %
    (1 sigma of a 300-draw std is 4 %; measured 1.03 and 1.04). Draws from the covariance's
    diagonal alone spread 11x the frontal term: the distortion coefficients' correlations matter."""
    cam = _calibrated(1)
    R, t = pose_looking_at_centre(CENTRE, 4000, 0.0, pitch, 0.0)
    px = CAM.project(LAY.points_3d_mm(), R, t)
    est = estimate_pose(LAY.points_mm(), px, cam, centre_mm=CENTRE)
    names = cam.param_names()
    theta = np.array([cam.params()[n] for n in names])
    draws = np.random.default_rng(3).multivariate_normal(np.zeros(len(names)), cam.intrinsics_covariance(), 300)
    yaw = []
    for d in draws:
        fx, fy, cx, cy, *dist = theta + d
        moved = cam.with_(K=np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), dist=np.array(dist))
        yaw.append(estimate_pose(LAY.points_mm(), px, moved, centre_mm=CENTRE).yaw_deg - est.yaw_deg)
    assert np.std(yaw) / est.sigma_terms["camera"]["yaw_deg"] == pytest.approx(1.0, abs=0.1)


def test_camera_term_matches_the_spread_over_calibrations():
    """Monte Carlo: 40 calibrations from fresh noise; the pose bias on exact points of the marker
    spreads as the camera term predicts (1 sigma of a 40-sample std is 11 %)."""
    R, t = pose_looking_at_centre(CENTRE, 4000, 0.0, 0.0, 0.0)
    px = CAM.project(LAY.points_3d_mm(), R, t)
    bias, pred = [], []
    for seed in range(40):
        est = estimate_pose(LAY.points_mm(), px, _calibrated(seed), centre_mm=CENTRE)
        bias.append([est.depth_mm - 4000, est.pitch_deg, est.yaw_deg])
        pred.append([est.sigma_terms["camera"][k] for k in ("depth_mm", "pitch_deg", "yaw_deg")])
    ratio = np.std(bias, axis=0) / np.sqrt(np.mean(np.square(pred), axis=0))
    assert np.all((ratio > 0.7) & (ratio < 1.35)), ratio


def test_terms_add_and_unknown_terms_are_named():
    R, t = pose_looking_at_centre(CENTRE, 3000, 0.0, 30.0, 10.0)
    px = CAM.project(LAY.points_3d_mm(), R, t) + np.random.default_rng(2).normal(0, 0.05, (25, 2))
    bare = estimate_pose(LAY.points_mm(), px, CAM, centre_mm=CENTRE)   # from-values camera, no print
    assert bare.unknown_terms == ("camera", "print")
    assert np.isnan(bare.sigma_terms["camera"]["depth_mm"])
    assert bare.sigma == pytest.approx(bare.sigma_terms["corners"])
    d = bare.to_dict()
    assert d["sigma_terms"]["camera"] is None and d["unknown_terms"] == ["camera", "print"]
    json.dumps(d)
    cam = _calibrated(3)
    printed = print_model(_measured(100.0))
    full = estimate_pose(LAY.points_mm(), px, cam, centre_mm=CENTRE, printed=printed)
    assert full.unknown_terms == () and set(full.sigma_terms) == set(TERMS)
    for k in ("depth_mm", "pitch_deg", "rotation_deg"):
        total = np.sqrt(sum(full.sigma_terms[term][k] ** 2 for term in TERMS))
        assert full.sigma[k] == pytest.approx(total)
    assert np.allclose(full.cov6, sum(full.cov6_terms.values()))


def test_rotation_sigma_is_honest_on_noisy_points():
    rng = np.random.default_rng(5)
    R, t = pose_looking_at_centre(CENTRE, 3000, 0.0, 30.0, 0.0)
    px = CAM.project(LAY.points_3d_mm(), R, t)
    z = [rotation_angle_deg(R, (p := estimate_pose(LAY.points_mm(), px + rng.normal(0, 0.1, px.shape), CAM,
                                                    centre_mm=CENTRE)).R) / p.sigma["rotation_deg"]
         for _ in range(60)]
    assert 0.8 < np.sqrt(np.mean(np.square(z))) < 1.25


def _measured(bar_x, bar_y=None, flatness=None, read=0.5):
    return LAY.__class__(**{**LAY.__dict__, "measured": PrintMeasurement(bar_x, bar_y, 100.0, read, flatness)})


@pytest.mark.parametrize("sx, sy", [(1.004, 1.004), (0.997, 1.002)])
def test_measured_print_scale_corrects_the_pose(sx, sy):
    layout = _measured(100 * sx, 100 * sy if sy != sx else None)
    printed = print_model(layout)
    assert (printed.scale_x, printed.scale_y) == pytest.approx((sx, sy))
    R, t = pose_looking_at_centre(CENTRE, 6000, 0.0, 25.0, 0.0)
    physical = printed.board_points(LAY.points_3d_mm())        # what the printer made
    px = CAM.project(physical, R, t)
    fixed = estimate_pose(printed.board_points(LAY.points_mm()), px, CAM, centre_mm=CENTRE, printed=printed)
    assert fixed.depth_mm == pytest.approx(6000, abs=1e-3) and rotation_angle_deg(R, fixed.R) < 1e-5
    nominal = estimate_pose(LAY.points_mm(), px, CAM, centre_mm=CENTRE)
    assert abs(nominal.depth_mm - 6000) > 5   # uncorrected: off by about the print's scale
    # print term of depth: depth x the scale's sigma (0.5 mm ruler over 100 mm)
    s_scale = reading_sigma_mm(0.5) / 100
    assert fixed.sigma_terms["print"]["depth_mm"] == pytest.approx(6000 * s_scale, rel=0.15)


def test_flatness_term_is_the_pose_change_of_a_bowed_plate():
    printed = print_model(_measured(100.0, flatness=0.5))
    R, t = pose_looking_at_centre(CENTRE, 2500, 0.0, 40.0, 0.0)
    obj = printed.board_points(LAY.points_3d_mm())
    x = _pose_vector(R, t)
    A = print_sensitivity(x, obj, CAM, printed)
    D = printed.point_derivatives(obj)
    for k in (2, 3, 4):   # the plate bowed / twisted by 0.5 mm, posed as flat: the error is -A dp
        bowed = obj + 0.5 * D[:, :, k]
        est = estimate_pose(LAY.points_mm(), CAM.project(bowed, R, t), CAM, centre_mm=CENTRE)
        assert np.allclose(_pose_vector(est.R, est.t_mm) - x, -0.5 * A[:, k], rtol=0.02, atol=1e-8)
    assert printed.cov[2, 2] == pytest.approx(0.5 ** 2 / 3)


def test_print_measurement_is_kept_in_the_layout_file(tmp_path):
    layout = _measured(99.8, 100.1, 0.5)
    path = save_layout(layout, tmp_path / "m.json")
    back = load_layout(path)
    assert back.measured == layout.measured
    data = json.loads(path.read_text())
    del data["measured"]   # a layout from before the extension still loads
    assert layout_from_dict(data).measured is None
    assert not print_model(layout_from_dict(data)).known
    with pytest.raises(UserError, match="reprint at 100 %"):
        check_measurement(PrintMeasurement(93.0))
    with pytest.raises(UserError, match="--flatness-mm"):
        check_measurement(PrintMeasurement(100.0, flatness_mm=-1))

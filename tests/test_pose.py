"""Pose core on exact and noisy projected points (the paper's camera and 228 mm marker)."""

import numpy as np
import pytest

from workbench.camera import from_values, paper_camera
from workbench.caltag.layout import create_layout
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg, rotation_from_euler
from workbench.pose.estimate import (AMBIGUITY_RATIO, SIGMA_FLOOR_PX, estimate_joint_pose, estimate_pose,
                                     pose_covariance, pose_from_rt)

CAM = paper_camera()
LAY = create_layout(4, 4, 45.6)
CENTRE = LAY.centre_mm()


def views(depth_mm, pitch_deg=0.0, yaw_deg=0.0, roll_deg=0.0, offset=(0.0, 0.0)):
    R, t = pose_looking_at_centre(CENTRE, depth_mm, roll_deg, pitch_deg, yaw_deg, offset)
    return R, t, CAM.project(LAY.points_3d_mm(), R, t)


@pytest.mark.parametrize("depth,pitch,yaw,roll", [(1963, 0, 0, 0), (4000, 45, 0, 0), (7558, 20, -15, 30),
                                                  (3000, -60, 10, -170)])
def test_exact_points_recover_the_pose(depth, pitch, yaw, roll):
    R, t, px = views(depth, pitch, yaw, roll, offset=(120.0, -80.0))
    p = estimate_pose(LAY.points_mm(), px, CAM, centre_mm=CENTRE)
    assert p.ok and p.n_points == 25 and not p.ambiguous
    assert rotation_angle_deg(R, p.R) < 1e-5
    assert np.allclose(p.t_mm, t, atol=1e-4)
    assert p.rms_px < 1e-6
    assert p.pitch_deg == pytest.approx(pitch, abs=1e-5)
    assert p.yaw_deg == pytest.approx(yaw, abs=1e-5)
    assert ((p.roll_deg - roll + 180) % 360 - 180) == pytest.approx(0, abs=1e-5)
    assert p.depth_mm == pytest.approx(depth, abs=1e-4)
    assert np.allclose(p.centre_cam_mm, [120.0, -80.0, depth], atol=1e-4)
    # exact points: the covariance uses the floor sigma
    floor = pose_covariance(p.rvec, p.t_mm, LAY.points_mm(), px, CAM)
    assert np.allclose(floor, p.cov6)
    assert p.sigma["depth_mm"] == p.sigma["z_mm"] > 0


@pytest.mark.parametrize("depth,pitch", [(2450, 30), (4150, 45)])
def test_a_symmetric_view_where_ippe_fails_is_not_posed_in_the_mirror_solution(depth, pitch):
    """Exact points, roll and yaw 0, board centred: OpenCV's IPPE returns NaN here and EPnP starts
    in the other solution's basin; before SQPnP was added as the fallback the pose came out at
    pitch -29.5 (-44.9) with 2.7 px RMS."""
    R, t, px = views(depth, pitch)
    p = estimate_pose(LAY.points_mm(), px, CAM, centre_mm=CENTRE)
    assert p.rms_px < 1e-6
    assert p.pitch_deg == pytest.approx(pitch, abs=1e-5)
    assert p.depth_mm == pytest.approx(depth, abs=1e-4)


def test_reference_orientation_and_default_centre():
    R, t, px = views(3000, pitch_deg=25, yaw_deg=5)
    p = estimate_pose(LAY.points_mm(), px, CAM, R_ref=R)
    assert abs(p.pitch_deg) < 1e-5 and abs(p.yaw_deg) < 1e-5 and abs(p.roll_deg) < 1e-5
    # default centre is the centroid of the points, here the grid centre
    assert p.depth_mm == pytest.approx(3000, abs=1e-4)


def test_sigmas_are_honest_on_noisy_points():
    rng = np.random.default_rng(7)
    noise_px = 0.1
    R, t, px = views(3000, pitch_deg=30)
    err_p, sig_p, err_d, sig_d = [], [], [], []
    for _ in range(60):
        p = estimate_pose(LAY.points_mm(), px + rng.normal(0, noise_px, px.shape), CAM, centre_mm=CENTRE)
        err_p.append(p.pitch_deg - 30)
        sig_p.append(p.sigma["pitch_deg"])
        err_d.append(p.depth_mm - 3000)
        sig_d.append(p.sigma["depth_mm"])
    for err, sig in ((err_p, sig_p), (err_d, sig_d)):
        ratio = np.sqrt(np.mean(np.square(err))) / np.mean(sig)
        assert 0.7 < ratio < 1.4
        assert np.mean(np.abs(err) <= 3 * np.asarray(sig)) >= 0.9


def test_frontal_far_board_flags_ambiguity_and_widens_sigma():
    rng = np.random.default_rng(3)
    R, t, px = views(7500)
    res = [estimate_pose(LAY.points_mm(), px + rng.normal(0, 0.05, px.shape), CAM, centre_mm=CENTRE)
           for _ in range(40)]
    amb = [p for p in res if p.ambiguous]
    assert 3 <= len(amb) < 40
    for p in amb:
        assert p.alt_rms_px <= AMBIGUITY_RATIO * p.rms_px
    err = np.array([p.pitch_deg for p in res])
    sig = np.array([p.sigma["pitch_deg"] for p in res])
    assert np.mean(np.abs(err) <= 3 * sig) >= 0.85
    # a tilted near board is never ambiguous: the other planar solution fits far worse
    R, t, px = views(2000, pitch_deg=45)
    p = estimate_pose(LAY.points_mm(), px + rng.normal(0, 0.05, px.shape), CAM, centre_mm=CENTRE)
    assert not p.ambiguous and (np.isnan(p.alt_rms_px) or p.alt_rms_px > 5 * p.rms_px)


def test_robust_loss_rejects_an_outlier():
    rng = np.random.default_rng(1)
    R, t, px = views(2500, pitch_deg=20)
    noisy = px + rng.normal(0, 0.05, px.shape)
    noisy[7] += (15.0, -10.0)
    plain = estimate_pose(LAY.points_mm(), noisy, CAM, centre_mm=CENTRE)
    robust = estimate_pose(LAY.points_mm(), noisy, CAM, robust=True, centre_mm=CENTRE)
    assert rotation_angle_deg(R, robust.R) < 0.1
    assert abs(robust.depth_mm - 2500) < 0.5
    assert rotation_angle_deg(R, plain.R) > 3 * rotation_angle_deg(R, robust.R)


def test_joint_estimate_of_a_static_configuration():
    rng = np.random.default_rng(5)
    R, t, px = views(5000, pitch_deg=30)
    vs = [(LAY.points_mm(), px + rng.normal(0, 0.1, px.shape)) for _ in range(5)]
    single = estimate_pose(*vs[0], CAM, centre_mm=CENTRE)
    joint = estimate_joint_pose(vs, CAM, centre_mm=CENTRE)
    assert joint.ok and joint.n_points == 125
    assert joint.sigma["pitch_deg"] == pytest.approx(single.sigma["pitch_deg"] / np.sqrt(5), rel=0.25)
    assert abs(joint.pitch_deg - 30) < 3 * joint.sigma["pitch_deg"]
    assert abs(joint.depth_mm - 5000) < 3 * joint.sigma["depth_mm"]
    exact = estimate_joint_pose([(LAY.points_mm(), px)] * 3, CAM)
    assert rotation_angle_deg(R, exact.R) < 1e-5


def test_partial_and_bad_inputs():
    R, t, px = views(3000, pitch_deg=10)
    keep = np.arange(25) % 3 == 0  # 9 points
    p = estimate_pose(LAY.points_mm()[keep], px[keep], CAM, centre_mm=CENTRE)
    assert p.ok and p.n_points == 9 and p.depth_mm == pytest.approx(3000, abs=1e-3)
    few = estimate_pose(LAY.points_mm()[:3], px[:3], CAM)
    assert not few.ok and "at least 4" in few.error and np.isnan(few.depth_mm)
    nan_px = px.copy()
    nan_px[:22] = np.nan
    assert not estimate_pose(LAY.points_mm(), nan_px, CAM).ok
    with pytest.raises(UserError):
        estimate_pose(LAY.points_mm(), px[:10], CAM)
    assert estimate_pose(LAY.points_mm(), px, CAM).to_dict()["error"] is None


def test_pose_from_rt_uses_a_given_covariance_and_undistorted_camera():
    cam = from_values(1000, 1000, 639.5, 479.5, 1280, 960)
    R = rotation_from_euler(pitch_deg=15)
    t = np.array([-90.0, -90.0, 2000.0])
    px = cam.project(LAY.points_3d_mm(), R, t)
    cov = np.diag([1e-6] * 3 + [1.0] * 3)
    p = pose_from_rt(R, t, LAY.points_mm(), px, cam, centre_mm=CENTRE, cov6=cov)
    assert p.sigma["x_mm"] == pytest.approx(1.0, rel=0.05) and p.cov6 is not None
    assert p.pitch_deg == pytest.approx(15, abs=1e-9)
    # without a covariance: the floor sigma on exact points
    q = pose_from_rt(R, t, LAY.points_mm(), px, cam, centre_mm=CENTRE)
    J_scale = q.sigma["depth_mm"] / SIGMA_FLOOR_PX
    assert 0 < J_scale < 100


def test_angle_error_folds_across_180():
    import numpy as np
    from workbench.pose.angles import angle_error_deg
    assert angle_error_deg(179.0, -179.0) == pytest.approx(2.0)
    assert angle_error_deg(10.0, 4.0) == pytest.approx(6.0)
    assert np.allclose(angle_error_deg(np.array([170.0, np.nan]), np.array([-170.0, 0.0])), [20.0, np.nan],
                       equal_nan=True)

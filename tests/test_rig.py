"""Rig core: transforms, rig files, the kinematic fit, relative poses and mount calibration,
on exactly projected twin points (fast; the rendered twin is in test_rig_render.py)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from workbench.errors import UserError
from workbench.pose.estimate import estimate_pose
from workbench.rig.calibrate import calibrate_rig
from workbench.rig.chain import MarkerPoints, calibration_parameters, fit_frame, frame_shift_jacobian, groups
from workbench.rig.relative import camera_sensitivity, relative_pose
from workbench.rig.rigfile import load_rig, rig_text, save_rig
from workbench.rig.transforms import apply, hinge, invert, rotation, transform, twist_angle
from workbench.caltag.layout import save_layout
from workbench.simulate.excavator import (JOINTS, LINKS, cab_in_world, joint_trajectory, site_camera, tripod_view,
                                          twin)


# ---- helpers ---------------------------------------------------------------------------------
def _observe(rig_true, rig_used, camera, angles_deg, slew_deg=0.0, noise_px=0.05, seed=0, hide=()):
    """MarkerPoints of every marker of the true rig at these angles, projected exactly plus
    Gaussian noise; poses from the corner LM. ``hide``: markers left out."""
    rng = np.random.default_rng(seed)
    T_cam_cab = rig_true.camera.T_cam_link if rig_true.camera else tripod_view(8000) @ cab_in_world(slew_deg)
    links = rig_true.link_transforms({j: math.radians(a) for j, a in angles_deg.items()})
    out = []
    for m in rig_true.markers:
        if m.name in hide:
            continue
        T = T_cam_cab @ links[m.link] @ m.mount.T
        board = m.layout.points_3d_mm()
        px = camera.project(board, T[:3, :3], T[:3, 3]) + rng.normal(0, noise_px, (len(board), 2))
        pose = estimate_pose(board[:, :2], px, camera)
        out.append(MarkerPoints(m.name, board, px, transform(pose.R, pose.t_mm)))
    return out


@pytest.fixture(scope="module")
def rigs():
    return twin()


@pytest.fixture(scope="module")
def camera():
    return site_camera()


# ---- transforms --------------------------------------------------------------------------------
def test_hinge_keeps_its_axis_and_twist_recovers_the_angle():
    point, axis = np.array([100.0, -20.0, 300.0]), np.array([0.0, -1.0, 0.0])
    H = hinge(point, axis, math.radians(37.0))
    np.testing.assert_allclose(apply(H, [point, point + 500 * axis]), [point, point + 500 * axis], atol=1e-9)
    assert twist_angle(H[:3, :3], axis) == pytest.approx(math.radians(37.0), abs=1e-12)
    # a swing about another axis does not change the twist to first order
    R = rotation([0.01, 0.0, 0.0]) @ H[:3, :3]
    assert abs(twist_angle(R, axis) - math.radians(37.0)) < 1e-4
    np.testing.assert_allclose(invert(H) @ H, np.eye(4), atol=1e-12)


# ---- rig files --------------------------------------------------------------------------------
def _write_twin(tmp_path, rig):
    rig = dataclasses.replace(rig, folder=tmp_path)
    for m in rig.markers:
        save_layout(m.layout, tmp_path / m.layout_file, force=True)
    return save_rig(rig, tmp_path / "rig.toml")


def test_rig_file_round_trip(tmp_path, rigs):
    true, measured = rigs
    path = _write_twin(tmp_path, measured)
    back = load_rig(path)
    assert [m.name for m in back.markers] == list(LINKS) and back.root == "cab"
    assert back.links() == list(LINKS) and [j.name for j in back.joints] == list(JOINTS)
    for a, b in zip(measured.markers, back.markers):
        np.testing.assert_allclose(b.mount.R, a.mount.R, atol=1e-12)
        np.testing.assert_allclose(b.mount.t_mm, a.mount.t_mm, atol=1e-9)
        assert b.mount.sigma_deg == a.mount.sigma_deg
        assert (b.layout.ids == a.layout.ids).all()
    for a, b in zip(measured.joints, back.joints):
        np.testing.assert_allclose(b.axis, a.axis, atol=1e-12)
        assert b.range_deg == a.range_deg
    np.testing.assert_allclose(back.tip.point_mm, measured.tip.point_mm)
    with pytest.raises(UserError, match="already exists"):
        save_rig(back, path)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('parent = "stick"\nchild = "bucket"', 'parent = "cab"\nchild = "stick"'),
     "child of two joints"),
    (lambda t: t.replace('link = "bucket"\nlayout', 'link = "arm"\nlayout'), "which no joint connects"),
    (lambda t: re.sub(r"axis = \[.*\]", "axis = [0.0, 0.0, 0.0]", t, count=1), "must not be zero"),
    (lambda t: t.replace('type = "workbench-rig"', 'type = "x"'), "not a workbench rig file"),
    (lambda t: t.replace("t_mm = [", "t_mm = [1.0, ", 1), "3 finite numbers"),
])
def test_bad_rig_files_name_the_file_and_the_fix(tmp_path, rigs, edit, message):
    path = _write_twin(tmp_path, rigs[1])
    path.write_text(edit(path.read_text()))
    with pytest.raises(UserError, match=message) as err:
        load_rig(path)
    assert str(path) in str(err.value)


def test_markers_sharing_ids_are_refused(tmp_path, rigs):
    from workbench.caltag.layout import create_layout
    path = _write_twin(tmp_path, rigs[1])
    save_layout(create_layout(4, 4, 45.6, offset=0), tmp_path / "markers" / "boom.json", force=True)
    with pytest.raises(UserError, match=r"cab and boom both carry marker ID \d+; give each its own code-set offset .*N = 64 is free"):
        load_rig(path)


# ---- the kinematic fit ------------------------------------------------------------------------
def test_groups_split_at_unseen_links(rigs):
    rig = rigs[0]
    assert [(g.base, g.joints) for g in groups(rig, ["cab", "boom", "stick", "bucket"])] == \
        [("cab", ("boom", "stick", "bucket"))]
    assert [(g.base, g.joints) for g in groups(rig, ["cab", "boom", "bucket"])] == \
        [("cab", ("boom",)), ("bucket", ())]


def test_fit_recovers_joint_angles_and_tip(rigs, camera):
    true = rigs[0]
    angles = {"boom": 23.0, "stick": -97.0, "bucket": -41.0}
    fit = fit_frame(true, _observe(true, true, camera, angles, seed=1), camera)
    assert fit.ok and fit.joints == list(JOINTS)
    for j in JOINTS:
        assert math.degrees(fit.angles_rad[j]) == pytest.approx(angles[j], abs=0.02)
        assert 0.0005 < fit.sigma_deg(j) < 0.05
    tip_true = true.tip_position({j: math.radians(a) for j, a in angles.items()})
    assert np.linalg.norm(fit.tip_mm - tip_true) < 3.0
    assert 0.05 < np.sqrt(np.trace(fit.cov_tip)) < 10.0


def test_hidden_marker_gives_gaps_not_angles(rigs, camera):
    true = rigs[0]
    angles = {"boom": 23.0, "stick": -97.0, "bucket": -41.0}
    fit = fit_frame(true, _observe(true, true, camera, angles, hide=("stick",)), camera)
    assert fit.ok and fit.joints == ["boom"]
    assert math.isnan(fit.sigma_deg("stick")) and not np.isfinite(fit.tip_mm).any()
    fit = fit_frame(true, _observe(true, true, camera, angles, hide=("cab",)), camera)
    assert fit.joints == ["stick", "bucket"]  # relative to the boom, still measured


def test_joint_sigmas_are_honest_over_noise(rigs, camera):
    true = rigs[0]
    z = []
    for k in range(30):
        angles = {"boom": 10.0 + k, "stick": -120.0 + 2 * k, "bucket": -60.0 + 3 * k}
        fit = fit_frame(true, _observe(true, true, camera, angles, noise_px=0.1, seed=10 + k), camera)
        z += [(math.degrees(fit.angles_rad[j]) - angles[j]) / fit.sigma_deg(j) for j in JOINTS]
    z = np.array(z)
    assert np.mean(np.abs(z) <= 3) >= 0.95
    assert 0.6 < np.sqrt(np.mean(z ** 2)) < 1.5


# ---- relative pose ---------------------------------------------------------------------------
def test_relative_pose_and_its_shared_camera_term(rigs, camera):
    true = rigs[0]
    # an uncertain focal length alone: it scales every depth alike
    cam = camera.with_(covariance=np.diag([4.0, 4.0] + [0.0] * 7), covariance_names=camera.param_names())
    obs = {o.marker: o for o in _observe(true, true, cam, {"boom": 20.0, "stick": -90.0, "bucket": -30.0})}
    poses = {k: estimate_pose(o.board_mm[:, :2], o.image_px, cam) for k, o in obs.items()}
    sens = {k: camera_sensitivity(poses[k], obs[k].board_mm, obs[k].image_px, cam) for k in obs}
    rel = relative_pose(poses["boom"], poses["stick"], cam, sens["boom"], sens["stick"])
    T_est = invert(obs["boom"].T_cam_marker) @ obs["stick"].T_cam_marker
    np.testing.assert_allclose(rel.R, T_est[:3, :3], atol=1e-9)
    np.testing.assert_allclose(rel.t_mm, T_est[:3, 3], atol=1e-6)
    assert set(rel.terms) == {"noise", "camera"}
    # each marker's depth moves by ~7 mm with the focal length; the two move together, so the
    # shared term in their relative pose is far below what independent terms would give (what
    # remains: the focal length also shifts each board's tilt, which turns the 3 m between them)
    own = {k: sens[k] @ cam.intrinsics_covariance() @ sens[k].T for k in ("boom", "stick")}
    assert 5.0 < np.sqrt(own["stick"][5, 5]) < 10.0
    independent = relative_pose(poses["boom"], poses["stick"], cam.with_(covariance=None, covariance_names=()))
    from workbench.rig.relative import _jacobian  # the same Jacobian, the camera term per marker
    J = _jacobian(np.concatenate([poses["boom"].rvec, poses["boom"].t_mm]),
                  np.concatenate([poses["stick"].rvec, poses["stick"].t_mm]), T_est)
    indep_cov = J[:, :6] @ own["boom"] @ J[:, :6].T + J[:, 6:] @ own["stick"] @ J[:, 6:].T
    assert np.trace(rel.terms["camera"][3:, 3:]) < 0.4 * np.trace(indep_cov[3:, 3:])
    assert set(independent.terms) == {"noise"}


# ---- mount calibration -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def calibration_frames(rigs, camera):
    true, measured = rigs
    angles, slew = joint_trajectory(40, seed=5)
    frames, truth = [], {}
    for k in range(40):
        a = dict(zip(JOINTS, angles[k]))
        frames.append(_observe(true, measured, camera, a, slew[k], noise_px=0.05, seed=100 + k))
        truth[k] = a
    return frames, truth


def test_calibration_recovers_mounts_and_hinges(rigs, camera, calibration_frames):
    true, measured = rigs
    frames, truth = calibration_frames
    res = calibrate_rig(measured, frames, camera, truth, session="test")
    assert res.fixed == ["cab"] and res.rms_px < 0.1
    for t, c, m in zip(true.markers[1:], res.rig.markers[1:], measured.markers[1:]):
        err_deg = math.degrees(np.linalg.norm(cv2_rvec(c.mount.R @ t.mount.R.T)))
        before = math.degrees(np.linalg.norm(cv2_rvec(m.mount.R @ t.mount.R.T)))
        assert err_deg < 0.1 < before
        d = c.mount.t_mm - t.mount.t_mm
        assert np.hypot(d[0], d[2]) < 1.5  # in the plane of motion
        assert abs(d[1]) < 3 * c.mount.sigma_mm  # along the hinges (toward the camera): weakly seen, and said so
    for t, c, m in zip(true.joints, res.rig.joints, measured.joints):
        err = math.degrees(math.acos(min(1.0, t.axis @ c.axis)))
        assert err < 0.1 and err < 0.5 * math.degrees(math.acos(min(1.0, t.axis @ m.axis)))
        assert np.linalg.norm(np.cross(c.point_mm - t.point_mm, t.axis)) < 2.0
    params, cov = calibration_parameters(res.rig)
    assert cov.shape == (len(params), len(params)) and np.all(np.diag(cov) > 0)
    # the calibrated rig measures new frames to a few hundredths of a degree
    a = {"boom": 31.0, "stick": -77.0, "bucket": -12.0}
    fit = fit_frame(res.rig, _observe(true, res.rig, camera, a, seed=999), camera, params, cov)
    for j in JOINTS:
        assert abs(math.degrees(fit.angles_rad[j]) - a[j]) < 0.05
        assert fit.cov_terms["calibration"][fit.joints.index(j), fit.joints.index(j)] > 0


def test_calibration_refuses_an_unfixed_zero(rigs, camera, calibration_frames):
    _, measured = rigs
    frames, _ = calibration_frames
    loose = measured.with_mounts({m.name: m.mount.__class__(m.mount.R, m.mount.t_mm) for m in measured.markers[1:]})
    with pytest.raises(UserError, match="nothing fixes its zero angle"):
        calibrate_rig(loose, frames[:10], camera, {})


def test_calibrated_rig_file_keeps_the_covariance(tmp_path, rigs, camera, calibration_frames):
    frames, truth = calibration_frames
    res = calibrate_rig(rigs[1], frames[:20], camera, truth, session="s")
    path = _write_twin(tmp_path, res.rig)
    back = load_rig(path)
    np.testing.assert_allclose(back.calibration.covariance, res.rig.calibration.covariance, rtol=1e-12)
    assert back.calibration.names == res.rig.calibration.names
    assert "[calibration]" in rig_text(back)
    # a joint named as not calibrated must be a joint of the rig (a typo would hide that it is not)
    path.write_text(path.read_text().replace("[calibration]\n", '[calibration]\njoints_not_calibrated = ["buckt"]\n', 1))
    with pytest.raises(UserError, match="joints_not_calibrated names 'buckt', which is not a"):
        load_rig(path)


def cv2_rvec(R):
    from workbench.rig.transforms import rotation_vector
    return rotation_vector(R)


def test_markers_without_a_mount_start_from_the_true_angles(rigs, camera, calibration_frames):
    true, measured = rigs
    frames, truth = calibration_frames
    bare = dataclasses.replace(measured, markers=(measured.markers[0],) + tuple(
        dataclasses.replace(m, mount=None) for m in measured.markers[1:]))
    res = calibrate_rig(bare, frames, camera, truth)
    for t, c in zip(true.markers[1:], res.rig.markers[1:]):
        assert math.degrees(np.linalg.norm(cv2_rvec(c.mount.R @ t.mount.R.T))) < 0.1
    with pytest.raises(UserError, match="has no mount in the rig file and no frame gives one"):
        calibrate_rig(bare, frames, camera, {})


def test_a_root_marker_without_mount_defines_the_machine_frame(tmp_path, rigs):
    rig = dataclasses.replace(rigs[1], markers=(dataclasses.replace(rigs[1].markers[0], mount=None),)
                              + rigs[1].markers[1:])
    back = load_rig(_write_twin(tmp_path, rig))
    np.testing.assert_allclose(back.markers[0].mount.T, np.eye(4))
    assert back.markers[0].mount.sigma_deg == 0.0


# ---- a camera on the cab -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def cab_rigs():
    return twin("cab")


def test_cab_camera_rig_file_round_trip_and_its_checks(tmp_path, cab_rigs):
    _, measured = cab_rigs
    path = _write_twin(tmp_path, measured)
    assert "[camera]" in path.read_text()
    back = load_rig(path)
    assert back.camera.link == "cab" and [m.name for m in back.markers] == list(JOINTS)
    np.testing.assert_allclose(back.camera.T_cam_link, measured.camera.T_cam_link, atol=1e-9)
    camera_table = path.read_text().split("[camera]")[1]
    assert back.camera.mount.sigma_deg == 0.0 and "\nsigma_deg" not in camera_table  # only the commented option
    assert "\n# sigma_deg = 0.3" in camera_table
    from workbench.rig.model import CameraMount, Mount
    stated = dataclasses.replace(measured, camera=CameraMount("cab", Mount(measured.camera.mount.R,
                                                                           measured.camera.mount.t_mm, 0.3, 8.0)))
    again = load_rig(save_rig(dataclasses.replace(stated, folder=tmp_path), tmp_path / "stated.toml"))
    assert (again.camera.mount.sigma_deg, again.camera.mount.sigma_mm) == (0.3, 8.0)
    text = path.read_text()
    path.write_text(text.replace('[camera]\nlink = "cab"', '[camera]\nlink = "boom"'))
    with pytest.raises(UserError, match=r"\[camera\] link 'boom' must be the root link 'cab'") as err:
        load_rig(path)
    assert str(path) in str(err.value)
    path.write_text(text.replace('name = "boom"\nlink = "boom"', 'name = "boom"\nlink = "cab"'))
    with pytest.raises(UserError, match="which carries the camera; the camera's mount defines the machine frame"):
        load_rig(path)
    path.write_text(re.sub(r"(\[camera\]\n(?:.*\n)*?)t_mm = .*\n", r"\1", text))
    with pytest.raises(UserError, match="rotation_deg and t_mm go together"):
        load_rig(path)


def test_cab_camera_fit_needs_no_cab_marker(cab_rigs, camera):
    true = cab_rigs[0]
    assert [(g.base, g.joints, g.camera) for g in groups(true, ["boom", "bucket"])] == \
        [("cab", ("boom",), True), ("bucket", (), False)]
    angles = {"boom": 23.0, "stick": -97.0, "bucket": -41.0}
    fit = fit_frame(true, _observe(true, true, camera, angles, seed=1), camera)
    assert fit.ok and fit.joints == list(JOINTS)
    for j in JOINTS:
        assert math.degrees(fit.angles_rad[j]) == pytest.approx(angles[j], abs=0.02)
        assert 0.0001 < fit.sigma_deg(j) < 0.05
    tip_true = true.tip_position({j: math.radians(a) for j, a in angles.items()})
    assert np.linalg.norm(fit.tip_mm - tip_true) < 3.0
    # the boom marker alone gives the boom angle: the camera's mount places the cab
    fit = fit_frame(true, _observe(true, true, camera, angles, seed=2, hide=("stick", "bucket")), camera)
    assert fit.joints == ["boom"] and abs(math.degrees(fit.angles_rad["boom"]) - 23.0) < 0.02
    # without the boom marker the boom angle is a gap; stick-to-bucket is still measured
    fit = fit_frame(true, _observe(true, true, camera, angles, seed=3, hide=("boom",)), camera)
    assert fit.joints == ["bucket"]


def test_cab_camera_calibration_recovers_mounts_and_hinges(cab_rigs, camera):
    true, measured = cab_rigs
    angles, _ = joint_trajectory(30, seed=5)
    frames, truth = [], {}
    for k in range(30):
        a = dict(zip(JOINTS, angles[k]))
        frames.append(_observe(true, measured, camera, a, noise_px=0.05, seed=300 + k))
        truth[k] = a
    res = calibrate_rig(measured, frames, camera, truth, session="cab")
    assert res.fixed == [] and res.rms_px < 0.1
    for t, c, m in zip(true.markers, res.rig.markers, measured.markers):
        err_deg = math.degrees(np.linalg.norm(cv2_rvec(c.mount.R @ t.mount.R.T)))
        before = math.degrees(np.linalg.norm(cv2_rvec(m.mount.R @ t.mount.R.T)))
        assert err_deg < 0.1 < before
    for t, c in zip(true.joints, res.rig.joints):
        assert math.degrees(math.acos(min(1.0, t.axis @ c.axis))) < 0.1
        assert np.linalg.norm(np.cross(c.point_mm - t.point_mm, t.axis)) < 2.0
    params, cov = calibration_parameters(res.rig)
    a = {"boom": 31.0, "stick": -77.0, "bucket": -12.0}
    fit = fit_frame(res.rig, _observe(true, res.rig, camera, a, seed=999), camera, params, cov)
    for j in JOINTS:
        assert abs(math.degrees(fit.angles_rad[j]) - a[j]) < 0.05
    # markers with no mount start from the camera's mount and the true angles
    bare = dataclasses.replace(measured, markers=tuple(dataclasses.replace(m, mount=None) for m in measured.markers))
    res = calibrate_rig(bare, frames, camera, truth)
    for t, c in zip(true.markers, res.rig.markers):
        assert math.degrees(np.linalg.norm(cv2_rvec(c.mount.R @ t.mount.R.T))) < 0.1


def _in_frame(rig, G):
    """The rig written in another machine frame ``X' = G X`` (what calibrating with a camera mount
    off by ``G`` gives): camera, hinges and marker mounts move with the frame (the images fix them
    relative to the camera); the tip point stays as drawn (the calibration does not touch it)."""
    from workbench.rig.model import CameraMount, Joint, Mount
    R, t = G[:3, :3], G[:3, 3]
    markers = tuple(dataclasses.replace(m, mount=Mount(R @ m.mount.R, R @ m.mount.t_mm + t)) for m in rig.markers)
    joints = tuple(Joint(j.name, j.parent, j.child, R @ j.point_mm + t, R @ j.axis, j.range_deg) for j in rig.joints)
    cam = CameraMount(rig.camera.link, Mount(R @ rig.camera.mount.R, R @ rig.camera.mount.t_mm + t, 0.0, 0.0))
    return dataclasses.replace(rig, markers=markers, joints=joints, camera=cam)


def test_a_camera_mount_error_moves_the_tip_not_the_angles_and_its_sigma_says_so(cab_rigs, camera):
    from workbench.rig.model import CameraMount, Mount
    true = cab_rigs[0]
    angles = {"boom": 23.0, "stick": -97.0, "bucket": -41.0}
    obs = _observe(true, true, camera, angles, seed=4)
    r, d = np.radians([0.3, -0.4, 0.2]), np.array([10.0, -8.0, 6.0])  # the mount: R = exp(r) R0, t = t0 + d
    t0 = true.camera.mount.t_mm
    G = transform(rotation(r), t0 + d - rotation(r) @ t0)  # the frame that mount defines
    shifted = _in_frame(true, G)
    np.testing.assert_allclose(shifted.camera.mount.t_mm, t0 + d, atol=1e-9)
    ref, fit = fit_frame(true, obs, camera), fit_frame(shifted, obs, camera)
    for j in JOINTS:  # nothing in the images sees the frame's definition
        assert fit.angles_rad[j] == pytest.approx(ref.angles_rad[j], abs=1e-7)
    shift = fit.tip_mm - ref.tip_mm
    assert np.linalg.norm(shift) > 30.0
    T = true.link_transforms(ref.angles_rad)["bucket"]
    x = true.tip.point_mm
    J = frame_shift_jacobian(T[:3, :3] @ x + T[:3, 3]) - T[:3, :3] @ frame_shift_jacobian(x)
    np.testing.assert_allclose(J @ np.concatenate([r, G[:3, 3]]), shift, atol=1.0)
    stated = dataclasses.replace(true, camera=CameraMount("cab", Mount(true.camera.mount.R, true.camera.mount.t_mm,
                                                                       0.3, 8.0)))
    fit_s = fit_frame(stated, obs, camera)
    M = np.eye(6)  # mount error (r, d) -> frame shift (r, d + t0 x r)
    M[3:, :3] = np.column_stack([np.cross(t0, e) for e in np.eye(3)])
    Jm = J @ M
    np.testing.assert_allclose(Jm @ np.concatenate([r, d]), shift, atol=1.0)
    np.testing.assert_allclose(fit_s.cov_tip - ref.cov_tip,
                               Jm @ np.diag([math.radians(0.3) ** 2] * 3 + [64.0] * 3) @ Jm.T, rtol=1e-6, atol=1e-9)
    assert shift @ np.linalg.solve(fit_s.cov_tip, shift) < 14.16  # the shift lies inside its 3-sigma ellipsoid
    assert math.sqrt(ref.cov_tip[1, 1]) < 0.1 * abs(shift[1])      # ... and far outside without the term
    assert fit_s.sigma_deg("boom") == pytest.approx(ref.sigma_deg("boom"))

"""Whole-marker pose refinement on rendered frames (workbench.simulate.scene).

The renderer runs with supersample 8: at its default 4 samples per pixel side every edge
is quantised to 1/4 px, a systematic error that dominates the refinement at range (see
docs/refinement.md).
"""

from functools import lru_cache

import cv2
import numpy as np
import pytest

from workbench.caltag.layout import create_layout
from workbench.camera import paper_camera
from workbench.errors import UserError
from workbench.pose import marker_refine as mr
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg
from workbench.pose.marker_refine import RefineOptions, refine_pose_to_image, refine_poses_jointly
from workbench.simulate.occlusion import Occluder
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_scene

LAYOUT = create_layout(4, 4, 45.6)
CAMERA = paper_camera()
CENTRE = np.array([*LAYOUT.centre_mm(), 0.0])
OPTIONS = BENCHMARK_OPTIONS.with_(supersample=8)


@lru_cache(maxsize=8)
def _render(depth_mm, seed=0, pitch_deg=0.0):
    R, t = pose_looking_at_centre(LAYOUT.centre_mm(), depth_mm, 0.0, pitch_deg, 0.0)
    return render_scene(LAYOUT, CAMERA, R, t, OPTIONS, seed)


def _perturbed(R, t, angle_deg=2.0, depth_frac=0.01, axis=(1.0, 0.4, 0.1)):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    dR = cv2.Rodrigues(np.radians(angle_deg) * axis)[0]
    return dR @ R, t * (1 + depth_frac)


def _corner_pose(render, seed):
    rng = np.random.default_rng(seed)
    img = render.points_px + rng.normal(0, 0.05, render.points_px.shape)
    obj = LAYOUT.points_3d_mm()
    _, rv, tv = cv2.solvePnP(obj, img, CAMERA.K, CAMERA.dist, flags=cv2.SOLVEPNP_IPPE)
    rv, tv = cv2.solvePnPRefineLM(obj, img, CAMERA.K, CAMERA.dist, rv, tv)
    return cv2.Rodrigues(rv)[0], tv.ravel()


def _depth_err(R, t, render):
    return float((R @ CENTRE + t)[2] - (render.R @ CENTRE + render.t)[2])


def test_blurred_model_is_the_pattern_and_its_pose_jacobian_is_exact():
    cells = mr._cell_table(LAYOUT)
    rng = np.random.default_rng(0)
    X = rng.uniform(-30, 215, (4000, 2))
    tiny = np.full(len(X), 1e-4)
    P = mr._blurred_pattern(cells, X.T, tiny, tiny)[0]
    from workbench.caltag.raster import pattern_intensity
    # Away from edges (>> sigma) the blurred model is the printed pattern (to its 4.5-sigma reach).
    far = cells.distance_to_edge_mm(X.T) > 0.1
    assert np.abs(P[far] - pattern_intensity(LAYOUT, X[far, 0], X[far, 1])).max() < 1e-5

    R, t = pose_looking_at_centre(LAYOUT.centre_mm(), 2500, 10, 25, -15)
    rvec = cv2.Rodrigues(R)[0].ravel()
    pix = CAMERA.project(np.column_stack([X, np.zeros(len(X))]), R, t)
    rays = CAMERA.normalize(pix).T
    Xb, Xh, Hinv = mr._board_points(rays, R, t)
    assert np.abs(Xb.T - X).max() < 1e-6   # pixel -> board is the inverse of camera.project
    Px, Py = rng.normal(size=(2, len(X)))   # any pattern gradient
    J = mr._pose_jacobian(Xh, Hinv, rvec, Px, Py)
    for k, step in enumerate([1e-6] * 3 + [1e-3] * 3):
        d = np.zeros(6)
        d[k] = step
        Xp = mr._board_points(rays, cv2.Rodrigues(rvec + d[:3])[0], t + d[3:])[0]
        Xm = mr._board_points(rays, cv2.Rodrigues(rvec - d[:3])[0], t - d[3:])[0]
        num = Px * (Xp[0] - Xm[0]) / (2 * step) + Py * (Xp[1] - Xm[1]) / (2 * step)
        assert np.abs(num - J[k]).max() < 1e-4 * np.abs(num).max()


def test_blurred_edge_matches_the_exact_normal_cdf():
    from scipy.special import ndtr
    z = np.linspace(-7, 7, 2001)
    cdf, pdf = mr._gauss(z)
    assert np.abs(cdf - ndtr(z)).max() < 2e-7
    assert np.allclose(pdf, np.exp(-z * z / 2) / np.sqrt(2 * np.pi), rtol=1e-12)


@pytest.mark.parametrize("depth_mm, bound_deg", [(3000, 0.4), (5000, 0.8)])
def test_refinement_from_a_perturbed_pose_beats_corner_only(depth_mm, bound_deg):
    render = _render(depth_mm, seed=depth_mm)
    R0, t0 = _perturbed(render.R, render.t)
    R1, t1, info = refine_pose_to_image(render.image, LAYOUT, CAMERA, R0, t0)
    assert info.converged and info.n_samples > 1000
    err = rotation_angle_deg(render.R, R1)
    Rc, tc = _corner_pose(render, seed=depth_mm)
    assert err < bound_deg
    assert err < rotation_angle_deg(render.R, Rc)
    assert abs(_depth_err(R1, t1, render)) < 2.0
    # optical sigma 0.6 px (pixel area modelled apart); fitted on the 2-sigma core of the edges it
    # reads 0.44-0.6: the renderer blurs with a discrete kernel, whose profile core is steeper
    assert 0.35 < info.blur_px[0] < 0.7
    assert info.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(info.covariance) > 0)


def test_result_does_not_depend_on_the_start():
    render = _render(3000, seed=3000)
    poses = [refine_pose_to_image(render.image, LAYOUT, CAMERA, *_perturbed(render.R, render.t, a, f, ax))[:2]
             for a, f, ax in ((2.0, 0.01, (1, 0.4, 0.1)), (6.0, -0.02, (0.2, 1, 0)), (0.0, 0.0, (1, 0, 0)))]
    for R, t in poses[1:]:
        assert rotation_angle_deg(R, poses[0][0]) < 0.01
        assert np.abs(t - poses[0][1]).max() < 0.05


def test_joint_refinement_of_three_frames():
    renders = [_render(5000, seed=s) for s in (11, 12, 13)]
    R0, t0 = _perturbed(renders[0].R, renders[0].t, 1.5, -0.01)
    singles = [refine_pose_to_image(r.image, LAYOUT, CAMERA, R0, t0) for r in renders]
    Rj, tj, info = refine_poses_jointly([r.image for r in renders], LAYOUT, CAMERA, R0, t0)
    errs = [rotation_angle_deg(renders[0].R, R) for R, _, _ in singles]
    err_j = rotation_angle_deg(renders[0].R, Rj)
    assert info.converged and len(info.blur_px) == 3
    assert err_j < 0.8 and err_j <= max(errs) + 0.02
    # Three frames: the formal rotation sigma shrinks by about sqrt(3).
    ratio = np.mean([i.sigma_rotation_deg() for _, _, i in singles]) / info.sigma_rotation_deg()
    assert 1.4 < ratio < 2.1


def test_occluding_bar_is_rejected_by_the_robust_loss():
    R, t = pose_looking_at_centre(LAYOUT.centre_mm(), 3000, 0.0, 0.0, 0.0)
    bar = Occluder.bar((-30, 100), (250, 60), 25, colour=0.9)   # across a third of the board
    render = render_scene(LAYOUT, CAMERA, R, t, OPTIONS.with_(occluders=(bar,)), 7)
    R1, t1, info = refine_pose_to_image(render.image, LAYOUT, CAMERA, *_perturbed(R, t))
    assert info.converged
    assert rotation_angle_deg(R, R1) < 0.5 and abs(_depth_err(R1, t1, render)) < 1.0


def test_unusable_input():
    render = _render(5000, seed=3)
    with pytest.raises(UserError, match="camera model"):
        refine_pose_to_image(render.image[:-1], LAYOUT, CAMERA, render.R, render.t)
    rotated = create_layout(4, 4, 45.6, kind="rotated")
    R, t, info = refine_pose_to_image(render.image, rotated, CAMERA, render.R, render.t)
    assert not info.converged and "checker" in info.message and np.allclose(R, render.R)
    R_away, t_away = pose_looking_at_centre(LAYOUT.centre_mm(), 5000, offset_mm=(5000.0, 0.0))
    R, t, info = refine_pose_to_image(render.image, LAYOUT, CAMERA, R_away, t_away)
    assert not info.converged and np.allclose(t, t_away)
    with pytest.raises(UserError):
        refine_pose_to_image(render.image, LAYOUT, CAMERA, render.R, render.t,
                             options=RefineOptions(schedule_px=(1.0,), iterations=(3, 3)))
    # No marker where the start pose puts it: a flat frame, then pure noise.
    flat = np.full_like(render.image, 128)
    noise = np.random.default_rng(0).integers(0, 256, render.image.shape).astype(np.uint8)
    for frame in (flat, noise):
        R, t, info = refine_pose_to_image(frame, LAYOUT, CAMERA, render.R, render.t)
        assert not info.converged and np.allclose(R, render.R) and info.message
    R_behind, t_behind = np.eye(3), np.array([0.0, 0.0, -3000.0])
    assert not refine_pose_to_image(render.image, LAYOUT, CAMERA, R_behind, t_behind)[2].converged

"""The calibration covariance is honest for correlated residuals: the white-noise
``sigma^2 (J^T J)^-1`` scaled by the views' design effect (cluster-robust, views as clusters),
a design effect below 1 moved towards 1 as the number of views allows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.calibration import CalibrationOptions, View, fit_views
from workbench.calibration import diagnostics as dg
from workbench.targets import parse_target

K = np.array([[800.0, 0, 320.0], [0, 800.0, 240.0], [0, 0, 1]])
DIST = np.array([-0.1, 0.02, 0, 0, 0])
BOARD = parse_target("chessboard:8x6:30").object_points()
OPTIONS = CalibrationOptions()


def _poses(n=16, seed=8):
    rng = np.random.default_rng(seed)
    rvecs, tvecs = [], []
    for i in range(n):
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4)])
        R, _ = cv2.Rodrigues(rvec)
        corner = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1), (0, 0)][i % 5])
        rvecs.append(rvec)
        tvecs.append([*(corner * [120, 90]), 700] - R @ [105, 75, 0])
    return rvecs, tvecs


def _views(noise, seed: int) -> list[View]:
    """Exact projections plus ``noise(rng) -> (N, 2)`` px per view."""
    rng = np.random.default_rng(seed)
    out = []
    for i, (r, t) in enumerate(zip(*_poses())):
        px, _ = cv2.projectPoints(BOARD, r, np.asarray(t, float), K, DIST)
        out.append(View(f"v{i}.png", px.reshape(-1, 2) + noise(rng), BOARD))
    return out


def _white(rng) -> np.ndarray:
    return rng.normal(0, 0.1, (len(BOARD), 2))


def _smooth(rng) -> np.ndarray:
    """Residuals correlated along the board: a random wave one board long per view, plus a
    little white noise (RMS ~0.1 px, as the white case)."""
    x, y = BOARD[:, 0] / 210.0, BOARD[:, 1] / 150.0
    field = [0.13 * np.sin(2 * np.pi * (rng.uniform(0.6, 1.2) * x + rng.uniform(0.6, 1.2) * y) + rng.uniform(0, 2 * np.pi))
             for _ in range(2)]
    return np.stack(field, axis=1) + rng.normal(0, 0.01, (len(BOARD), 2))


def _fx_sigmas(views):
    fit = fit_views(views, (640, 480), OPTIONS)
    b = dg.normal_blocks(fit, OPTIONS)
    honest = dg.covariance(fit, OPTIONS, b)[0][0, 0] ** 0.5
    white = dg.covariance(fit, OPTIONS, b, white=True)[0][0, 0] ** 0.5
    return fit.K[0, 0], honest, white, b.design_effect, b.covariance_scale


def test_cluster_scores_match_the_dense_hat_matrix():
    """``cluster_meat``'s thin-SVD form equals ``Q^T (I - H_vv)^+1/2 r`` with the dense hat matrix."""
    fit = fit_views(_views(_smooth, 3), (640, 480), OPTIONS)
    b = dg.normal_blocks(fit, OPTIONS)
    S_inv = np.linalg.pinv(b.S)
    for i in (0, 7):
        v, r, t = fit.views[i], fit.rvecs[i], fit.tvecs[i]
        px, Jp, Ja = fit.camera.project_jacobians(v.object_mm, r, t)
        Q = Ja @ b.M - Jp @ b.C_inv[i] @ b.B[i].T
        H = Jp @ b.C_inv[i] @ Jp.T + Q @ S_inv @ Q.T
        w, E = np.linalg.eigh(np.eye(len(H)) - H)
        root = E @ np.diag(np.where(w > 1e-9, 1 / np.sqrt(np.clip(w, 1e-9, None)), 0.0)) @ E.T
        np.testing.assert_allclose(b.scores[i], Q.T @ root @ (v.image_px - px).ravel(), rtol=1e-6, atol=1e-9)


def test_white_residuals_leave_the_covariance_nearly_unchanged_correlated_ones_grow_it():
    _, honest, white, c, k = _fx_sigmas(_views(_white, 1))
    assert 0.6 < c < 1.5 and honest == pytest.approx(white * np.sqrt(k), rel=1e-9)
    _, honest, white, c, k = _fx_sigmas(_views(_smooth, 1))
    assert c > 1.3 and k == c and honest > 1.15 * white


def test_a_design_effect_below_1_is_moved_towards_1_by_the_views_evidence():
    """From V views a measured c < 1 counts as V views against 3 views' worth of the white value 1:
    the 6-view yard low of 0.24 gives 0.49 (sigma x0.70 of white, not x0.49); 20 views keep most of
    a 0.6. c >= 1 is used as measured (a cautious sigma is never made smaller)."""
    assert dg.DESIGN_EFFECT_PRIOR_VIEWS == 3.0
    assert dg.shrunk_design_effect(0.24, 6) == pytest.approx((6 * 0.24 + 3) / 9) == pytest.approx(0.4933, abs=1e-4)
    assert dg.shrunk_design_effect(0.6, 6) == pytest.approx(0.7333, abs=1e-4)
    assert dg.shrunk_design_effect(0.6, 20) == pytest.approx(0.6522, abs=1e-4)
    assert dg.shrunk_design_effect(1.9, 6) == 1.9 and dg.shrunk_design_effect(1.0, 3) == 1.0
    # on a real 6-view calibration whose residuals are rougher than white (alternating by point)
    rough = lambda rng: np.where((np.arange(len(BOARD)) % 2)[:, None] == 0, 1.0, -1.0) * 0.1 \
        + rng.normal(0, 0.01, (len(BOARD), 2))  # noqa: E731
    fit = fit_views(_views(rough, 5)[:6], (640, 480), OPTIONS)
    b = dg.normal_blocks(fit, OPTIONS)
    assert b.design_effect < 0.8 and b.covariance_scale == pytest.approx((6 * b.design_effect + 3) / 9)
    honest = dg.covariance(fit, OPTIONS, b)[0][0, 0] ** 0.5
    white = dg.covariance(fit, OPTIONS, b, white=True)[0][0, 0] ** 0.5
    assert honest == pytest.approx(white * np.sqrt(b.covariance_scale), rel=1e-9)
    assert white * np.sqrt(b.design_effect) < honest < white


@pytest.mark.parametrize("noise, white_ok", [(_white, True), (_smooth, False)])
def test_focal_sigma_matches_the_monte_carlo_spread(noise, white_ok):
    """30 calibrations of the same poses with fresh residuals: the spread of fx against the RMS of
    the reported sigma is ~1 for white and for correlated residuals; the white-noise sigma alone
    under-states the correlated case."""
    fx, honest, white, c, _ = np.array([_fx_sigmas(_views(noise, 100 + k)) for k in range(30)]).T
    assert (0.8 < np.median(c) < 1.2) == white_ok and (np.median(c) > 1.5) != white_ok
    spread = np.std(fx - K[0, 0])
    assert 0.7 < spread / np.sqrt(np.mean(honest ** 2)) < 1.35
    assert (0.7 < spread / np.sqrt(np.mean(white ** 2)) < 1.35) == white_ok


def test_a_camera_file_written_before_the_shrink_is_read_with_the_shrunk_sigma(tmp_path):
    """Files of 2026-12-24's first round stored the covariance scaled by the measured c (key
    covariance_design_effect, no design_effect key); read as is, a 6-view file with c = 0.4 was
    sqrt(0.4 / 0.6) = 0.82 of today's sigma. Such files are rescaled on read; new ones are not."""
    from workbench.camera import load_camera, paper_camera, save_camera
    from workbench.calibration.diagnostics import shrunk_design_effect

    names = ("fx", "fy", "cx", "cy")
    cov = np.diag([4.0, 4.0, 1.0, 1.0])
    std = {n: float(np.sqrt(cov[i, i])) for i, n in enumerate(names)}
    base = paper_camera().with_(covariance=cov, covariance_names=names, std=std)
    old = save_camera(base.with_(extra={"views_used": 6, "covariance_design_effect": 0.4}), tmp_path / "old.yaml")
    new = save_camera(base.with_(extra={"views_used": 6, "covariance_design_effect": 0.6, "design_effect": 0.4}),
                      tmp_path / "new.yaml")
    k = shrunk_design_effect(0.4, 6)
    assert k == pytest.approx(0.6)
    read_old, read_new = load_camera(old), load_camera(new)
    np.testing.assert_allclose(read_old.covariance, cov * k / 0.4, rtol=1e-9)
    assert read_old.std["fx"] == pytest.approx(2.0 * np.sqrt(k / 0.4))
    assert read_old.extra["covariance_design_effect"] == pytest.approx(k)
    assert read_old.extra["design_effect"] == pytest.approx(0.4)
    np.testing.assert_allclose(read_new.covariance, cov, rtol=1e-12)
    assert read_new.std["fx"] == pytest.approx(2.0)

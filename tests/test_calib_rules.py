"""The outlier rule, the advice and the progress callback, on projected points."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.calibration import CalibrationOptions, View, calibrate_views, outlier_mask
from workbench.errors import UserError
from workbench.targets import parse_target

K = np.array([[800.0, 0, 320.0], [0, 800.0, 240.0], [0, 0, 1]])
DIST = np.array([-0.1, 0.02, 0, 0, 0])
BOARD = parse_target("chessboard:8x6:30").object_points()


def _views(rvecs, tvecs, noise_px=0.05, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i, (r, t) in enumerate(zip(rvecs, tvecs)):
        px, _ = cv2.projectPoints(BOARD, np.asarray(r, float), np.asarray(t, float), K, DIST)
        out.append(View(f"v{i}.png", px.reshape(-1, 2) + rng.normal(0, noise_px, (len(BOARD), 2)), BOARD))
    return out


def test_outlier_rule():
    base = [0.10, 0.11, 0.09, 0.12, 0.10, 0.11, 0.10]
    assert outlier_mask(base + [0.6]).tolist() == [False] * 7 + [True]
    assert not outlier_mask(base + [0.28]).any()  # 2.8 x the median but under the 0.3 px floor
    assert not outlier_mask([0.5, 0.55, 0.6, 0.52, 0.58, 0.7]).any()  # uniformly mediocre: nothing dropped
    assert outlier_mask([0.2, 0.21, 0.19, 0.2, 0.45, 3.0]).tolist() == [False] * 5 + [True]


def test_frontal_few_views_get_plain_advice_and_progress_is_reported():
    rvecs = [[0.05 * i, -0.04 * i, 0.1 * i] for i in range(5)]
    tvecs = [[-105 + 10 * i, -75, 700] for i in range(5)]
    calls = []
    result = calibrate_views(_views(rvecs, tvecs), (640, 480), CalibrationOptions(fix_k3=True),
                             progress=lambda d, t: calls.append((d, t)))
    assert calls[0] == (0, 4) and calls[-1] == (4, 4)
    text = "\n".join(result.recommendations)
    assert "Too few views to cross-validate" in text and "Only 5 views" in text
    assert "nearly frontal" in text and "corner" in text
    assert result.cross_validation is None and "k3" not in result.std
    assert result.summary()["cross_validation_px"] == {"max": None, "rms": None}


def test_good_set_needs_no_advice_and_a_bad_view_is_named():
    rng = np.random.default_rng(4)
    rvecs, tvecs = [], []
    for i in range(24):  # tilted views, board centre moved to each quadrant in turn
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4)])
        corner = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)][i % 4])
        R, _ = cv2.Rodrigues(rvec)
        rvecs.append(rvec)
        tvecs.append([*(corner * [140, 100]), 700 + 20 * (i % 3)] - R @ [105, 75, 0])
    views = _views(rvecs, tvecs)
    inside = [v for v in views if v.image_px.min() > 0 and (v.image_px.max(0) < [639, 479]).all()]
    assert len(inside) >= 12
    good = calibrate_views(inside, (640, 480))
    assert good.coverage["fraction"] > 0.7, good.coverage
    assert [a for a in good.recommendations if "uncertainty" not in a] == []
    bad = list(inside)
    bad[3] = View(bad[3].name, bad[3].image_px + np.random.default_rng(1).normal(0, 1.0, bad[3].image_px.shape),
                  bad[3].object_mm)
    result = calibrate_views(bad, (640, 480))
    assert [n for n, _ in result.dropped] == [bad[3].name]
    assert any(a.startswith(f"View {bad[3].name} was dropped") for a in result.recommendations)


def test_fewer_than_three_views_is_a_user_error():
    views = _views([[0.3, 0, 0], [0, 0.3, 0]], [[-105, -75, 700]] * 2)
    with pytest.raises(UserError, match="at least 3"):
        calibrate_views(views, (640, 480), missing=["a.png"])


def test_reported_sigmas_match_the_monte_carlo_spread():
    """Same poses, fresh noise: the estimates scatter as the reported sigmas say
    (40 trials: the sample std is within ~25 % of the truth)."""
    from workbench.calibration import fit_views
    from workbench.calibration.diagnostics import model_difference

    rng = np.random.default_rng(8)
    rvecs, tvecs = [], []
    for i in range(20):
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4)])
        R, _ = cv2.Rodrigues(rvec)
        corner = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1), (0, 0)][i % 5])
        rvecs.append(rvec)
        tvecs.append([*(corner * [120, 90]), 700] - R @ [105, 75, 0])
    clean = _views(rvecs, tvecs, noise_px=0.0)
    reference = calibrate_views(_views(rvecs, tvecs, 0.1, seed=99), (640, 480))
    truth = fit_views(clean, (640, 480), CalibrationOptions())
    est, sq = [], []
    for k in range(40):
        fit = fit_views(_views(rvecs, tvecs, 0.1, seed=k), (640, 480), CalibrationOptions())
        est.append([fit.K[0, 0], fit.K[1, 1], fit.K[0, 2], fit.K[1, 2]])
        sq.append(model_difference(fit, truth, (640, 480))["map_px"] ** 2)
    spread = np.std(est, axis=0, ddof=1)
    reported = np.array([reference.std[n] for n in ("fx", "fy", "cx", "cy")])
    np.testing.assert_allclose(spread / reported, 1.0, atol=0.35)
    empirical = np.sqrt(np.mean(sq, axis=0)).mean()
    assert empirical / reference.uncertainty["mean_px"] == pytest.approx(1.0, abs=0.35)

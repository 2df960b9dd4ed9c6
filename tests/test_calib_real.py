"""Real photos: the 25 asymmetric-circle images of ../shared/reference/circles-ximea."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.calibration import diagnostics as dg
from workbench.calibration.fit import opencv_std
from workbench.calibration import CalibrationOptions, calibrate_views, detect_views
from workbench.targets import parse_target

SPEC = "acircles:4x11:20"


@pytest.fixture(scope="module")
def ximea(shared):
    paths = sorted(str(p) for p in (shared / "reference" / "circles-ximea").glob("*.jpg"))
    views, missing, size = detect_views(paths, parse_target(SPEC), workers=2)
    return paths, views, missing, size


def test_every_photo_is_detected(ximea):
    paths, views, missing, size = ximea
    assert len(paths) == 25 and len(views) == 25 and missing == []
    assert size == (640, 512)
    assert all(len(v.ids) == 44 for v in views)


def test_sample_settings_reach_0_15_px_and_match_opencv(ximea):
    _, views, _, size = ximea
    options = CalibrationOptions(fix_aspect_ratio=True, fix_principal_point=True, zero_tangent=True)
    result = calibrate_views(views, size, options, target=SPEC)
    assert result.fit.rms_px < 0.15 and not result.dropped
    obj = [v.object_mm.astype(np.float32) for v in views]
    img = [v.image_px.astype(np.float32) for v in views]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=options.flags())
    assert result.fit.rms_px == pytest.approx(rms, abs=1e-6)
    np.testing.assert_allclose(result.camera.K, K, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(result.camera.dist, dist.ravel()[:5], rtol=1e-4, atol=1e-6)
    assert result.camera.cx == (640 - 1) / 2 and result.camera.fx == result.camera.fy
    assert set(result.std) == {"fx", "fy", "k1", "k2", "k3"}
    std_cv = dict(zip(result.camera.param_names(), opencv_std(result.views, size, options)))
    for name in result.std:
        if std_cv[name] > 0:  # OpenCV reports the tied fx as 0
            assert result.white_std[name] == pytest.approx(std_cv[name], rel=1e-3), name
    lo, hi = result.ci95["fx"]
    assert lo < result.camera.fx < hi and hi - lo == pytest.approx(2 * 1.96 * result.std["fx"], rel=1e-3)


def test_diagnostics_tell_the_truth_about_these_photos(ximea):
    """The board stays in the middle of the frame: coverage is poor, the corners
    are extrapolated, and the advice says so."""
    _, views, _, size = ximea
    result = calibrate_views(views, size, CalibrationOptions(fix_principal_point=True, zero_tangent=True))
    assert 0.3 < result.coverage["fraction"] < 0.7
    assert result.coverage["regions"]["right"] == 0.0
    text = " ".join(result.recommendations)
    assert "Cover the right border" in text and "corner" in text
    # the residuals are correlated along the board: the sigmas are scaled by the design effect (as
    # measured: above 1 it is never moved) and the advice says what that means and what to do
    assert result.design_effect > 10 and result.covariance_scale == result.design_effect
    assert result.std["fx"] == pytest.approx(result.white_std["fx"] * np.sqrt(result.design_effect), rel=1e-9)
    advice = [r for r in result.recommendations if r.startswith("Design effect")]
    assert advice == [r for r in advice if f"Design effect {result.design_effect:.1f}: each view's residuals are "
                      "correlated along the board" in r and "already scaled by it" in r and "--rational" in r]
    assert len(advice) == 1
    cv = result.cross_validation
    assert cv["views_a"] == 13 and cv["views_b"] == 12
    # the halves (12-13 views each) differ by 1.5 % in focal length: they are compared where
    # the board was seen; the unseen corners are reported apart, as extrapolation
    half_a, half_b = dg.split_halves(views, size)
    seen = dg.observed_mask(half_a, size) & dg.observed_mask(half_b, size)
    assert cv["observed_fraction"] == pytest.approx(seen.mean()) and seen.mean() < 0.7
    assert cv["max_px"] > 1.0 and np.isfinite(cv["extrapolated_max_px"])
    assert "halves" in text


def test_calibrate_images_progress_and_cancel(shared):
    import threading

    from workbench.calibration import calibrate_images
    from workbench.errors import UserError

    paths = sorted(str(p) for p in (shared / "reference" / "circles-ximea").glob("*.jpg"))[:8]
    calls = []
    result = calibrate_images(paths, SPEC, workers=1, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (12, 12) and len(result.views) == 8 and result.camera.target == SPEC
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    stop = threading.Event()
    stop.set()
    with pytest.raises(UserError, match="cancelled"):
        calibrate_images(paths, SPEC, workers=2, cancel=stop)

"""The error budget on renders with known truth: the camera calibrated from 6 simulated yard
views, the paper's 12 depth configurations posed with it (benchmarks/bench_budget.py is the full
validation)."""

import numpy as np

from workbench.camera import paper_camera
from workbench.caltag.layout import create_layout
from workbench.parallel import imap_ordered
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg
from workbench.pose.image import pose_from_image
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.presets import PAPER_DEPTHS_MM
from workbench.simulate.scene import render_scene
from workbench.study.yard import calibrate_yard

LAYOUT = create_layout(4, 4, 45.6)


def _frame(job):
    depth, seed, camera = job
    R, t = pose_looking_at_centre(LAYOUT.centre_mm(), depth, 0.0, 0.0, 0.0)
    image = render_scene(LAYOUT, paper_camera(), R, t, BENCHMARK_OPTIONS.with_(supersample=16), seed).image
    p = pose_from_image(image, LAYOUT, camera).pose
    return (p.depth_mm - depth, p.pitch_deg, rotation_angle_deg(R, p.R),
            {t: p.sigma_terms[t] for t in ("corners", "camera")})


def test_camera_term_covers_the_errors_of_a_6_view_calibration():
    # one fixed yard session (seed 7: its depth error is mostly the camera's); the statistics over
    # many calibrations are benchmarks/bench_budget.py's
    cal = calibrate_yard(paper_camera(), LAYOUT, 6, seed=7, options=BENCHMARK_OPTIONS)
    assert cal.camera.intrinsics_covariance() is not None and cal.fit.rms_px < 0.1
    rows = list(imap_ordered(_frame, [(d, 40 + i, cal.camera) for i, d in enumerate(PAPER_DEPTHS_MM)]))
    for i, key in ((0, "depth_mm"), (1, "pitch_deg"), (2, "rotation_deg")):
        err = np.abs([r[i] for r in rows])
        corners = np.array([r[3]["corners"][key] for r in rows])
        total = np.hypot(corners, [r[3]["camera"][key] for r in rows])
        assert np.mean(err <= 3 * total) >= 0.9, key
        assert np.sqrt(np.mean((err / total) ** 2)) < 1.6, key
        if key == "depth_mm":   # without the camera term the depth sigma is far too small
            assert np.sqrt(np.mean((err / corners) ** 2)) > 3

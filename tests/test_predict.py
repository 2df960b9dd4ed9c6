"""The shared design model of `marker fit` and `study marker-size` (workbench.study.predict)."""

from dataclasses import replace

import pytest

from workbench.caltag.layout import create_layout
from workbench.camera import paper_camera
from workbench.pose.angles import pose_looking_at_centre
from workbench.pose.estimate import TERMS, estimate_pose
from workbench.pose.printed import print_model
from workbench.study.predict import (ASSUMED_PRINT, CORNER_SIGMA_PX, MIN_PX_PER_DOT, TERMS as PREDICT_TERMS,
                                     decode_depth_mm, largest_square_mm, plate_mm, predict_layout)
from workbench.study.yard import calibrate_yard


def test_one_decode_model_and_one_plate_rule():
    cam, lay = paper_camera(), create_layout(4, 4, 45.6)
    assert decode_depth_mm(cam, lay.dot_mm) == pytest.approx(cam.fx * 5.7 / MIN_PX_PER_DOT)
    assert plate_mm(lay) == pytest.approx((273.6, 273.6))   # pattern + a half-square quiet zone
    unit = create_layout(4, 4, 1.0)
    assert largest_square_mm(unit, 273.6) == 45.6
    assert plate_mm(replace(unit, square_mm=largest_square_mm(unit, 300.0, "a4")))[0] < 200   # one A4 sheet
    assert PREDICT_TERMS == TERMS


def test_prediction_is_the_budget_pose_reports():
    """The predicted sigmas are those `pose` reports for the same design, camera and print."""
    cam = calibrate_yard(paper_camera(), create_layout(4, 4, 45.6), 6, seed=2).camera
    lay = replace(create_layout(4, 4, 45.6), measured=ASSUMED_PRINT)
    pred = predict_layout(cam, lay, 6000.0, 20.0)
    assert pred.unknown_terms == () and pred.note == ""
    R, t = pose_looking_at_centre(lay.centre_mm(), 6000.0, 0.0, 20.0, 0.0)
    px = cam.project(lay.points_3d_mm(), R, t)
    est = estimate_pose(lay.points_mm(), px, cam, centre_mm=lay.centre_mm(), printed=print_model(lay))
    for term in ("camera", "print"):
        for q in ("depth_mm", "pitch_deg", "rotation_deg"):
            assert pred.sigma_terms[term][q] == pytest.approx(est.sigma_terms[term][q], rel=1e-6)
    # the corners term at the assumed corner noise (exact points: the floor is that noise)
    est_c = estimate_pose(lay.points_mm(), px, cam, centre_mm=lay.centre_mm())
    scale = CORNER_SIGMA_PX / 0.02   # estimate_pose floors exact points at SIGMA_FLOOR_PX = 0.02
    assert pred.sigma_terms["corners"]["pitch_deg"] == pytest.approx(scale * est_c.sigma_terms["corners"]["pitch_deg"],
                                                                     rel=1e-3)
    assert pred.dominant["depth_mm"] in ("camera", "print")
    bare = predict_layout(paper_camera(), lay, 6000.0)
    assert bare.unknown_terms == ("camera",) and "calibration covariance" in bare.note

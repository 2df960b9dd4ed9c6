"""Target specs: parsing, OpenCV's object-point conventions, detection accuracy."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.caltag.layout import create_layout, save_layout
from workbench.errors import UserError
from workbench.targets import find_in_file, parse_target


@pytest.mark.parametrize("spec, kind, cols, rows, pitch", [
    ("chessboard:9x6:25", "chessboard", 9, 6, 25.0),
    ("circles:7x5:15.5", "circles", 7, 5, 15.5),
    ("acircles:4x11:20", "acircles", 4, 11, 20.0),
    ("charuco:5x7:30:22:DICT_4X4_50", "charuco", 5, 7, 30.0),
    ("charuco:5x7:30:22:5x5_100", "charuco", 5, 7, 30.0),
])
def test_specs_parse(spec, kind, cols, rows, pitch):
    t = parse_target(spec)
    assert (t.kind, t.cols, t.rows, t.pitch_mm) == (kind, cols, rows, pitch)


@pytest.mark.parametrize("spec, words", [
    ("chess:9x6:25", "unknown target kind"),
    ("chessboard:9by6:25", "COLSxROWS"),
    ("chessboard:9x6", "takes 2 fields"),
    ("chessboard:9x6:-3", "positive"),
    ("circles:1x5:10", "at least 2"),
    ("charuco:5x7:30:40:DICT_4X4_50", "smaller than the square"),
    ("charuco:5x7:30:22:DICT_9X9_1", "unknown ArUco dictionary"),
    ("caltag:/no/such/layout.json", "not found"),
    ("", "unknown target kind"),
])
def test_bad_specs_name_the_spec_and_the_fix(spec, words):
    with pytest.raises(UserError) as err:
        parse_target(spec)
    assert words in str(err.value) and repr(spec) in str(err.value)


def test_object_points_follow_opencv():
    a = parse_target("acircles:4x11:20").object_points()
    assert a.shape == (44, 3)
    np.testing.assert_allclose(a[:5], [[0, 0, 0], [40, 0, 0], [80, 0, 0], [120, 0, 0], [20, 20, 0]])
    c = parse_target("chessboard:9x6:25").object_points()
    np.testing.assert_allclose(c[[0, 1, 9, 53]], [[0, 0, 0], [25, 0, 0], [0, 25, 0], [200, 125, 0]])


def _warp(pattern, H, size=(640, 480)):
    return cv2.warpPerspective(pattern, H, size, flags=cv2.INTER_AREA, borderValue=200)


def test_chessboard_corners_within_0_1_px():
    t = parse_target("chessboard:7x5:10")
    ppmm = 8  # the pattern drawn at 8 px/mm; its square (i, j) corner at ((j+1)*10, (i+1)*10) mm
    img = np.full((6 * 10 * ppmm, 8 * 10 * ppmm), 255, np.uint8)
    for i in range(6):
        for j in range(8):
            if (i + j) % 2 == 0:
                img[i * 80:(i + 1) * 80, j * 80:(j + 1) * 80] = 0
    # board mm -> image px homography (mild perspective); pattern pixel centre u = x*ppmm - 0.5
    Hb = np.array([[4.2, 0.4, 120.0], [-0.3, 4.0, 90.0], [0.0004, 0.0002, 1.0]])
    S = np.array([[1 / ppmm, 0, 0.5 / ppmm], [0, 1 / ppmm, 0.5 / ppmm], [0, 0, 1]])
    gray = cv2.GaussianBlur(_warp(img, Hb @ S), (0, 0), 0.7)
    pts = t.find(gray)
    assert pts is not None and len(pts) == 35
    board = pts.object_mm[:, :2] + 10.0  # corner (0, 0) of the spec is the pattern's (10, 10) mm
    truth = cv2.perspectiveTransform(board.reshape(-1, 1, 2), Hb).reshape(-1, 2)
    # an odd x odd corner grid is symmetric: OpenCV may number it from either end
    err = min(np.linalg.norm(pts.image_px - order, axis=1).max() for order in (truth, truth[::-1]))
    assert err < 0.1, err


def test_circles_grid_centres_within_0_1_px(tmp_path):
    t = parse_target("circles:6x4:20")
    ppmm = 8
    img = np.full((5 * 20 * ppmm, 7 * 20 * ppmm), 255, np.uint8)
    for i in range(4):
        for j in range(6):
            cv2.circle(img, ((j + 1) * 160, (i + 1) * 160), 48, 0, -1, cv2.LINE_AA, 0)
    Hb = np.array([[3.0, 0.0, 110.0], [0.0, 3.0, 80.0], [0.0, 0.0, 1.0]])
    S = np.array([[1 / ppmm, 0, 0.5 / ppmm], [0, 1 / ppmm, 0.5 / ppmm], [0, 0, 1]])
    path = tmp_path / "circles.png"
    cv2.imwrite(str(path), _warp(img, Hb @ S))
    (w, h), pts = find_in_file((t, str(path)))
    assert (w, h) == (640, 480) and pts is not None and len(pts) == 24
    # pixel centres of the pattern are at (k + 0.5) / ppmm mm, so circle centre (j+1)*160 px -> +0.5/ppmm
    board = pts.object_mm[:, :2] + 20.0 + 0.5 / ppmm
    truth = cv2.perspectiveTransform(board.reshape(-1, 1, 2), Hb).reshape(-1, 2)
    assert np.linalg.norm(pts.image_px - truth, axis=1).max() < 0.1


def test_target_not_found_is_none_not_an_error():
    blank = np.full((240, 320), 128, np.uint8)
    for spec in ("chessboard:9x6:25", "circles:4x4:10", "acircles:4x11:20", "charuco:5x7:30:22:DICT_4X4_50"):
        assert parse_target(spec).find(blank) is None


def test_caltag_spec_loads_the_layout(tmp_path):
    path = tmp_path / "m.json"
    save_layout(create_layout(4, 4, 45.6), path)
    t = parse_target(f"caltag:{path}")
    assert t.kind == "caltag" and t.object_points().shape == (25, 3)
    np.testing.assert_allclose(t.object_points()[6], [45.6, 45.6, 0])

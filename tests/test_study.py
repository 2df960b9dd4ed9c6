"""Marker-size study on a tiny sweep: the real renderer, CALTag detector,
cv2.aruco references and pose core; the occlusion trade-off in numbers."""

import json

import pypdfium2 as pdfium
import pytest

from workbench.camera import paper_camera
from workbench.cli import main
from workbench.errors import UserError
from workbench.study import StudyOptions, parse_grids, parse_sizes, run_marker_size_study
from workbench.study.candidates import StudyCandidate, reference_points_mm


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    opts = StudyOptions(sizes_mm=(228.0,), grids=((2, 2),), depths=(3000.0, 6000.0, 40000.0),
                        required_depth_mm=5000.0, manipulator_width_mm=310.0)
    return run_marker_size_study(opts, out_dir=out), out


def test_range_occlusion_and_accuracy(study):
    result, _ = study
    t = result.table.set_index("candidate")
    cal, tag = t.loc["CALTag 2x2 228 mm"], t.loc["AprilTag 36h11 228 mm"]
    assert cal.max_depth_p0_mm == 6000 and cal.ended_by_p0 == "detection-rate"  # nothing reads at 40 m
    assert cal.occlusion_rate == 1.0 and tag.occlusion_rate == 0.0  # one hidden corner loses the tag
    assert t.loc["ChArUco 5x5 228 mm"].points == 16 and tag.points == 4 and cal.points == 9
    assert cal.mean_depth_err_mm < 10 and cal.max_pitch_err_deg < 8.5
    assert result.recommended and not result.recommended.startswith("AprilTag")
    dot = StudyCandidate("caltag", 228.0, 2, 2).layout().dot_mm
    assert result.px_per_dot_limit == pytest.approx(paper_camera().fx * dot / 6000)
    # the cut plate (pattern + half-square quiet zone) is what must fit: 228 + 2 x 38 mm
    assert cal.plate_mm == pytest.approx(304.0) and cal.fits
    # the shared model of `marker fit`: decode range at 1.5 px per dot, the budget at the required depth
    assert cal.pred_max_depth_mm == pytest.approx(paper_camera().fx * dot / 1.5)
    assert 0 < cal.pred_sigma_pitch_deg < 10 and cal.pred_sigma_depth_mm > 5000 * 0.002 * 0.9   # print term
    assert cal.pred_unknown_terms == "camera" and "calibration covariance" in result.options["camera_note"]
    assert "1.5 px per dot" in result.recommendation_text()


def test_files_written(study):
    result, out = study
    data = json.loads((out / "marker-size.json").read_text())
    assert data["recommended"] == result.recommended and len(data["candidates"]) == 3
    doc = pdfium.PdfDocument(str(out / "marker-size.pdf"))
    text = doc[0].get_textpage().get_text_range()
    assert "Marker-size study" in text and "AprilTag 36h11 228 mm" in text and "Recommendation" in text
    assert (out / "marker-size.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(UserError, match="--force"):
        run_marker_size_study(StudyOptions(sizes_mm=(228.0,), grids=((2, 2),)), out_dir=out)


def test_reference_geometry():
    # AprilTag corners in OpenCV's order, board frame y up; ChArUco y flipped from OpenCV's y-down board
    assert reference_points_mm("apriltag", 200.0).tolist() == [[0, 200], [200, 200], [200, 0], [0, 0]]
    ch = reference_points_mm("charuco", 200.0)
    assert ch[0].tolist() == pytest.approx([40.0, 160.0]) and len(ch) == 16


def test_parsing_errors(capsys):
    assert parse_sizes("150, 228") == (150.0, 228.0) and parse_grids("2x2,3x4") == ((2, 2), (3, 4))
    for bad in ("abc", "5", ""):
        with pytest.raises(UserError, match="--sizes-mm"):
            parse_sizes(bad)
    with pytest.raises(UserError, match="--grids"):
        parse_grids("4by4")
    assert main(["study", "marker-size", "--grids", "0x3"]) == 2
    assert "--grids" in capsys.readouterr().err

"""``workbench marker measured``: the print measurement in the layout file, used by pose."""

import json

import pytest

from workbench.caltag.layout import create_layout, load_layout, save_layout
from workbench.camera import paper_camera
from workbench.cli import main
from workbench.pose.angles import pose_looking_at_centre
from workbench.pose.image import pose_from_image
from workbench.pose.printed import print_model
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_scene


def test_measured_is_recorded_and_keeps_the_file(tmp_path, capsys):
    path = save_layout(create_layout(4, 4, 45.6), tmp_path / "m.json")
    data = json.loads(path.read_text())
    data["note_by_user"] = "kept"
    path.write_text(json.dumps(data))
    assert main(["marker", "measured", str(path), "--bar-mm", "99.8", "--bar-y-mm", "100.1",
                 "--flatness-mm", "0.5"]) == 0
    assert "-2.5 ± 7.2 mm" in capsys.readouterr().out   # 5 m: 0.2 % x 5 m, 0.5 mm ruler over 100 mm
    back = json.loads(path.read_text())
    assert back["note_by_user"] == "kept" and back["measured"]["bar_y_mm"] == 100.1
    m = load_layout(path).measured
    assert (m.bar_x_mm, m.bar_y_mm, m.flatness_mm, m.read_mm) == (99.8, 100.1, 0.5, 0.5) and m.date
    # a second measurement needs --force; a scaled print and a .mat file are refused; nothing changes
    before = path.read_bytes()
    assert main(["marker", "measured", str(path), "--bar-mm", "100.2"]) == 2
    assert main(["marker", "measured", str(path), "--bar-mm", "94", "--force"]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and f"{path}: --bar-mm 94 is -6.0 %" in err and "reprint at 100 %" in err
    assert path.read_bytes() == before
    assert main(["marker", "measured", str(tmp_path / "x.mat"), "--bar-mm", "100"]) == 2
    assert main(["marker", "measured", str(path), "--bar-mm", "228.4", "--nominal-mm", "228", "--force",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scale_x"] == pytest.approx(228.4 / 228) and out["scale_y"] == out["scale_x"]


def test_pose_of_a_print_at_the_measured_scale(tmp_path):
    """A print 0.6 % too large: rendered as such, posed with its measurement the depth is right."""
    nominal = create_layout(4, 4, 45.6)
    printed = create_layout(4, 4, 45.6 * 1.006)   # what the printer made (same codes)
    cam = paper_camera()
    R, t = pose_looking_at_centre(printed.centre_mm(), 4000.0, 0.0, 20.0, 0.0)
    image = render_scene(printed, cam, R, t, BENCHMARK_OPTIONS, 3).image
    path = save_layout(nominal, tmp_path / "m.json")
    assert main(["marker", "measured", str(path), "--bar-mm", "100.6"]) == 0
    measured = load_layout(path)
    true_depth = 4000.0   # of the printed grid centre, the physical point of the layout's centre
    blind = pose_from_image(image, nominal, cam).pose
    fixed = pose_from_image(image, measured, cam).pose
    assert abs(blind.depth_mm - true_depth) > 15
    assert fixed.depth_mm == pytest.approx(true_depth, abs=2.0)
    assert fixed.unknown_terms == ("camera",)
    s = print_model(measured).sigma_scale[0]
    assert fixed.sigma_terms["print"]["depth_mm"] == pytest.approx(4000 * s, rel=0.15)

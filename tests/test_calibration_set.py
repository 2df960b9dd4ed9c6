"""`workbench simulate calibration-set`: a rehearsal yard session with the true camera."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.camera import load_camera, paper_camera
from workbench.caltag.layout import create_layout
from workbench.cli import main
from workbench.simulate.calibration_set import plan_views
from tests.conftest import ROOT


def test_planned_views_cover_the_image_tilt_and_keep_the_board_in_view():
    cam, layout = paper_camera(), create_layout(4, 4, 45.6)
    views = plan_views(cam, layout, 20, seed=3)
    centre = np.array([*layout.centre_mm(), 0.0])
    px = np.array([cam.project(centre, v.R, v.t)[0] for v in views])
    # the board centre visits the left/right thirds and top/bottom thirds, and some views are cut
    assert px[:, 0].min() < cam.width / 5 and px[:, 0].max() > 4 * cam.width / 5
    assert px[:, 1].min() < cam.height / 5 and px[:, 1].max() > 4 * cam.height / 5
    tilts = np.array([v.tilt_deg for v in views])
    assert tilts.max() > 30 and (tilts > 15).sum() >= 12
    pts = layout.points_3d_mm()
    cut = 0
    for v in views:
        p = cam.project(pts, v.R, v.t)
        inside = (p[:, 0] > 3) & (p[:, 0] < cam.width - 4) & (p[:, 1] > 3) & (p[:, 1] < cam.height - 4)
        assert inside.mean() >= 0.3
        cut += inside.mean() < 1
        assert float(v.R[:, 2] @ v.t) < 0  # printed face toward the camera
    assert cut >= 3


def test_cli_writes_views_true_camera_and_truth(tmp_path, capsys):
    out = tmp_path / "set"
    cam_file = ROOT / "calib_data" / "paper-2021.yaml"
    rc = main(["simulate", "calibration-set", "--camera", str(cam_file), "--marker",
               str(ROOT / "markers" / "caltag-4x4-228mm.json"), "--views", "4", "--out", str(out),
               "--workers", "1", "--json"])
    assert rc == 0
    truth = json.loads((out / "truth.json").read_text())
    assert [v["image"] for v in truth["views"]] == [f"view_{i:03d}.png" for i in range(4)]
    assert all((out / v["image"]).is_file() and v["visible_points"] >= 8 for v in truth["views"])
    np.testing.assert_array_equal(load_camera(out / "camera_true.yaml").K, load_camera(cam_file).K)
    assert (out / "marker.json").is_file()
    capsys.readouterr()
    rc = main(["simulate", "calibration-set", "--camera", str(cam_file), "--marker",
               str(ROOT / "markers" / "caltag-4x4-228mm.json"), "--views", "4", "--out", str(out)])
    assert rc == 2 and "--force" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "calibration-set", "--help"])

"""Several sheets per frame (depth order, hidden points), all of a rig's markers from one
search, and the rendered excavator twin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.camera import paper_camera
from workbench.caltag.detect import detect
from workbench.caltag.layout import create_layout
from workbench.caltag.multi import detect_markers
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre
from workbench.rig.frame import rig_detect_options, rig_frame
from workbench.simulate.excavator import (JOINTS, LINKS, cab_camera_view, render_twin, site_camera, tripod_view,
                                          twin)
from workbench.simulate.layers import Sheet, plate_sheet, render_sheets
from workbench.simulate.occlusion import Occluder
from workbench.simulate.options import BENCHMARK_OPTIONS, NOISELESS_OPTIONS
from workbench.simulate.presets import SMOKE_OPTIONS
from workbench.simulate.scene import render_scene
from workbench.simulate.sheets import caltag_sheet

LAYOUTS = [create_layout(4, 4, 45.6, offset=16 * k) for k in range(3)]


def _marker_sheet(layout, depth, roll, x_mm, y_mm=0.0, options=BENCHMARK_OPTIONS):
    R, t = pose_looking_at_centre(layout.centre_mm(), depth, roll_deg=roll, pitch_deg=10, offset_mm=(x_mm, y_mm))
    return Sheet(caltag_sheet(layout, options), R, t, layout.points_mm())


def test_a_nearer_plate_hides_the_marker_behind_it():
    cam = paper_camera()
    marker = _marker_sheet(LAYOUTS[0], 4000, 0, 0, options=NOISELESS_OPTIONS)
    R, t = pose_looking_at_centre((0.0, 0.0), 3900, offset_mm=(60.0, 0.0))
    plate = Sheet(plate_sheet(120, 400, 0.5, (0.0, -200.0)), R, t)  # covers x > 60 mm of the marker
    r = render_sheets([marker, plate], cam, NOISELESS_OPTIONS, seed=1)
    x_cam = (marker.R @ LAYOUTS[0].points_3d_mm().T).T[:, 0] + marker.t[0]
    covered = x_cam > 70  # well inside the plate (which starts at 60 mm)
    clear = x_cam < 40
    assert covered.any() and clear.any()
    assert not r.visible[0][covered].any() and r.hidden[0][covered].all()
    assert r.visible[0][clear].all()
    # the same plate behind the marker hides nothing of it
    R2, t2 = pose_looking_at_centre((0.0, 0.0), 4100, offset_mm=(60.0, 0.0))
    r2 = render_sheets([marker, Sheet(plate.printed, R2, t2)], cam, NOISELESS_OPTIONS, seed=1)
    assert r2.visible[0].all()
    # which sheet each pixel shows
    px = np.round(r.points_px[0]).astype(int)
    assert (r.front[px[clear, 1], px[clear, 0]] == 0).all() and (r.front[px[covered, 1], px[covered, 0]] == 1).all()


def test_one_sheet_renders_as_the_scene_renderer():
    cam = paper_camera()
    sheet = _marker_sheet(LAYOUTS[0], 3000, 20, 100)
    a = render_sheets([sheet], cam, BENCHMARK_OPTIONS, seed=4)
    b = render_scene(LAYOUTS[0], cam, sheet.R, sheet.t, BENCHMARK_OPTIONS, seed=4)
    assert np.abs(a.image.astype(int) - b.image.astype(int)).max() <= 1
    np.testing.assert_allclose(a.points_px[0], b.points_px, atol=1e-9)
    assert (a.visible[0] == b.visible).all()


def test_board_frame_occluders_are_refused():
    cam = paper_camera()
    opts = BENCHMARK_OPTIONS.with_(occluders=(Occluder.disc((50, 50), 20, frame="board"),))
    with pytest.raises(UserError, match="image frame"):
        render_sheets([_marker_sheet(LAYOUTS[0], 3000, 0, 0)], cam, opts)


@pytest.fixture(scope="module")
def three_markers():
    cam = paper_camera()
    sheets = [_marker_sheet(lay, 6000, 15 * k, x, 80 * k) for k, (lay, x) in enumerate(zip(LAYOUTS, (-480, 0, 420)))]
    return render_sheets(sheets, cam, BENCHMARK_OPTIONS, seed=2)


def test_one_search_finds_every_marker_where_it_is(three_markers):
    r = three_markers
    dets = detect_markers(r.image, LAYOUTS)
    for k, (det, lay) in enumerate(zip(dets, LAYOUTS)):
        assert len(det) == 25
        truth = r.points_px[k][det.rows * (lay.cols + 1) + det.cols]
        assert np.max(np.hypot(*(det.image_px - truth).T)) < 0.1
        assert set(det.ids) <= set(lay.ids.ravel().tolist()) and len(det.ids) >= 8
        single = detect(r.image, lay)  # the same points as a search for this marker alone
        np.testing.assert_allclose(single.image_px, det.image_px, atol=1e-9)
    # a layout that is not in the image: nothing, and no other marker's points given to it
    absent = create_layout(4, 4, 45.6, offset=200)
    assert not detect_markers(r.image, [absent, LAYOUTS[1]])[0].ok


def test_layouts_sharing_ids_are_refused(three_markers):
    with pytest.raises(UserError, match="both carry marker ID"):
        detect_markers(three_markers.image, [LAYOUTS[0], create_layout(4, 4, 45.6, offset=8)])


def test_a_marker_on_a_plain_plate_is_found():
    # the contrast range once came from a 1/8 size copy, where a small marker on a plain grey
    # surface averaged away; the stretch then broke its squares apart (workbench.caltag.quads.to_uint8)
    from workbench.simulate.scene import render_at
    opts = SMOKE_OPTIONS.with_(clutter=False, background=0.56)
    images = [render_at(LAYOUTS[1], 8000, roll_deg=roll, camera=site_camera(), options=opts, seed=0).image
              for roll in (20, 41)]
    assert [len(detect(im, LAYOUTS[1], rig_detect_options(im.shape))) for im in images] == [25, 25]


def test_rig_frames_are_searched_at_full_resolution():
    # a 5 MP site frame: the one-marker default searches it at the 1280 px range (finest scale 2),
    # where the twin's 13 px squares at 8 m would shrink below the quad search's reach
    from workbench.caltag.detect import DetectOptions, search_scales
    shape = (site_camera().height, site_camera().width)
    assert search_scales(shape, rig_detect_options(shape)) == (2, 1)
    assert search_scales(shape, DetectOptions()) == (4, 2)


def test_twin_links_hide_markers_and_give_gaps():
    true, measured = twin()
    cam = site_camera()
    # the bucket curled in front of the stick (the bucket's side plate is nearer): its marker is hidden
    angles = {"boom": 38.0, "stick": -44.0, "bucket": -154.0}
    f = render_twin(true, cam, tripod_view(8000), angles, 0.0, SMOKE_OPTIONS, seed=3)
    assert f.n_visible["cab"] == 25 and f.n_visible["bucket"] == 25 and f.n_visible["stick"] < 13
    frame = rig_frame(f.render.image, true, cam)
    for j in ("stick", "bucket"):  # both need the stick's marker
        assert math.isnan(frame.angles_deg[j]) and "stick" in frame.gaps[j]
    assert abs(frame.angles_deg["boom"] - angles["boom"]) < 0.05
    # in an open pose every marker is found, on its own link, and the angles are right
    angles = {"boom": 20.0, "stick": -95.0, "bucket": -30.0}
    f = render_twin(true, cam, tripod_view(8000), angles, 2.0, SMOKE_OPTIONS, seed=4)
    frame = rig_frame(f.render.image, true, cam)
    for i, m in enumerate(frame.markers):
        assert len(m.rows) == 25
        truth = f.render.points_px[len(LINKS) + i][m.rows * 5 + m.cols]
        assert np.max(np.hypot(*(m.image_px - truth).T)) < 0.25
    for j in JOINTS:
        assert abs(frame.angles_deg[j] - angles[j]) < 0.05 and frame.sigma_deg[j] < 0.05
    assert np.linalg.norm(frame.tip_mm - f.tip_mm) < 5.0


def test_a_camera_on_the_cab_slews_with_it_and_measures_the_joints():
    true, measured = twin("cab")
    cam = site_camera()
    angles = {"boom": 35.0, "stick": -115.0, "bucket": 10.0}
    f = [render_twin(true, cam, cab_camera_view(slew), angles, slew, SMOKE_OPTIONS, seed=5) for slew in (-4.0, 4.0)]
    for a, b in zip(f[0].render.points_px[len(LINKS):], f[1].render.points_px[len(LINKS):]):
        np.testing.assert_allclose(a, b, atol=1e-6)  # the machine does not move in the cab camera's picture
    np.testing.assert_allclose(f[0].T_cam_cab, true.camera.T_cam_link, atol=1e-9)
    assert f[0].n_visible == {"boom": 25, "stick": 25, "bucket": 25}
    frame = rig_frame(f[1].render.image, true, cam)
    for i, m in enumerate(frame.markers):  # each marker found on its own link
        truth = f[1].render.points_px[len(LINKS) + i][m.rows * 5 + m.cols]
        assert len(m.rows) == 25 and np.max(np.hypot(*(m.image_px - truth).T)) < 0.25
    for j in JOINTS:
        assert abs(frame.angles_deg[j] - angles[j]) < 0.05 and frame.sigma_deg[j] < 0.05
    assert np.linalg.norm(frame.tip_mm - f[1].tip_mm) < 5.0
    # the boom raised high: the stick and bucket turn away from the cab, their joints are gaps
    angles = {"boom": 52.0, "stick": -46.0, "bucket": -147.0}
    f2 = render_twin(true, cam, cab_camera_view(0.0), angles, 0.0, SMOKE_OPTIONS, seed=6)
    frame = rig_frame(f2.render.image, true, cam)
    assert f2.n_visible["stick"] == 0 and abs(frame.angles_deg["boom"] - 52.0) < 0.05
    assert math.isnan(frame.angles_deg["stick"]) and "no marker seen on link stick" in frame.gaps["stick"]


def test_unrefined_rig_marker_poses_carry_the_small_square_depth_allowance():
    """At the 11 m station (d11) the twin's squares image at 10-11 px: each marker's own corner pose gets
    the one-marker pose's far-range depth allowance (the same function), its depth sigma growing
    by sigma_s * depth in quadrature."""
    from workbench.pose.estimate import estimate_pose
    from workbench.pose.image import pose_from_image
    from workbench.pose.printed import print_model
    from workbench.pose.small_squares import SMALL_SQUARE_PX, scale_sigma, square_px

    true, _ = twin()
    cam = site_camera()
    angles = {"boom": 20.0, "stick": -95.0, "bucket": -30.0}
    image = render_twin(true, cam, tripod_view(11000), angles, 2.0, SMOKE_OPTIONS, seed=4).render.image
    frame = rig_frame(image, true, cam)  # refine="off": the rig's default
    dets = detect_markers(image, true.layouts, rig_detect_options(image.shape))
    for m, res, det in zip(true.markers, frame.markers, dets):
        square = square_px(res.rows, res.cols, res.image_px)
        assert res.pose.ok and not res.refined and 5.0 < square < SMALL_SQUARE_PX
        assert res.small_square_sigma == pytest.approx(scale_sigma(square)) and res.small_square_sigma > 0.002
        one = pose_from_image(image, m.layout, cam, refine="off", detection=det)  # the one-marker pose
        assert one.small_square_sigma == res.small_square_sigma
        assert res.pose.sigma["depth_mm"] == pytest.approx(one.pose.sigma["depth_mm"], rel=1e-12)
        printed = print_model(m.layout)
        bare = estimate_pose(printed.board_points(m.layout.point_mm(res.rows, res.cols)), res.image_px, cam,
                             centre_mm=m.layout.centre_mm(), printed=printed)
        grown = np.sqrt(res.pose.sigma["depth_mm"] ** 2 - bare.sigma["depth_mm"] ** 2)
        assert grown == pytest.approx(res.small_square_sigma * res.pose.depth_mm, rel=0.05)
        assert res.pose.sigma["depth_mm"] > 1.2 * bare.sigma["depth_mm"]

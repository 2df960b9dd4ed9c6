"""Frame-to-frame tracking (workbench.caltag.track) on rendered videos with known truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.caltag.layout import create_layout
from workbench.caltag.track import TrackOptions, Tracker
from workbench.errors import UserError
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions
from workbench.simulate.scene import render_at
from workbench.simulate.sensor import motion_blur
from workbench.simulate.video import MarkerPath, render_video, write_video

LAYOUT = create_layout(4, 4, 45.6)
FAST = BENCHMARK_OPTIONS.with_(supersample=4)


def _errors(render, det):
    """Distance (px) of each found point to the true position of its (row, col)."""
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    return np.array([np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(det.rows, det.cols, det.image_px)])


def _swaying(depth_mm=3000.0, frames=12, **kw):
    path = MarkerPath(depth_mm, depth_mm + 2000, 1500.0, sway_mm=250, sway_period_s=3, **kw)
    return list(render_video(LAYOUT, path, fps=30, options=FAST, times_s=np.arange(frames) / 30))


def test_track_holds_identity_and_sub_pixel_accuracy_on_a_moving_board():
    tracker = Tracker(LAYOUT)
    events = []
    for _t, r in _swaying(frames=14):
        f = tracker.update(r.image)
        events.append(f.event)
        err = _errors(r, f.detection)
        assert len(err) == 25
        assert err.max() < 0.1  # same saddle fit as the detector: sub-pixel, right (row, col)
        assert f.tracked == (f.event in ("tracked", "verified"))
    assert events[0] == "detected"
    # ~17 px of image motion per frame: the first track step has no velocity yet and falls back
    # to a detection; from then on every frame is tracked
    assert all(e in ("tracked", "verified") for e in events[3:]), events


def test_codes_are_reverified_periodically():
    tracker = Tracker(LAYOUT, TrackOptions(verify_every=4))
    events = [tracker.update(r.image).event for _t, r in _swaying(frames=12)]
    tracked = [e for e in events if e in ("tracked", "verified")]
    assert tracked.count("verified") >= 2, events


def _static(layout, seed, **kw):
    return render_at(layout, 3000, pitch_deg=20, options=FAST, seed=seed, **kw)


def test_a_cut_to_another_board_does_not_carry_the_track_over():
    other = create_layout(4, 4, 45.6, offset=16)  # same geometry, other codes
    tracker = Tracker(LAYOUT)
    for seed in range(3):
        assert tracker.update(_static(LAYOUT, seed).image).tracked == (seed > 0)
    for seed in range(3, 6):  # same place, same checker: every saddle passes, only the codes differ
        f = tracker.update(_static(other, seed).image)
        assert not f.tracked and f.event == "none", (seed, f.event)
        assert len(f.detection) == 0
    assert tracker.update(_static(LAYOUT, 9).image).event == "detected"


def test_a_cut_to_the_board_turned_half_way_round_gets_the_right_identity():
    tracker = Tracker(LAYOUT)
    for seed in range(3):
        tracker.update(_static(LAYOUT, seed).image)
    # roll 180 deg about the grid centre: the saddles land where the old ones were, colours alike
    for seed in range(3, 7):
        r = _static(LAYOUT, seed, roll_deg=180.0)
        f = tracker.update(r.image)
        assert len(f.detection) == 25
        assert _errors(r, f.detection).max() < 0.25 * 48, f.event  # every (row, col) right
    assert f.tracked


def test_a_lost_board_is_detected_again():
    tracker = Tracker(LAYOUT)
    frames = _swaying(frames=4)
    for _t, r in frames[:3]:
        tracker.update(r.image)
    blank = render_at(LAYOUT, 3000, offset_mm=(1e5, 0), options=FAST, seed=5).image  # marker out of view
    f = tracker.update(blank)
    assert f.event == "none" and not tracker.active and f.reason
    assert tracker.update(frames[3][1].image).event == "detected"


def test_a_thin_track_is_reverified_at_once():
    from workbench.simulate.occlusion import Occluder

    def hidden(cols_mm: float, seed: int):  # a vertical bar (board frame) over the left columns
        bar = Occluder.bar((cols_mm / 2 - 20, -60), (cols_mm / 2 - 20, 250), cols_mm + 40)
        return render_at(LAYOUT, 3000, pitch_deg=20, options=FAST.with_(occluders=(bar,)), seed=seed).image

    tracker = Tracker(LAYOUT, TrackOptions(verify_every=1000))
    tracker.update(_static(LAYOUT, 0).image)
    assert tracker.update(hidden(60, 1)).event == "tracked"  # columns 0-1 hidden: 15 of 25 points
    f = tracker.update(hidden(100, 2))                         # columns 0-2 hidden: 10 of 25, thin
    assert f.tracked and f.event == "verified" and len(f.detection) == 10
    assert set(f.detection.cols.tolist()) == {3, 4}


def test_motion_blur_spreads_along_the_path_and_keeps_the_mean():
    img = np.zeros((21, 21), np.float32)
    img[10, 10] = 1.0
    out = motion_blur(img, (6.0, 0.0))
    assert out.sum() == pytest.approx(1.0, rel=1e-5)
    ys, xs = np.nonzero(out > 1e-6)
    assert set(ys) == {10} and xs.min() == 7 and xs.max() == 13
    assert np.sum(out * np.arange(21)[None, :]) == pytest.approx(10.0, abs=1e-5)  # centred
    assert motion_blur(img, (0.05, 0.0)) is img
    with pytest.raises(UserError):
        SceneOptions(motion_px=(500.0, 0.0))


def test_render_video_blurs_with_the_motion_and_writes_an_avi(tmp_path):
    path = MarkerPath(3000, 3300, 300.0, sway_mm=300, sway_period_s=2)
    frames = list(render_video(LAYOUT, path, fps=10, exposure_s=0.02, options=FAST))
    assert len(frames) == 11
    # sideways 300 mm x 2 pi / 2 s = 942 mm/s at 3 m: ~1000 px/s, 20 px in the 0.02 s exposure
    assert frames[0][1].options.motion_px[0] == pytest.approx(20, rel=0.05)
    out = write_video((r.image for _t, r in frames), tmp_path / "clip.avi", fps=10)
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 11 and cap.get(cv2.CAP_PROP_FPS) == pytest.approx(10)
    with pytest.raises(UserError):
        write_video([frames[0][1].image], out, fps=10)  # exists: needs force


def test_marker_tracker_follows_each_layout_and_searches_the_missing_one():
    """MarkerTracker (the rig's): the marker in view tracked, the other searched in every frame;
    a cut to the other marker at the same place ends the first track and finds the other one."""
    from workbench.caltag.track import MarkerTracker

    other = create_layout(4, 4, 45.6, offset=16)
    tracker = MarkerTracker([LAYOUT, other])
    events = [[f.event for f in tracker.update(_static(LAYOUT, seed).image)] for seed in range(3)]
    assert events == [["detected", "none"], ["tracked", "none"], ["tracked", "none"]]
    first, second = tracker.update(_static(other, 3).image)  # same place, same checker, other codes
    assert first.event == "none" and not first.tracked and len(first.detection) == 0 and first.reason
    assert second.event == "detected" and len(second.detection) == 25


def test_two_marker_tracks_on_the_same_points_are_both_ended():
    """A track slid onto another marker's points (codes too small to read: identity by continuity)
    is ended with the other's, and the frame detected: it never takes the other marker's points."""
    import copy

    from workbench.caltag.track import MarkerTracker

    other = create_layout(4, 4, 45.6, offset=16)
    tracker = MarkerTracker([LAYOUT, other], TrackOptions(readable_dot_px=1e9, verify_every=1000))
    for seed in range(2):
        tracker.update(_static(LAYOUT, seed).image)
    tracker.trackers[1]._track = copy.deepcopy(tracker.trackers[0]._track)  # the other's grid on these points
    first, second = tracker.update(_static(LAYOUT, 2).image)
    assert first.event == "detected" and len(first.detection) == 25
    assert second.event == "none" and len(second.detection) == 0 and "another marker" in second.reason

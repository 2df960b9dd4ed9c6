"""The TUI's Live tab: a video file watched, the picture and figures shown, a labelled capture
recorded into a session with its truth row."""

from __future__ import annotations

import asyncio

import cv2
import numpy as np

from workbench.camera import from_values, save_camera
from workbench.caltag.detect import Detection
from workbench.caltag.layout import create_layout, save_layout
from workbench.sessions.session import load_session
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.video import MarkerPath, render_video, write_video
from workbench.tui.live import board_crop, live_picture

from test_live import MjpegServer
from test_tui import notifications, run_app

LAYOUT = create_layout(4, 4, 45.6)
CAMERA = from_values(1586.1, 1572.4, 294.5, 242.3, 640, 480, target="half paper camera")


def _clip(folder, n=20):
    path = MarkerPath(2000, 2400, 600.0, pitch_deg=10, sway_mm=100)
    frames = [r.image for _t, r in render_video(LAYOUT, path, fps=30, camera=CAMERA, times_s=np.arange(n) / 30,
                                                options=BENCHMARK_OPTIONS.with_(supersample=4))]
    return (frames, write_video(frames, folder / "clip.avi", fps=30), save_camera(CAMERA, folder / "cam.yaml"),
            save_layout(LAYOUT, folder / "m228.json"))


def test_live_tab_watches_a_stream_and_records_a_labelled_configuration(tmp_path):
    frames, _video, camera, marker = _clip(tmp_path)
    jpegs = [cv2.imencode(".jpg", f)[1].tobytes() for f in frames]

    async def script(app, pilot):
        await pilot.press("f10")
        await pilot.pause()
        for fid, value in (("live-camera", camera), ("live-marker", marker), ("live-source", server.url),
                           ("live-session", "yard"), ("live-config", "d2000_p10"), ("live-depth-mm", "2000"),
                           ("live-pitch-deg", "10"), ("live-frames", "4")):
            app.query_one(f"#{fid}").value = str(value)
        await pilot.press("ctrl+r")  # 8 frames/s for 25 s: time to press Record, however loaded
        await pilot.pause()
        workers = [w for w in app.workers if w.group == "live"]
        assert workers
        await asyncio.sleep(0.3)
        await pilot.press("ctrl+e")
        pane = app.query_one("#live-pane")
        for _ in range(300):  # the 4 frames are recorded within a second at 8 frames/s
            if pane.recorder is None or pane.recorder.current.done:
                break
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.3)  # a few more frames shown, then Stop
        await pilot.press("ctrl+t")
        await app.workers.wait_for_complete(workers)
        await pilot.pause()
        assert 6 <= pane.frames_seen < 200  # stopped while the stream still ran
        figures = str(app.query_one("#live-figures").content)
        assert "25 points" in figures and "depth" in figures and "±" in figures and "frames/s" in figures
        assert app.query_one("#live-picture").image is not None
        assert len(app.query_one("#live-depth").data) >= 5
        assert "frames, " in str(app.query_one("#live-status").content)
        assert not notifications(app), notifications(app)
        assert "d2000_p10: 4 frames (0-3) recorded" in "\n".join(app.history)
        assert app.query_one("#report-session").value.endswith("yard")  # the session is picked everywhere
    with MjpegServer(jpegs * 10, [(200, "close")], fps=8) as server:
        run_app(tmp_path, script, size=(100, 40))
    s = load_session(tmp_path / "yard")
    assert len(s.frames) == 4 and sorted(s.truth) == [0, 1, 2, 3]
    assert s.truth[0].true_depth_mm == 2000 and s.truth[0].true_pitch_deg == 10


def test_record_without_a_running_view_or_with_a_bad_truth_is_a_clear_error(tmp_path):
    async def script(app, pilot):
        await pilot.press("f10")
        await pilot.pause()
        await pilot.press("ctrl+e")
        await pilot.pause()
        assert any("start the live view first" in m for m in notifications(app))
        await pilot.press("ctrl+r")
        await pilot.pause()
        assert any("enter the camera file" in m for m in notifications(app))
    run_app(tmp_path, script)


def test_the_picture_zooms_to_the_board_and_draws_its_grid():
    grey = np.full((480, 640), 128, np.uint8)
    pts = np.array([(300.0 + 10 * c, 200.0 + 10 * r) for r in range(5) for c in range(5)])
    rows, cols = np.repeat(np.arange(5), 5), np.tile(np.arange(5), 5)
    det = Detection(rows, cols, pts, LAYOUT.point_mm(rows, cols), np.ones(25))
    x0, y0, x1, y1 = board_crop(grey.shape, pts)
    assert x0 <= 300 and x1 >= 340 and y0 <= 200 and y1 >= 240 and (x1 - x0) == 160
    rgb = live_picture(grey, det, tracked=True, width_px=320)
    assert rgb.shape == (240, 320, 3)
    green = (rgb[..., 1] > 180) & (rgb[..., 0] < 120)
    assert green.sum() > 200  # grid lines and dots in the tracked colour
    assert board_crop(grey.shape, np.zeros((0, 2))) == (0, 0, 640, 480)

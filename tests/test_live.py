"""Live view: real local MJPEG streams over HTTP (served from a thread), video files, stalls and
drops, labelled recording into a session, and the `workbench live` command."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from workbench.camera import from_values, save_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.cli import main
from workbench.errors import UserError
from workbench.live.process import LiveProcessor, LiveRequest, open_live, run_live
from workbench.live.record import ConfigRequest, SessionRecorder
from workbench.live.source import LiveSource
from workbench.sessions.session import load_session
from workbench.sessions.truth import load_ground_truth
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.video import MarkerPath, render_video, write_video

LAYOUT = create_layout(4, 4, 45.6)
#: half the paper camera: 640 x 480, same field of view (renders and detects four times faster)
CAMERA = from_values(1586.1, 1572.4, 294.5, 242.3, 640, 480, target="half paper camera")
FRAMES = 24


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 24-frame clip of the board swaying at 2-2.6 m: grey frames, JPEG bytes, an AVI, files."""
    folder = tmp_path_factory.mktemp("live")
    path = MarkerPath(2000, 2600, 750.0, pitch_deg=15, sway_mm=150, sway_period_s=3)
    frames = [r.image for _t, r in render_video(LAYOUT, path, fps=30, camera=CAMERA,
                                                options=BENCHMARK_OPTIONS.with_(supersample=4),
                                                times_s=np.arange(FRAMES) / 30)]
    jpegs = [cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes() for f in frames]
    video = write_video(frames, folder / "clip.avi", fps=30)
    camera_file = save_camera(CAMERA, folder / "cam.yaml")
    marker_file = save_layout(LAYOUT, folder / "m228.json")
    return {"frames": frames, "jpegs": jpegs, "video": video, "camera": camera_file, "marker": marker_file}


class MjpegServer:
    """A local HTTP MJPEG stream (multipart/x-mixed-replace) from a thread. Connection ``k`` gets
    ``plan[k]`` = (frames to send, then "close" | "stall"); a stall holds the connection open
    without data until the server stops (bounded: at most 30 s)."""

    def __init__(self, jpegs, plan, fps=60.0):
        self.jpegs, self.plan, self.fps = jpegs, list(plan), fps
        self.connections = 0
        self.sent = 0
        self._stop = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):
                k = server.connections
                server.connections += 1
                n, then = server.plan[min(k, len(server.plan) - 1)]
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                try:
                    for _ in range(n):
                        jpg = server.jpegs[server.sent % len(server.jpegs)]
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                         % len(jpg) + jpg + b"\r\n")
                        self.wfile.flush()
                        server.sent += 1
                        time.sleep(1 / server.fps)
                    if then == "stall":
                        server._stop.wait(30)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *args):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/stream.mjpg"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()


def _process(source, recorder=None):
    frames: list = []
    summary = run_live(source, LiveProcessor(LAYOUT, CAMERA), frames.append, recorder=recorder)
    return frames, summary


def test_a_local_mjpeg_stream_is_tracked_and_posed(clip):
    got = []
    with MjpegServer(clip["jpegs"], [(FRAMES, "close")], fps=15) as server:
        source = LiveSource(server.url, stall_s=3, reconnects=0)
        with pytest.raises(UserError, match="ended or dropped; gave up after 0 reconnects"):
            run_live(source, LiveProcessor(LAYOUT, CAMERA), got.append)
    # every frame sent was processed or counted as dropped (the consumer was slower than the camera)
    assert len(got) + source.dropped == FRAMES and len(got) >= 8
    assert all(f.pose.ok for f in got)
    assert sum(f.track.tracked for f in got) >= len(got) // 2
    line = got[-1].to_json()
    assert list(line)[:6] == ["frame", "time_s", "ok", "tracked", "n_points", "points"]
    for key in ("R", "t_mm", "depth_mm", "sigma", "pitch_deg", "roll_deg", "yaw_deg"):
        assert key in line
    assert set(line["points"][0]) == {"row", "col", "x", "y"} and line["n_points"] == 25
    assert 2400 < line["depth_mm"] < 2700 and abs(line["pitch_deg"] - 15) < 0.5
    json.dumps(line, allow_nan=False)


def test_a_dropped_stream_reconnects_and_the_track_starts_afresh(clip):
    messages = []
    with MjpegServer(clip["jpegs"], [(8, "close"), (8, "close"), (0, "close")], fps=15) as server:
        source = LiveSource(server.url, stall_s=3, reconnects=1, on_message=messages.append)
        got: list = []
        with pytest.raises(UserError, match="gave up after 1 reconnects"):
            run_live(source, LiveProcessor(LAYOUT, CAMERA), got.append)
    assert any("dropped" in m and "reconnecting (1/1)" in m for m in messages), messages
    assert len(got) + source.dropped == 16 and server.connections == 3
    assert source.n_reconnects == 2
    # the tracker started afresh after the reconnect: a detection in each connection
    assert sum(f.track.event == "detected" for f in got) >= 2


def test_a_stalled_stream_is_reported_and_reopened_never_a_hang(clip):
    messages = []
    with MjpegServer(clip["jpegs"], [(3, "stall")]) as server:
        source = LiveSource(server.url, stall_s=1.0, reconnects=2, on_message=messages.append)
        start = time.monotonic()
        got: list = []
        summary = run_live(source, LiveProcessor(LAYOUT, CAMERA), got.append, max_frames=9)
        elapsed = time.monotonic() - start
        # a stream that only ever stalls: given up after 2 reopenings in a row
        dead = LiveSource(server.url, stall_s=1.0, reconnects=2)
        server.plan = [(0, "stall")]
        start_dead = time.monotonic()
        with pytest.raises(UserError, match=r"no frame for 1 s \(stalled\); gave up after 2 reconnects"):
            run_live(dead, LiveProcessor(LAYOUT, CAMERA), got.append)
        elapsed_dead = time.monotonic() - start_dead
    # three connections of 3 frames each, two stalls of 1 s between them: bounded, never a hang
    assert len(got) == 9 and summary.reconnects == 2 and server.connections >= 3
    assert sum("no frame for 1 s (stalled); reconnecting" in m for m in messages) == 2
    assert elapsed < 20 and elapsed_dead < 20


def test_recorded_frames_survive_a_dropped_stream_and_the_session_runs(clip, tmp_path):
    session = tmp_path / "yard"
    messages = []
    with MjpegServer(clip["jpegs"], [(5, "close"), (FRAMES, "close"), (0, "close")], fps=15) as server:
        source = LiveSource(server.url, stall_s=3, reconnects=1, on_message=messages.append)
        recorder = SessionRecorder(session, camera_file=clip["camera"], marker_file=clip["marker"],
                                   on_message=messages.append)
        recorder.start(ConfigRequest("d2000_p15", 2000.0, 15.0, n_frames=9))
        with pytest.raises(UserError):  # the stream ends for good after its second connection
            run_live(source, LiveProcessor(LAYOUT, CAMERA), lambda f: None, recorder=recorder)
    names = sorted(p.name for p in (session / "frames").glob("*.png"))
    assert names == [f"{i:05d}.png" for i in range(9)]  # 5 before the drop, 4 after
    s = load_session(session)
    truth = load_ground_truth(session / "ground_truth.csv", s.frames.names)
    assert sorted(truth) == list(range(9)) and truth[0].config == "d2000_p15"
    assert all(np.isfinite(t) for t in s.frames.timestamps_s)
    assert any("9 frames (0-8) recorded" in m for m in messages)


def test_a_labelled_capture_cut_short_keeps_its_frames_and_a_consistent_truth(clip, tmp_path):
    session = tmp_path / "short"
    recorder = SessionRecorder(session, camera_file=clip["camera"], marker_file=clip["marker"])
    recorder.start(ConfigRequest("near", 2000.0, 15.0, n_frames=50))  # more than the clip holds
    summary = run_live(LiveSource(str(clip["video"])), LiveProcessor(LAYOUT, CAMERA), lambda f: None,
                       recorder=recorder)
    assert summary.n_frames == FRAMES and summary.n_ok == FRAMES
    s = load_session(session)
    assert len(s.frames) == FRAMES and sorted(s.truth) == list(range(FRAMES))
    # a second configuration continues the numbering and cannot reuse a label
    again = SessionRecorder(session)
    with pytest.raises(UserError, match="already there"):
        again.start(ConfigRequest("near", 2100.0, 15.0, 3))
    again.start(ConfigRequest("far", 2600.0, 15.0, 3))
    run_live(LiveSource(str(clip["video"])), LiveProcessor(LAYOUT, CAMERA), lambda f: None, recorder=again)
    s = load_session(session)
    assert len(s.frames) == FRAMES + 3
    assert [s.truth[i].config for i in (FRAMES - 1, FRAMES, FRAMES + 2)] == ["near", "far", "far"]


def test_a_file_is_processed_frame_by_frame_or_at_its_own_rate(clip):
    frames, _ = _process(LiveSource(str(clip["video"])))
    assert [f.grab.index for f in frames] == list(range(FRAMES))
    assert frames[3].grab.time_s == pytest.approx(0.1)
    start = time.monotonic()
    paced, _ = _process(LiveSource(str(clip["video"]), realtime=True))
    assert time.monotonic() - start >= (FRAMES - 1) / 30 * 0.9  # not faster than the file's own rate
    assert len(paced) <= FRAMES


def test_bad_inputs_are_one_line_errors(clip, tmp_path):
    with pytest.raises(UserError, match="no such video file"):
        LiveSource(str(tmp_path / "missing.avi"))
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(UserError, match="cannot open"):
        LiveSource(str(tmp_path / "junk.avi"))
    big = save_camera(from_values(3172, 3144, 589, 484, 1280, 960), tmp_path / "big.yaml")
    proc, source, _ = open_live(LiveRequest(str(big), str(clip["marker"]), str(clip["video"])))
    with pytest.raises(UserError, match="640 x 480 px frames but the camera file is for 1280 x 960"):
        run_live(source, proc, lambda f: None)
    with pytest.raises(UserError, match="--config records into a session"):
        open_live(LiveRequest(str(clip["camera"]), str(clip["marker"]), str(clip["video"]),
                              config=ConfigRequest("a", 1000.0, 0.0)))
    with pytest.raises(UserError, match="> 0 mm"):
        ConfigRequest("a", -5.0, 0.0)
    with pytest.raises(UserError, match="label"):
        ConfigRequest("a/b", 1000.0, 0.0)


def test_live_command_json_lines(clip, tmp_path, capsys):
    session = tmp_path / "cli"
    code = main(["live", "--camera", str(clip["camera"]), "--marker", str(clip["marker"]), "--source",
                 str(clip["video"]), "--json", "--record", str(session), "--config", "c1", "--true-depth-mm",
                 "2000", "--true-pitch-deg", "15", "--frames", "4"])
    out, err = capsys.readouterr()
    assert code == 0
    lines = [json.loads(line) for line in out.splitlines()]
    assert [d["frame"] for d in lines] == list(range(FRAMES))
    assert all(d["ok"] for d in lines) and sum(d["tracked"] for d in lines) >= FRAMES - 3
    assert "c1: 4 frames (0-3) recorded" in err and "latency grab -> pose median" in err
    assert len(load_session(session).frames) == 4
    code = main(["live", "--camera", str(clip["camera"]), "--marker", str(clip["marker"]), "--source",
                 str(tmp_path / "nope.avi"), "--json"])
    assert code == 2 and "no such video file" in capsys.readouterr().err
    code = main(["live", "--camera", str(clip["camera"]), "--marker", str(clip["marker"]), "--source",
                 str(clip["video"]), "--config", "x", "--json"])
    assert code == 2 and "--true-depth-mm and --true-pitch-deg" in capsys.readouterr().err


def test_session_new_records_thresholds_and_capture_config_appends_labelled_configurations(clip, tmp_path, capsys):
    from workbench.analysis.session import session_thresholds
    from workbench.sessions.config import load_session_config

    session = tmp_path / "yard"
    th = tmp_path / "site.toml"
    th.write_text("[thresholds]\nmax_pitch_error_deg = 5\nmax_depth_error_mm = 30\n")
    base = ["--camera", str(clip["camera"]), "--marker", str(clip["marker"])]
    assert main(["session", "new", str(session), *base, "--thresholds", str(th), "--required-depth-m", "9"]) == 0
    got = session_thresholds(load_session_config(session))
    assert (got.max_pitch_error_deg, got.max_depth_error_mm, got.required_depth_mm) == (5.0, 30.0, 9000.0)
    assert (session / "ground_truth.csv").read_text().splitlines()[-1].startswith("config,frames,true_depth_mm")
    assert load_ground_truth(session / "ground_truth.csv", []) == {}  # the template names no frame yet
    for label, depth, n in (("d2000_p15", "2000", "5"), ("d2100_p15", "2100", "3")):
        assert main(["capture", "--source", str(clip["video"]), "--out", str(session), "--config", label,
                     "--true-depth-mm", depth, "--true-pitch-deg", "15", "--frames", n]) == 0
    s = load_session(session)
    assert len(s.frames) == 8 and [s.truth[i].config for i in (0, 4, 5, 7)] == ["d2000_p15"] * 2 + ["d2100_p15"] * 2
    assert s.truth[5].true_depth_mm == 2100 and s.truth[5].true_pitch_deg == 15
    assert "d2100_p15: 3 frames (5-7) recorded" in capsys.readouterr().out
    assert main(["run", str(session), "--workers", "1"]) == 0  # ready to run without hand-editing
    capsys.readouterr()
    code = main(["capture", "--source", str(clip["video"]), "--out", str(session), "--config", "d2000_p15",
                 "--true-depth-mm", "2000", "--true-pitch-deg", "15"])
    assert code == 2 and "already there" in capsys.readouterr().err
    assert main(["session", "new", str(tmp_path / "bad"), *base, "--required-depth-m", "-3"]) == 2
    assert "--required-depth-m" in capsys.readouterr().err


def test_run_tracks_a_video_session_and_records_tracked_or_detected_per_frame(clip, tmp_path, capsys):
    import shutil

    from workbench.analysis.run_status import run_status
    from workbench.sessions.results import read_results_csv

    session = tmp_path / "video"
    session.mkdir()
    shutil.copy(clip["video"], session / "clip.avi")
    assert main(["session", "new", str(session), "--camera", str(clip["camera"]), "--marker", str(clip["marker"]),
                 "--video", "clip.avi"]) == 0
    assert main(["run", str(session), "--workers", "2"]) == 0
    tracked = read_results_csv(session / "results.csv")
    assert tracked["ok"].all() and tracked["tracked"].iloc[0] == 0 and tracked["tracked"].sum() >= FRAMES - 3
    assert not run_status(session, tracked).stale  # tracking is recorded as the run's own choice
    assert main(["run", str(session), "--workers", "2"]) == 0  # a rerun keeps every tracked frame
    assert "re-running" not in capsys.readouterr().err
    assert main(["run", str(session), "--workers", "2", "--no-track"]) == 0
    assert "tracking (run --no-track) changed since the last run" in capsys.readouterr().err
    detected = read_results_csv(session / "results.csv")
    assert detected["ok"].all() and detected["tracked"].sum() == 0
    # the tracked points give the detector's pose: same saddle fit, same identity
    diff = (tracked["depth_mm"] - detected["depth_mm"]).abs()
    assert diff.median() < 0.5 and diff.max() < 3.0
    assert (tracked["pitch_deg"] - detected["pitch_deg"]).abs().max() < 0.2


def test_tui_run_tracks_a_video_session_unless_unticked(clip, tmp_path):
    import asyncio
    import shutil

    from workbench.sessions.results import read_results_csv
    from workbench.tui.app import WorkbenchApp

    session = tmp_path / "video"
    session.mkdir()
    shutil.copy(clip["video"], session / "clip.avi")
    assert main(["session", "new", str(session), "--camera", str(clip["camera"]), "--marker", str(clip["marker"]),
                 "--video", "clip.avi"]) == 0

    async def run(track: bool) -> None:
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=(100, 40)) as pilot:
            await pilot.pause()
            await pilot.press("f3")
            pane = app.query_one("#sessions-pane")
            app.query_one("#session-dir").value = str(session)
            assert app.query_one("#session-track").value is True  # the CLI's default
            app.query_one("#session-track").value = track
            pane.action_run()
            # the worker Run started, taken before any await: a finished worker leaves app.workers, and
            # wait_for_complete([]) waits for every worker of the app - the two DirectoryTree loaders too,
            # which end only with the app: the full-run hang (an idle event loop, no session thread)
            ours = [w for w in app.workers if w.group == "session"]
            assert len(ours) == 1, f"Run started {len(ours)} session workers; log: {app.history}"
            # bounded: a run that never completes is a failure with a message, not a hung suite
            await asyncio.wait_for(app.workers.wait_for_complete(ours), timeout=180)
            await pilot.pause()
            assert app.history[-1].startswith("run: ") and "24/24 frames (24 new)" in app.history[-1], app.history

    async def both() -> tuple:
        await run(track=True)
        tracked = read_results_csv(session / "results.csv")
        await run(track=False)  # the choice is in the setup fingerprint: the frames are re-run
        return tracked, read_results_csv(session / "results.csv")

    tracked, detected = asyncio.run(both())  # one event loop for both apps
    assert tracked["ok"].all() and tracked["tracked"].sum() >= FRAMES - 3
    assert detected["ok"].all() and detected["tracked"].sum() == 0

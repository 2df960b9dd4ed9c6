"""Live tab: the camera's picture with the tracked grid drawn on it, the points found, the pose
with its sigmas, frames per second, a rolling plot of depth and pitch, and labelled capture.

Same core calls as ``workbench live`` (:mod:`workbench.live`, through :mod:`workbench.tui.adapters`).
The picture is a `textual-image <https://pypi.org/project/textual-image/>`_ widget: Sixel or the
Kitty graphics protocol where the terminal has them, coloured half cells in any other terminal,
plain Unicode blocks without a terminal (docs/live.md says why this library). It is redrawn at
most :data:`REDRAW_S` apart; every frame is processed and counted.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Integer, Number
from textual.widgets import Button, Checkbox, Input, Label, Sparkline, Static
from textual_image.widget import Image as TerminalImage

from workbench.errors import UserError
from workbench.tui import adapters

if TYPE_CHECKING:
    from workbench.live.record import SessionRecorder
from workbench.tui.widgets import Field, Pane

#: The picture and figures are redrawn at most this often (s): a terminal is not a monitor.
REDRAW_S = 0.1
#: Width (px) of the picture handed to the image widget.
PICTURE_PX = 320
GRID_TRACKED = (40, 220, 60)   # green: the grid follows the track
GRID_DETECTED = (250, 200, 0)  # amber: found from scratch in this frame


def board_crop(shape, points_px, aspect: float = 4 / 3, grow: float = 3.0, min_px: int = 160):
    """``(x0, y0, x1, y1)`` of the frame around the board: ``grow`` times the points' extent, at
    least ``min_px`` wide, of the given width/height ``aspect``, inside the frame (the whole frame
    without points)."""
    h, w = shape[:2]
    pts = np.asarray(points_px, float).reshape(-1, 2)
    if not len(pts):
        return 0, 0, w, h
    (x_lo, y_lo), (x_hi, y_hi) = pts.min(axis=0), pts.max(axis=0)
    cw = min(w, max(min_px, grow * max(x_hi - x_lo, (y_hi - y_lo) * aspect)))
    ch = min(h, cw / aspect)
    cx = float(np.clip((x_lo + x_hi) / 2, cw / 2, w - cw / 2))
    cy = float(np.clip((y_lo + y_hi) / 2, ch / 2, h - ch / 2))
    return int(cx - cw / 2), int(cy - ch / 2), int(cx + cw / 2), int(cy + ch / 2)


def live_picture(grey: np.ndarray, det, tracked: bool, width_px: int = PICTURE_PX, zoom: bool = True) -> np.ndarray:
    """RGB uint8 picture of ``grey`` (with ``zoom``: the part around the board, :func:`board_crop`)
    scaled to ``width_px``, with the grid of ``det`` drawn on it: lines along the rows and columns
    between neighbouring points, a dot on every point."""
    import cv2

    x0, y0, x1, y1 = board_crop(grey.shape, det.image_px) if zoom else (0, 0, grey.shape[1], grey.shape[0])
    scale = width_px / (x1 - x0)
    small = cv2.resize(grey[y0:y1, x0:x1], (width_px, max(1, int(round((y1 - y0) * scale)))),
                       interpolation=cv2.INTER_AREA)
    rgb = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB)
    colour = GRID_TRACKED if tracked else GRID_DETECTED
    at = {(int(r), int(c)): tuple(int(round(v)) for v in (p - (x0, y0)) * scale * 16)
          for r, c, p in zip(det.rows, det.cols, det.image_px)}
    for (r, c), p in at.items():
        for q in (at.get((r, c + 1)), at.get((r + 1, c))):
            if q is not None:
                cv2.line(rgb, p, q, colour, 1, cv2.LINE_AA, 4)
    for p in at.values():
        cv2.circle(rgb, p, 2 * 16, colour, -1, cv2.LINE_AA, 4)
    return rgb


class LivePane(Pane):
    """Watch the marker at camera rate, and record labelled configurations into a session."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.cancel_event: threading.Event | None = None
        self.recorder: SessionRecorder | None = None
        self._shown_at = 0.0
        self.frames_seen = 0

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns"):
            with Vertical(classes="form"):
                yield Field("Camera", Input("", id="live-camera", placeholder="CAM.yaml"))
                yield Field("Marker", Input("", id="live-marker", placeholder="markers/m228.json"))
                yield Field("Source", Input("0", id="live-source", placeholder="0, rtsp://..., clip.avi"))
                yield Field("Session", Input("", id="live-session", placeholder="to record into (optional)"))
                yield Checkbox("track from frame to frame", True, id="live-track", compact=True)
                yield Checkbox("video file at its own rate", False, id="live-realtime", compact=True)
                yield Checkbox("zoom the picture to the board", True, id="live-zoom", compact=True)
                with Horizontal(classes="buttons"):
                    yield Button("Start ^R", compact=True, id="live-run", variant="primary")
                    yield Button("Stop ^T", compact=True, id="live-cancel", disabled=True)
                yield Label("", id="live-status")
            with Vertical(classes="side"):
                yield TerminalImage(None, id="live-picture")
                yield Static("(not started)", id="live-figures")
        yield Label("depth mm, last 10 s", classes="caption", id="live-depth-label")
        yield Sparkline([], id="live-depth")
        yield Label("pitch °, last 10 s", classes="caption", id="live-pitch-label")
        yield Sparkline([], id="live-pitch")
        yield Label("Labelled capture: the next N frames as one configuration and its truth row",
                    classes="caption")
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                yield Field("Config", Input("", id="live-config", placeholder="d4000_p00"))
                yield Field("True depth mm", Input("", id="live-depth-mm", validators=[Number(minimum=0)],
                                                   placeholder="laser, board centre"))
            with Vertical(classes="form"):
                yield Field("True pitch °", Input("", id="live-pitch-deg", validators=[Number()],
                                                  placeholder="angle ruler"))
                yield Field("Frames", Input("10", id="live-frames", validators=[Integer(minimum=1)]))
        with Horizontal(classes="buttons"):
            yield Button("Record ^E", compact=True, id="live-record", variant="primary")
        yield Label("", id="live-record-status")

    def prefill(self, request) -> None:
        """Show a ``workbench live`` request in the form (the command opens the app on this tab)."""
        for fid, value in (("live-camera", request.camera_file), ("live-marker", request.marker_file),
                           ("live-source", request.source), ("live-session", request.record or "")):
            self.query_one(f"#{fid}", Input).value = str(value)
        self.query_one("#live-track", Checkbox).value = request.track
        self.query_one("#live-realtime", Checkbox).value = request.realtime
        if request.config is not None:
            c = request.config
            for fid, value in (("live-config", c.label), ("live-depth-mm", c.true_depth_mm),
                               ("live-pitch-deg", c.true_pitch_deg), ("live-frames", c.n_frames)):
                self.query_one(f"#{fid}", Input).value = f"{value:g}" if isinstance(value, float) else str(value)

    def set_session(self, path: str) -> None:
        """The session picked elsewhere is where labelled captures go."""
        self.query_one("#live-session", Input).value = path

    # ---- start / stop ----------------------------------------------------------------
    @on(Button.Pressed, "#live-run")
    def action_run(self) -> None:
        try:
            if not self.value("live-camera") or not self.value("live-marker") or not self.value("live-source"):
                raise UserError("enter the camera file, the marker layout and the source (0, a URL or a video file)")
            request = adapters.live_request(str(self.path("live-camera")), str(self.path("live-marker")),
                                            self._source_text(), self.query_one("#live-track", Checkbox).value,
                                            self.query_one("#live-realtime", Checkbox).value)
        except UserError as exc:
            self.app.show_error(exc, "live")
            return
        self.cancel_event = threading.Event()
        self._busy(True, f"live: {request.source}")
        self._watch(request, self.cancel_event)

    def _source_text(self) -> str:
        text = self.value("live-source")
        return text if text.isdigit() or "://" in text else str(self.resolve(text))

    @on(Button.Pressed, "#live-cancel")
    def action_cancel(self) -> None:
        if self.cancel_event is not None:
            self.cancel_event.set()

    def _busy(self, busy: bool, message: str) -> None:
        self.query_one("#live-run", Button).disabled = busy
        self.query_one("#live-cancel", Button).disabled = not busy
        self.query_one("#live-status", Label).update(message)

    @work(thread=True, exclusive=True, group="live")
    def _watch(self, request, stop: threading.Event) -> None:
        history = adapters.live_history()

        def on_frame(frame) -> None:
            recorder = self.recorder
            if recorder is not None:
                recorder.offer(frame.grab)
            history.add(frame)
            self.frames_seen += 1
            now = time.perf_counter()
            if now - self._shown_at >= REDRAW_S:
                self._shown_at = now
                picture = live_picture(frame.grey, frame.track.detection, frame.track.tracked,
                                       zoom=self.query_one("#live-zoom", Checkbox).value)
                self.app.ui(self._show, picture, adapters.live_text(frame, history), history.series())

        message = "stopped"
        try:
            processor, source = adapters.open_live(request, self.app.log_action)
            summary = adapters.run_live(source, processor, on_frame, stop)
            message = (f"{summary.n_frames} frames, {summary.n_ok} with a pose, {summary.n_tracked} tracked; "
                       f"latency median {1000 * summary.latency_median_s:.0f} ms")
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "live")
            message = "stopped on an error"
        finally:
            stop.set()  # a view that ended by itself is not running: Record says so
            self._close_recorder()
        self.app.log_action(f"live: {message}")
        self.app.ui(self._busy, False, message)

    def _show(self, picture: np.ndarray, text: str, series) -> None:
        from PIL import Image as PILImage

        self.query_one("#live-picture", TerminalImage).image = PILImage.fromarray(picture)
        self.query_one("#live-figures", Static).update(text)
        _t, depth, pitch = series
        for sid, values, unit in (("live-depth", depth, "mm"), ("live-pitch", pitch, "°")):
            good = [float(v) for v in values if math.isfinite(v)]
            self.query_one(f"#{sid}", Sparkline).data = good
            span = f"{min(good):.1f} .. {max(good):.1f} {unit}" if good else "no pose"
            name = "depth mm" if sid == "live-depth" else "pitch °"
            self.query_one(f"#{sid}-label", Label).update(f"{name}, last 10 s: {span}")
        if self.recorder is not None and self.recorder.current is not None:
            c = self.recorder.current
            self.query_one("#live-record-status", Label).update(
                f"{c.label}: {c.written}/{c.n_frames} frames recorded" + (" - done" if c.done else ""))

    # ---- labelled capture ----------------------------------------------------------------
    def _recorded(self, text: str) -> None:
        """A recorder's message: in the log and under the Record button."""
        self.app.log_action(text)
        self.app.ui(self.query_one("#live-record-status", Label).update, text)

    @on(Button.Pressed, "#live-record")
    def action_record(self) -> None:
        """Record the next N frames as the configuration in the form (the live view must run)."""
        try:
            if self.cancel_event is None or self.cancel_event.is_set():
                raise UserError("start the live view first (Start ^R), then record")
            if not self.value("live-session"):
                raise UserError("enter the session folder to record into")
            request = adapters.config_request(self.value("live-config"), self.value("live-depth-mm"),
                                              self.value("live-pitch-deg"), self.value("live-frames"))
            recorder = self.recorder
            if recorder is None or recorder.folder != self.path("live-session"):
                self._close_recorder()
                recorder = adapters.session_recorder(self.path("live-session"), str(self.path("live-camera")),
                                                     str(self.path("live-marker")), self._recorded)
                self.recorder = recorder
            recorder.start(request)
        except UserError as exc:
            self.app.show_error(exc, "record")
            return
        self.query_one("#live-record-status", Label).update(f"{request.label}: recording {request.n_frames} frames")
        self.app.log_action(f"live: recording {request.n_frames} frames as {request.label} into "
                            f"{self.path('live-session')}")

    def _close_recorder(self) -> None:
        recorder, self.recorder = self.recorder, None
        if recorder is None:
            return
        try:
            done = recorder.close()
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "record")
            return
        if done:
            self.app.ui(self.app.session_selected, str(recorder.folder))

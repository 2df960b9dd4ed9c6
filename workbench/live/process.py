"""Live processing: each grabbed frame tracked (or detected) and posed, with its latency, and the
rolling figures a live view shows (frames per second, depth and pitch over the last seconds).

:class:`LiveProcessor` is the one per-frame step behind ``workbench live`` (JSON lines or the
TUI's Live tab) and :func:`workbench.sessions.capture.capture` with a configuration label: grey
once, :class:`workbench.caltag.track.Tracker` (or a detection from scratch with tracking off),
then :func:`workbench.pose.image.pose_from_image` on the points found (the corner pose; the
whole-marker refinement only with ``refine`` "auto"/"on", it costs tens of ms per frame).
Conventions: :mod:`workbench.pose.estimate` (pose board -> camera, mm; angles
:mod:`workbench.pose.angles`; depth = z of the grid centre).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.caltag.track import TrackFrame, Tracker, detect_frame
from workbench.errors import UserError
from workbench.imageio import grey8
from workbench.live.record import ConfigRequest
from workbench.live.source import STALL_S, Grab, LiveSource
from workbench.pose.estimate import PoseEstimate
from workbench.pose.image import pose_from_image, whole_marker_refiner

#: Seconds of history in the rolling depth/pitch plot and the frame-rate figure.
HISTORY_S = 10.0


@dataclass
class LiveFrame:
    """One processed frame: its grab, what the tracker did, the pose (``pose.ok`` False with the
    reason when none), marker IDs read in this frame, and ``latency_s`` from the grab to the pose."""

    grab: Grab
    track: TrackFrame
    pose: PoseEstimate
    n_ids: int
    refined: bool
    latency_s: float

    @property
    def grey(self) -> np.ndarray:
        return grey8(self.grab.image)

    def to_json(self) -> dict:
        """The ``workbench live --json`` line: frame, time_s, ok, tracked, n_points, points
        ({row, col, x, y} px), then the fields of ``workbench pose --json`` (R, t_mm, angles,
        depth_mm, sigma, ...), the tracker's event and the latency (ms)."""
        det = self.track.detection
        pose = self.pose.to_dict()
        pose.pop("n_points", None)
        pose.pop("ok", None)
        return {"frame": int(self.grab.index), "time_s": float(self.grab.time_s), "ok": bool(self.pose.ok),
                "tracked": bool(self.track.tracked), "n_points": len(det),
                "points": [{"row": int(r), "col": int(c), "x": round(float(p[0]), 4), "y": round(float(p[1]), 4)}
                           for r, c, p in zip(det.rows, det.cols, det.image_px)],
                **pose, "n_ids": int(self.n_ids), "refined": bool(self.refined), "event": self.track.event,
                "latency_ms": round(1000 * self.latency_s, 3)}


class LiveProcessor:
    """Track (``track=True``) or detect, then pose, frame after frame of one stream.

    ``refine``: whole-marker refinement ("off" by default here: live rate), as
    :func:`workbench.pose.image.whole_marker_refiner`; ``R_ref``: reference orientation of the
    angles (default: board facing the camera). A frame of another size than the camera's is a
    UserError (the wrong camera file), raised on the first such frame.
    """

    def __init__(self, layout: Layout, camera: CameraModel, *, track: bool = True, refine: str = "off",
                 robust: bool = False, R_ref=None):
        whole_marker_refiner(refine)  # a bad mode is one error before the stream opens
        self.layout, self.camera = layout, camera
        self.track, self.refine, self.robust, self.R_ref = track, refine, robust, R_ref
        self.tracker = Tracker(layout)

    def reset(self) -> None:
        """A cut in the stream (a reconnect): the next frame is detected from scratch."""
        self.tracker.reset()

    def process(self, grab: Grab) -> LiveFrame:
        image = grey8(grab.image)
        h, w = image.shape[:2]
        if (w, h) != self.camera.size:
            raise UserError(f"the source delivers {w} x {h} px frames but the camera file is for "
                            f"{self.camera.width} x {self.camera.height}; pass the camera file calibrated "
                            "for this camera and resolution")
        found = self.tracker.update(image) if self.track else detect_frame(image, self.layout)
        res = pose_from_image(image, self.layout, self.camera, robust=self.robust, refine=self.refine,
                              R_ref=self.R_ref, detection=found.detection)
        return LiveFrame(grab, found, res.pose, res.n_ids, res.refined, time.perf_counter() - grab.grabbed_s)


class LiveHistory:
    """The last ``window_s`` seconds of frames: frames per second (processed), depth and pitch
    series for the rolling plot, the share of frames tracked."""

    def __init__(self, window_s: float = HISTORY_S):
        self.window_s = float(window_s)
        self._items: collections.deque = collections.deque()  # (wall s, source s, depth mm, pitch deg, tracked)

    def add(self, frame: LiveFrame, wall_s: float | None = None) -> None:
        wall = time.perf_counter() if wall_s is None else wall_s
        p = frame.pose
        self._items.append((wall, frame.grab.time_s, p.depth_mm if p.ok else math.nan,
                            p.pitch_deg if p.ok else math.nan, frame.track.tracked))
        while self._items and wall - self._items[0][0] > self.window_s:
            self._items.popleft()

    @property
    def frames_per_s(self) -> float:
        """Frames processed per second over the window (NaN with fewer than two)."""
        if len(self._items) < 2:
            return math.nan
        span = self._items[-1][0] - self._items[0][0]
        return (len(self._items) - 1) / span if span > 0 else math.nan

    def series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(time_s, depth_mm, pitch_deg)`` of the window (source times; NaN where no pose)."""
        if not self._items:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        a = np.array([(s, d, p) for _w, s, d, p, _t in self._items], float)
        return a[:, 0], a[:, 1], a[:, 2]

    @property
    def tracked_share(self) -> float:
        return float(np.mean([t for *_, t in self._items])) if self._items else math.nan


@dataclass
class LiveSummary:
    """What a live run did: frames processed, with a pose, tracked; frames the source dropped
    (consumer too slow); reconnections; median and 95th-percentile latency grab -> pose (s)."""

    n_frames: int = 0
    n_ok: int = 0
    n_tracked: int = 0
    dropped: int = 0
    reconnects: int = 0
    latency_median_s: float = math.nan
    latency_p95_s: float = math.nan


def run_live(source, processor: LiveProcessor, on_frame: Callable[[LiveFrame], None], *,
             recorder=None, stop: threading.Event | None = None, max_frames: int | None = None) -> LiveSummary:
    """Process every frame ``source`` (a :class:`workbench.live.source.LiveSource`) delivers until
    it ends, ``stop`` is set or ``max_frames`` were processed; ``on_frame(frame)`` sees each one, a
    ``recorder`` (:class:`workbench.live.record.SessionRecorder`) is offered each one first. After a
    reconnect the tracker starts afresh (the stream may show something else). The source and the
    recorder are closed at the end (every queued frame written), also on an error."""
    out = LiveSummary()
    latencies: list[float] = []
    reconnects = source.n_reconnects
    try:
        for grab in source:
            if recorder is not None:
                recorder.offer(grab)
            if source.n_reconnects != reconnects:
                reconnects = source.n_reconnects
                processor.reset()
            frame = processor.process(grab)
            out.n_frames += 1
            out.n_ok += bool(frame.pose.ok)
            out.n_tracked += bool(frame.track.tracked)
            latencies.append(frame.latency_s)
            on_frame(frame)
            if (stop is not None and stop.is_set()) or (max_frames is not None and out.n_frames >= max_frames):
                break
    finally:
        source.close()
        if recorder is not None:
            recorder.close()
    out.dropped, out.reconnects = source.dropped, source.n_reconnects
    if latencies:
        out.latency_median_s = float(np.median(latencies))
        out.latency_p95_s = float(np.percentile(latencies, 95))
    return out


@dataclass(frozen=True)
class LiveRequest:
    """Everything ``workbench live`` (and the TUI's Live tab) is asked for: camera and marker files,
    the source (camera index, URL or video file), an optional session to record into and a labelled
    capture to start at once, and how to process (tracking, file at its own rate, refinement,
    stall timeout, frame limit)."""

    camera_file: str
    marker_file: str
    source: str
    record: str | None = None
    config: ConfigRequest | None = None
    track: bool = True
    realtime: bool = False
    refine: str = "off"
    stall_s: float = STALL_S
    max_frames: int | None = None


def open_live(req: LiveRequest, on_message: Callable[[str], None] | None = None):
    """``(processor, source, recorder or None)`` for :func:`run_live`; every input is checked
    (one UserError) before the source is opened or anything is written."""
    from workbench.camera import load_camera
    from workbench.caltag.matfile import load_marker
    from workbench.live.record import SessionRecorder

    if req.max_frames is not None and req.max_frames < 1:
        raise UserError("--max-frames must be a whole number >= 1")
    if not req.stall_s > 0:
        raise UserError("--stall-s must be > 0 seconds")
    if req.config is not None and req.record is None:
        raise UserError("--config records into a session: pass --record SESSION")
    camera = load_camera(req.camera_file)
    layout = load_marker(req.marker_file)
    processor = LiveProcessor(layout, camera, track=req.track, refine=req.refine)
    source = LiveSource(req.source, realtime=req.realtime, stall_s=req.stall_s, on_message=on_message)
    recorder = None
    if req.record is not None:
        try:
            recorder = SessionRecorder(req.record, camera_file=req.camera_file, marker_file=req.marker_file,
                                       on_message=on_message)
            if req.config is not None:
                recorder.start(req.config)
        except BaseException:
            source.close()
            if recorder is not None:
                recorder.close()
            raise
    return processor, source, recorder

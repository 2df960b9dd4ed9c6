"""Live frame sources: a camera index, a network stream (RTSP, HTTP MJPEG) or a video file,
read through ``cv2.VideoCapture`` - and never hanging.

:class:`LiveSource` yields :class:`Grab` s. A **video file** is read in the calling thread, every
frame in order, as fast as the consumer takes them, or at the file's own frame rate with
``realtime`` (frames the consumer is too slow for are skipped, as a camera would drop them).
A **camera or stream** is read by a background thread that keeps the newest few frames (older
ones are dropped and counted when the consumer is slower than the camera); the consumer waits
at most ``stall_s`` for a frame. A stream that ends, errors or stalls is reported in one line
(``on_message``) and reopened, up to ``reconnects`` times in a row; then the source raises a
:class:`~workbench.errors.UserError` naming it. OpenCV's own open and read timeouts are set too
(longer than ``stall_s``), so an abandoned reader thread ends by itself.

Times: ``time_s`` is the file position (frame index / frame rate) for a file, seconds since the
first frame (monotonic clock) for a camera or stream; ``grabbed_s`` is the
:func:`time.perf_counter` at which the frame reached this process (the start of the
grab -> pose latency).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from workbench.errors import UserError

#: No frame for this long (s) from a camera or stream: it is stalled and reopened.
STALL_S = 5.0
#: Reopen a camera or stream at most this many times in a row before giving up.
RECONNECTS = 5
#: Frames a camera/stream reader keeps for a consumer that fell behind (the oldest is dropped).
BUFFER_FRAMES = 2


@dataclass(frozen=True)
class Grab:
    """One frame: ``index`` 0.. in delivery order, ``time_s`` (see module doc), ``image`` as the
    source delivers it (BGR or grey, 8-bit), ``grabbed_s`` perf_counter at arrival."""

    index: int
    time_s: float
    image: np.ndarray
    grabbed_s: float


def source_kind(spec: str) -> str:
    """``camera`` (an index such as "0"), ``stream`` (a URL) or ``file`` (an existing video file);
    UserError for anything else."""
    text = str(spec).strip()
    if text.isdigit():
        return "camera"
    if "://" in text:
        return "stream"
    if Path(text).is_file():
        return "file"
    raise UserError(f"{text}: no such video file; pass a camera index (0), a stream URL "
                    "(rtsp://..., http://...) or a video file")


def open_capture(spec: str, timeout_s: float = STALL_S) -> cv2.VideoCapture:
    """``cv2.VideoCapture`` of ``spec`` with OpenCV's open/read timeouts (streams); UserError if
    it cannot be opened."""
    kind = source_kind(spec)
    ms = int(1000 * timeout_s)
    # OpenCV's backends print their own [ WARN ] lines for a missing camera; the message below says it
    level = cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        if kind == "camera":
            cap = cv2.VideoCapture(int(spec))
        elif kind == "stream":
            cap = cv2.VideoCapture(str(spec), cv2.CAP_FFMPEG,
                                   [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])
        else:
            cap = cv2.VideoCapture(str(spec))
    finally:
        cv2.utils.logging.setLogLevel(level)
    if not cap.isOpened():
        cap.release()
        what = {"camera": "check the camera index and that no other program holds the camera",
                "stream": "check the URL, the network and that the camera is streaming",
                "file": "convert it (e.g. ffmpeg to MJPG AVI or MP4)"}[kind]
        raise UserError(f"{spec}: OpenCV cannot open this {kind}; {what}")
    return cap


class LiveSource:
    """Frames of a camera index, stream URL or video file (see module doc).

    ``on_message(text)`` receives one-line notices (stalls, drops, reconnects). Use as an
    iterator (``for grab in source``) or call :meth:`frames`; :meth:`close` stops the reader.
    """

    def __init__(self, spec: str, *, realtime: bool = False, stall_s: float = STALL_S,
                 reconnects: int = RECONNECTS, on_message: Callable[[str], None] | None = None):
        self.spec = str(spec)
        self.kind = source_kind(self.spec)
        self.realtime = realtime
        self.stall_s = float(stall_s)
        self.reconnects = int(reconnects)
        self.on_message = on_message or (lambda _text: None)
        self.dropped = 0          # frames the consumer was too slow for
        self.n_reconnects = 0     # reconnections so far
        self.frame_rate_hz = math.nan
        self._closed = threading.Event()
        self._reader: _StreamReader | None = None
        self._cap: cv2.VideoCapture | None = None
        if self.kind == "file":  # a bad file is refused at once, before any output
            self._cap = open_capture(self.spec)
            fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self.frame_rate_hz = fps if fps > 0 and math.isfinite(fps) else math.nan

    def __iter__(self) -> Iterator[Grab]:
        return self.frames()

    def frames(self) -> Iterator[Grab]:
        """The frames until the file ends, :meth:`close` is called, or the stream cannot be reopened."""
        if self.kind == "file":
            yield from self._file_frames()
        else:
            yield from self._stream_frames()

    def close(self) -> None:
        self._closed.set()
        if self._reader is not None:
            self._reader.stop()
        if self._cap is not None:
            self._cap.release()

    # ---- files ----------------------------------------------------------------------
    def _file_frames(self) -> Iterator[Grab]:
        cap = self._cap
        assert cap is not None
        fps = self.frame_rate_hz
        start = time.perf_counter()
        index = 0
        while not self._closed.is_set():
            pos = index / fps if math.isfinite(fps) else cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if self.realtime and math.isfinite(fps):
                lag = time.perf_counter() - start - pos
                if lag < 0:
                    time.sleep(-lag)
                elif lag > 1.0 / fps:  # behind by a whole frame: skip it, as a camera drops frames
                    if not cap.grab():
                        return
                    self.dropped += 1
                    index += 1
                    continue
            ok, image = cap.read()
            if not ok:
                return
            yield Grab(index, pos, image, time.perf_counter())
            index += 1

    # ---- cameras and streams -----------------------------------------------------------
    def _stream_frames(self) -> Iterator[Grab]:
        failures = 0
        index = 0
        t0: float | None = None
        while not self._closed.is_set():
            reader = self._reader = _StreamReader(self.spec, self.stall_s)
            problem = ""
            try:
                while not self._closed.is_set():
                    item = reader.get(self.stall_s)
                    if isinstance(item, str):  # the reader's end: why it stopped
                        problem = item
                        break
                    if item is None:
                        problem = f"no frame for {self.stall_s:g} s (stalled)"
                        break
                    image, arrived = item
                    failures = 0
                    t0 = arrived if t0 is None else t0
                    yield Grab(index, arrived - t0, image, arrived)
                    index += 1
            finally:
                reader.stop()
                self.dropped += reader.dropped
            if self._closed.is_set():
                return
            failures += 1
            if failures > self.reconnects:
                raise UserError(f"{self.spec}: {problem}; gave up after {self.reconnects} reconnects - check the "
                                "camera, the network and the URL")
            self.n_reconnects += 1
            self.on_message(f"{self.spec}: {problem}; reconnecting ({failures}/{self.reconnects})")
            self._closed.wait(min(0.2 * failures, 2.0))


class _StreamReader:
    """A daemon thread reading one ``cv2.VideoCapture`` into a small drop-oldest buffer. ``get``
    returns ``(image, perf_counter)``, a one-line reason (str) once the capture ended or failed,
    or None on a timeout. An abandoned reader (stalled inside OpenCV) exits when OpenCV's read
    timeout fires, and its frames are never delivered."""

    def __init__(self, spec: str, timeout_s: float):
        self.dropped = 0
        self._spec, self._timeout = spec, timeout_s
        self._buffer: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._stopped = False
        self._end: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"workbench-live-{spec}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            # OpenCV gives up later than the consumer's stall timer: the consumer names the stall,
            # and this abandoned reader still ends by itself
            cap = open_capture(self._spec, 2 * self._timeout + 1)
        except UserError as exc:
            self._finish(str(exc).split(": ", 1)[-1])
            return
        try:
            while not self._stopped:
                ok, image = cap.read()
                if not ok:
                    self._finish("the stream ended or dropped")
                    return
                with self._cond:
                    if self._stopped:
                        return
                    if len(self._buffer) >= BUFFER_FRAMES:
                        self._buffer.popleft()
                        self.dropped += 1
                    self._buffer.append((image, time.perf_counter()))
                    self._cond.notify()
        finally:
            cap.release()

    def _finish(self, reason: str) -> None:
        with self._cond:
            self._end = reason
            self._cond.notify()

    def get(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._buffer and self._end is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._buffer:
                return self._buffer.popleft()
            return self._end

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify()

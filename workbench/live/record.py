"""Labelled recording into a session: the next N frames of a stream as one configuration, with
its truth row in ``ground_truth.csv``, so the session is ready for ``workbench run`` and
``workbench report`` without hand-editing.

:class:`SessionRecorder` appends frames to ``SESSION/frames/NNNNN.png`` (numbered after the frames
already there, as the source delivers them, lossless) and their times to
``frames/timestamps.csv``; while a configuration records, its line in ``ground_truth.csv``
(``config,frames,true_depth_mm,true_pitch_deg,...``; :func:`workbench.sessions.truth.put_truth_row`)
names exactly the frames already on disk. A writer thread does the PNG encoding, so the stream is
not held up; its queue is unbounded and :meth:`SessionRecorder.close` waits for it, and every file
is written atomically after its frame: a dropped stream, a quit or a crash loses no recorded frame
and leaves no truth row naming a frame that is not there. A session folder without ``session.toml``
gets one (with copies of the camera file and marker layout when given).
"""

from __future__ import annotations

import contextlib
import fnmatch
import math
import queue
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2

from workbench.errors import UserError
from workbench.fileio import atomic_output, write_text_atomic
from workbench.live.source import Grab
from workbench.sessions.config import SESSION_FILE, load_session_config
from workbench.sessions.frames import TIMESTAMPS_FILE
from workbench.sessions.lock import session_lock
from workbench.sessions.truth import TruthRow, check_label, put_truth_row

_NUMBERED = re.compile(r"^(\d+)")


@dataclass(frozen=True)
class ConfigRequest:
    """A labelled capture as the user types it: configuration ``label`` (no separators), measured
    ``true_depth_mm`` (> 0, board centre) and ``true_pitch_deg``, optional roll/yaw (NaN = not
    measured), and how many frames to record. Invalid input is a UserError naming the option."""

    label: str
    true_depth_mm: float
    true_pitch_deg: float
    n_frames: int = 10
    true_roll_deg: float = math.nan
    true_yaw_deg: float = math.nan

    def __post_init__(self):
        label = check_label(self.label, "--config")
        if any(c in label for c in ",\""):
            raise UserError(f"--config {label!r}: give a label without '/', '\\', ',' or quotes, e.g. d4000_p45")
        if not (math.isfinite(self.true_depth_mm) and self.true_depth_mm > 0):
            raise UserError("--true-depth-mm must be the measured distance to the board centre, > 0 mm "
                            f"(got {self.true_depth_mm})")
        if not math.isfinite(self.true_pitch_deg) or any(math.isinf(v) for v in (self.true_roll_deg,
                                                                                  self.true_yaw_deg)):
            raise UserError(f"--true-pitch-deg must be a finite angle in degrees (got {self.true_pitch_deg})")
        if int(self.n_frames) != self.n_frames or self.n_frames < 1:
            raise UserError(f"--frames must be a whole number >= 1 (got {self.n_frames})")

    def truth_row(self) -> TruthRow:
        """The configuration's line of ground_truth.csv (without its frames)."""
        return TruthRow(self.label, float(self.true_depth_mm), float(self.true_pitch_deg),
                        float(self.true_roll_deg), float(self.true_yaw_deg))


@dataclass
class Labelled:
    """One configuration being recorded: its request, frames queued and written so far, and the
    session frame index of its first frame."""

    request: ConfigRequest
    queued: int = 0
    written: int = 0
    first_index: int = -1

    @property
    def label(self) -> str:
        return self.request.label

    @property
    def n_frames(self) -> int:
        return int(self.request.n_frames)

    @property
    def done(self) -> bool:
        return self.written >= self.n_frames

    def frames_text(self) -> str:
        """The ground-truth ``frames`` cell of the frames written so far (``a-b``)."""
        return f"{self.first_index}-{self.first_index + self.written - 1}" if self.written else ""


class SessionRecorder:
    """Records labelled configurations into the session folder ``session_dir``.

    ``camera_file`` / ``marker_file``: copied into a new session (a folder without session.toml);
    ``on_message(text)``: one line when a configuration is complete. Use :meth:`start` to begin a
    configuration, :meth:`offer` with every frame, :meth:`close` at the end.
    """

    def __init__(self, session_dir: str | Path, *, camera_file: str | Path | None = None,
                 marker_file: str | Path | None = None, on_message: Callable[[str], None] | None = None):
        self.folder = Path(session_dir)
        self.on_message = on_message or (lambda _text: None)
        if not (self.folder / SESSION_FILE).is_file():
            if camera_file is None or marker_file is None:
                raise UserError(f"{self.folder}: no session.toml; create the session first "
                                "(`workbench session new`) or pass --camera and --marker")
            from workbench.sessions.session import new_session
            new_session(self.folder, camera_file, marker_file, images="frames/*.png")
        cfg = load_session_config(self.folder)
        # held until close(): a `run` or a second recorder must not read or write half-recorded frames
        self._session_lock = contextlib.ExitStack()
        self._session_lock.enter_context(session_lock(self.folder, "live --record"))
        try:
            self._open(cfg)
        except BaseException:
            self._session_lock.close()
            raise

    def _open(self, cfg) -> None:
        if cfg.video or not fnmatch.fnmatchcase("frames/00000.png", cfg.images):
            raise UserError(f"{self.folder / SESSION_FILE}: frames come from {cfg.video or cfg.images!r}; "
                            "recording appends frames/NNNNN.png, so set images = \"frames/*.png\"")
        self.truth_path = cfg.truth_path
        self.frames_dir = self.folder / "frames"
        existing = sorted(p.relative_to(self.folder).as_posix() for p in self.folder.glob(cfg.images)
                          if p.is_file() and not p.name.startswith("."))
        self._names = existing
        numbers = [int(m.group(1)) for p in existing if (m := _NUMBERED.match(Path(p).name))]
        self._next_number = max(numbers, default=-1) + 1
        self._stamps = _read_stamps(self.frames_dir / TIMESTAMPS_FILE)
        self.current: Labelled | None = None
        self.finished: list[Labelled] = []
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._lock = threading.Lock()
        self._writer = threading.Thread(target=self._write_loop, name="workbench-recorder", daemon=True)
        self._writer.start()

    # ---- control (consumer thread) --------------------------------------------------------
    def start(self, request: ConfigRequest) -> Labelled:
        """Record the next ``request.n_frames`` offered frames as configuration ``request.label``."""
        self._raise_error()
        label = request.label
        with self._lock:
            if self.current is not None and not self.current.done:
                raise UserError(f"configuration {self.current.label} is still recording "
                                f"({self.current.written}/{self.current.n_frames} frames)")
            taken = {c.label for c in self.finished} | _labels(self.truth_path)
            if label in taken:
                raise UserError(f"{self.truth_path}: configuration {label!r} is already there; choose another label")
            self.current = Labelled(request)
            return self.current

    @property
    def recording(self) -> bool:
        """Whether a configuration still wants frames."""
        c = self.current
        return c is not None and c.queued < c.n_frames

    def offer(self, grab: Grab) -> bool:
        """Queue ``grab`` when a configuration wants frames; returns whether it was taken."""
        self._raise_error()
        with self._lock:
            c = self.current
            if c is None or c.queued >= c.n_frames:
                return False
            name = f"frames/{self._next_number:05d}.png"
            self._next_number += 1
            if self._names and name <= self._names[-1]:
                raise UserError(f"{self.frames_dir}: the next frame name {name} would sort before "
                                f"{self._names[-1]}; record into a new session")
            index = len(self._names)
            self._names.append(name)
            c.first_index = index if c.queued == 0 else c.first_index
            c.queued += 1
        self._queue.put((c, name, grab.time_s, grab.image))
        return True

    def close(self) -> list[Labelled]:
        """Wait until every queued frame is on disk; returns the configurations recorded (a
        configuration cut short keeps the frames it has, and says so)."""
        self._queue.put(None)
        self._writer.join()
        self._session_lock.close()
        c = self.current
        if c is not None and c.written and not c.done and c not in self.finished:
            self.finished.append(c)
            self.on_message(f"{c.label}: only {c.written} of {c.n_frames} frames (the source stopped); "
                            f"ground truth names frames {c.frames_text()}")
        self._raise_error()
        return list(self.finished)

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    # ---- writer thread ---------------------------------------------------------------------
    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            c, name, time_s, image = item
            try:
                self._write(c, name, time_s, image)
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer thread
                self._error = exc if isinstance(exc, UserError) else UserError(f"{self.folder}: recording failed: {exc}")

    def _write(self, c: Labelled, name: str, time_s: float, image) -> None:
        path = self.folder / name
        with atomic_output(path, force=False) as tmp:
            if not cv2.imwrite(str(tmp), image):
                raise UserError(f"{path}: OpenCV could not write the frame")
        self._stamps[Path(name).name] = time_s
        text = "image,timestamp_s\n" + "".join(f"{n},{t:.6f}\n" for n, t in self._stamps.items())
        write_text_atomic(self.frames_dir / TIMESTAMPS_FILE, text, force=True)
        c.written += 1
        put_truth_row(self.truth_path, c.request.truth_row(), c.frames_text())
        if c.done:
            self.finished.append(c)
            self.on_message(f"{c.label}: {c.written} frames ({c.frames_text()}) recorded with their ground truth "
                            f"in {self.truth_path.name}")


def _read_stamps(path: Path) -> dict[str, float]:
    from workbench.sessions.frames import _read_timestamps
    return _read_timestamps(path.parent) if path.is_file() else {}


def _labels(truth_path: Path) -> set[str]:
    """Configuration labels already in a ground-truth file."""
    import csv

    if not truth_path.is_file():
        return set()
    rows = [ln for ln in truth_path.read_text(encoding="utf-8").splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")]
    return {r[0].strip() for r in list(csv.reader(rows))[1:] if r}


def record_configuration(source, recorder: SessionRecorder, request: ConfigRequest) -> Labelled:
    """``workbench capture --config``: the next ``request.n_frames`` frames of ``source`` (a
    :class:`workbench.live.source.LiveSource`) recorded as one configuration with its truth row.
    Closes the source and the recorder (every frame on disk); returns the configuration, cut short
    (``done`` False) when the source ended first."""
    labelled = recorder.start(request)
    try:
        for grab in source:
            recorder.offer(grab)
            if not recorder.recording:
                break
    finally:
        source.close()
        recorder.close()
    return labelled

"""Record frames into a session folder through ``cv2.VideoCapture`` (camera, stream or video file).

Frames go to ``SESSION/frames/NNNNN.png`` (lossless, as the source delivers them; a run reads
them as greyscale), their timestamps to ``SESSION/frames/timestamps.csv`` (``image,timestamp_s``):
for a video file its own position (``CAP_PROP_POS_MSEC``), for a live camera or stream seconds
since the first frame. A session folder without ``session.toml`` gets one (images ``frames/*.png``).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Callable

import cv2

from workbench.errors import UserError
from workbench.fileio import creating_folder, write_text_atomic
from workbench.imageio import write_image
from workbench.sessions.config import SESSION_FILE, new_session_config, save_session_config
from workbench.sessions.frames import TIMESTAMPS_FILE
from workbench.sessions.lock import session_lock
from workbench.sessions.results import clear_run_outputs


def open_source(source: str):
    """``cv2.VideoCapture`` of a camera index ("0"), a URL or a video file, and whether it is a
    file; UserError if it fails (the live view's opener, :func:`workbench.live.source.open_capture`)."""
    from workbench.live.source import open_capture, source_kind
    return open_capture(source), source_kind(source) == "file"


def capture(source: str, out: str | Path, *, every: int = 1, count: int | None = None,
            force: bool = False, progress: Callable[[int, int], None] | None = None,
            cancel: threading.Event | None = None, camera: str = "camera.yaml",
            marker: str = "marker.json") -> int:
    """Save every ``every``-th frame of ``source`` (up to ``count``) into ``out``; returns frames saved.

    Stops at the end of a video, after ``count`` frames, or when ``cancel`` is set.
    Refuses to add to a folder that already holds captured frames unless ``force``; replacing them
    also removes the run's results of the old frames. The folder is locked while capturing.
    """
    out = Path(out)
    if every < 1 or (count is not None and count < 1):
        raise UserError("--every and --count must be whole numbers >= 1")
    frames_dir = out / "frames"
    if frames_dir.is_dir() and any(frames_dir.glob("*.png")) and not force:
        raise UserError(f"{frames_dir} already holds frames; pass --force to replace them")
    cap, is_file = open_source(source)  # a bad source is refused before anything is written
    try:
        # a failed capture leaves no new folder, unless it saved frames (which cannot be taken again)
        with creating_folder(out, keep_if="frames/*.png"), session_lock(out, "capture"):
            return _capture_locked(cap, is_file, source, out, every, count, progress, cancel, camera, marker)
    except OSError as exc:
        raise UserError(f"{out}: cannot write the session folder ({exc.strerror or exc})") from None
    finally:
        cap.release()


def _capture_locked(cap, is_file, source, out: Path, every, count, progress, cancel, camera, marker) -> int:
    frames_dir = out / "frames"
    if frames_dir.is_dir() and any(frames_dir.glob("*.png")):  # --force (checked before the lock)
        for old in frames_dir.glob("*.png"):
            old.unlink()
        clear_run_outputs(out)
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) if is_file else 0.0
    n_avail = -(-int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) // every) if is_file else 0
    total = min(n_avail, count) if (n_avail and count) else (n_avail or count or 0)
    frames_dir.mkdir(parents=True, exist_ok=True)
    stamps: list[tuple[str, float]] = []
    i, t0 = 0, None
    try:
        while count is None or len(stamps) < count:
            if cancel is not None and cancel.is_set():
                break
            ok, frame = cap.read()
            if not ok:
                break
            now = time.monotonic()
            t0 = now if t0 is None else t0
            if i % every == 0:
                ts = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if is_file else now - t0
                name = f"{len(stamps):05d}.png"
                write_image(frames_dir / name, frame, force=True)
                stamps.append((name, ts))
                if progress:
                    progress(len(stamps), max(total, len(stamps)))
            i += 1
    finally:
        if stamps:
            text = "image,timestamp_s\n" + "".join(f"{n},{t:.6f}\n" for n, t in stamps)
            write_text_atomic(frames_dir / TIMESTAMPS_FILE, text, force=True)
    if not stamps:
        raise UserError(f"{source}: no frames could be read")
    if not (out / SESSION_FILE).exists():
        cfg = new_session_config(out, camera=camera, marker=marker, images="frames/*.png",
                                 notes=f"captured from {source}, every {every} frame(s)")
        if fps > 0 and math.isfinite(fps):
            cfg.frame_rate_hz = fps / every
        save_session_config(cfg)
    return len(stamps)

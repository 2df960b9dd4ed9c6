"""Frame sources of a session: an image glob or a video file, with timestamps.

Frames are numbered 0.. in source order (images: sorted by name). Names are the image's
path relative to the session folder, or ``<video name>#<index>`` for video. Timestamps, in
seconds: from ``timestamps.csv`` beside the images (written by ``workbench capture``;
columns ``image,timestamp_s``), else the video's position, else ``index / frame_rate_hz``,
else NaN. Images are read as 8-bit greyscale.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from workbench.errors import UserError
from workbench.imageio import grey8, read_image

TIMESTAMPS_FILE = "timestamps.csv"


@dataclass
class FrameSource:
    """The frames of one session (see module docstring)."""

    kind: str                    # "images" or "video"
    names: list[str]
    timestamps_s: list[float]
    paths: list[Path] = field(default_factory=list)  # images only
    video_path: Path | None = None

    def __len__(self) -> int:
        return len(self.names)

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as a greyscale uint8 image."""
        if self.kind == "images":
            return read_frame_file(self.paths[index])
        return next(self.iter_frames([index]))[1]

    def iter_frames(self, indices) -> Iterator[tuple[int, np.ndarray]]:
        """``(index, image)`` for the given indices, in increasing order (video decoded once)."""
        wanted = sorted(set(int(i) for i in indices))
        if self.kind == "images":
            for i in wanted:
                yield i, read_frame_file(self.paths[i])
            return
        assert self.video_path is not None  # a video source always has its path
        cap = _open_video(self.video_path)
        try:
            pos = 0
            for i in wanted:
                while pos < i:
                    if not cap.grab():
                        raise UserError(f"{self.video_path}: ends before frame {i}; the file may be truncated")
                    pos += 1
                ok, frame = cap.read()
                pos += 1
                if not ok:
                    raise UserError(f"{self.video_path}: cannot decode frame {i}")
                yield i, grey8(frame)
        finally:
            cap.release()


def read_frame_file(path: Path) -> np.ndarray:
    """One image frame of a session as 8-bit grey (the form every session frame takes)."""
    return grey8(read_image(path, fix="remove it from the session or fix images = ... in session.toml"))


def _open_video(path: Path):
    if not path.is_file():
        raise UserError(f"{path}: no such video file; fix video = ... in session.toml")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError(f"{path}: OpenCV cannot open this video; convert it (e.g. ffmpeg to MJPG AVI or MP4)")
    return cap


def _read_timestamps(folder: Path) -> dict[str, float]:
    path = folder / TIMESTAMPS_FILE
    if not path.is_file():
        return {}
    out = {}
    with path.open(newline="", encoding="utf-8") as fh:
        for lineno, rec in enumerate(csv.DictReader(fh), 2):
            try:
                out[rec["image"]] = float(rec["timestamp_s"])
            except (KeyError, TypeError, ValueError):
                raise UserError(f"{path} line {lineno}: needs columns image,timestamp_s with a number")
    return out


def image_source(folder: Path, pattern: str, frame_rate_hz: float = math.nan) -> FrameSource:
    """The images matching ``pattern`` (relative to ``folder``), sorted by name."""
    paths = sorted(p for p in folder.glob(pattern) if p.is_file() and not p.name.startswith("."))
    if not paths:
        raise UserError(f"{folder / pattern}: no images match; fix images = ... in session.toml "
                        "or record frames with `workbench capture`")
    names = [p.relative_to(folder).as_posix() for p in paths]
    for name in names:  # results.csv and the report hold frame names as UTF-8 text
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:
            shown = os.fsencode(folder / name).decode("utf-8", "backslashreplace")
            raise UserError(f"{shown}: the file name is not UTF-8 text; rename the frame (e.g. with "
                            "plain letters and digits)") from None
    stamps = {}
    for parent in {p.parent for p in paths}:
        stamps.update({(parent / k).relative_to(folder).as_posix(): v
                       for k, v in _read_timestamps(parent).items()})
    ts = [stamps.get(n, i / frame_rate_hz if math.isfinite(frame_rate_hz) else math.nan)
          for i, n in enumerate(names)]
    return FrameSource("images", names, ts, paths=paths)


def video_source(path: Path, frame_rate_hz: float = math.nan) -> FrameSource:
    """Every frame of the video at ``path`` (counted by decoding, which is exact)."""
    cap = _open_video(path)
    try:
        fps = frame_rate_hz if math.isfinite(frame_rate_hz) else float(cap.get(cv2.CAP_PROP_FPS) or math.nan)
        n = 0
        while cap.grab():
            n += 1
    finally:
        cap.release()
    if n == 0:
        raise UserError(f"{path}: the video has no frames OpenCV can decode")
    ts = [i / fps if fps and math.isfinite(fps) and fps > 0 else math.nan for i in range(n)]
    return FrameSource("video", [f"{path.name}#{i}" for i in range(n)], ts, video_path=path)

"""Rendered videos: the marker moving along a path, every frame motion-blurred, with its truth.

A :class:`MarkerPath` says where the board centre is at each time (camera frame, mm) and how it is
turned; :func:`render_video` renders it at a frame rate with :func:`workbench.simulate.scene.render_scene`,
each frame blurred by the image motion during its exposure (:func:`workbench.simulate.sensor.motion_blur`:
the mean displacement of the saddle points between the exposure's start and end, a straight-line
model of the motion; the zoom of a receding board adds at most ~1 px at 2 m and is not modelled).
:func:`write_video` stores frames as an MJPG AVI that ``cv2.VideoCapture`` reads back anywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from workbench.camera import CameraModel, paper_camera
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.fileio import atomic_output
from workbench.pose.angles import pose_looking_at_centre
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions
from workbench.simulate.scene import Render, render_scene


@dataclass(frozen=True)
class MarkerPath:
    """The board moving from ``start_depth_mm`` to ``end_depth_mm`` at ``speed_mm_s`` along the
    optical axis, swaying sideways ``sway_mm`` (amplitude, camera x) with period ``sway_period_s``
    - the manipulator swinging - at a fixed ``pitch_deg`` / ``yaw_deg`` / ``roll_deg``
    (:mod:`workbench.pose.angles`)."""

    start_depth_mm: float
    end_depth_mm: float
    speed_mm_s: float
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    sway_mm: float = 0.0
    sway_period_s: float = 4.0

    def __post_init__(self):
        if not (self.start_depth_mm > 0 and self.end_depth_mm > 0 and self.speed_mm_s > 0):
            raise UserError("a marker path needs positive depths and a positive speed (mm, mm/s)")

    @property
    def duration_s(self) -> float:
        return abs(self.end_depth_mm - self.start_depth_mm) / self.speed_mm_s

    def depth_mm(self, time_s: float) -> float:
        """Camera-frame z of the board centre at ``time_s``."""
        step = math.copysign(self.speed_mm_s * time_s, self.end_depth_mm - self.start_depth_mm)
        return self.start_depth_mm + step

    def offset_mm(self, time_s: float) -> tuple[float, float]:
        return (self.sway_mm * math.sin(2 * math.pi * time_s / self.sway_period_s), 0.0)

    def pose(self, layout: Layout, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R, t)``, board to camera (mm), at ``time_s``."""
        return pose_looking_at_centre(layout.centre_mm(), self.depth_mm(time_s), self.roll_deg, self.pitch_deg,
                                      self.yaw_deg, self.offset_mm(time_s))


def frame_times(path: MarkerPath, fps: float) -> np.ndarray:
    """Times (s) of the frames of ``path`` at ``fps`` frames per second, from 0 to its end."""
    return np.arange(int(math.floor(path.duration_s * fps)) + 1) / float(fps)


def motion_during(layout: Layout, camera: CameraModel, path: MarkerPath, time_s: float,
                  exposure_s: float) -> tuple[float, float]:
    """Mean image displacement (px) of the saddle points while the shutter is open around ``time_s``."""
    pts = layout.points_3d_mm()
    R0, t0 = path.pose(layout, time_s - exposure_s / 2)
    R1, t1 = path.pose(layout, time_s + exposure_s / 2)
    d = np.nanmean(camera.project(pts, R1, t1) - camera.project(pts, R0, t0), axis=0)
    return float(d[0]), float(d[1])


def render_video(layout: Layout, path: MarkerPath, *, fps: float = 30.0, exposure_s: float = 0.01,
                 camera: CameraModel | None = None, options: SceneOptions = BENCHMARK_OPTIONS,
                 seed: int = 0, times_s: Iterable[float] | None = None) -> Iterator[tuple[float, Render]]:
    """``(time_s, render)`` of every frame of ``path`` (or of ``times_s``); frame ``k`` uses seed
    ``seed + k`` (clutter, lighting and noise change from frame to frame as a sensor's do; the
    background stays the same scene only in layout, which a tracker does not rely on)."""
    camera = camera or paper_camera()
    times = frame_times(path, fps) if times_s is None else np.asarray(list(times_s), float)
    for k, t in enumerate(times):
        R, tv = path.pose(layout, float(t))
        motion = motion_during(layout, camera, path, float(t), exposure_s)
        yield float(t), render_scene(layout, camera, R, tv, options.with_(motion_px=motion), seed + k)


def write_video(images: Iterable[np.ndarray], out: str | Path, fps: float, *, force: bool = False) -> Path:
    """Write grey or BGR ``images`` (all one size) as an MJPG AVI at ``fps`` (atomically)."""
    out = Path(out)
    if out.suffix.lower() != ".avi":
        raise UserError(f"{out}: write the video as .avi (MJPG, readable by every OpenCV build)")
    with atomic_output(out, force=force) as tmp:
        writer = None
        try:
            for img in images:
                frame = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                if writer is None:
                    h, w = frame.shape[:2]
                    # the temporary file needs the .avi suffix for OpenCV to pick the container
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"MJPG"), float(fps), (w, h))
                    if not writer.isOpened():
                        raise UserError(f"{out}: OpenCV cannot write MJPG video here")
                writer.write(frame)
        finally:
            if writer is not None:
                writer.release()
        if writer is None:
            raise UserError(f"{out}: no frames to write")
    return out

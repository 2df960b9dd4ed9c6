"""A synthetic yard calibration session with known truth.

:func:`plan_views` chooses board poses the way a careful yard user takes them
(docs/calibration.md, "Shooting calibration images"): the board centre visits
the image centre, every border and every corner (some views pushed past the
edge so the border cuts the board), tilted 15-45 degrees in every direction,
at distances where the board spans about a quarter to a half of the frame
width. :func:`write_calibration_set` renders them through the given camera
(pinhole or fisheye: the renderer uses the camera model's rays) and writes::

    DIR/view_000.png ...        the images (lossless PNG)
    DIR/camera_true.yaml        the true camera (the one that rendered them)
    DIR/marker.json             the layout, for --target caltag:DIR/marker.json
    DIR/truth.json              per view: file, rvec (rad), tvec (mm), visible points

Pose convention: ``X_cam = R X_board + t`` (mm), board frame as everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from workbench.camera import CameraModel, save_camera
from workbench.caltag.layout import Layout, save_layout
from workbench.errors import UserError
from workbench.fileio import check_overwrite, creating_folder
from workbench.imageio import write_image
from workbench.jsonio import write_json
from workbench.parallel import imap_ordered
from workbench.pose.angles import R_FACING_CAMERA, rotation_from_euler
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene

#: Where the board centre goes, as fractions of the image (0 = left/top, 1 = right/bottom):
#: centre, the four borders, the four corners, then the same places pushed past the edge.
_PLACES = ((0.5, 0.5), (0.12, 0.5), (0.88, 0.5), (0.5, 0.14), (0.5, 0.86), (0.14, 0.16), (0.86, 0.16),
           (0.14, 0.84), (0.86, 0.84), (0.35, 0.4), (0.65, 0.6), (-0.02, 0.3), (1.02, 0.7), (0.4, -0.03),
           (0.6, 1.03), (0.02, 0.03), (0.98, 0.97))
TRUE_CAMERA_FILE = "camera_true.yaml"
TRUTH_FILE = "truth.json"
MIN_VISIBLE_FRACTION = 0.3


@dataclass(frozen=True)
class PlannedView:
    """One planned board pose: rotation ``R`` (3 x 3), translation ``t`` (mm), and
    the tilt of the board normal from the line of sight (deg)."""

    R: np.ndarray
    t: np.ndarray
    tilt_deg: float


def _align_z(d: np.ndarray) -> np.ndarray:
    """A rotation taking the camera's optical axis (0, 0, 1) to the unit vector ``d``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-12:
        return np.eye(3)
    rvec = axis / s * np.arctan2(s, c)
    return cv2.Rodrigues(rvec)[0]


def plan_views(camera: CameraModel, layout: Layout, n_views: int, seed: int = 0) -> list[PlannedView]:
    """``n_views`` board poses of a good yard session (see module doc); each keeps at
    least 30 % of the board's points inside the image (tried up to 50 times per view)."""
    if int(seed) != seed or seed < 0:
        raise UserError(f"--seed must be a whole number >= 0 (got {seed})")
    if not 3 <= int(n_views) <= 500:
        raise UserError(f"--views must be 3 to 500 (got {n_views}); a good session has 15-30")
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = layout.extent_mm()
    board_w = max(x1 - x0, y1 - y0)
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    pts = layout.points_3d_mm()
    f = 0.5 * (camera.fx + camera.fy)
    out: list[PlannedView] = []
    for i in range(int(n_views)):
        for attempt in range(50):
            fu, fv = _PLACES[i % len(_PLACES)] if attempt < 10 else rng.uniform(0.1, 0.9, 2)
            u = fu * (camera.width - 1) + rng.normal(0, 0.02) * camera.width
            v = fv * (camera.height - 1) + rng.normal(0, 0.02) * camera.height
            ray = camera.rays([[np.clip(u, 0, camera.width - 1), np.clip(v, 0, camera.height - 1)]])[0]
            if not np.all(np.isfinite(ray)) or ray[2] < 0.05:
                continue
            span = rng.uniform(0.25, 0.5) * camera.width  # board width in the image, px
            dist_mm = board_w * f / span
            tilt = rng.uniform(15.0, 45.0) if i % 5 else rng.uniform(0.0, 12.0)
            azimuth = rng.uniform(0, 2 * np.pi)
            R = _align_z(ray) @ rotation_from_euler(rng.uniform(-30, 30), tilt * np.sin(azimuth),
                                                    tilt * np.cos(azimuth), R_FACING_CAMERA)
            t = dist_mm * ray - R @ centre
            px = camera.project(pts, R, t)
            cam_z = (pts @ R.T + t)[:, 2]
            inside = (cam_z > 0) & np.all(np.isfinite(px), axis=1) & (px[:, 0] > 3) & (px[:, 1] > 3) \
                & (px[:, 0] < camera.width - 4) & (px[:, 1] < camera.height - 4)
            if inside.mean() >= MIN_VISIBLE_FRACTION:
                out.append(PlannedView(R, t, float(tilt)))
                break
        else:
            raise UserError(f"could not place view {i + 1} of the board inside the image; is the marker "
                            "far too large for this camera?")
    return out


@dataclass(frozen=True)
class _Job:
    path: str
    layout: Layout
    camera: CameraModel
    R: np.ndarray
    t: np.ndarray
    options: SceneOptions
    seed: int


def _render_view(job: _Job) -> int:
    render = render_scene(job.layout, job.camera, job.R, job.t, job.options, job.seed)
    write_image(job.path, render.image, force=True)
    return int(render.visible.sum())


def write_calibration_set(camera: CameraModel, layout: Layout, n_views: int, out: str | Path, *,
                          seed: int = 0, options: SceneOptions | None = None, force: bool = False,
                          workers: int | None = None,
                          progress: Callable[[int, int], None] | None = None) -> Path:
    """Render a calibration set (module doc) into the folder ``out``; returns ``out``.
    Refuses an existing set unless ``force``; view ``i`` uses noise seed ``seed + i``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} is a file; give a folder for --out")
    check_overwrite(out / TRUTH_FILE, force)
    views = plan_views(camera, layout, n_views, seed)
    with creating_folder(out):  # a failed render leaves no half set
        if force:
            for old in out.glob("view_*.png"):
                old.unlink()
        opts = options or SceneOptions()
        jobs = [_Job(str(out / f"view_{i:03d}.png"), layout, camera, v.R, v.t, opts, seed + i)
                for i, v in enumerate(views)]
        visible = list(imap_ordered(_render_view, jobs, workers=workers, progress=progress))
        save_camera(camera, out / TRUE_CAMERA_FILE, force=True)
        save_layout(layout, out / "marker.json", force=True)
        truth = {"camera": TRUE_CAMERA_FILE, "marker": "marker.json", "seed": seed,
                 "convention": "X_cam = R X_board + t; rvec Rodrigues rad, tvec mm; board frame of the layout",
                 "views": [{"image": Path(j.path).name, "rvec": cv2.Rodrigues(v.R)[0].ravel().tolist(),
                            "tvec_mm": v.t.tolist(), "tilt_deg": v.tilt_deg, "visible_points": n}
                           for j, v, n in zip(jobs, views, visible)]}
        write_json(out / TRUTH_FILE, truth, force=True)  # last: marks complete
    return out

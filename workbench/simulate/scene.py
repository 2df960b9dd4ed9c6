"""The scene renderer: a CALTag layout seen by a camera, with known truth.

Model (every step in this order; see docs/simulation.md):

1. Geometry. Each image sample (``supersample`` x ``supersample`` per pixel
   inside the box covering the marker sheet and board-frame occluders) is
   turned into a ray by exact undistortion of the camera model, the ray meets
   the board plane ``X_cam = R X_board + t`` and the printed pattern is read
   there with :func:`workbench.caltag.raster.pattern_intensity`. A pixel's
   n x n samples follow :func:`sample_pattern` (one per stratum, all x and y
   positions distinct) from its top-left corner at ``(j - 0.5, i - 0.5)``
   (OpenCV pixels: (0, 0) is the centre of the top-left pixel). Pixels that
   provably hold no edge are read once (exact adaptive super-sampling, see
   :func:`_render_sheet`).
2. Radiance. Ink and paper map to ``paper_black`` / ``paper_white``; outside
   the printed sheet the background (plain grey or clutter) shows; occluders
   paint their ``colour`` on top; a smooth multiplicative lighting field
   (amplitude ``lighting``) covers the whole scene.
3. Camera. Gaussian optical blur (sigma ``blur_px``), additive Gaussian
   sensor noise (std ``noise`` of full scale), quantisation to 8 or 16 bit,
   then JPEG at ``jpeg_quality`` (8-bit only).

The steps live in their own modules: options (:mod:`.options`), occluders
(:mod:`.occlusion`), pixel rays (:mod:`.rays`: a cached grid of the camera
model's converged rays at pixel corners, pinhole or fisheye, interpolated
bilinearly, which keeps rendering and ``camera.project`` of the true points
within ~1e-4 px for ordinary lenses),
printed sheets (:mod:`.sheets`), super-sampling (:mod:`.sampling`), background
and sensor (:mod:`.sensor`) and truth files (:mod:`.truth`). This module holds
the pipeline and the public render functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from workbench.camera import CameraModel, paper_camera
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre
from workbench.simulate.options import SceneOptions
from workbench.simulate.rays import NODE_STEP_PX, normalized_rays
from workbench.simulate.sampling import paint_image_occluders, render_sheet
from workbench.simulate.sensor import apply_sensor, clutter_image, lighting_field
from workbench.simulate.sheets import PrintedSheet, caltag_sheet, texture_sheet

#: The clutter and lighting fields need a few pixels; no real camera is smaller than this.
MIN_IMAGE_PX = 16


@dataclass
class Render:
    """A rendered frame and its truth.

    image: H x W grey, uint8 (or uint16 with bit_depth 16).
    points_px: (N, 2) true OpenCV pixel positions of every saddle point in
        ``layout.grid_indices()`` order (NaN when behind the camera).
    rows, cols: (N,) grid indices; visible: (N,) in front of the camera, facing
        it, inside the image by ``edge_margin_px`` and not within 2 px of an occluder.
    occluded: (N,) covered (or nearly) by an occluder. R, t: the pose (mm).
    """

    image: np.ndarray
    points_px: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    visible: np.ndarray
    R: np.ndarray
    t: np.ndarray
    camera: CameraModel
    options: SceneOptions
    occluded: np.ndarray | None = field(default=None, repr=False)


def _true_points(pts3: np.ndarray, camera: CameraModel, R, t, cover: np.ndarray, options: SceneOptions):
    """``(points_px, visible, occluded)`` of board points ``(N, 3)`` mm.

    A point whose projection does not undistort back to its own ray (beyond the
    lens model's fold, far off-axis) has no image position: NaN, not visible."""
    cam = pts3 @ R.T + t
    z = cam[:, 2]
    px = camera.project(pts3, R, t)
    px[z <= 0] = np.nan
    g = NODE_STEP_PX
    with np.errstate(invalid="ignore", divide="ignore"):
        on_grid = (z > 0) & (px[:, 0] > -2 * g) & (px[:, 0] < camera.width + 2 * g) \
            & (px[:, 1] > -2 * g) & (px[:, 1] < camera.height + 2 * g)
        if on_grid.any():
            xn, yn = normalized_rays(camera, px[on_grid, 0], px[on_grid, 1])
            miss = np.hypot(xn - cam[on_grid, 0] / z[on_grid], yn - cam[on_grid, 1] / z[on_grid])
            folded = np.flatnonzero(on_grid)[miss * max(camera.fx, camera.fy) > 0.01]
            px[folded] = np.nan
    facing = float(R[:, 2] @ t) < 0
    m = options.edge_margin_px
    with np.errstate(invalid="ignore"):
        inside = (px[:, 0] >= m) & (px[:, 0] <= camera.width - 1 - m) & (px[:, 1] >= m) & (px[:, 1] <= camera.height - 1 - m)
    near = cv2.dilate((cover > 1e-3).astype(np.uint8), np.ones((5, 5), np.uint8))  # within 2 px
    occluded = np.zeros(len(px), dtype=bool)
    ij = np.round(px[inside]).astype(int)
    occluded[np.flatnonzero(inside)] = near[ij[:, 1], ij[:, 0]] > 0
    visible = (z > 0) & facing & inside & ~occluded
    return px, visible, occluded


def _render(printed: PrintedSheet | None, points_3d: np.ndarray, camera, R, t, options: SceneOptions, seed: int):
    """The whole pipeline for one printed sheet (or none) and its truth points."""
    camera = camera or paper_camera()
    if R is None or t is None:
        raise UserError("rendering needs a pose R, t (see workbench.pose.angles.pose_looking_at_centre)")
    R = np.asarray(R, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).ravel()
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise UserError("the pose must be finite: check depth, angles and offsets")
    if int(seed) != seed or seed < 0:
        raise UserError(f"--seed must be a whole number >= 0 (got {seed})")
    w, h = int(camera.width), int(camera.height)
    if min(w, h) < MIN_IMAGE_PX:
        raise UserError(f"the camera image is {w} x {h} px; rendering needs at least {MIN_IMAGE_PX} px each way: "
                        "pass the camera file of a real camera")
    rng = np.random.default_rng(seed)
    if options.clutter:
        img = clutter_image(rng, w, h, options.distractors)
    else:
        img = np.full((h, w), options.background, dtype=np.float32)
    cover = np.zeros((h, w), dtype=np.float32)
    if printed is not None:
        render_sheet(img, cover, printed, camera, R, t, options)
    paint_image_occluders(img, cover, [o for o in options.occluders if o.frame == "image"],
                           int(options.supersample))
    if options.lighting > 0:
        img *= lighting_field(rng, w, h, options.lighting)
    points_px, visible, occluded = _true_points(points_3d, camera, R, t, cover, options)
    image = apply_sensor(img, rng, options)
    return image, points_px, visible, occluded, camera, R, t


def render_scene(layout: Layout | None, camera: CameraModel | None = None, R=None, t=None,
                 options: SceneOptions = SceneOptions(), seed: int = 0) -> Render:
    """Render ``layout`` under pose ``X_cam = R X_board + t`` (mm) seen by ``camera``
    (default: :func:`workbench.camera.paper_camera`). Deterministic for a ``seed``.
    ``layout=None`` renders the scene without a marker (see :func:`render_background`)."""
    if layout is None:
        printed, pts3, rows, cols = None, np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int)
    else:
        printed, pts3 = caltag_sheet(layout, options), layout.points_3d_mm()
        rows, cols = layout.grid_indices()
    image, px, visible, occluded, camera, R, t = _render(printed, pts3, camera, R, t, options, seed)
    return Render(image, px, rows, cols, visible, R, t, camera, options, occluded)


def render_texture(texture, extent_mm, camera: CameraModel | None = None, R=None, t=None,
                   options: SceneOptions = SceneOptions(), seed: int = 0, points_mm=None,
                   margin_mm: float | None = None) -> Render:
    """Render any printed raster (another target: ChArUco, AprilTag, a chessboard)
    through the same pipeline; see :func:`texture_sheet` for ``texture`` and
    ``extent_mm``. ``points_mm`` (N, 2) board points give ``points_px`` /
    ``visible`` (``rows`` = their index, ``cols`` = 0). ``margin_mm``: paper
    around the texture (default ``options.sheet_margin_mm`` or 0)."""
    margin = margin_mm if margin_mm is not None else (options.sheet_margin_mm or 0.0)
    pts = np.zeros((0, 2)) if points_mm is None else np.asarray(points_mm, float).reshape(-1, 2)
    pts3 = np.column_stack([pts, np.zeros(len(pts))])
    image, px, visible, occluded, camera, R, t = _render(texture_sheet(texture, extent_mm, margin), pts3,
                                                         camera, R, t, options, seed)
    return Render(image, px, np.arange(len(pts)), np.zeros(len(pts), int), visible, R, t, camera, options,
                  occluded)


def render_background(camera: CameraModel | None = None, options: SceneOptions = SceneOptions(),
                      seed: int = 0) -> Render:
    """A scene without any marker (clutter, occluders, lighting, sensor as in
    ``options``): the negatives of false-positive tests. No points."""
    return render_scene(None, camera, np.eye(3), np.array([0.0, 0.0, 1000.0]), options, seed)


def render_at(layout: Layout, depth_mm: float, *, roll_deg: float = 0.0, pitch_deg: float = 0.0,
              yaw_deg: float = 0.0, offset_mm=(0.0, 0.0), camera: CameraModel | None = None,
              options: SceneOptions = SceneOptions(), seed: int = 0) -> Render:
    """:func:`render_scene` with the board centre at ``depth_mm`` on the optical
    axis (plus ``offset_mm``) and the given Euler angles (workbench.pose.angles)."""
    if not (math.isfinite(depth_mm) and depth_mm > 0):
        raise UserError(f"--depth-mm must be a positive distance in front of the camera (got {depth_mm})")
    for name, value in (("--roll-deg", roll_deg), ("--pitch-deg", pitch_deg), ("--yaw-deg", yaw_deg),
                        ("--offset-mm", offset_mm[0]), ("--offset-mm", offset_mm[1])):
        if not math.isfinite(value):
            raise UserError(f"{name} must be a finite number (got {value})")
    R, t = pose_looking_at_centre(layout.centre_mm(), depth_mm, roll_deg, pitch_deg, yaw_deg, offset_mm)
    return render_scene(layout, camera, R, t, options, seed)

"""One study frame: render a candidate at a pose, detect it, estimate the pose.

CALTag candidates go through the scene renderer
(:func:`workbench.simulate.scene.render_scene`), the CALTag detector and the
pose core (:func:`workbench.pose.image.pose_from_image`, corner pose, no
whole-marker refinement, to keep the study fast). The references are painted
by :func:`render_texture` — the same ray model (exactly undistorted rays
meeting the board plane, supersampled), the same background, lighting and
sensor model (blur, noise, JPEG) with the same options and seed — and read by
``cv2.aruco``'s own detectors, then the same pose core
(:func:`workbench.pose.estimate.estimate_pose`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from workbench.camera import CameraModel
from workbench.pose.angles import pose_looking_at_centre
from workbench.pose.estimate import estimate_pose
from workbench.pose.image import pose_from_image
from workbench.simulate import sensor
from workbench.simulate.occlusion import Occluder
from workbench.simulate.options import SceneOptions
from workbench.simulate.rays import normalized_rays, rays_to_board
from workbench.simulate.scene import render_scene
from workbench.study.candidates import (StudyCandidate, _apriltag_dictionary, charuco_board, reference_points_mm,
                                        texture)


@dataclass(frozen=True)
class FrameJob:
    """One frame to simulate; ``occluded``: a disc hides the top-right corner of the marker."""

    candidate: StudyCandidate
    camera: CameraModel
    options: SceneOptions
    depth_mm: float
    pitch_deg: float
    occluded: bool
    seed: int
    test: str  # "range" or "occlusion"


def corner_occluder(candidate: StudyCandidate) -> Occluder:
    """The occlusion test: a disc of radius 0.2 x size over the marker's top-right corner."""
    x0, y0, x1, y1 = candidate.extent_mm()
    return Occluder.disc((x1, y1), 0.2 * candidate.size_mm, frame="board", colour=0.3)


def render_texture(candidate: StudyCandidate, camera: CameraModel, R, t, options: SceneOptions, seed: int) -> np.ndarray:
    """A uint8 image of a reference marker (texture on a white sheet) under ``X_cam = R X + t``."""
    rng = np.random.default_rng(seed)
    w, h = camera.width, camera.height
    img = sensor.clutter_image(rng, w, h) if options.clutter else np.full((h, w), options.background, np.float32)
    tex = texture(candidate.kind, candidate.size_mm)
    size = candidate.size_mm
    margin = size / (10 if candidate.kind == "charuco" else 8) if options.sheet_margin_mm is None \
        else options.sheet_margin_mm
    sheet = np.array([[-margin, -margin], [size + margin, -margin], [size + margin, size + margin],
                      [-margin, size + margin]])
    cam_z = (np.asarray(R) @ np.column_stack([sheet, np.zeros(4)]).T).T[:, 2] + np.asarray(t)[2]
    if np.all(cam_z > 0):
        px = camera.project(np.column_stack([sheet, np.zeros(4)]), R, t)
        xa, ya = np.floor(px.min(axis=0)).astype(int) - 2
        xb, yb = np.ceil(px.max(axis=0)).astype(int) + 3
        xa, ya, xb, yb = max(xa, 0), max(ya, 0), min(xb, w), min(yb, h)
        if xb > xa and yb > ya:
            n = int(options.supersample)
            offs = (np.arange(n) + 0.5) / n - 0.5
            xs = (np.arange(xa, xb)[:, None] + offs).ravel()
            ys = (np.arange(ya, yb)[:, None] + offs).ravel()
            X, Y = np.meshgrid(xs, ys)
            xn, yn = normalized_rays(camera, X, Y)
            bx, by, front = rays_to_board(np.asarray(R, float), np.asarray(t, float), xn, yn)
            on_sheet = front & (bx >= -margin) & (bx <= size + margin) & (by >= -margin) & (by <= size + margin)
            inside = on_sheet & (bx >= 0) & (bx < size) & (by >= 0) & (by < size)
            N = tex.shape[0]
            col = np.clip((bx / size * N).astype(int), 0, N - 1)
            row = np.clip(((size - by) / size * N).astype(int), 0, N - 1)
            ink = np.where(inside, tex[row, col], 1.0)
            value = options.paper_black + (options.paper_white - options.paper_black) * ink
            for occ in options.occluders:
                if occ.frame == "board":
                    value = np.where(on_sheet & occ.contains(bx, by), occ.colour, value)
            box = img[ya:yb, xa:xb]
            samples = np.where(on_sheet, value, np.repeat(np.repeat(box, n, 0), n, 1))
            img[ya:yb, xa:xb] = samples.reshape(yb - ya, n, xb - xa, n).mean(axis=(1, 3))
    if options.lighting > 0:
        img *= sensor.lighting_field(rng, w, h, options.lighting)
    return sensor.apply_sensor(img, rng, options)


def _detect_reference(candidate: StudyCandidate, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(board_mm (N, 2), image_px (N, 2))`` found by OpenCV's detector (empty when none)."""
    empty = (np.zeros((0, 2)), np.zeros((0, 2)))
    if candidate.kind == "apriltag":
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        corners, ids, _ = cv2.aruco.ArucoDetector(_apriltag_dictionary(), params).detectMarkers(image)
        if ids is None or 0 not in ids.ravel():
            return empty
        k = int(np.flatnonzero(ids.ravel() == 0)[0])
        return reference_points_mm("apriltag", candidate.size_mm), corners[k].reshape(4, 2).astype(float)
    detector = cv2.aruco.CharucoDetector(charuco_board(candidate.size_mm))
    ch_corners, ch_ids, _, _ = detector.detectBoard(image)
    if ch_ids is None or len(ch_ids) < 4:
        return empty
    board = reference_points_mm("charuco", candidate.size_mm)
    return board[ch_ids.ravel().astype(int)], ch_corners.reshape(-1, 2).astype(float)


def run_frame(job: FrameJob) -> dict:
    """Simulate one frame; a row in the ``results.csv`` schema plus ``candidate`` and ``test``."""
    c = job.candidate
    R, t = pose_looking_at_centre(c.centre_mm(), job.depth_mm, 0.0, job.pitch_deg, 0.0)
    options = job.options.with_(occluders=(corner_occluder(c),)) if job.occluded else job.options
    row = {"candidate": c.name, "test": job.test, "config": f"d{job.depth_mm:.0f}_p{job.pitch_deg:g}",
           "true_depth_mm": job.depth_mm, "true_pitch_deg": job.pitch_deg, "true_roll_deg": 0.0,
           "true_yaw_deg": 0.0, "true_x_mm": 0.0, "true_y_mm": 0.0}
    if c.kind == "caltag":
        layout = c.layout()
        image = render_scene(layout, job.camera, R, t, options, job.seed).image
        result = pose_from_image(image, layout, job.camera, refine="off")
        pose, n_ids = result.pose, result.n_ids
    else:
        image = render_texture(c, job.camera, R, t, options, job.seed)
        board, img_px = _detect_reference(c, image)
        n_ids = int(len(board) > 0)
        if len(board) < 4:
            row.update(ok=0, n_points=len(board), error="marker not found")
            return row
        pose = estimate_pose(board, img_px, job.camera, centre_mm=c.centre_mm())
    if not pose.ok:
        row.update(ok=0, n_points=pose.n_points, n_ids=n_ids, error=pose.error or "no pose")
        return row
    row.update(ok=1, n_points=pose.n_points, n_ids=n_ids, rms_px=pose.rms_px, ambiguous=int(pose.ambiguous),
               roll_deg=pose.roll_deg, pitch_deg=pose.pitch_deg, yaw_deg=pose.yaw_deg, depth_mm=pose.depth_mm,
               x_mm=pose.centre_cam_mm[0], y_mm=pose.centre_cam_mm[1],
               **{f"sigma_{k}": pose.sigma.get(k, np.nan) for k in ("roll_deg", "pitch_deg", "yaw_deg",
                                                                     "x_mm", "y_mm", "depth_mm")})
    return row

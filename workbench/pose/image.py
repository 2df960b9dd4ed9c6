"""Pose from one image: CALTag detection, corner pose, optional whole-marker refinement.

Used by the run loop (one call per frame, in a worker) and by ``workbench pose``.
The whole-marker step is :func:`workbench.pose.marker_refine.refine_pose_to_image`
(``image, layout, camera, R, t -> (R, t, info)``) unless ``refine = "off"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from workbench.camera import CameraModel
from workbench.caltag.detect import MIRRORED_FIX, Detection, detect
from workbench.caltag.detect import unmirror as unmirror_image
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.imageio import grey8, read_image
from workbench.parallel import imap_ordered
from workbench.pose import marker_refine
from workbench.pose.estimate import (PoseEstimate, estimate_joint_pose, estimate_pose, failed_pose,
                                     pose_from_rt, set_sigma_term)
from workbench.pose.angles import R_FACING_CAMERA
from workbench.pose.printed import PrintModel, print_model
from workbench.pose.small_squares import add_small_square_allowance, square_px

REFINE_MODES = ("auto", "on", "off")


@dataclass
class ImagePose:
    """Pose of one image plus what the detector found (rows, cols, image_px of the points used);
    ``small_square_sigma``: the relative depth allowance of an unrefined pose on squares under
    13 px (:mod:`workbench.pose.small_squares`; 0 when none was added)."""

    pose: PoseEstimate
    n_ids: int = 0
    refined: bool = False
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    small_square_sigma: float = 0.0


def whole_marker_refiner(mode: str = "auto"):
    """``refine_pose_to_image`` of :mod:`workbench.pose.marker_refine`, or None for "off".

    ``mode``: "off", "auto" or "on" ("auto" and "on" both refine); UserError for any other.
    """
    if mode not in REFINE_MODES:
        raise UserError(f"refine must be one of {', '.join(REFINE_MODES)} (got {mode!r})")
    return None if mode == "off" else marker_refine.refine_pose_to_image


def refine_outcome(info) -> tuple[bool, np.ndarray | None]:
    """``(converged, cov6 or None)`` from a refiner's :class:`~workbench.pose.marker_refine.RefineInfo`;
    a covariance that is not a finite 6 x 6 matrix counts as none."""
    ok, cov = info.converged, info.covariance
    if cov is not None:
        cov = np.asarray(cov, float)
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            cov = None
    return bool(ok), cov


def honest_sigma(corner: dict, refined: dict | None) -> dict:
    """Sigmas of a refined pose: per quantity the larger of the corner and refiner sigma.

    The refiner's pixel-level covariance knows only the image noise, not the model error
    (pattern, blur, photometry) nor the detector's systematic corner error; on the paper-2021
    benchmark it understates the error about tenfold, while the corner covariance (scaled by
    the observed corner residuals) holds 94 % of the refined errors within 3 sigma.
    """
    if refined is None:
        return dict(corner)
    return {k: float(np.fmax(corner.get(k, np.nan), refined.get(k, np.nan))) for k in corner}


def _refined_pose(pose: PoseEstimate, refiner_out, board, img, camera: CameraModel, R_ref,
                  centre, printed: PrintModel) -> PoseEstimate | None:
    """The :class:`PoseEstimate` of a refiner's ``(R, t, info)``, keeping ``pose``'s ambiguity;
    its corners term is :func:`honest_sigma` of the corner and refiner sigmas, its camera and
    print terms are those of the refined pose. None when the refinement did not converge."""
    R2, t2, info = refiner_out
    ok, cov6 = refine_outcome(info)
    if not (ok and np.all(np.isfinite(R2)) and np.all(np.isfinite(t2))):
        return None
    better = pose_from_rt(R2, t2, board, img, camera, R_ref=R_ref, centre_mm=centre, cov6=cov6, printed=printed)
    better.ambiguous, better.alt_rms_px = pose.ambiguous, pose.alt_rms_px
    set_sigma_term(better, "corners", honest_sigma(pose.sigma_terms["corners"],
                                                   better.sigma_terms["corners"] if cov6 is not None else None))
    return better


def pose_from_image(image: np.ndarray, layout: Layout, camera: CameraModel, *, robust: bool = False,
                    refine: str = "auto", R_ref=None, unmirror: bool = False,
                    detection: Detection | None = None) -> ImagePose:
    """Detect ``layout`` in ``image`` (grey, camera-sized) and estimate its pose.

    Depth and centre refer to the layout's grid centre. The board points are corrected by the
    print measurement recorded in the layout (:func:`workbench.pose.printed.print_model`),
    whose uncertainty is the print term. With a refiner available (see
    :func:`whole_marker_refiner`) the corner pose is refined against the whole marker; its
    covariance replaces the corner one when the refiner reports one. A frame without a
    marker gives ``pose.ok = False`` with the reason, not an exception. A marker seen mirrored
    (a mirroring camera) would give a wrong-handed pose: it raises :class:`UserError` naming the
    fix; ``unmirror`` flips the image left-right first (positions are then in the flipped image).
    ``detection``: the points already found in ``image`` (e.g. by
    :class:`workbench.caltag.track.Tracker`, after any unmirroring); None detects them.
    """
    if unmirror:
        image = unmirror_image(image)
    det = detection if detection is not None else detect(image, layout)
    if det.mirrored:
        raise UserError(f"the marker is seen mirrored, which gives no valid pose; {MIRRORED_FIX}")
    n_ids, n = len(det.ids), len(det.image_px)
    if not det.ok or n < 4:
        return ImagePose(failed_pose("no marker found" if not det.ok else f"only {n} points found", n), n_ids)
    rows, cols = np.asarray(det.rows, int), np.asarray(det.cols, int)
    img = np.asarray(det.image_px, float).reshape(-1, 2)
    pose, refined, small = pose_from_detection(image, det, layout, camera, robust=robust, refine=refine, R_ref=R_ref)
    return ImagePose(pose, n_ids, refined, rows, cols, img, small)


def pose_from_detection(image: np.ndarray, det: Detection, layout: Layout, camera: CameraModel, *,
                        robust: bool = False, refine: str = "auto", R_ref=None) -> tuple[PoseEstimate, bool, float]:
    """The pose of one found marker ``det`` in ``image``: the corner pose (print-corrected board
    points), refined against the whole marker unless ``refine`` is "off" (or no refiner), and, when
    it was not refined, the small-square depth allowance (:mod:`workbench.pose.small_squares`).
    Returns ``(pose, refined, small_square_sigma)``. The one-marker pose and each rig marker's pose."""
    rows, cols = np.asarray(det.rows, int), np.asarray(det.cols, int)
    printed = print_model(layout)
    board = printed.board_points(layout.point_mm(rows, cols))
    img = np.asarray(det.image_px, float).reshape(-1, 2)
    centre = layout.centre_mm()
    pose = estimate_pose(board, img, camera, robust=robust, R_ref=R_ref, centre_mm=centre, printed=printed)
    fn = whole_marker_refiner(refine)
    if pose.ok and fn is not None:
        better = _refined_pose(pose, fn(image, layout, camera, pose.R, pose.t_mm), board, img, camera,
                               R_ref, centre, printed)
        if better is not None:
            return better, True, 0.0
    small = 0.0
    if pose.ok:   # the saddle fits' bias on small squares (the refinement has none)
        small = add_small_square_allowance(pose, square_px(rows, cols, img), np.array([*centre, 0.0]),
                                           R_FACING_CAMERA if R_ref is None else np.asarray(R_ref, float))
    return pose, False, small


def _check_size(path, image: np.ndarray, camera: CameraModel) -> None:
    h, w = image.shape[:2]
    if (w, h) != camera.size:
        raise UserError(f"{path}: image is {w} x {h} px but the camera is {camera.width} x {camera.height}; "
                        "pass the camera file calibrated for it")


@dataclass(frozen=True)
class PoseFileJob:
    """One image file for :func:`pose_file` (picklable for worker processes)."""

    path: str
    layout: Layout
    camera: CameraModel
    robust: bool = False
    refine: str = "auto"
    unmirror: bool = False


@dataclass
class PoseFileResult:
    """``result`` the pose (None when the file failed); ``error`` the one-line reason;
    ``readable`` whether the file could be used at all: read as an image of the camera's size
    (False is bad input, exit 2 when no file is usable; True with no pose is a finding)."""

    path: str
    result: ImagePose | None
    error: str | None = None
    readable: bool = True


def pose_file(job: PoseFileJob) -> PoseFileResult:
    """Pose of one image file; bad files give ``result=None`` and the error instead of raising."""
    try:
        image = grey8(read_image(job.path))
        _check_size(job.path, image, job.camera)
    except UserError as exc:
        return PoseFileResult(job.path, None, str(exc), readable=False)
    try:
        pose = pose_from_image(image, job.layout, job.camera, robust=job.robust, refine=job.refine,
                               unmirror=job.unmirror)
    except UserError as exc:
        return PoseFileResult(job.path, None, str(exc))
    return PoseFileResult(job.path, pose)


def pose_files(paths, layout: Layout, camera: CameraModel, *, robust: bool = False, refine: str = "auto",
               workers: int | None = None, progress=None, unmirror: bool = False):
    """Yield :func:`pose_file` of each path in order, on ``workers`` processes (default: every core),
    reporting ``progress(done, total)``."""
    whole_marker_refiner(refine)  # a bad mode is one UserError, not one per image
    jobs = [PoseFileJob(str(p), layout, camera, robust, refine, unmirror) for p in paths]
    yield from imap_ordered(pose_file, jobs, workers=workers, progress=progress)


def joint_marker_refiner(mode: str = "auto"):
    """``refine_poses_jointly(images, layout, camera, R, t)`` of the whole-marker module, or None
    for "off" (modes as :func:`whole_marker_refiner`)."""
    return None if whole_marker_refiner(mode) is None else marker_refine.refine_poses_jointly


def joint_pose_from_images(images, views, layout: Layout, camera: CameraModel, *, robust: bool = False,
                           refine: str = "auto", R_ref=None, start=None,
                           fine_only: bool = False) -> tuple[PoseEstimate, bool]:
    """One pose of a static configuration from its frames: the corner joint estimate
    (Eq. 3 summed over ``views`` = [(board_mm, image_px)]) refined against the whole marker in
    all ``images`` together when available. Returns ``(pose, refined)``; sigmas as
    :func:`honest_sigma`. ``views`` hold the nominal board points (as points.csv); the layout's
    print measurement corrects them here.

    ``start`` = ``(R, t_mm)`` starts the refinement there instead of at the corner joint pose;
    with ``fine_only`` only the refiner's unblurred stages run (for a start that is already a
    whole-marker refined pose, e.g. the mean of the frames' own refined poses: the coarse stages
    only widen the basin of convergence).
    """
    centre = layout.centre_mm()
    printed = print_model(layout)
    views = [(printed.board_points(b), i) for b, i in views]
    pose = estimate_joint_pose(views, camera, robust=robust, R_ref=R_ref, centre_mm=centre, printed=printed)
    fn = joint_marker_refiner(refine)
    if not pose.ok or fn is None or not len(images):
        return pose, False
    board = np.vstack([b for b, _ in views])
    img = np.vstack([i for _, i in views])
    R0, t0 = (pose.R, pose.t_mm) if start is None else start
    options = None
    if fine_only:
        full = marker_refine.RefineOptions()
        stages = [(s, n) for s, n in zip(full.schedule_px, full.iterations) if s <= 0]
        options = replace(full, schedule_px=tuple(s for s, _ in stages), iterations=tuple(n for _, n in stages))
    better = _refined_pose(pose, fn(list(images), layout, camera, R0, t0, options=options), board, img, camera,
                           R_ref, centre, printed)
    return (pose, False) if better is None else (better, True)

"""One image of a rig: every marker found in one search, each marker's own pose, then the
kinematic fit of the whole chain (joint angles with sigmas, the tip).

Used by the rig run loop (one call per frame, in a worker) and by ``workbench pose --rig``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.camera import CameraModel
from workbench.caltag.detect import Detection, DetectOptions
from workbench.caltag.multi import detect_markers
from workbench.caltag.track import MarkerTracker
from workbench.pose.estimate import PoseEstimate, failed_pose
from workbench.pose.image import _check_size, pose_from_detection, whole_marker_refiner
from workbench.pose.printed import print_model
from workbench.rig.chain import MIN_MARKER_POINTS, ChainFit, MarkerPoints, fit_frame, uncertain_parameters
from workbench.rig.model import Rig
from workbench.rig.transforms import transform


@dataclass
class MarkerResult:
    """One rig marker in one frame: what the detector found and the marker's own pose
    (board -> camera, angles relative to the board facing the camera)."""

    name: str
    link: str
    pose: PoseEstimate
    n_ids: int = 0
    refined: bool = False
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    small_square_sigma: float = 0.0  # relative depth allowance of an unrefined pose (pose.small_squares)
    tracked: bool = False  # its points followed from the frame before (caltag.track), not detected


@dataclass
class RigFrame:
    """A frame of a rig: per marker its result (rig order), the chain fit, and per joint its
    angle (deg) and 1-sigma (deg), NaN for a gap with the reason in ``gaps``."""

    markers: list[MarkerResult]
    fit: ChainFit
    angles_deg: dict[str, float]
    sigma_deg: dict[str, float]
    gaps: dict[str, str]

    @property
    def tip_mm(self) -> np.ndarray:
        return self.fit.tip_mm

    @property
    def sigma_tip_mm(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.fit.cov_tip), 0, None))


def marker_pose(image, det: Detection, layout, camera: CameraModel, *, robust: bool = False,
                refine: str = "off") -> tuple[PoseEstimate, bool, float]:
    """The marker's own pose from its detection, as the one-marker pose
    (:func:`workbench.pose.image.pose_from_detection`: corner pose, the whole-marker refinement
    unless ``refine`` is "off", the small-square depth allowance when not refined);
    ``(pose, refined, small_square_sigma)``."""
    if not det.ok:
        return failed_pose("not found"), False, 0.0
    return pose_from_detection(image, det, layout, camera, robust=robust, refine=refine)


def rig_detect_options(shape: tuple[int, ...]) -> DetectOptions:
    """The detector settings of a rig frame of ``shape``: the quad search runs at the frame's own
    resolution (scales 2 and 1). The one-marker default searches frames over 1.5x 1280 px at the
    range of a 1280-px frame (:func:`workbench.caltag.detect.search_scales`); a rig's markers are
    small parts of a wide view - the twin's 45.6 mm squares are ~13 px at 8 m on a 5 MP camera,
    ~7 px at the halved finest scale, below what the quad search finds."""
    return DetectOptions(reference_px=max(shape[:2]))


def rig_tracker(rig: Rig, shape: tuple[int, ...]) -> MarkerTracker:
    """A frame-to-frame tracker of the rig's markers (:class:`workbench.caltag.track.MarkerTracker`)
    for frames of ``shape``, detecting with :func:`rig_detect_options`."""
    return MarkerTracker(rig.layouts, detect_options=rig_detect_options(shape))


def rig_markers(image: np.ndarray, rig: Rig, camera: CameraModel, *, robust: bool = False, refine: str = "off",
                detect_options: DetectOptions | None = None,
                tracker: MarkerTracker | None = None) -> list[MarkerResult]:
    """Every rig marker in one image with its own pose, in rig order: from one search (the
    detector settings default to :func:`rig_detect_options`), or, with ``tracker`` (a video's
    frames in order, :func:`rig_tracker`), followed from the frame before where the track holds
    (``MarkerResult.tracked``) and the others found by one search."""
    image = np.asarray(image)
    if tracker is not None:
        found = tracker.update(image)
        dets, tracked = [f.detection for f in found], [f.tracked for f in found]
    else:
        dets = detect_markers(image, rig.layouts, detect_options or rig_detect_options(image.shape))
        tracked = [False] * len(dets)
    return marker_results(image, rig, camera, dets, tracked, robust=robust, refine=refine)


def marker_results(image: np.ndarray, rig: Rig, camera: CameraModel, dets: list[Detection], tracked: list[bool],
                   *, robust: bool = False, refine: str = "off") -> list[MarkerResult]:
    """Each rig marker's result from its detection in ``image`` (rig order; ``tracked``: whether
    its points were followed from the frame before) with its own pose (:func:`marker_pose`)."""
    results = []
    for m, det, followed in zip(rig.markers, dets, tracked):
        pose, refined, small = marker_pose(image, det, m.layout, camera, robust=robust, refine=refine)
        results.append(MarkerResult(m.name, m.link, pose, len(det.ids), refined, np.asarray(det.rows, int),
                                    np.asarray(det.cols, int), np.asarray(det.image_px, float).reshape(-1, 2),
                                    small, bool(followed and det.ok)))
    return results


def rig_frame(image: np.ndarray, rig: Rig, camera: CameraModel, *, robust: bool = False, refine: str = "off",
              detect_options: DetectOptions | None = None, tracker: MarkerTracker | None = None) -> RigFrame:
    """Everything about one image of ``rig`` (grey, of the camera's size); a frame without
    markers gives gaps with reasons, not an exception. ``tracker``: as :func:`rig_markers`."""
    results = rig_markers(image, rig, camera, robust=robust, refine=refine, detect_options=detect_options,
                          tracker=tracker)
    return frame_from_markers(rig, results, camera)


def observations(rig: Rig, results: list[MarkerResult]) -> list[MarkerPoints]:
    """The chain fit's input: the points and own pose of every marker seen well enough."""
    out = []
    for m, res in zip(rig.markers, results):
        if res.pose.ok and len(res.rows) >= MIN_MARKER_POINTS:
            board_xy = print_model(m.layout).board_points(m.layout.point_mm(res.rows, res.cols))
            board = np.column_stack([board_xy[:, :2], np.zeros(len(res.rows))])
            out.append(MarkerPoints(m.name, board, res.image_px, transform(res.pose.R, res.pose.t_mm)))
    return out


def frame_from_markers(rig: Rig, results: list[MarkerResult], camera: CameraModel) -> RigFrame:
    """The chain fit and joint angles of a frame from its markers' results."""
    params, cov = uncertain_parameters(rig)
    fit = fit_frame(rig, observations(rig, results), camera, params, cov)
    return RigFrame(results, fit, *_joint_values(rig, fit, results))


def _joint_values(rig: Rig, fit: ChainFit, results: list[MarkerResult]):
    seen = {r.link for r in results if r.pose.ok and len(r.rows) >= MIN_MARKER_POINTS}
    if rig.camera is not None:
        seen.add(rig.camera.link)  # the camera is fixed on it: always "seen"
    angles, sigmas, gaps = {}, {}, {}
    for j in rig.joints:
        if fit.ok and j.name in fit.angles_rad:
            angles[j.name] = math.degrees(fit.angles_rad[j.name])
            sigmas[j.name] = fit.sigma_deg(j.name)
            continue
        angles[j.name] = sigmas[j.name] = math.nan
        unseen = [link for link in (j.parent, j.child) if link not in seen]
        gaps[j.name] = (f"no marker seen on link {', '.join(unseen)}" if unseen else fit.error or "not fitted")
    return angles, sigmas, gaps


# ---- image files ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RigImageJob:
    """One image file for :func:`rig_image` (picklable)."""

    path: str
    rig: Rig
    camera: CameraModel
    robust: bool = False
    refine: str = "off"


@dataclass
class RigImageResult:
    """``frame`` (None when the file failed) or the one-line ``error``; ``readable``: whether
    the file could be read as an image at all."""

    path: str
    frame: RigFrame | None
    error: str | None = None
    readable: bool = True


def rig_image(job: RigImageJob) -> RigImageResult:
    """The :class:`RigFrame` of one image file; bad files give the error instead of raising
    (the checks of :func:`workbench.pose.image.pose_file`)."""
    from workbench.errors import UserError
    from workbench.imageio import grey8, read_image

    try:
        image = grey8(read_image(job.path))
        _check_size(job.path, image, job.camera)  # another camera's file: bad input, as in pose_file
    except UserError as exc:
        return RigImageResult(job.path, None, str(exc), readable=False)
    return RigImageResult(job.path, rig_frame(image, job.rig, job.camera, robust=job.robust, refine=job.refine))


def rig_images(paths, rig: Rig, camera: CameraModel, *, robust: bool = False, refine: str = "off",
               workers: int | None = None, progress=None):
    """Yield :func:`rig_image` of each path in order, on ``workers`` processes (default: every
    core), reporting ``progress(done, total)``."""
    from workbench.parallel import imap_ordered

    whole_marker_refiner(refine)
    jobs = [RigImageJob(str(p), rig, camera, robust, refine) for p in paths]
    yield from imap_ordered(rig_image, jobs, workers=workers, progress=progress)


def frame_dict(frame: RigFrame, rig: Rig, camera: CameraModel) -> dict:
    """JSON-ready content of a frame: joints (angle, sigma, gap), tip, every marker's own pose
    and the relative pose of the first markers on the two links of every joint."""
    from workbench.rig.relative import camera_sensitivity, relative_pose

    joints = {j.name: {"angle_deg": frame.angles_deg[j.name], "sigma_deg": frame.sigma_deg[j.name],
                       "gap": frame.gaps.get(j.name)} for j in rig.joints}
    markers = {}
    for m in frame.markers:
        d = m.pose.to_dict()
        d.update(link=m.link, n_ids=m.n_ids, refined=m.refined, small_square_sigma=m.small_square_sigma)
        markers[m.name] = d
    by_link = {}
    for rm, res in zip(rig.markers, frame.markers):
        if res.pose.ok and rm.link not in by_link:
            board = print_model(rm.layout).board_points(rm.layout.point_mm(res.rows, res.cols))
            by_link[rm.link] = (res, camera_sensitivity(res.pose, board, res.image_px, camera))
    relative = []
    for j in rig.joints:
        if j.parent in by_link and j.child in by_link:
            (a, sa), (b, sb) = by_link[j.parent], by_link[j.child]
            rel = relative_pose(a.pose, b.pose, camera, sa, sb)
            relative.append({"joint": j.name, "from": a.name, "to": b.name, **rel.to_dict()})
    return {"ok": bool(frame.fit.ok), "error": frame.fit.error or None, "joints": joints,
            "tip_mm": frame.tip_mm.tolist(), "sigma_tip_mm": frame.sigma_tip_mm.tolist(),
            "rms_px": frame.fit.rms_px, "markers": markers, "relative": relative}

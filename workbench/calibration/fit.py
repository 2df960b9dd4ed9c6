"""One Zhang calibration (``cv2.calibrateCameraExtended``) and the outlier rule.

Units: pixels (OpenCV convention, (0, 0) = centre of the top-left pixel) and
target-frame millimetres; poses ``X_cam = R X_target + t`` as Rodrigues
vectors (rad) and translations (mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from workbench.camera import DIST_NAMES, FISHEYE_DIST_NAMES, CameraModel
from workbench.errors import UserError
from workbench.stats import robust_sigma

MIN_VIEWS = 3
MIN_POINTS_PER_VIEW = 6
# Outlier rule: a view is dropped when its RMS exceeds OUTLIER_FACTOR x the median
# AND median + OUTLIER_MADS x 1.4826 x MAD (a robust 4-sigma), AND OUTLIER_FLOOR_PX
# (so that a set of uniformly excellent views loses nothing).
OUTLIER_FACTOR = 3.0
OUTLIER_MADS = 4.0
OUTLIER_FLOOR_PX = 0.3
MAX_OUTLIER_ROUNDS = 3


@dataclass(frozen=True)
class View:
    """One image's observations: ``image_px (N, 2)``, ``object_mm (N, 3)`` target
    frame, ``ids (N,)`` point numbers stable across views; ``name`` is the file."""

    name: str
    image_px: np.ndarray
    object_mm: np.ndarray
    ids: Any = field(default=None, repr=False)  # None: 0..N-1; stored as an int array

    def __post_init__(self):
        object.__setattr__(self, "image_px", np.asarray(self.image_px, float).reshape(-1, 2))
        object.__setattr__(self, "object_mm", np.asarray(self.object_mm, float).reshape(-1, 3))
        ids = np.arange(len(self.image_px)) if self.ids is None else np.asarray(self.ids, int).ravel()
        object.__setattr__(self, "ids", ids)


@dataclass(frozen=True)
class CalibrationOptions:
    """Model choices. ``model``: ``pinhole`` (OpenCV's, k1 k2 p1 p2 k3) or ``fisheye``
    (Kannala-Brandt, k1 k2 k3 k4, ``cv2.fisheye``). ``rational`` adds k4 k5 k6 (pinhole);
    ``fix_principal_point`` holds
    (cx, cy) at the image centre ((w-1)/2, (h-1)/2) or at ``guess``'s;
    ``guess`` seeds the optimiser (its image size must match);
    ``working_distance_mm`` is where projection uncertainty is evaluated;
    ``grid_cells`` = (columns, rows) of the coverage grid."""

    rational: bool = False
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    zero_tangent: bool = False
    fix_k3: bool = False
    guess: CameraModel | None = None
    drop_outliers: bool = True
    working_distance_mm: float = 5000.0
    grid_cells: tuple[int, int] = (8, 6)
    model: str = "pinhole"

    def __post_init__(self):
        if self.model not in ("pinhole", "fisheye"):
            raise UserError(f"--model must be pinhole or fisheye (got {self.model!r})")
        if self.model == "fisheye" and (self.rational or self.zero_tangent or self.fix_aspect_ratio):
            raise UserError("--rational, --zero-tangent and --fix-aspect-ratio are pinhole options "
                            "(cv2.fisheye fits fx, fy, cx, cy, k1-k4)")
        if not (np.isfinite(self.working_distance_mm) and self.working_distance_mm > 0):
            raise UserError(f"--working-distance-mm must be a positive number of mm (got {self.working_distance_mm})")
        if self.guess is not None and self.guess.model != self.model:
            raise UserError(f"the guess camera is {self.guess.model} but --model is {self.model}; give a guess of "
                            "the same lens model")

    @property
    def is_fisheye(self) -> bool:
        return self.model == "fisheye"

    @property
    def n_dist(self) -> int:
        return 4 if self.is_fisheye else (8 if self.rational else 5)

    def dist_names(self) -> tuple[str, ...]:
        return FISHEYE_DIST_NAMES if self.is_fisheye else DIST_NAMES[:self.n_dist]

    def flags(self) -> int:
        """OpenCV calibration flags for these options (``cv2.fisheye`` flags for a fisheye)."""
        if self.is_fisheye:
            return self._fisheye_flags()
        f = 0
        f |= cv2.CALIB_RATIONAL_MODEL if self.rational else 0
        f |= cv2.CALIB_FIX_ASPECT_RATIO if self.fix_aspect_ratio else 0
        f |= cv2.CALIB_FIX_PRINCIPAL_POINT if self.fix_principal_point else 0
        f |= cv2.CALIB_ZERO_TANGENT_DIST if self.zero_tangent else 0
        f |= cv2.CALIB_FIX_K3 if self.fix_k3 else 0
        f |= cv2.CALIB_USE_INTRINSIC_GUESS if self.guess is not None else 0
        return f

    def _fisheye_flags(self) -> int:
        fe = cv2.fisheye
        f = fe.CALIB_RECOMPUTE_EXTRINSIC | fe.CALIB_FIX_SKEW
        f |= fe.CALIB_FIX_PRINCIPAL_POINT if self.fix_principal_point else 0
        f |= fe.CALIB_FIX_K3 if self.fix_k3 else 0
        f |= fe.CALIB_USE_INTRINSIC_GUESS if self.guess is not None else 0
        return f

    def free_names(self) -> list[str]:
        """Names of the parameters the optimiser moves (``f`` = fy with fx = a * fy)."""
        names = ["f"] if self.fix_aspect_ratio else ["fx", "fy"]
        names += [] if self.fix_principal_point else ["cx", "cy"]
        if self.is_fisheye:
            return names + ["k1", "k2"] + ([] if self.fix_k3 else ["k3"]) + ["k4"]
        names += ["k1", "k2"] + ([] if self.zero_tangent else ["p1", "p2"])
        names += [] if self.fix_k3 else ["k3"]
        return names + (["k4", "k5", "k6"] if self.rational else [])


@dataclass(frozen=True)
class Fit:
    """The outcome of one calibration (``cv2.calibrateCamera`` or ``cv2.fisheye.calibrate``) over ``views``."""

    views: list[View]
    rms_px: float
    K: np.ndarray
    dist: np.ndarray
    rvecs: np.ndarray  # (V, 3) rad
    tvecs: np.ndarray  # (V, 3) mm
    per_view_rms_px: np.ndarray
    model: str = "pinhole"
    size: tuple[int, int] = (1, 1)  # image (width, height) px

    @property
    def camera(self) -> CameraModel:
        """The fitted intrinsics as a bare :class:`CameraModel` (the one projection)."""
        return CameraModel(int(self.size[0]), int(self.size[1]), self.K, self.dist, model=self.model)


def _initial(size: tuple[int, int], options: CalibrationOptions) -> tuple[np.ndarray, np.ndarray]:
    w, h = size
    dist = np.zeros(options.n_dist)
    if options.guess is None:
        f = float(max(w, h))  # only the ratio fx/fy = 1 is used without a guess
        return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]), dist
    g = options.guess
    if (g.width, g.height) != (w, h):
        raise UserError(f"guess camera is {g.width}x{g.height} px but the images are {w}x{h}; "
                        "give a guess calibrated at the same resolution")
    n = min(dist.size, g.dist.size)
    dist[:n] = g.dist[:n]
    return g.K.copy(), dist


def fit_views(views: list[View], size: tuple[int, int], options: CalibrationOptions) -> Fit:
    """Calibrate once over ``views`` (image ``size`` = (width, height) px)."""
    if options.is_fisheye:
        return _fit_fisheye(views, size, options)
    K0, d0 = _initial(size, options)
    obj, img = _arrays(views)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:  # calibrateCamera, not ...Extended: its sigmas cost O(views^3); ours come from the Schur complement
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(int(s) for s in size), K0, d0,
                                                         flags=options.flags(), criteria=criteria)
    except cv2.error as exc:
        raise UserError(f"calibration failed on {len(views)} views ({exc.err}); check that the "
                        "target spec matches the printed target and that views are varied") from None
    dist = np.asarray(dist, float).ravel()[:options.n_dist]
    return _finish(views, size, np.asarray(K, float), dist, rvecs, tvecs, "pinhole")


def _arrays(views: list[View]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return ([v.object_mm.astype(np.float32) for v in views], [v.image_px.astype(np.float32) for v in views])


def opencv_std(views: list[View], size: tuple[int, int], options: CalibrationOptions) -> np.ndarray:
    """OpenCV's own ``stdDeviationsIntrinsics`` (``calibrateCameraExtended``), for checks."""
    K0, d0 = _initial(size, options)
    obj, img = _arrays(views)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    out = cv2.calibrateCameraExtended(obj, img, tuple(int(s) for s in size), K0, d0, flags=options.flags(),
                                      criteria=criteria)
    return np.asarray(out[5], float).ravel()


def _finish(views, size, K, dist, rvecs, tvecs, model: str) -> Fit:
    """The :class:`Fit` with per-view and overall RMS from the camera model."""
    rvecs = np.asarray(rvecs, float).reshape(-1, 3)
    tvecs = np.asarray(tvecs, float).reshape(-1, 3)
    cam = CameraModel(int(size[0]), int(size[1]), K, dist, model=model)
    sq = np.array([np.sum((cam.project(v.object_mm, cv2.Rodrigues(r)[0], t) - v.image_px) ** 2)
                   for v, r, t in zip(views, rvecs, tvecs)])
    counts = np.array([len(v.image_px) for v in views])
    return Fit(list(views), float(np.sqrt(sq.sum() / counts.sum())), K, dist, rvecs, tvecs,
               np.sqrt(sq / counts), model, (int(size[0]), int(size[1])))


def _fit_fisheye(views: list[View], size: tuple[int, int], options: CalibrationOptions) -> Fit:
    """``cv2.fisheye.calibrate`` (Kannala-Brandt); per-view RMS from the camera model."""
    K0, d0 = _initial(size, options)
    if options.guess is None:  # equidistant start covering the image diagonal with ~180 degrees
        f = float(np.hypot(*size)) / np.pi
        K0[0, 0] = K0[1, 1] = f
    obj = [v.object_mm.reshape(-1, 1, 3).astype(np.float64) for v in views]
    img = [v.image_px.reshape(-1, 1, 2).astype(np.float64) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    flags = options.flags() | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
    try:
        rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(obj, img, tuple(int(s) for s in size), K0,
                                                           d0.reshape(4, 1), flags=flags, criteria=criteria)
    except cv2.error as exc:
        raise UserError(f"fisheye calibration failed on {len(views)} views ({exc.err}); add varied, tilted views "
                        "of the whole target, or check the target spec") from None
    return _finish(views, size, np.asarray(K, float), np.asarray(dist, float).ravel(), rvecs, tvecs, "fisheye")


def outlier_mask(per_view_rms_px: np.ndarray) -> np.ndarray:
    """True for views whose RMS is far above the rest (see OUTLIER_* constants)."""
    e = np.asarray(per_view_rms_px, float)
    med = float(np.median(e))
    limit = max(OUTLIER_FACTOR * med, med + OUTLIER_MADS * robust_sigma(e), OUTLIER_FLOOR_PX)
    return e > limit


def fit_dropping_outliers(views: list[View], size, options: CalibrationOptions,
                          ) -> tuple[Fit, list[tuple[str, float]]]:
    """Fit, drop outlier views, refit; repeat until none is dropped (at most
    MAX_OUTLIER_ROUNDS). Returns the final fit and ``[(view name, rms_px)]`` dropped."""
    fit = fit_views(views, size, options)
    dropped: list[tuple[str, float]] = []
    for _ in range(MAX_OUTLIER_ROUNDS if options.drop_outliers else 0):
        bad = outlier_mask(fit.per_view_rms_px)
        if not bad.any() or (~bad).sum() < MIN_VIEWS:
            break
        dropped += [(v.name, float(e)) for v, e, b in zip(fit.views, fit.per_view_rms_px, bad) if b]
        fit = fit_views([v for v, b in zip(fit.views, bad) if not b], size, options)
    return fit, dropped


def full_params(K: np.ndarray, dist: np.ndarray, model: str = "pinhole") -> dict[str, float]:
    """fx fy cx cy k1 ... as a dict in OpenCV's order (of the lens ``model``)."""
    out = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    out.update(zip(FISHEYE_DIST_NAMES if model == "fisheye" else DIST_NAMES, dist))
    return {k: float(v) for k, v in out.items()}

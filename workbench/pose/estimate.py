"""Pose of a planar marker from its points: EPnP + IPPE starts, LM refinement, covariance.

Conventions: pose maps board to camera, ``X_cam = R X_board + t`` (mm); board points are
board-frame mm (``(N, 2)`` on the face, z = 0, or ``(N, 3)``); image points OpenCV pixels
((0, 0) = centre of the top-left pixel). Angles follow :mod:`workbench.pose.angles`.

Method (docs/pose.md):

1. Starts: EPnP (the paper's initial pose) and IPPE's two planar solutions.
2. Each start is refined by Levenberg–Marquardt on the re-projection error (the paper's
   Eq. 3); ``robust=True`` uses a Huber loss with scale :data:`ROBUST_SCALE_PX` instead.
3. The lowest-RMS solution is kept. The frame is ``ambiguous`` when another *distinct*
   solution (rotation differing by more than :data:`DISTINCT_DEG`) has an RMS within
   :data:`AMBIGUITY_RATIO` of the best.
4. Covariance of (rvec, t): ``s² (JᵀJ)⁻¹`` with ``s²`` the residual variance per coordinate
   (``SSR / (2N − 6)``), floored at :data:`SIGMA_FLOOR_PX`²; propagated to roll/pitch/yaw and
   to the board centre by central-difference Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from workbench.camera import CameraModel
from workbench.errors import UserError
from workbench.pose.angles import R_FACING_CAMERA, euler_from_rotation, rotation_angle_deg

#: Second solution within this RMS ratio of the best (and distinct) -> ``ambiguous``.
AMBIGUITY_RATIO = 1.2
#: Two refined solutions whose rotations differ by less than this are the same solution, deg.
DISTINCT_DEG = 1.0
#: Floor of the per-coordinate residual sigma used in the covariance, px (corner noise is never
#: known better than this; it keeps sigmas honest on near-noise-free synthetic points).
SIGMA_FLOOR_PX = 0.02
#: Huber loss scale of the robust refinement, px.
ROBUST_SCALE_PX = 0.5
MIN_POINTS = 4

SIGMA_KEYS = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm", "depth_mm")


@dataclass
class PoseEstimate:
    """One pose estimate: board -> camera, angles relative to ``R_ref``, uncertainty.

    ``sigma`` holds 1-sigma values for roll_deg, pitch_deg, yaw_deg (deg) and x_mm, y_mm,
    z_mm, depth_mm of the board centre in the camera frame (z_mm == depth_mm).
    ``cov6`` is the covariance of (rvec [rad], t [mm]).
    """

    ok: bool
    R: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    t_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    rvec: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    roll_deg: float = np.nan
    pitch_deg: float = np.nan
    yaw_deg: float = np.nan
    depth_mm: float = np.nan
    centre_cam_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    sigma: dict = field(default_factory=lambda: {k: np.nan for k in SIGMA_KEYS})
    cov6: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan), repr=False)
    rms_px: float = np.nan
    n_points: int = 0
    ambiguous: bool = False
    alt_rms_px: float = np.nan  # RMS of the best distinct other solution (NaN when none)
    error: str = ""

    def to_dict(self) -> dict:
        """Plain JSON-able dict (the `workbench pose --json` line without the image)."""
        return {"ok": bool(self.ok), "R": self.R.tolist(), "t_mm": self.t_mm.tolist(),
                "rvec": self.rvec.tolist(), "roll_deg": self.roll_deg, "pitch_deg": self.pitch_deg,
                "yaw_deg": self.yaw_deg, "depth_mm": self.depth_mm,
                "centre_cam_mm": self.centre_cam_mm.tolist(),
                "sigma": {k: float(v) for k, v in self.sigma.items()}, "rms_px": self.rms_px,
                "n_points": int(self.n_points), "ambiguous": bool(self.ambiguous),
                "error": self.error or None}


def failed_pose(reason: str, n_points: int = 0) -> PoseEstimate:
    """A ``PoseEstimate`` with ``ok = False`` and the reason."""
    return PoseEstimate(ok=False, n_points=int(n_points), error=reason)


# ---- residuals -------------------------------------------------------------------------
def _as_3d(board_mm) -> np.ndarray:
    pts = np.asarray(board_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise UserError(f"board points must be N x 2 or N x 3 mm (got shape {pts.shape})")
    return np.column_stack([pts, np.zeros(len(pts))]) if pts.shape[1] == 2 else pts


def _residuals(x, obj, img, camera):
    return (camera.project_jacobians(obj, x[:3], x[3:])[0] - img).ravel()


def _jacobian(x, obj, img, camera):
    return camera.project_jacobians(obj, x[:3], x[3:])[1]


def _refine(x0, obj, img, camera, robust: bool):
    """LM (or Huber-loss TRF) refinement of x = (rvec, t) from ``x0``."""
    if robust:
        sol = least_squares(_residuals, x0, jac=_jacobian, args=(obj, img, camera), method="trf",
                            loss="huber", f_scale=ROBUST_SCALE_PX, x_scale="jac", max_nfev=200)
    else:
        sol = least_squares(_residuals, x0, jac=_jacobian, args=(obj, img, camera), method="lm",
                            x_scale="jac", max_nfev=400)
    return sol.x


def _starts(obj, img, camera) -> list[np.ndarray]:
    """Initial (rvec, t) vectors: EPnP and both IPPE solutions (planar points only)."""
    starts = []
    o = obj.reshape(-1, 1, 3)
    i, K, dist = camera.pnp_inputs(img)
    planar = np.ptp(obj[:, 2]) < 1e-9
    methods = [cv2.SOLVEPNP_EPNP] + ([cv2.SOLVEPNP_IPPE] if planar else [cv2.SOLVEPNP_ITERATIVE])
    for method in methods:
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(o, i, K, dist, flags=method)
        except cv2.error:
            continue
        for rv, tv in zip(rvecs[:n], tvecs[:n]):
            x = np.concatenate([np.ravel(rv), np.ravel(tv)]).astype(float)
            if np.all(np.isfinite(x)) and x[5] > 0:
                starts.append(x)
    return starts


def _rms(x, obj, img, camera) -> float:
    r = _residuals(x, obj, img, camera)
    return float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2))


# ---- uncertainty -----------------------------------------------------------------------
def pose_covariance(rvec, t_mm, board_mm, image_px, camera: CameraModel,
                    sigma_floor_px: float = SIGMA_FLOOR_PX) -> np.ndarray:
    """Covariance (6 x 6) of (rvec rad, t mm): ``s² (JᵀJ)⁻¹``, ``s² = max(SSR/(2N−6), floor²)``."""
    obj, img = _as_3d(board_mm), np.asarray(image_px, float).reshape(-1, 2)
    x = np.concatenate([np.ravel(rvec), np.ravel(t_mm)])
    r = _residuals(x, obj, img, camera)
    J = _jacobian(x, obj, img, camera)
    dof = max(r.size - 6, 1)
    s2 = max(float(r @ r) / dof, sigma_floor_px ** 2)
    try:
        return s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def _derived(x, centre3, R_ref) -> np.ndarray:
    """(roll, pitch, yaw deg, centre x, y, z mm) of pose vector x."""
    R, _ = cv2.Rodrigues(x[:3])
    return np.array([*euler_from_rotation(R, R_ref), *(R @ centre3 + x[3:])])


def _wrap_deg(d):
    d = np.array(d, dtype=float)
    d[:3] = (d[:3] + 180.0) % 360.0 - 180.0
    return d


def propagate_sigma(x, cov6, centre3, R_ref=R_FACING_CAMERA) -> dict:
    """1-sigma of roll/pitch/yaw (deg) and board-centre x/y/z/depth (mm) from ``cov6``."""
    x = np.asarray(x, float)
    J = np.zeros((6, 6))
    for k in range(6):
        h = 1e-6 if k < 3 else 1e-4
        dx = np.zeros(6)
        dx[k] = h
        J[:, k] = _wrap_deg(_derived(x + dx, centre3, R_ref) - _derived(x - dx, centre3, R_ref)) / (2 * h)
    var = np.diag(J @ cov6 @ J.T)
    sd = np.sqrt(np.clip(var, 0, None))
    return dict(zip(SIGMA_KEYS, [*map(float, sd), float(sd[5])]))


# ---- public ----------------------------------------------------------------------------
def pose_from_rt(R, t_mm, board_mm, image_px, camera: CameraModel, *, R_ref=None, centre_mm=None,
                 cov6=None) -> PoseEstimate:
    """A full :class:`PoseEstimate` for a given ``(R, t)`` (e.g. after a refinement step).

    RMS and, unless ``cov6`` is given, the covariance come from the corner points.
    """
    obj, img = _as_3d(board_mm), np.asarray(image_px, float).reshape(-1, 2)
    R_ref = R_FACING_CAMERA if R_ref is None else np.asarray(R_ref, float)
    centre3 = _centre3(obj, centre_mm)
    rvec = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    t = np.asarray(t_mm, float).ravel()
    x = np.concatenate([rvec, t])
    cov = pose_covariance(rvec, t, obj, img, camera) if cov6 is None else np.asarray(cov6, float)
    R = cv2.Rodrigues(rvec)[0]
    roll, pitch, yaw = euler_from_rotation(R, R_ref)
    centre_cam = R @ centre3 + t
    return PoseEstimate(ok=True, R=R, t_mm=t, rvec=rvec, roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw,
                        depth_mm=float(centre_cam[2]), centre_cam_mm=centre_cam,
                        sigma=propagate_sigma(x, cov, centre3, R_ref), cov6=cov,
                        rms_px=_rms(x, obj, img, camera), n_points=len(obj))


def _centre3(obj, centre_mm) -> np.ndarray:
    if centre_mm is None:
        return obj.mean(axis=0)
    c = np.asarray(centre_mm, float).ravel()
    return np.array([c[0], c[1], c[2] if c.size > 2 else 0.0])


def estimate_pose(board_mm, image_px, camera: CameraModel, *, robust: bool = False, R_ref=None,
                  centre_mm=None) -> PoseEstimate:
    """Pose of the board from point correspondences (board mm ↔ image px).

    ``centre_mm``: board-frame point whose camera-frame position/depth is reported
    (default: the centroid of ``board_mm``; the run loop passes the layout's grid centre).
    ``R_ref``: reference orientation of the angles (default: board facing the camera).
    Fewer than 4 points or a degenerate configuration give ``ok = False`` with a reason.
    """
    obj = _as_3d(board_mm)
    img = np.asarray(image_px, dtype=float).reshape(-1, 2)
    if len(obj) != len(img):
        raise UserError(f"board and image points differ in number ({len(obj)} vs {len(img)})")
    good = np.all(np.isfinite(obj), axis=1) & np.all(np.isfinite(img), axis=1)
    obj, img = obj[good], img[good]
    if len(obj) < MIN_POINTS:
        return failed_pose(f"{len(obj)} points; a pose needs at least {MIN_POINTS}", len(obj))
    starts = _starts(obj, img, camera)
    if not starts:
        return failed_pose("no initial pose (EPnP/IPPE failed)", len(obj))
    sols = []
    for x0 in starts:
        x = _refine(x0, obj, img, camera, robust)
        if np.all(np.isfinite(x)) and x[5] > 0:
            sols.append((_rms(x, obj, img, camera), x))
    if not sols:
        return failed_pose("refinement diverged", len(obj))
    sols.sort(key=lambda s: s[0])
    best_rms, best = sols[0]
    R_best = cv2.Rodrigues(best[:3])[0]
    alt = [(rms, x) for rms, x in sols[1:] if rotation_angle_deg(R_best, cv2.Rodrigues(x[:3])[0]) > DISTINCT_DEG]
    est = pose_from_rt(R_best, best[3:], obj, img, camera, R_ref=R_ref, centre_mm=centre_mm)
    if alt:
        alt_rms, alt_x = alt[0]
        est.alt_rms_px = float(alt_rms)
        est.ambiguous = bool(alt_rms <= AMBIGUITY_RATIO * max(best_rms, 1e-12))
        _add_mode_spread(est, best, best_rms, alt_x, alt_rms, len(obj), _centre3(obj, centre_mm),
                         R_FACING_CAMERA if R_ref is None else np.asarray(R_ref, float))
    return est


def _add_mode_spread(est, x1, rms1, x2, rms2, n, centre3, R_ref) -> None:
    """Widen sigmas by the second planar solution, weighted by its relative likelihood.

    Near-frontal boards have two nearly equally good poses; the linearised covariance of
    the best one alone then understates the error. Treat the two as a mixture with weights
    ``exp(-ΔSSR / 2s²)`` and use its second moment about the kept estimate.
    """
    dof = max(2 * n - 6, 1)
    s2 = max(rms1 ** 2 * n / dof, SIGMA_FLOOR_PX ** 2)
    d_ssr = (rms2 ** 2 - rms1 ** 2) * n
    w2 = np.exp(-min(d_ssr / (2 * s2), 700.0))
    w2 = w2 / (1 + w2)
    spread = _wrap_deg(_derived(x2, centre3, R_ref) - _derived(x1, centre3, R_ref))
    keys = SIGMA_KEYS[:6]
    for k, d in zip(keys, spread):
        est.sigma[k] = float(np.sqrt(est.sigma[k] ** 2 + w2 * d ** 2))
    est.sigma["depth_mm"] = est.sigma["z_mm"]


def estimate_joint_pose(views, camera: CameraModel, *, robust: bool = False, R_ref=None,
                        centre_mm=None) -> PoseEstimate:
    """One pose from several frames of a static configuration (Eq. 3 summed over images).

    ``views``: iterable of ``(board_mm, image_px)`` pairs, one per frame. Since the pose is
    common to all frames, the summed re-projection error is that of the stacked points;
    the covariance follows from the stacked residuals as for one frame.
    """
    views = [(_as_3d(b), np.asarray(i, float).reshape(-1, 2)) for b, i in views if len(b)]
    if not views:
        return failed_pose("no frames with points")
    obj = np.vstack([b for b, _ in views])
    img = np.vstack([i for _, i in views])
    return estimate_pose(obj, img, camera, robust=robust, R_ref=R_ref,
                         centre_mm=obj.mean(axis=0) if centre_mm is None else centre_mm)

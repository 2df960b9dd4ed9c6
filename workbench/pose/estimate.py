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
4. Uncertainty, an error budget of independent terms (docs/pose.md, "Error budget"), each a
   covariance of (rvec, t) propagated to roll/pitch/yaw, the board centre and the rotation by
   central-difference Jacobians:

   * ``corners``: ``s² (J_pᵀJ_p)⁻¹`` with ``s²`` the residual variance per coordinate
     (``SSR / (2N − 6)``), floored at :data:`SIGMA_FLOOR_PX`², widened by the planar ambiguity;
   * ``camera``: the calibration covariance ``Σ_θ`` of the intrinsics through the pose solution,
     ``A Σ_θ Aᵀ`` with ``A = dx/dθ = −(J_pᵀJ_p)⁻¹ J_pᵀ J_θ`` (implicit-function theorem);
   * ``print``: the printed marker's scale and flatness (:mod:`workbench.pose.printed`) the same
     way, ``dx/dp = −(J_pᵀJ_p)⁻¹ J_pᵀ J_X dX/dp``.

   A camera without a covariance or an unmeasured print makes that term unknown: NaN in
   ``sigma_terms``, named in ``unknown_terms``, left out of the total ``sigma``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from workbench.camera import CameraModel
from workbench.errors import UserError
from workbench.pose.angles import R_FACING_CAMERA, euler_from_rotation, rotation_angle_deg
from workbench.pose.printed import PrintModel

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

#: ``rotation_deg``: RMS of the rotation error angle, sqrt(trace) of the rotation covariance.
SIGMA_KEYS = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm", "depth_mm", "rotation_deg")
#: The independent terms of the pose covariance (docs/pose.md, "Error budget").
TERMS = ("corners", "camera", "print")


def _nan_sigma() -> dict:
    return {k: float("nan") for k in SIGMA_KEYS}


@dataclass
class PoseEstimate:
    """One pose estimate: board -> camera, angles relative to ``R_ref``, uncertainty.

    ``sigma`` holds the total 1-sigma values (over the known terms) for roll_deg, pitch_deg,
    yaw_deg, rotation_deg (deg) and x_mm, y_mm, z_mm, depth_mm of the board centre in the camera
    frame (z_mm == depth_mm); ``sigma_terms[term]`` the same per term of :data:`TERMS` (NaN for a
    term in ``unknown_terms``). ``cov6`` is the total covariance of (rvec [rad], t [mm]),
    ``cov6_terms`` per known term.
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
    sigma: dict = field(default_factory=_nan_sigma)
    sigma_terms: dict = field(default_factory=lambda: {t: _nan_sigma() for t in TERMS})
    unknown_terms: tuple = TERMS
    cov6: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan), repr=False)
    cov6_terms: dict = field(default_factory=dict, repr=False)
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
                "sigma": {k: float(v) for k, v in self.sigma.items()},
                "sigma_terms": {t: None if t in self.unknown_terms else {k: float(v) for k, v in s.items()}
                                for t, s in self.sigma_terms.items()},
                "unknown_terms": list(self.unknown_terms), "rms_px": self.rms_px,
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


class _Projection:
    """Residuals and pose Jacobian of one point set, projected once per pose (the solver asks
    for both at the same x)."""

    def __init__(self, obj, img, camera: CameraModel):
        self.obj, self.img, self.camera = obj, img, camera
        self.x: np.ndarray | None = None

    def _at(self, x):
        if self.x is None or not np.array_equal(x, self.x):
            px, self.J, _ = self.camera.project_jacobians(self.obj, x[:3], x[3:])
            self.r, self.x = (px - self.img).ravel(), np.array(x, float)
        return self

    def residuals(self, x):
        return self._at(x).r

    def jacobian(self, x):
        return self._at(x).J


def _refine(x0, obj, img, camera, robust: bool):
    """LM (or Huber-loss TRF) refinement of x = (rvec, t) from ``x0``."""
    proj = _Projection(obj, img, camera)
    if robust:
        sol = least_squares(proj.residuals, x0, jac=proj.jacobian, method="trf", loss="huber",
                            f_scale=ROBUST_SCALE_PX, x_scale="jac", max_nfev=200)
    else:
        sol = least_squares(proj.residuals, x0, jac=proj.jacobian, method="lm", x_scale="jac", max_nfev=400)
    return sol.x


def _starts(obj, img, camera) -> list[np.ndarray]:
    """Initial (rvec, t) vectors: EPnP and both IPPE solutions (planar points only), on the
    camera model's PnP inputs (any lens model). IPPE returns NaN on some exactly symmetric views
    (roll and yaw 0, the board centred: OpenCV 5.1, e.g. exact points at 2.45 m, pitch 30 deg,
    of the paper's camera), and EPnP of a planar board can start in the other solution's basin
    (there: depth 56 % off); then SQPnP's solution is added, so the true pose is never lost."""
    starts: list[np.ndarray] = []
    o = obj.reshape(-1, 1, 3)
    i, K, dist = camera.pnp_inputs(img)
    planar = np.ptp(obj[:, 2]) < 1e-9
    methods = [cv2.SOLVEPNP_EPNP] + ([cv2.SOLVEPNP_IPPE] if planar else [cv2.SOLVEPNP_ITERATIVE])
    for method in methods:
        found = _pnp_solutions(o, i, K, dist, method)
        if not found and method == cv2.SOLVEPNP_IPPE:
            found = _pnp_solutions(o, i, K, dist, cv2.SOLVEPNP_SQPNP)
        starts += found
    return starts


def _pnp_solutions(o, i, K, dist, method) -> list[np.ndarray]:
    """The finite (rvec, t) solutions in front of the camera of one ``cv2.solvePnPGeneric`` method."""
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(o, i, K, dist, flags=method)
    except cv2.error:
        return []
    out = []
    for rv, tv in zip(rvecs[:n], tvecs[:n]):
        x = np.concatenate([np.ravel(rv), np.ravel(tv)]).astype(float)
        if np.all(np.isfinite(x)) and x[5] > 0:
            out.append(x)
    return out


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


def _derived(x, centre3, R_ref, R0) -> np.ndarray:
    """(roll, pitch, yaw deg, centre x, y, z mm, small rotation vector of R(x) R0ᵀ deg) of pose x.

    The rotation vector is the axial vector of the antisymmetric part (sin θ · axis, exact to
    O(θ³) for the tiny steps it is differentiated with; cv2.Rodrigues returns 0 below 1e-5 rad)."""
    R, _ = cv2.Rodrigues(x[:3])
    M = R @ R0.T
    rho = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    return np.array([*euler_from_rotation(R, R_ref), *(R @ centre3 + x[3:]), *np.degrees(rho)])


def _wrap_deg(d):
    d = np.array(d, dtype=float)
    d[:3] = (d[:3] + 180.0) % 360.0 - 180.0
    return d


def derived_jacobian(x, centre3, R_ref=R_FACING_CAMERA) -> np.ndarray:
    """``(9, 6)`` Jacobian of (roll, pitch, yaw deg, centre x, y, z mm, rotation error vector deg)
    with respect to the pose (rvec rad, t mm), by central differences."""
    x = np.asarray(x, float)
    R0 = cv2.Rodrigues(x[:3])[0]
    J = np.zeros((9, 6))
    for k in range(6):
        h = 1e-6 if k < 3 else 1e-4
        dx = np.zeros(6)
        dx[k] = h
        J[:, k] = _wrap_deg(_derived(x + dx, centre3, R_ref, R0) - _derived(x - dx, centre3, R_ref, R0)) / (2 * h)
    return J


def _sigma_of(cov_q: np.ndarray) -> dict:
    """Sigmas (:data:`SIGMA_KEYS`) of a covariance over the derived quantities."""
    sd = np.sqrt(np.clip(np.diag(cov_q), 0, None))
    rot = float(np.sqrt(max(float(np.trace(cov_q[6:9, 6:9])), 0.0)))
    return dict(zip(SIGMA_KEYS, [*map(float, sd[:6]), float(sd[5]), rot]))


def propagate_sigma(x, cov6, centre3, R_ref=R_FACING_CAMERA) -> dict:
    """1-sigma of roll/pitch/yaw, rotation (deg) and board-centre x/y/z/depth (mm) from ``cov6``."""
    D = derived_jacobian(x, centre3, R_ref)
    return _sigma_of(D @ np.asarray(cov6, float) @ D.T)


def parameter_sensitivity(x, board_mm, camera: CameraModel, dr_dp: np.ndarray) -> np.ndarray:
    """``dx/dp = −(J_pᵀJ_p)⁻¹ J_pᵀ dr/dp`` (6 x P): how the least-squares pose x = (rvec, t) moves
    with parameters p that move the residuals by ``dr_dp`` (2N x P), implicit-function theorem."""
    obj = _as_3d(board_mm)
    J = camera.project_jacobians(obj, x[:3], x[3:])[1]
    return -np.linalg.solve(J.T @ J, J.T @ dr_dp)


def camera_covariance(x, board_mm, camera: CameraModel) -> np.ndarray | None:
    """The camera term: covariance (6 x 6) of the pose from the calibration covariance of the
    intrinsics, ``A Σ_θ Aᵀ`` with ``A = −(J_pᵀJ_p)⁻¹ J_pᵀ J_θ``; None when the camera has none."""
    cov_theta = camera.intrinsics_covariance()
    if cov_theta is None:
        return None
    x = np.asarray(x, float)
    obj = _as_3d(board_mm)
    J_theta = camera.project_jacobians(obj, x[:3], x[3:])[2]
    A = parameter_sensitivity(x, obj, camera, J_theta)
    return A @ cov_theta @ A.T


def print_sensitivity(x, board_mm, camera: CameraModel, printed: PrintModel) -> np.ndarray:
    """``dx/dp`` (6 x 5) of the pose with respect to the print parameters
    (:data:`workbench.pose.printed.PARAM_NAMES`) at the physical board points ``board_mm``."""
    x = np.asarray(x, float)
    obj = _as_3d(board_mm)
    J_pose = camera.project_jacobians(obj, x[:3], x[3:])[1]
    R = cv2.Rodrigues(x[:3])[0]
    J_X = J_pose[:, 3:6].reshape(-1, 2, 3) @ R            # d pixel / d X_board, (N, 2, 3)
    dr_dp = np.einsum("nij,njk->nik", J_X, printed.point_derivatives(obj)).reshape(len(obj) * 2, -1)
    return parameter_sensitivity(x, obj, camera, dr_dp)


def print_covariance(x, board_mm, camera: CameraModel, printed: PrintModel | None) -> np.ndarray | None:
    """The print term (6 x 6): scale and flatness uncertainty through the pose solution; None
    when the print was not measured."""
    if printed is None or not printed.known:
        return None
    A = print_sensitivity(x, board_mm, camera, printed)
    return A @ printed.cov @ A.T


def budget(x, board_mm, image_px, camera: CameraModel, centre3, R_ref, *, corner_cov6=None,
           printed: PrintModel | None = None) -> tuple[dict, dict, tuple]:
    """``(sigma_terms, cov6_terms, unknown_terms)`` of the pose x: every term of :data:`TERMS`
    (corners from ``corner_cov6`` or the residuals)."""
    corner = pose_covariance(x[:3], x[3:], board_mm, image_px, camera) if corner_cov6 is None else corner_cov6
    covs = {"corners": np.asarray(corner, float), "camera": camera_covariance(x, board_mm, camera),
            "print": print_covariance(x, board_mm, camera, printed)}
    D = derived_jacobian(x, centre3, R_ref)
    sigma_terms = {t: _nan_sigma() if c is None else _sigma_of(D @ c @ D.T) for t, c in covs.items()}
    unknown = tuple(t for t, c in covs.items() if c is None)
    return sigma_terms, {t: c for t, c in covs.items() if c is not None}, unknown


def total_sigma(sigma_terms: dict, unknown_terms=()) -> dict:
    """Per quantity, the root sum of squares of the known terms (independent terms add)."""
    known = [s for t, s in sigma_terms.items() if t not in unknown_terms]
    return {k: float(np.sqrt(sum(s[k] ** 2 for s in known))) for k in SIGMA_KEYS}


def set_sigma_term(est: PoseEstimate, term: str, sigma: dict) -> None:
    """Replace one term's sigmas of ``est`` and recompute the total."""
    est.sigma_terms[term] = dict(sigma)
    est.sigma = total_sigma(est.sigma_terms, est.unknown_terms)


# ---- public ----------------------------------------------------------------------------
def pose_from_rt(R, t_mm, board_mm, image_px, camera: CameraModel, *, R_ref=None, centre_mm=None,
                 cov6=None, printed: PrintModel | None = None) -> PoseEstimate:
    """A full :class:`PoseEstimate` for a given ``(R, t)`` (e.g. after a refinement step).

    ``board_mm`` are the physical (scale-corrected) board points, ``printed`` their print model
    (None: print term unknown). RMS and, unless ``cov6`` is given, the corner term come from the
    corner points; the camera and print terms always do.
    """
    obj, img = _as_3d(board_mm), np.asarray(image_px, float).reshape(-1, 2)
    R_ref = R_FACING_CAMERA if R_ref is None else np.asarray(R_ref, float)
    centre3 = _centre3(obj, centre_mm)
    rvec = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    t = np.asarray(t_mm, float).ravel()
    x = np.concatenate([rvec, t])
    terms, covs, unknown = budget(x, obj, img, camera, centre3, R_ref, corner_cov6=cov6, printed=printed)
    R = cv2.Rodrigues(rvec)[0]
    roll, pitch, yaw = euler_from_rotation(R, R_ref)
    centre_cam = R @ centre3 + t
    return PoseEstimate(ok=True, R=R, t_mm=t, rvec=rvec, roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw,
                        depth_mm=float(centre_cam[2]), centre_cam_mm=centre_cam,
                        sigma=total_sigma(terms, unknown), sigma_terms=terms, unknown_terms=unknown,
                        cov6=sum(covs.values(), np.zeros((6, 6))), cov6_terms=covs, rms_px=_rms(x, obj, img, camera),
                        n_points=len(obj))


def _centre3(obj, centre_mm) -> np.ndarray:
    if centre_mm is None:
        return obj.mean(axis=0)
    c = np.asarray(centre_mm, float).ravel()
    return np.array([c[0], c[1], c[2] if c.size > 2 else 0.0])


def estimate_pose(board_mm, image_px, camera: CameraModel, *, robust: bool = False, R_ref=None,
                  centre_mm=None, printed: PrintModel | None = None) -> PoseEstimate:
    """Pose of the board from point correspondences (board mm ↔ image px).

    ``board_mm`` are the physical board points (nominal points through
    :meth:`PrintModel.board_points` when the print was measured); ``printed`` gives the print
    term (None: unknown).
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
    est = pose_from_rt(R_best, best[3:], obj, img, camera, R_ref=R_ref, centre_mm=centre_mm, printed=printed)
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
    R1 = cv2.Rodrigues(x1[:3])[0]
    spread = _wrap_deg(_derived(x2, centre3, R_ref, R1) - _derived(x1, centre3, R_ref, R1))
    corner = dict(est.sigma_terms["corners"])
    for k, d in zip(SIGMA_KEYS[:6], spread[:6]):
        corner[k] = float(np.sqrt(corner[k] ** 2 + w2 * d ** 2))
    corner["depth_mm"] = corner["z_mm"]
    d_rot = rotation_angle_deg(R1, cv2.Rodrigues(x2[:3])[0])
    corner["rotation_deg"] = float(np.sqrt(corner["rotation_deg"] ** 2 + w2 * d_rot ** 2))
    set_sigma_term(est, "corners", corner)


def estimate_joint_pose(views, camera: CameraModel, *, robust: bool = False, R_ref=None,
                        centre_mm=None, printed: PrintModel | None = None) -> PoseEstimate:
    """One pose from several frames of a static configuration (Eq. 3 summed over images).

    ``views``: iterable of ``(board_mm, image_px)`` pairs, one per frame. Since the pose is
    common to all frames, the summed re-projection error is that of the stacked points;
    the covariance follows from the stacked residuals as for one frame. The camera and print
    terms are common to all frames and do not shrink with their number.
    """
    views = [(_as_3d(b), np.asarray(i, float).reshape(-1, 2)) for b, i in views if len(b)]
    if not views:
        return failed_pose("no frames with points")
    obj = np.vstack([b for b, _ in views])
    img = np.vstack([i for _, i in views])
    return estimate_pose(obj, img, camera, robust=robust, R_ref=R_ref,
                         centre_mm=obj.mean(axis=0) if centre_mm is None else centre_mm, printed=printed)

"""Relative pose of two markers seen in one frame, with its covariance.

``T_a_b`` maps marker b's board frame into marker a's (``X_a = R X_b + t``, mm), from the two
poses board -> camera: ``T_a_b = T_cam_a⁻¹ T_cam_b``. Its covariance (6 x 6 over a small
rotation vector in a's frame, rad, and t, mm) has two terms:

* **noise**: each pose's own covariance (``PoseEstimate.cov6``, the corner residuals), the two
  independent;
* **camera**: the calibration's intrinsics covariance moves both poses *together* - a
  focal-length error scales both depths alike - so it is propagated through both poses'
  sensitivities at once, ``[K_a; K_b] Σ_K [K_a; K_b]ᵀ`` with ``K = -(JᵀJ)⁻¹ Jᵀ J_intrinsics``
  of each pose's re-projection. Most of it cancels in the relative pose, which is the point of
  correlating it: treating it as independent per marker would overstate the relative error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.camera import CameraModel
from workbench.pose.estimate import PoseEstimate
from workbench.rig.transforms import invert, rotation, rotation_vector, transform


@dataclass
class RelativePose:
    """``T_a_b`` (see module doc) with ``cov6`` = the sum of ``terms`` (``noise``, ``camera``);
    ``angle_deg`` the rotation angle between the two boards, ``distance_mm`` the distance of
    their origins; ``sigma`` 1-sigma of the rotation (about a's x, y, z, deg) and of t (mm)."""

    R: np.ndarray
    t_mm: np.ndarray
    cov6: np.ndarray
    terms: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def angle_deg(self) -> float:
        return float(np.degrees(np.linalg.norm(rotation_vector(self.R))))

    @property
    def distance_mm(self) -> float:
        return float(np.linalg.norm(self.t_mm))

    @property
    def sigma(self) -> dict[str, float]:
        sd = np.sqrt(np.clip(np.diag(self.cov6), 0, None))
        return {"rx_deg": math.degrees(sd[0]), "ry_deg": math.degrees(sd[1]), "rz_deg": math.degrees(sd[2]),
                "tx_mm": float(sd[3]), "ty_mm": float(sd[4]), "tz_mm": float(sd[5])}

    def to_dict(self) -> dict:
        return {"R": self.R.tolist(), "t_mm": self.t_mm.tolist(), "angle_deg": self.angle_deg,
                "distance_mm": self.distance_mm, "sigma": self.sigma}


def camera_sensitivity(pose: PoseEstimate, board_mm, image_px, camera: CameraModel) -> np.ndarray:
    """``(6, P)`` change of the pose vector (rvec rad, t mm) per unit change of each intrinsic
    (:meth:`CameraModel.param_names` order), at the least-squares pose of these points."""
    board = np.asarray(board_mm, float)
    board = np.column_stack([board, np.zeros(len(board))]) if board.shape[1] == 2 else board
    _, J_pose, J_intr = camera.project_jacobians(board, pose.rvec, pose.t_mm)
    return -np.linalg.solve(J_pose.T @ J_pose, J_pose.T @ J_intr)


def relative_pose(pose_a: PoseEstimate, pose_b: PoseEstimate, camera: CameraModel,
                  sensitivity_a: np.ndarray | None = None, sensitivity_b: np.ndarray | None = None) -> RelativePose:
    """Pose of marker b in marker a's board frame with its covariance (module doc).

    ``sensitivity_*``: :func:`camera_sensitivity` of each pose; without them (or without an
    intrinsics covariance in ``camera``) the camera term is zero - and says so by its absence
    from ``terms``."""
    x_a = np.concatenate([pose_a.rvec, pose_a.t_mm])
    x_b = np.concatenate([pose_b.rvec, pose_b.t_mm])
    T_ab = _relative(x_a, x_b)
    J = _jacobian(x_a, x_b, T_ab)
    terms = {"noise": J[:, :6] @ pose_a.cov6 @ J[:, :6].T + J[:, 6:] @ pose_b.cov6 @ J[:, 6:].T}
    cov_k = camera.intrinsics_covariance()
    if cov_k is not None and sensitivity_a is not None and sensitivity_b is not None:
        A = J @ np.vstack([sensitivity_a, sensitivity_b])
        terms["camera"] = A @ cov_k @ A.T
    return RelativePose(T_ab[:3, :3], T_ab[:3, 3], sum(terms.values(), np.zeros((6, 6))), terms)


def _relative(x_a, x_b) -> np.ndarray:
    return invert(transform(rotation(x_a[:3]), x_a[3:])) @ transform(rotation(x_b[:3]), x_b[3:])


def _jacobian(x_a, x_b, T0, step: float = 1e-6) -> np.ndarray:
    """``(6, 12)``: change of (local rotation in a's frame, t) of ``T_a_b`` per change of (x_a, x_b)."""
    x = np.concatenate([x_a, x_b])
    J = np.zeros((6, 12))
    for k in range(12):
        cols = []
        for sign in (1.0, -1.0):
            d = x.copy()
            d[k] += sign * step
            T = _relative(d[:6], d[6:])
            cols.append(np.concatenate([rotation_vector(T[:3, :3] @ T0[:3, :3].T), T[:3, 3]]))
        J[:, k] = (cols[0] - cols[1]) / (2 * step)
    return J

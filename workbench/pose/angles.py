"""Euler angles of the marker, one convention for the whole package.

A pose maps board to camera, ``X_cam = R X_board + t``. Angles describe the
orientation *relative to a reference* ``R_ref`` (by default the board facing
the camera squarely: board x = image right, board y = image up, board z
toward the camera, i.e. ``R_ref = diag(1, -1, -1)``):

    R = R_ref @ R_rel,   R_rel = Rz(roll) @ Ry(yaw) @ Rx(pitch)

about the board's own axes: **pitch** about x (horizontal, along the
columns; the paper's rotation about a horizontal axis, positive when the top
of the board tilts toward the camera), **yaw** about y (vertical, up the
rows), **roll** about z (the face normal). Degrees. In a session the
reference can be the measured pose of a named frame (the manipulator's zero).
"""

from __future__ import annotations

import numpy as np

R_FACING_CAMERA = np.diag([1.0, -1.0, -1.0])
CONVENTION = "R = R_ref @ Rz(roll) @ Ry(yaw) @ Rx(pitch); board axes; degrees; R_ref = board facing camera"


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rotation_from_euler(roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0,
                        R_ref: np.ndarray = R_FACING_CAMERA) -> np.ndarray:
    """Rotation board -> camera for the given angles (deg) relative to ``R_ref``."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    return np.asarray(R_ref) @ _rz(r) @ _ry(y) @ _rx(p)


def euler_from_rotation(R: np.ndarray, R_ref: np.ndarray = R_FACING_CAMERA) -> tuple[float, float, float]:
    """``(roll_deg, pitch_deg, yaw_deg)`` of ``R`` relative to ``R_ref``.

    Yaw is in [-90, 90]; at yaw = ±90 (gimbal lock) roll is set to 0.
    """
    M = np.asarray(R_ref).T @ np.asarray(R)
    yaw = np.arcsin(np.clip(-M[2, 0], -1.0, 1.0))
    if abs(M[2, 0]) < 1 - 1e-12:
        pitch = np.arctan2(M[2, 1], M[2, 2])
        roll = np.arctan2(M[1, 0], M[0, 0])
    else:
        pitch = np.arctan2(-M[1, 2], M[1, 1])
        roll = 0.0
    r, p, y = np.degrees([roll, pitch, yaw])
    return float(r), float(p), float(y)


def angle_error_deg(true_deg, est_deg):
    """Eq. 4 absolute error ``|true - est|`` of angles, folded into [0, 180] deg
    (so 179 vs -179 is 2, not 358). Works on scalars and arrays; NaN stays NaN."""
    diff = (np.asarray(true_deg, dtype=float) - np.asarray(est_deg, dtype=float) + 180.0) % 360.0 - 180.0
    return np.abs(diff) if np.ndim(diff) else float(abs(diff))


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees."""
    M = np.asarray(R_a).T @ np.asarray(R_b)
    return float(np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1.0, 1.0))))


def pose_looking_at_centre(centre_board_mm, depth_mm: float, roll_deg: float = 0.0, pitch_deg: float = 0.0,
                           yaw_deg: float = 0.0, offset_mm=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` placing the board point ``centre_board_mm`` (x, y) at
    ``(offset_x, offset_y, depth_mm)`` in the camera frame with the given angles."""
    R = rotation_from_euler(roll_deg, pitch_deg, yaw_deg)
    c = np.array([centre_board_mm[0], centre_board_mm[1], 0.0])
    t = np.array([offset_mm[0], offset_mm[1], depth_mm]) - R @ c
    return R, t

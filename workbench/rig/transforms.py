"""Rigid transforms as 4 x 4 matrices, rotation vectors and hinges.

A transform ``T_a_b`` maps points of frame b into frame a: ``X_a = T_a_b @ [X_b, 1]`` (mm).
Rotation vectors are OpenCV's (Rodrigues, radians); a hinge is a rotation by ``angle`` about
the line through ``point`` along the unit ``axis``, right-handed.
"""

from __future__ import annotations

import cv2
import numpy as np


def rotation(rvec) -> np.ndarray:
    """3 x 3 rotation of an OpenCV rotation vector (rad)."""
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def rotation_vector(R) -> np.ndarray:
    """OpenCV rotation vector (3,) of a rotation matrix (rad)."""
    return cv2.Rodrigues(np.asarray(R, float))[0].ravel()


def transform(R, t) -> np.ndarray:
    """The 4 x 4 transform of rotation ``R`` and translation ``t`` (mm)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, float)
    T[:3, 3] = np.asarray(t, float).ravel()
    return T


def from_vector(x) -> np.ndarray:
    """The transform of a 6-vector ``(rvec rad, t mm)``."""
    x = np.asarray(x, float).ravel()
    return transform(rotation(x[:3]), x[3:6])


def to_vector(T) -> np.ndarray:
    """The 6-vector ``(rvec rad, t mm)`` of a transform."""
    return np.concatenate([rotation_vector(T[:3, :3]), T[:3, 3]])


def invert(T) -> np.ndarray:
    """Inverse of a rigid transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def apply(T, points) -> np.ndarray:
    """Points ``(N, 3)`` (mm) mapped by ``T``."""
    p = np.asarray(points, float).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


def axis_rotation(axis, angle_rad: float) -> np.ndarray:
    """3 x 3 rotation by ``angle_rad`` about the unit ``axis`` (right-handed)."""
    return rotation(np.asarray(axis, float) * float(angle_rad))


def hinge(point, axis, angle_rad: float) -> np.ndarray:
    """The transform of a rotation by ``angle_rad`` about the line through ``point`` along ``axis``."""
    R = axis_rotation(axis, angle_rad)
    p = np.asarray(point, float).ravel()
    return transform(R, p - R @ p)


def twist_angle(R, axis) -> float:
    """The angle (rad, in (-pi, pi]) of the rotation about the unit ``axis`` in the swing-twist
    decomposition of ``R``: for a pure rotation about ``axis`` it is that rotation's angle."""
    q = _quaternion(R)
    return float(2.0 * np.arctan2(q[1:] @ np.asarray(axis, float), q[0])) if q[0] >= 0 else \
        float(2.0 * np.arctan2(-q[1:] @ np.asarray(axis, float), -q[0]))


def _quaternion(R) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix."""
    v = rotation_vector(R)
    a = float(np.linalg.norm(v))
    if a < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * v / a])


def wrap_rad(a):
    """Angles folded into [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def perpendicular_basis(axis) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to ``axis`` and to each other (right-handed with it)."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)

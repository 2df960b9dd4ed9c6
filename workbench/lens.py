"""Lens models: projection, its Jacobians and converged unprojection.

Two models, both with OpenCV's parameter conventions:

* ``pinhole`` -- OpenCV's standard model (``cv2.projectPoints``): distortion
  ``k1 k2 p1 p2 k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]`` applied to the
  normalised coordinates ``(x/z, y/z)``.
* ``fisheye`` -- OpenCV's Kannala-Brandt model (``cv2.fisheye``): the angle
  ``theta`` between the ray and the optical axis maps to the distorted radius
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``;
  ``(u, v) = (fx theta_d x / r + cx, fy theta_d y / r + cy)``, ``r = hypot(x, y)``.
  ``theta = atan2(r, z)`` here, so rays beyond 90 degrees off axis (lenses over
  180 degrees) project too (OpenCV's own code takes ``atan(r / z)`` and folds them).

Pixels are OpenCV's ((0, 0) = centre of the top-left pixel); camera-frame points
in any length unit (only directions matter). Unprojection returns unit rays and
a validity mask: a pixel is valid when the model maps exactly one ray inside its
invertible region onto it (round trip below 1e-9 px in the tests, Jacobian
determinant positive). Pixels beyond a polynomial's fold are invalid.
"""

from __future__ import annotations

import cv2
import numpy as np

#: Newton iterations of the unprojection; both models converge quadratically in 4-8.
_NEWTON_STEPS = 30
#: A pixel unprojects validly when re-projecting its ray lands within this many px.
ROUND_TRIP_TOL_PX = 1e-6
_SMALL_R = 1e-9


# ---- Kannala-Brandt (cv2.fisheye) ---------------------------------------------------
def _kb_poly(theta: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``theta_d(theta)`` and ``d theta_d / d theta``."""
    t2 = theta * theta
    poly = 1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))
    dpoly = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
    return theta * poly, dpoly


def fisheye_theta_max(k: np.ndarray) -> float:
    """The largest angle (rad, at most pi) up to which ``theta_d`` increases."""
    theta = np.linspace(0.0, np.pi, 20001)
    _, d = _kb_poly(theta, np.asarray(k, float))
    bad = np.flatnonzero(d <= 0)
    return float(np.pi if bad.size == 0 else theta[max(bad[0] - 1, 1)])


def fisheye_distort(Xc: np.ndarray, k: np.ndarray, need_jac: bool = False):
    """Distorted normalised coordinates ``(N, 2)`` of camera-frame points ``(N, 3)``,
    and with ``need_jac`` their Jacobians w.r.t. the point ``(N, 2, 3)`` and to
    ``k1..k4`` ``(N, 2, 4)``."""
    x, y, z = Xc[:, 0], Xc[:, 1], Xc[:, 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    thd, dthd = _kb_poly(theta, k)
    small = r < _SMALL_R * np.maximum(np.abs(z), 1e-300)
    rs = np.where(small, 1.0, r)
    zs = np.where(small, z, 1.0)
    s = np.where(small, 1.0 / zs, thd / rs)
    xy = np.column_stack([x * s, y * s])
    if not need_jac:
        return xy
    rho2 = r * r + z * z
    # s = theta_d / r: ds/dr (at fixed z) divided by r, and ds/dz
    ds_dr_over_r = np.where(small, 2 * (k[0] - 1.0 / 3.0) / zs ** 3,
                            (dthd * z / rho2 * rs - thd) / rs ** 3)
    ds_dz = np.where(small, -1.0 / zs ** 2, -dthd / rho2)
    J = np.empty((len(Xc), 2, 3))
    J[:, 0, 0] = s + x * x * ds_dr_over_r
    J[:, 0, 1] = x * y * ds_dr_over_r
    J[:, 0, 2] = x * ds_dz
    J[:, 1, 0] = J[:, 0, 1]
    J[:, 1, 1] = s + y * y * ds_dr_over_r
    J[:, 1, 2] = y * ds_dz
    ux, uy = np.where(small, 0.0, x / rs), np.where(small, 0.0, y / rs)
    powers = np.column_stack([theta ** 3, theta ** 5, theta ** 7, theta ** 9])
    Jk = np.stack([ux[:, None] * powers, uy[:, None] * powers], axis=1)
    return xy, J, Jk


def fisheye_undistort(xd: np.ndarray, k: np.ndarray, theta_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays ``(N, 3)`` of distorted normalised coordinates ``(N, 2)`` and a
    validity mask: Newton on ``theta_d(theta) = r_d``, safeguarded to ``[0, theta_max]``."""
    rd = np.hypot(xd[:, 0], xd[:, 1])
    thd_max, _ = _kb_poly(np.array([theta_max]), k)
    theta = np.clip(rd, 0.0, theta_max)
    for _ in range(_NEWTON_STEPS):
        f, d = _kb_poly(theta, k)
        step = (f - rd) / np.where(d > 1e-12, d, 1e-12)
        theta = np.clip(theta - step, 0.0, theta_max)
        if np.nanmax(np.abs(step), initial=0.0) < 1e-15:
            break
    f, d = _kb_poly(theta, k)
    valid = np.isfinite(rd) & (rd <= thd_max[0]) & (np.abs(f - rd) < 1e-10 * np.maximum(1.0, rd)) & (d > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(rd > 0, xd[:, 0] / np.where(rd > 0, rd, 1.0), 0.0)
        uy = np.where(rd > 0, xd[:, 1] / np.where(rd > 0, rd, 1.0), 0.0)
    st = np.sin(theta)
    rays = np.column_stack([st * ux, st * uy, np.cos(theta)])
    rays[~valid] = np.nan
    return rays, valid


# ---- OpenCV pinhole -------------------------------------------------------------------
def pinhole_distort(xn: np.ndarray, dist: np.ndarray, need_jac: bool = False):
    """Distorted normalised coordinates of undistorted ones ``(N, 2)`` under OpenCV's
    model, with the 2 x 2 Jacobians ``(N, 2, 2)``. Up to 12 coefficients in numpy
    (checked against ``cv2.projectPoints`` in the tests); the tilted-sensor model
    (14) through ``cv2.projectPoints`` with K = I."""
    dist = np.asarray(dist, float).ravel()
    if dist.size > 12:
        return _pinhole_distort_cv(xn, dist, need_jac)
    d = np.zeros(12)
    d[:dist.size] = dist
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    xy2 = 2 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2 + r2 * (s3 + s4 * r2)
    out = np.column_stack([xd, yd])
    if not need_jac:
        return out
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    drad = (dnum * den - num * dden) / (den * den)  # d radial / d r2
    gx = s1 + 2 * s2 * r2  # d (s1 r2 + s2 r4) / d r2
    gy = s3 + 2 * s4 * r2
    J = np.empty((len(xn), 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x + 2 * x * gx
    J[:, 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y + 2 * y * gx
    J[:, 1, 0] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y + 2 * x * gy
    J[:, 1, 1] = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x + 2 * y * gy
    return out, J


def _pinhole_distort_cv(xn: np.ndarray, dist: np.ndarray, need_jac: bool):
    pts = np.column_stack([xn, np.ones(len(xn))])
    px, jac = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), dist)
    xy = px.reshape(-1, 2)
    if not need_jac:
        return xy
    # X = (x + tx, y + ty, 1 + tz): d px / d(tx, ty) at t = 0 is d px / d(x, y).
    return xy, jac[:, 3:5].reshape(-1, 2, 2)


def pinhole_undistort(xd: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates ``(N, 2)`` of distorted ones and a validity
    mask: OpenCV's fixed-point start, then Newton on the exact model to convergence
    (OpenCV's iteration alone leaves 0.3 px at k1 = -0.35 in the corners)."""
    xd = np.asarray(xd, float).reshape(-1, 2)
    finite = np.all(np.isfinite(xd), axis=1)
    x = xd.copy()
    x[~finite] = 0.0
    if np.any(dist):
        start = cv2.undistortPoints(x.reshape(-1, 1, 2), np.eye(3), dist).reshape(-1, 2)
        ok = np.all(np.isfinite(start), axis=1)
        x = np.where(ok[:, None], start, x)
        active = np.flatnonzero(finite)
        for _ in range(_NEWTON_STEPS):
            if active.size == 0:
                break
            xa = x[active]
            f, J = pinhole_distort(xa, dist, need_jac=True)
            r = f - xd[active]
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            safe = np.where(np.abs(det) > 1e-300, det, 1e-300)
            step = np.column_stack([(J[:, 1, 1] * r[:, 0] - J[:, 0, 1] * r[:, 1]) / safe,
                                    (-J[:, 1, 0] * r[:, 0] + J[:, 0, 0] * r[:, 1]) / safe])
            # damp steps that would leave the region where the polynomial is sane
            norm = np.hypot(step[:, 0], step[:, 1])
            limit = 0.5 * (1.0 + np.hypot(xa[:, 0], xa[:, 1]))
            step *= np.minimum(1.0, limit / np.maximum(norm, 1e-300))[:, None]
            x[active] = xa - step
            moving = np.isfinite(norm) & (norm > 1e-15 * (1.0 + np.hypot(xa[:, 0], xa[:, 1])))
            active = active[moving]
    f, J = pinhole_distort(x, dist, need_jac=True)
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    err = np.hypot(*(f - xd).T)
    valid = finite & np.all(np.isfinite(x), axis=1) & (err < 1e-10 * np.maximum(1.0, np.hypot(*xd.T))) \
        & (det > 0)
    x[~valid] = np.nan
    return x, valid


def rodrigues_jacobian_points(rvec: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R`` and ``d (R X) / d rvec`` ``(N, 3, 3)`` for points ``X`` ``(N, 3)``."""
    R, jac = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))
    dR = jac.reshape(3, 3, 3)  # [k] = d R / d rvec_k (row-major 3 x 3)
    out = np.einsum("kij,nj->nik", dR, X)
    return R, out

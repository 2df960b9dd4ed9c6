"""What to trust in a calibration: residuals, covariance, projection
uncertainty, cross-validation, coverage and view tilt.

Pixels are OpenCV's ((0, 0) = centre of the top-left pixel); the "full"
intrinsics vector is ``fx fy cx cy k1 k2 p1 p2 k3 [k4 k5 k6]``.
"""

from __future__ import annotations

import cv2
import numpy as np

from workbench.calibration.fit import CalibrationOptions, Fit, fit_views, full_params

UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def residuals(fit: Fit) -> list[np.ndarray]:
    """Per view, observed minus reprojected pixel positions ``(N, 2)`` px."""
    out = []
    for v, r, t in zip(fit.views, fit.rvecs, fit.tvecs):
        px, _ = cv2.projectPoints(v.object_mm, r, t, fit.K, fit.dist)
        out.append(v.image_px - px.reshape(-1, 2))
    return out


def _free_to_full(fit: Fit, options: CalibrationOptions) -> tuple[np.ndarray, list[str]]:
    """Linear map M with d(full intrinsics) = M d(free parameters), and the full names."""
    names = list(full_params(fit.K, fit.dist))
    free = options.free_names()
    M = np.zeros((len(names), len(free)))
    for j, p in enumerate(free):
        if p == "f":
            M[0, j], M[1, j] = fit.K[0, 0] / fit.K[1, 1], 1.0
        else:
            M[names.index(p), j] = 1.0
    return M, names


def covariance(fit: Fit, options: CalibrationOptions) -> tuple[np.ndarray, list[str], float]:
    """Covariance of the full intrinsics ``(P, P)``, their names, and the
    residual sigma (px). Gauss-Newton: ``sigma^2 (J^T J)^-1`` of the whole
    problem (free intrinsics + 6 pose parameters per view), with
    ``sigma^2 = sum(r^2) / (2N - n_params)``. The intrinsic block of the
    inverse (so pose uncertainty is accounted for) is the inverse of the Schur
    complement ``A - sum_i B_i C_i^-1 B_i^T`` over the views' 6 x 6 pose blocks;
    it is then mapped to the full vector."""
    M, names = _free_to_full(fit, options)
    n_free = M.shape[1]
    A = np.zeros((n_free, n_free))
    sq, n_obs = 0.0, 0
    for v, r, t in zip(fit.views, fit.rvecs, fit.tvecs):
        px, jac = cv2.projectPoints(v.object_mm, r, t, fit.K, fit.dist)
        res = v.image_px - px.reshape(-1, 2)
        Ji, Jv = jac[:, 6:6 + M.shape[0]] @ M, jac[:, :6]
        B, C = Ji.T @ Jv, Jv.T @ Jv
        A += Ji.T @ Ji - B @ np.linalg.solve(C, B.T)
        sq += float(np.sum(res ** 2))
        n_obs += res.size
    dof = max(n_obs - n_free - 6 * len(fit.views), 1)
    sigma2 = sq / dof
    cov_free = sigma2 * np.linalg.pinv(A)
    return M @ cov_free @ M.T, names, float(np.sqrt(sigma2))


def image_grid(size: tuple[int, int], step_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres ``(gx, gy)`` of an evaluation grid over the whole image (~40 columns)."""
    w, h = size
    step = step_px or max(w, h) / 40
    gx = np.linspace(0, w - 1, max(int(round((w - 1) / step)) + 1, 2))
    gy = np.linspace(0, h - 1, max(int(round((h - 1) / step)) + 1, 2))
    return gx, gy


def _rays(K, dist, pixels) -> np.ndarray:
    xn = cv2.undistortPoints(pixels.reshape(-1, 1, 2), K, dist, None, None, None, UNDISTORT_CRITERIA)
    xn = xn.reshape(-1, 2)
    return np.column_stack([xn, np.ones(len(xn))])


def projection_uncertainty(fit: Fit, cov_full: np.ndarray, size, working_distance_mm: float) -> dict:
    """1-sigma pixel uncertainty (``sqrt(trace)`` of the 2 x 2 covariance) of projecting
    the point at ``working_distance_mm`` on each grid pixel's ray, from the intrinsics
    covariance.

    ``map_px`` (the headline figure) first removes the part of every intrinsics
    error that a small rotation of the camera frame absorbs across the whole
    image (the poses absorb it in use; the same best-fit rotation as in
    :func:`model_difference`): linearised, ``Q = (I - B B^+) A`` with ``A`` the
    stacked projection Jacobians w.r.t. the intrinsics and ``B`` those w.r.t. a
    rotation. ``fixed_frame_map_px`` keeps it (an upper bound). For a pinhole
    model neither depends on the distance, which is kept for the record."""
    gx, gy = image_grid(size)
    px = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    X = _rays(fit.K, fit.dist, px) * working_distance_mm
    _, jac = cv2.projectPoints(X, np.zeros(3), np.zeros(3), fit.K, fit.dist)
    n = cov_full.shape[0]
    A, B = jac[:, 6:6 + n], jac[:, :3]
    Q = A - B @ np.linalg.solve(B.T @ B, B.T @ A)
    out = {"grid_x": gx, "grid_y": gy, "working_distance_mm": float(working_distance_mm)}
    for key, J in (("", Q), ("fixed_frame_", A)):
        Jp = J.reshape(-1, 2, n)
        var = np.einsum("kij,jl,kil->k", Jp, cov_full, Jp)  # trace of the 2 x 2 covariance
        sig = np.sqrt(np.clip(var, 0, None)).reshape(len(gy), len(gx))
        out.update({key + "map_px": sig, key + "max_px": float(sig.max()), key + "mean_px": float(sig.mean())})
    return out


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum |R a_i - b_i|^2 (unit vectors as rows)."""
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def model_difference(fit_a: Fit, fit_b: Fit, size) -> dict:
    """Pixel difference between two models across the image: each grid pixel's ray
    under A, rotated by the best-fit rotation between the two camera frames
    (which the board poses absorb, as in mrcal), projected by B. Rays at infinity."""
    gx, gy = image_grid(size)
    px = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    ra, rb = _rays(fit_a.K, fit_a.dist, px), _rays(fit_b.K, fit_b.dist, px)
    ua = ra / np.linalg.norm(ra, axis=1, keepdims=True)
    ub = rb / np.linalg.norm(rb, axis=1, keepdims=True)
    R = _kabsch(ua, ub)
    out = {}
    for key, rot in (("", R), ("unrotated_", np.eye(3))):
        rvec, _ = cv2.Rodrigues(rot)
        pb, _ = cv2.projectPoints(ra, rvec, np.zeros(3), fit_b.K, fit_b.dist)
        d = np.linalg.norm(pb.reshape(-1, 2) - px, axis=1)
        out[key + "max_px"] = float(d.max())
        out[key + "rms_px"] = float(np.sqrt(np.mean(d ** 2)))
        if not key:
            out["map_px"] = d.reshape(len(gy), len(gx))
    out.update(grid_x=gx, grid_y=gy, rotation_deg=float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0]))))
    return out


def cross_validate(views, size, options: CalibrationOptions) -> dict | None:
    """Calibrate the even- and odd-numbered views separately and compare
    (:func:`model_difference`). None with fewer than 6 views."""
    if len(views) < 6:
        return None
    a = fit_views(views[0::2], size, options)
    b = fit_views(views[1::2], size, options)
    out = model_difference(a, b, size)
    out.update(views_a=len(a.views), views_b=len(b.views))
    return out


REGIONS = ("left", "right", "top", "bottom", "centre", "top-left", "top-right", "bottom-left",
           "bottom-right")


def coverage(views, size, cells: tuple[int, int] = (8, 6)) -> dict:
    """Observed points per cell of a ``cells`` = (columns, rows) grid over the image,
    the share of cells reached (``fraction``) and the share per region
    (border columns / rows, the central half, the corner cells)."""
    w, h = size
    nc, nr = cells
    counts = np.zeros((nr, nc), int)
    for v in views:
        c = np.clip((v.image_px[:, 0] + 0.5) / w * nc, 0, nc - 1).astype(int)
        r = np.clip((v.image_px[:, 1] + 0.5) / h * nr, 0, nr - 1).astype(int)
        np.add.at(counts, (r, c), 1)
    hit = counts > 0
    qc, qr = max(nc // 4, 1), max(nr // 4, 1)
    regions = {
        "left": hit[:, 0].mean(), "right": hit[:, -1].mean(),
        "top": hit[0, :].mean(), "bottom": hit[-1, :].mean(),
        "centre": hit[qr:nr - qr, qc:nc - qc].mean(),
        "top-left": float(hit[0, 0]), "top-right": float(hit[0, -1]),
        "bottom-left": float(hit[-1, 0]), "bottom-right": float(hit[-1, -1]),
    }
    return {"fraction": float(hit.mean()), "counts": counts,
            "regions": {k: float(v) for k, v in regions.items()}}


def tilt_deg(fit: Fit) -> np.ndarray:
    """Per view, the angle (deg) between the target's normal and the optical axis."""
    out = []
    for r in fit.rvecs:
        R, _ = cv2.Rodrigues(r)
        out.append(np.degrees(np.arccos(np.clip(abs(R[2, 2]), 0, 1))))
    return np.array(out)


def radial_profile(fit: Fit, res: list[np.ndarray], bins: int = 10) -> dict:
    """Mean residual magnitude (px) per bin of distance from the principal point (px)."""
    pts = np.vstack([v.image_px for v in fit.views])
    mag = np.linalg.norm(np.vstack(res), axis=1)
    radius = np.linalg.norm(pts - fit.K[:2, 2], axis=1)
    edges = np.linspace(0, radius.max() + 1e-9, bins + 1)
    idx = np.clip(np.digitize(radius, edges) - 1, 0, bins - 1)
    mean = np.array([mag[idx == i].mean() if np.any(idx == i) else np.nan for i in range(bins)])
    count = np.bincount(idx, minlength=bins)
    return {"edges_px": edges, "mean_px": mean, "count": count}

"""What to trust in a calibration: residuals, covariance, projection
uncertainty, cross-validation, coverage and view tilt.

Pixels are OpenCV's ((0, 0) = centre of the top-left pixel); the "full"
intrinsics vector is ``fx fy cx cy k1 k2 p1 p2 k3 [k4 k5 k6]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from workbench import lens
from workbench.calibration.fit import CalibrationOptions, Fit, fit_views, full_params

def residuals(fit: Fit) -> list[np.ndarray]:
    """Per view, observed minus reprojected pixel positions ``(N, 2)`` px."""
    cam = fit.camera
    return [v.image_px - cam.project(v.object_mm, cv2.Rodrigues(r)[0], t)
            for v, r, t in zip(fit.views, fit.rvecs, fit.tvecs)]


def _free_to_full(fit: Fit, options: CalibrationOptions) -> tuple[np.ndarray, list[str]]:
    """Linear map M with d(full intrinsics) = M d(free parameters), and the full names."""
    names = list(full_params(fit.K, fit.dist, fit.model))
    free = options.free_names()
    M = np.zeros((len(names), len(free)))
    for j, p in enumerate(free):
        if p == "f":
            M[0, j], M[1, j] = fit.K[0, 0] / fit.K[1, 1], 1.0
        else:
            M[names.index(p), j] = 1.0
    return M, names


@dataclass(frozen=True)
class NormalBlocks:
    """The calibration's Gauss-Newton normal matrix in blocks, free intrinsics first:
    ``S`` the Schur complement over the view poses (P x P), ``B[i]`` (P x 6) the
    intrinsics-pose block and ``C_inv[i]`` (6 x 6) the inverse pose block of view i,
    ``M`` the free-to-full map, ``sigma2`` the residual variance (px^2), ``S_inv`` the
    (pseudo-)inverse of ``S``, and ``scores``
    (V x P): each view's Schur-reduced gradient ``Q_v^T (I - H_vv)^-1/2 r_v`` (px^2 per unit
    of each free parameter, :func:`cluster_meat`), the input of :func:`cluster_covariance`."""

    S: np.ndarray
    B: list[np.ndarray]
    C_inv: list[np.ndarray]
    M: np.ndarray
    sigma2: float
    S_inv: np.ndarray
    scores: np.ndarray

    @property
    def design_effect(self) -> float:
        """How much larger the intrinsics' variance is than white residuals say, averaged over
        the P directions that the white covariance makes equally uncertain:
        ``c = sum_v u_v^T S^-1 u_v / (P sigma^2) = tr(W^-1 Z) / P`` (W white, Z cluster-robust).
        ``E[c] = 1`` for white noise (``E[u_v u_v^T] = sigma^2 A_v``, ``sum_v A_v = S``); larger
        when each view's residuals are correlated along the board, smaller when they are
        rougher than smooth (e.g. alternating by checker parity) or largest where a point
        carries little weight. 1 for exact data (``sigma^2 = 0``)."""
        n_free = self.S.shape[0]
        if not (self.sigma2 > 0 and np.isfinite(self.sigma2)) or n_free == 0:
            return 1.0
        return float(np.einsum("vi,ij,vj->", self.scores, self.S_inv, self.scores) / (n_free * self.sigma2))

    @property
    def covariance_scale(self) -> float:
        """What the white-noise covariance is scaled by: the :attr:`design_effect`, moved towards 1
        when below it by :func:`shrunk_design_effect` (a few views' measured c is noisy)."""
        return shrunk_design_effect(self.design_effect, len(self.B))


def shrunk_design_effect(design_effect: float, n_views: int, prior_views: float | None = None) -> float:
    """The design effect the covariance is scaled by: a measured ``c`` below 1 (the white-noise
    sigma over-cautious) is moved towards 1 as if the white value had ``prior_views`` views of
    evidence, ``(V c + V0) / (V + V0)``; ``c >= 1`` is used as measured. From V clusters ``c`` is
    noisy (6 views: 0.24-1.99 on yard renders), and trusting a low one makes that calibration's
    sigma over-confident; a high one only makes it cautious (docs/calibration.md, "Parameter sigma").
    ``V0 = 3`` (:data:`DESIGN_EFFECT_PRIOR_VIEWS`): 6 views weigh a measured 0.6 at 2/3 (0.73),
    20 views at 0.87 (0.65)."""
    v0 = DESIGN_EFFECT_PRIOR_VIEWS if prior_views is None else prior_views
    if not design_effect < 1.0:
        return float(design_effect)
    return float((n_views * design_effect + v0) / (n_views + v0))


#: Largest leverage of a view in one direction the CR2 correction undoes (factor 1/sqrt(1 - h) <= 10).
MAX_LEVERAGE = 0.99


#: Views' worth of evidence the white-noise design effect 1 carries against a lower measured one
#: (:func:`shrunk_design_effect`; chosen by benchmarks/bench_calib_covariance.py, docs/benchmarks.md).
DESIGN_EFFECT_PRIOR_VIEWS = 3.0


def cluster_meat(Q: np.ndarray, res: np.ndarray, S_inv: np.ndarray) -> np.ndarray:
    """One view's leverage-corrected score ``Q^T (I - H_vv)^-1/2 r`` (P,), the "CR2" of
    Bell & McCaffrey: ``Q = J_a - J_p C^-1 B^T`` (2n x P) is the view's intrinsics Jacobian
    with its own pose projected out, ``r`` (2n,) its residuals (orthogonal to ``J_p`` at the
    optimum) and ``H_vv = P_p + Q S^-1 Q^T`` the view's block of the hat matrix. The fitted
    residuals are shrunk by ``I - H``; undoing it makes ``E[u u^T] = sigma^2 Q^T Q`` for white
    noise, so the sandwich is unbiased then. With ``Q = U s V^T`` (thin SVD) the square root acts
    in the P columns of U only: ``Q S^-1 Q^T = U T U^T``, ``T = E D E^T``,
    ``(I - H)^-1/2 r = r + U E ((1 - D)^-1/2 - 1) E^T U^T r`` on the complement of ``J_p``."""
    U, sv, Vt = np.linalg.svd(Q, full_matrices=False)
    T = (sv[:, None] * (Vt @ S_inv @ Vt.T)) * sv[None, :]
    d, E = np.linalg.eigh((T + T.T) / 2)
    # a view that alone determines a direction has leverage ~1 there and a residual ~0 along it:
    # the correction is capped at 10x (leverage 0.99) so that round-off cannot be amplified
    d = np.clip(d, 0.0, MAX_LEVERAGE)
    Ur = E.T @ (U.T @ res)
    return Q.T @ res + Q.T @ (U @ (E @ ((1.0 / np.sqrt(1.0 - d) - 1.0) * Ur)))


def normal_blocks(fit: Fit, options: CalibrationOptions) -> NormalBlocks:
    """Build :class:`NormalBlocks` from every view's projection Jacobians."""
    M, _ = _free_to_full(fit, options)
    n_free = M.shape[1]
    S = np.zeros((n_free, n_free))
    Bs, Cs, per_view = [], [], []
    sq, n_obs = 0.0, 0
    cam = fit.camera
    for v, r, t in zip(fit.views, fit.rvecs, fit.tvecs):
        px, Jv, Ja = cam.project_jacobians(v.object_mm, r, t)
        Ji = Ja @ M
        B, C_inv = Ji.T @ Jv, np.linalg.inv(Jv.T @ Jv)
        S += Ji.T @ Ji - B @ C_inv @ B.T
        Bs.append(B)
        Cs.append(C_inv)
        res = (v.image_px - px).ravel()
        per_view.append((Ji - Jv @ (C_inv @ B.T), res))
        sq += float(res @ res)
        n_obs += v.image_px.size
    dof = max(n_obs - n_free - 6 * len(fit.views), 1)
    S_inv = np.linalg.pinv(S)
    scores = np.array([cluster_meat(Q, res, S_inv) for Q, res in per_view]).reshape(len(fit.views), n_free)
    return NormalBlocks(S, Bs, Cs, M, sq / dof, S_inv, scores)


def covariance(fit: Fit, options: CalibrationOptions, blocks: NormalBlocks | None = None, *,
               white: bool = False) -> tuple[np.ndarray, list[str], float]:
    """Covariance of the full intrinsics ``(P, P)``, their names, and the residual sigma (px)
    it uses. Gauss-Newton: ``sigma^2 (J^T J)^-1`` of the whole problem (free intrinsics + 6
    pose parameters per view), ``sigma^2 = sum(r^2) / (2N - n_params)``; the intrinsic block of
    the inverse (pose uncertainty accounted for) is the inverse of the Schur complement
    ``S = A - sum_i B_i C_i^-1 B_i^T`` over the views' 6 x 6 pose blocks, mapped to the full
    vector. Unless ``white``, it is scaled by :attr:`NormalBlocks.covariance_scale` k (the views'
    design effect c, moved towards 1 when below it; sigma then ``sqrt(k) sigma``): the white-noise
    shape, the magnitude the views' own residuals support (docs/calibration.md, "Parameter sigma")."""
    b = blocks or normal_blocks(fit, options)
    _, names = _free_to_full(fit, options)
    scale = 1.0 if white else b.covariance_scale
    cov_free = scale * white_covariance(b)
    return b.M @ cov_free @ b.M.T, names, float(np.sqrt(scale * b.sigma2))


def white_covariance(blocks: NormalBlocks) -> np.ndarray:
    """Free-parameter covariance for white residuals, ``sigma^2 S^-1`` (P x P)."""
    return blocks.sigma2 * blocks.S_inv


def cluster_covariance(blocks: NormalBlocks) -> np.ndarray:
    """Free-parameter cluster-robust (sandwich) covariance, views as clusters:
    ``S^-1 (sum_v u_v u_v^T) S^-1`` with the leverage-corrected scores ``u_v`` of
    :func:`cluster_meat` (P x P). It needs no white-noise assumption within a view."""
    return blocks.S_inv @ (blocks.scores.T @ blocks.scores) @ blocks.S_inv


def image_grid(size: tuple[int, int], step_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres ``(gx, gy)`` of an evaluation grid over the whole image (~40 columns)."""
    w, h = size
    step = step_px or max(w, h) / 40
    gx = np.linspace(0, w - 1, max(int(round((w - 1) / step)) + 1, 2))
    gy = np.linspace(0, h - 1, max(int(round((h - 1) / step)) + 1, 2))
    return gx, gy


def _grid_pixels(size) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gx, gy = image_grid(size)
    return gx, gy, np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)


def projection_uncertainty(fit: Fit, blocks: NormalBlocks, size, working_distance_mm: float) -> dict:
    """1-sigma pixel uncertainty (``sqrt(trace)`` of the 2 x 2 covariance) of projecting
    the point at ``working_distance_mm`` on each grid pixel's ray, propagating the
    covariance of the whole solution: intrinsics *and* board poses, as mrcal does.

    The point is fixed in the world, i.e. in the board frames: it is mapped into each
    view's board frame with the solved pose, back with a perturbed pose, and the
    camera-frame results averaged over the views (mrcal's stationary camera, moving
    board). Its pixel ``q`` then varies with the intrinsics (``J_a``) and every pose
    (``J_i / V``); with the normal matrix in Schur form,
    ``Var q = G S^-1 G^T + sum_i (J_i/V) C_i^-1 (J_i/V)^T``, ``G = J_a - sum_i (J_i/V) C_i^-1 B_i^T``,
    scaled by the residual variance times :attr:`NormalBlocks.covariance_scale` (as :func:`covariance`).
    ``fixed_frame_map_px`` propagates the
    intrinsics alone (the camera frame held fixed). Pixels whose ray the model cannot
    invert are NaN."""
    gx, gy, px = _grid_pixels(size)
    cam = fit.camera
    rays, valid = cam.unproject(px)
    X = np.where(valid[:, None], rays, [0.0, 0.0, 1.0]) * working_distance_mm
    _, Jp, Ja = cam.project_jacobians(X, np.zeros(3), np.zeros(3))
    n = len(px)
    Ja = (Ja @ blocks.M).reshape(n, 2, -1)
    dq_dX = Jp.reshape(n, 2, 6)[:, :, 3:]
    V = len(fit.views)
    G = Ja.copy()
    pose_var = np.zeros((n, 2, 2))
    for r, t, B, C_inv in zip(fit.rvecs, fit.tvecs, blocks.B, blocks.C_inv):
        R = cv2.Rodrigues(r)[0]
        Xb = (X - t) @ R  # the point in this view's board frame
        _, dRX = lens.rodrigues_jacobian_points(r, Xb)
        Ji = np.concatenate([np.einsum("nij,njk->nik", dq_dX, dRX), dq_dX], axis=2) / V  # (n, 2, 6)
        JC = Ji @ C_inv
        G -= JC @ B.T
        pose_var += JC @ np.transpose(Ji, (0, 2, 1))
    S_inv = blocks.S_inv
    s2 = blocks.sigma2 * blocks.covariance_scale
    var = s2 * (np.einsum("kij,jl,kil->k", G, S_inv, G) + np.trace(pose_var, axis1=1, axis2=2))
    var_fixed = s2 * np.einsum("kij,jl,kil->k", Ja, S_inv, Ja)
    out: dict = {"grid_x": gx, "grid_y": gy, "working_distance_mm": float(working_distance_mm)}
    for key, v in (("", var), ("fixed_frame_", var_fixed)):
        sig = np.where(valid, np.sqrt(np.clip(v, 0, None)), np.nan).reshape(len(gy), len(gx))
        out.update({key + "map_px": sig, key + "max_px": float(np.nanmax(sig)),
                    key + "mean_px": float(np.nanmean(sig))})
    h, w = len(gy), len(gx)
    sig_map: np.ndarray = out["map_px"]
    centre = sig_map[h // 2, w // 2]
    corners = sig_map[[0, 0, -1, -1], [0, -1, 0, -1]]
    out.update(centre_px=float(centre), corners_px=float(np.nanmax(corners)) if np.any(np.isfinite(corners))
               else float("nan"))
    return out


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum |R a_i - b_i|^2 (unit vectors as rows)."""
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def observed_mask(views, size, cells: tuple[int, int] = (8, 6)) -> np.ndarray:
    """Grid pixels (:func:`image_grid` order, flattened) within half a coverage cell
    (``cells`` = columns, rows over the image) of an observed point of ``views``: the
    points marked on their nearest grid node, dilated by a disc of that radius less half
    a grid step (so no pixel further than half a cell counts)."""
    gx, gy = image_grid(size)
    hit = np.zeros((len(gy), len(gx)), np.uint8)
    if views:
        pts = np.vstack([v.image_px for v in views])
        ix = np.clip(np.rint(pts[:, 0] / (gx[1] - gx[0])), 0, len(gx) - 1).astype(int)
        iy = np.clip(np.rint(pts[:, 1] / (gy[1] - gy[0])), 0, len(gy) - 1).astype(int)
        hit[iy, ix] = 1
    # half a cell, less the half grid step by which marking a point on its nearest node moves it
    radius = 0.5 * max(size[0] / cells[0], size[1] / cells[1]) / (gx[1] - gx[0]) - 0.5
    k = int(np.ceil(radius))
    disc = (np.hypot(*np.mgrid[-k:k + 1, -k:k + 1]) <= radius).astype(np.uint8)
    return cv2.dilate(hit, disc).ravel() > 0


def _stats(d: np.ndarray) -> tuple[float, float]:
    if not np.any(np.isfinite(d)):
        return float("nan"), float("nan")
    return float(np.nanmax(d)), float(np.sqrt(np.nanmean(d ** 2)))


def model_difference(fit_a: Fit, fit_b: Fit, size, observed: np.ndarray | None = None) -> dict:
    """Pixel difference between two models across the image: each grid pixel's ray
    under A, rotated by the best-fit rotation between the two camera frames
    (which the board poses absorb, as in mrcal), projected by B. Rays at infinity.

    Only pixels where both models invert (unprojection converged, inside the region
    where each model is one-to-one) are compared; the others are NaN in ``map_px``
    (``valid_fraction`` says how many were compared). With ``observed`` (a grid mask,
    :func:`observed_mask`) the rotation is fitted and ``max_px`` / ``rms_px`` measured
    where the views saw the target; ``extrapolated_max_px`` is the largest difference
    elsewhere (where neither half had data, so a large value there is expected)."""
    gx, gy, px = _grid_pixels(size)
    ca, cb = fit_a.camera, fit_b.camera
    ra, va = ca.unproject(px)
    rb, vb = cb.unproject(px)
    valid = va & vb
    seen = valid & (np.ones(len(px), bool) if observed is None else observed)
    nan = float("nan")
    out: dict = {"grid_x": gx, "grid_y": gy, "valid_fraction": float(valid.mean()),
                 "observed_fraction": float(seen.mean())}
    if seen.sum() < 3:
        out.update(max_px=nan, rms_px=nan, unrotated_max_px=nan, unrotated_rms_px=nan, extrapolated_max_px=nan,
                   map_px=np.full((len(gy), len(gx)), np.nan), rotation_deg=0.0)
        return out
    R = _kabsch(ra[seen], rb[seen])
    for key, rot in (("", R), ("unrotated_", np.eye(3))):
        idx = np.flatnonzero(valid)
        pb = cb.project(ra[idx], rot)
        back, ok = cb.unproject(pb)
        # B must map the rotated ray back to itself: a ray outside B's invertible region is not compared
        good = ok & (np.einsum("ij,ij->i", back, ra[idx] @ rot.T) > 1 - 1e-9)
        d = np.full(len(px), np.nan)
        d[idx[good]] = np.linalg.norm(pb[good] - px[idx[good]], axis=1)
        out[key + "max_px"], out[key + "rms_px"] = _stats(np.where(seen, d, np.nan))
        if not key:
            out["map_px"] = d.reshape(len(gy), len(gx))
            out["extrapolated_max_px"] = _stats(np.where(seen, np.nan, d))[0]
            out["valid_fraction"] = float(np.isfinite(d).mean())
    out["rotation_deg"] = float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0])))
    return out


def split_halves(views, size, cells: tuple[int, int] = (8, 6)) -> tuple[list, list]:
    """Two disjoint halves of the views: even- and odd-numbered, unless those two saw
    less than half of the image the whole set saw in common (a session shot left, right,
    left, right ... gives each half one side); then the views ordered by the 3 x 3 zone
    of the image their points' centre falls in (then by input order), dealt alternately."""
    a, b = views[0::2], views[1::2]
    both = observed_mask(a, size, cells) & observed_mask(b, size, cells)
    if both.sum() >= 0.5 * observed_mask(views, size, cells).sum():
        return a, b
    w, h = size

    def zone(v) -> int:
        cx, cy = v.image_px.mean(axis=0)
        return int(np.clip(cy / h * 3, 0, 2)) * 3 + int(np.clip(cx / w * 3, 0, 2))
    order = sorted(range(len(views)), key=lambda i: (zone(views[i]), i))
    return [views[i] for i in order[0::2]], [views[i] for i in order[1::2]]


def cross_validate(views, size, options: CalibrationOptions) -> dict | None:
    """Calibrate two halves of the views (:func:`split_halves`) separately and compare
    (:func:`model_difference`) where both half-models are valid and both halves'
    views observed the target (elsewhere one half extrapolates). None with fewer than 6 views."""
    if len(views) < 6:
        return None
    half_a, half_b = split_halves(views, size, options.grid_cells)
    a = fit_views(half_a, size, options)
    b = fit_views(half_b, size, options)
    seen = observed_mask(half_a, size, options.grid_cells) & observed_mask(half_b, size, options.grid_cells)
    out = model_difference(a, b, size, seen)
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

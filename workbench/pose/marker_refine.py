"""Whole-marker pose refinement: align the known CALTag pattern to the image.

After EPnP + LM on the saddle points (:mod:`workbench.pose.estimate`), the pose is refined
against every square edge and code dot of the marker by a robust Gauss-Newton
(iteratively re-weighted, Huber) on pixel intensities. The model of the grey value at
pixel ``u`` is

    I(u) = a(u) + b(u) * P_sigma(X(u))

* ``X(u)``: board point (mm) seen through pixel ``u``: the undistorted ray of ``u``
  (through the camera's OpenCV distortion model) meets the board plane z = 0 under the
  pose ``X_cam = R X_board + t``; exact for any distortion.
* ``P_sigma``: the layout's pattern (:func:`workbench.caltag.raster.pattern_intensity`,
  0 = ink, 1 = paper) blurred by the camera, a Gaussian of optical ``sigma`` image px
  convolved with the 1 px pixel box, pulled back to the board with the local scale of the
  projection. Checker layouts are unions of dot-sized squares, so per board axis the blurred
  pattern is a sum of closed-form box-averaged Gaussian CDFs over neighbouring cells (exact
  for straight edges; at corners only the board-axis variances are kept).
* ``a, b``: black level and contrast, each affine across the marker (illumination).

Unknowns: the pose (rvec [rad], t [mm], OpenCV's parametrisation), ``a, b`` per frame and
``sigma`` per frame. Samples are the pixels within a few sigma of an edge of the projected
pattern. Convergence is coarse to fine: the image and the model are both blurred by an
extra ``schedule_px`` (default 2, 0.8, 0, 0 px; the last stage re-selects the samples at
the converged pose) so the start may be a few px off and does not change the result.

:func:`refine_poses_jointly` solves one pose common to several frames of a static
configuration (photometry and blur per frame) through the Schur complement of the
normal equations. The covariance of (rvec, t) is ``s^2 (J^T W J)^-1`` of the pose block,
scaled by :data:`NOISE_INFLATION`: the error is dominated by model mismatch (PSF shape,
JPEG, renderer sampling), not by the white pixel noise the formal value knows about.
Rotated (kind 2) layouts are not supported yet: the pose is returned unchanged.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
from scipy.special import ndtr

from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.caltag.raster import pattern_intensity
from workbench.errors import UserError
from workbench.imageio import to_grey

#: Factor on the formal standard deviations of the pose: on the benchmark renders
#: (bench_refine.py, supersample 16) the RMS rotation error is then about the predicted sigma.
NOISE_INFLATION = 3.0
_SQRT_2PI = np.sqrt(2 * np.pi)
_TABLE_MARGIN_CELLS = 8
_EDGE_RES = 16  # samples per dot of the edge-distance map
_MIN_SAMPLES = 200
_MAX_STEP_PX = 20.0   # a larger pose step means divergence
_STALL_PX = 0.01      # no descent after steps smaller than this: converged
_POOR_FIT = 0.15      # robust residual sigma above this fraction of the contrast: not a fit
_MAX_WINDOW = 64
_START_SLACK_PX = 10.0  # candidates reach this much further than the bands at the start pose


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`refine_pose_to_image` (px are image pixels)."""

    # Extra blur of image and model per stage, and max Gauss-Newton iterations per stage; the
    # last stage re-selects the samples at the converged pose, so they do not depend on the start.
    schedule_px: tuple[float, ...] = (2.0, 0.8, 0.0, 0.0)
    iterations: tuple[int, ...] = (3, 3, 8, 4)
    blur_px: float = 0.6           # start value of the optical blur sigma (pixel area is modelled)
    fix_blur: bool = False         # keep blur_px instead of estimating it
    photometric: str = "affine"    # "affine" (a, b vary linearly across the marker) or "constant"
    band_sigmas: float = 3.0       # samples within this many (stage) sigma of an edge
    margin_px: float = 3.0         # samples up to this far outside the printed extent
    huber: float = 2.0             # Huber threshold in robust (MAD) sigmas of the residual
    max_samples: int = 10000       # per frame in the final stage; a fixed random subset beyond
    coarse_samples: int = 5000     # per frame in the coarse stages
    tol_px: float = 1e-3           # converged when no marker corner moves more than this


@dataclass
class RefineInfo:
    """Outcome of a refinement. ``rms_residual`` is in the image's grey units divided by its
    full scale (255 for uint8, 65535 for uint16, 1 for float); ``covariance`` is 6 x 6 over
    (rvec [rad], t [mm]) or None; ``blur_px`` the estimated blur sigma per frame."""

    converged: bool
    iterations: int
    rms_residual: float
    n_samples: int
    blur_px: list[float] = field(default_factory=list)
    contrast: list[float] = field(default_factory=list)
    covariance: np.ndarray | None = None
    message: str = ""

    def sigma_rotation_deg(self) -> float:
        """1-sigma of the rotation (RMS over the three rotation-vector axes), degrees."""
        if self.covariance is None:
            return float("nan")
        return float(np.degrees(np.sqrt(np.trace(self.covariance[:3, :3]) / 3)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["covariance"] = None if self.covariance is None else np.asarray(self.covariance).tolist()
        return d


# ---- the pattern as a table of dot cells ----------------------------------------------
@dataclass(frozen=True)
class _Cells:
    table: np.ndarray   # (ny, nx) float, 1 = paper; row 0 at the lowest y
    x0_mm: float        # board x of the left edge of column 0
    y0_mm: float
    dot_mm: float
    edge_dist: np.ndarray  # distance to the nearest edge, dot units, _EDGE_RES samples per dot

    def distance_to_edge_mm(self, X: np.ndarray) -> np.ndarray:
        """Distance (mm) from board points (N, 2) to the nearest colour edge (to 1/_EDGE_RES dot)."""
        q = _EDGE_RES
        ix = np.clip(((X[:, 0] - self.x0_mm) / self.dot_mm * q).astype(int), 0, self.edge_dist.shape[1] - 1)
        iy = np.clip(((X[:, 1] - self.y0_mm) / self.dot_mm * q).astype(int), 0, self.edge_dist.shape[0] - 1)
        return self.edge_dist[iy, ix] * self.dot_mm


_CELL_CACHE: dict = {}


def _cell_table(layout: Layout) -> _Cells:
    """The checker pattern sampled at dot-cell centres; every edge lies on the dot grid."""
    key = (layout.kind, layout.rows, layout.cols, layout.square_mm, layout.spec.bits,
           layout.codes.tobytes())
    if key not in _CELL_CACHE:
        if len(_CELL_CACHE) > 8:
            _CELL_CACHE.clear()
        _CELL_CACHE[key] = _make_cell_table(layout)
    return _CELL_CACHE[key]


def _make_cell_table(layout: Layout) -> _Cells:
    dot = layout.dot_mm
    ex0, ey0, ex1, ey1 = layout.extent_mm()
    m = _TABLE_MARGIN_CELLS
    nx = int(round((ex1 - ex0) / dot)) + 2 * m
    ny = int(round((ey1 - ey0) / dot)) + 2 * m
    x0, y0 = ex0 - m * dot, ey0 - m * dot
    xc = x0 + (np.arange(nx) + 0.5) * dot
    yc = y0 + (np.arange(ny) + 0.5) * dot
    table = pattern_intensity(layout, xc[None, :], yc[:, None]).astype(float)
    fine = np.kron(table, np.ones((_EDGE_RES, _EDGE_RES))).astype(np.uint8)
    edge = np.zeros_like(fine)
    edge[:, 1:] |= fine[:, 1:] != fine[:, :-1]
    edge[1:, :] |= fine[1:, :] != fine[:-1, :]
    dist = cv2.distanceTransform((edge == 0).astype(np.uint8), cv2.DIST_L2, 5) / _EDGE_RES
    return _Cells(table, x0, y0, dot, dist)


def _blurred_pattern(cells: _Cells, X: np.ndarray, sx: np.ndarray, sy: np.ndarray, nwin: int,
                     hx: np.ndarray | None = None, hy: np.ndarray | None = None):
    """Pattern at board points X (N, 2) blurred by axis-aligned Gaussians (sigma sx, sy mm per
    sample) convolved with boxes (widths hx, hy mm: the pixel; tiny when None).

    Returns P and its derivatives d/dx, d/dy (per mm) and d/dsx, d/dsy (per mm).
    """
    d = cells.dot_mm
    xd, yd = (X[:, 0] - cells.x0_mm) / d, (X[:, 1] - cells.y0_mm) / d
    sxd, syd = sx / d, sy / d
    hxd = np.full(len(X), 1e-6) if hx is None else hx / d
    hyd = np.full(len(X), 1e-6) if hy is None else hy / d
    wx, dwx, swx, jx = _weights_1d(xd, sxd, hxd, nwin)
    wy, dwy, swy, jy = _weights_1d(yd, syd, hyd, nwin)
    ny, nx = cells.table.shape
    k = np.arange(nwin)
    iy = np.clip(jy[:, None] + k, 0, ny - 1)
    ix = np.clip(jx[:, None] + k, 0, nx - 1)
    W = cells.table[iy[:, :, None], ix[:, None, :]]          # (N, nwin_y, nwin_x)
    Wx = np.einsum("nij,nj->ni", W, wx)
    Wdx = np.einsum("nij,nj->ni", W, dwx)
    Wsx = np.einsum("nij,nj->ni", W, swx)
    P = np.einsum("ni,ni->n", wy, Wx)
    Px = np.einsum("ni,ni->n", wy, Wdx) / d
    Py = np.einsum("ni,ni->n", dwy, Wx) / d
    Psx = np.einsum("ni,ni->n", wy, Wsx) / d
    Psy = np.einsum("ni,ni->n", swy, Wx) / d
    return P, Px, Py, Psx, Psy


def _weights_1d(xd: np.ndarray, sd: np.ndarray, hd: np.ndarray, nwin: int):
    """Mass of each of ``nwin`` unit cells starting at ``j0`` under a Gaussian (sigma ``sd``)
    convolved with a box (width ``hd``, the pixel), all in dot units; the outer cells are
    open-ended so the weights sum to one. Also d/dxd and d/dsd of the weights."""
    j0 = np.floor(xd).astype(int) - (nwin - 1) // 2
    d = j0[:, None] + np.arange(1, nwin) - xd[:, None]          # inner boundaries - x
    s, h = sd[:, None], hd[:, None]
    zp, zm = (d + h / 2) / s, (d - h / 2) / s
    cp, cm = ndtr(zp), ndtr(zm)
    pp, pm = np.exp(-0.5 * zp * zp) / _SQRT_2PI, np.exp(-0.5 * zm * zm) / _SQRT_2PI
    n = len(xd)
    F = np.empty((n, nwin + 1))          # box-averaged Gaussian CDF at each boundary
    dF = np.zeros((n, nwin + 1))         # d F / d boundary
    sF = np.zeros((n, nwin + 1))         # d F / d sigma
    F[:, 0], F[:, -1] = 0.0, 1.0
    F[:, 1:-1] = s / h * (zp * cp + pp - zm * cm - pm)
    dF[:, 1:-1] = (cp - cm) / h
    sF[:, 1:-1] = (pp - pm) / h
    w = F[:, 1:] - F[:, :-1]
    dw = dF[:, :-1] - dF[:, 1:]          # moving x by +1 moves every boundary by -1
    sw = sF[:, 1:] - sF[:, :-1]
    return w, dw, sw, j0


# ---- geometry: pixels -> board points and their pose derivatives ------------------------
def _board_points(rays: np.ndarray, R: np.ndarray, t: np.ndarray):
    """Board points (N, 2) mm where the rays (N, 3; z = 1) meet the board, and the homogeneous
    coordinates (N, 3) and inverse homography they came from."""
    H = np.column_stack([R[:, 0], R[:, 1], t])
    Hinv = np.linalg.inv(H)
    # Explicit sums: an (N, 3) @ (3, 3) product is slow in BLAS.
    Xh = rays[:, 0:1] * Hinv[:, 0] + rays[:, 1:2] * Hinv[:, 1] + rays[:, 2:3] * Hinv[:, 2]
    return Xh[:, :2] / Xh[:, 2:3], Xh, Hinv


def _pose_derivatives(Xh: np.ndarray, Hinv: np.ndarray, rvec: np.ndarray) -> np.ndarray:
    """d X_board / d (rvec, t) at fixed pixels, (N, 2, 6) mm per (rad, mm)."""
    _, jac = cv2.Rodrigues(rvec)   # (3, 9): row k = d R.ravel() / d rvec_k
    Q = np.zeros((6, 3, 3))
    for k in range(3):
        dR = jac[k].reshape(3, 3)
        Q[k][:, 0], Q[k][:, 1] = dR[:, 0], dR[:, 1]
        Q[3 + k][k, 2] = 1.0
    Q = -np.einsum("ij,kjl->kil", Hinv, Q)
    dXh = np.einsum("kij,nj->nki", Q, Xh)                  # (N, 6, 3)
    w = Xh[:, 2][:, None]
    X = Xh[:, :2] / Xh[:, 2:3]
    dX = (dXh[:, :, :2] - X[:, None, :] * dXh[:, :, 2:3]) / w[:, :, None]
    return np.transpose(dX, (0, 2, 1))


def _board_scale(Xh: np.ndarray, Hinv: np.ndarray, camera: CameraModel):
    """Board mm per image px along board x and y for an isotropic image blur: rows of the
    2 x 2 map d X / d u (distortion neglected in this scale only)."""
    w = Xh[:, 2:3]
    X = Xh[:, :2] / w
    A = np.empty((len(Xh), 2, 2))
    for j, f in enumerate((camera.fx, camera.fy)):
        A[:, :, j] = (Hinv[:2, j][None, :] - X * Hinv[2, j]) / w / f
    return np.sqrt(A[:, 0, 0] ** 2 + A[:, 0, 1] ** 2), np.sqrt(A[:, 1, 0] ** 2 + A[:, 1, 1] ** 2)


# ---- one frame ---------------------------------------------------------------------------
@dataclass
class _Frame:
    image: np.ndarray      # float ROI, 0..1
    origin: tuple          # (x, y) of ROI pixel (0, 0) in the full image
    pix: np.ndarray        # (M, 2) candidate pixels, full-image coordinates
    rays: np.ndarray       # (M, 3) undistorted normalised rays
    basis: np.ndarray      # (M, nb) photometric basis
    blur_px: float
    coef: np.ndarray | None = None   # photometric coefficients (a..., b...)
    sel: np.ndarray | None = None    # indices of the stage's samples into the candidates
    values: np.ndarray | None = None


def _as_grey(image, camera: CameraModel) -> np.ndarray:
    try:
        grey = to_grey(image)
    except ValueError as exc:
        raise UserError(f"image must be a grey or BGR frame: {exc}")
    if grey.shape != (camera.height, camera.width):
        raise UserError(f"image is {grey.shape[1]} x {grey.shape[0]} px but the camera model is "
                        f"{camera.width} x {camera.height}; use the camera file of this camera")
    return grey


def _extent_corners(layout: Layout, grow_mm: float = 0.0) -> np.ndarray:
    x0, y0, x1, y1 = layout.extent_mm()
    g = grow_mm
    return np.array([[x0 - g, y0 - g, 0], [x1 + g, y0 - g, 0], [x1 + g, y1 + g, 0], [x0 - g, y1 + g, 0]])


def _inside_extent(layout: Layout, X: np.ndarray, grow_mm) -> np.ndarray:
    ex0, ey0, ex1, ey1 = layout.extent_mm()
    return ((X[:, 0] > ex0 - grow_mm) & (X[:, 0] < ex1 + grow_mm)
            & (X[:, 1] > ey0 - grow_mm) & (X[:, 1] < ey1 + grow_mm))


def _setup_frame(image, layout: Layout, cells: _Cells, camera: CameraModel, R, t,
                 opts: RefineOptions) -> _Frame | None:
    grey = _as_grey(image, camera)
    centre = np.array([*layout.centre_mm(), 0.0])
    depth = float((R @ centre + t)[2])
    if not depth > 0:
        return None
    mm_per_px = depth / camera.fx
    corners = camera.project(_extent_corners(layout, (opts.margin_px + _START_SLACK_PX) * mm_per_px), R, t)
    pad = int(np.ceil(4 * max(opts.schedule_px + (0.0,)) + 2))
    lo = np.floor(corners.min(axis=0)).astype(int) - pad
    hi = np.ceil(corners.max(axis=0)).astype(int) + pad
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [camera.width - 1, camera.height - 1])
    if np.any(hi - lo < 8):
        return None
    roi = grey[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
    yy, xx = np.mgrid[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
    pix = np.column_stack([xx.ravel(), yy.ravel()]).astype(float)
    # Undistortion is smooth: project the ROI through the homography of the start pose to
    # keep only pixels near an edge before the (slower) exact undistortion.
    X = _board_points_px(pix, camera, R, t)
    g = (opts.margin_px + _START_SLACK_PX) * mm_per_px
    band_px = opts.band_sigmas * np.hypot(opts.blur_px, max(opts.schedule_px)) + _START_SLACK_PX
    keep = _inside_extent(layout, X, g) & (cells.distance_to_edge_mm(X) < band_px * mm_per_px)
    pix = pix[keep]
    rays = np.column_stack([camera.normalize(pix), np.ones(len(pix))])
    if opts.photometric == "affine":
        c, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 1.0)
        basis = np.column_stack([np.ones(len(pix)), (pix - c) / half])
    else:
        basis = np.ones((len(pix), 1))
    return _Frame(roi, (int(lo[0]), int(lo[1])), pix, rays, basis, float(opts.blur_px))


def _board_points_px(pix: np.ndarray, camera: CameraModel, R, t) -> np.ndarray:
    """Approximate board points of pixels, distortion neglected (for pre-selection only;
    a fisheye's distortion is far too large to neglect, so its rays are exact)."""
    n = camera.normalize(pix) if camera.is_fisheye else (pix - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    return _board_points(np.column_stack([n, np.ones(len(n))]), R, t)[0]


def _model(frame: _Frame, cells: _Cells, camera: CameraModel, R, t, rvec, extra_px: float,
           idx: np.ndarray | None, need_jac: bool = True):
    """Pattern value and derivatives at the frame's samples ``idx`` (all candidates if None)."""
    rays = frame.rays if idx is None else frame.rays[idx]
    X, Xh, Hinv = _board_points(rays, R, t)
    kx, ky = _board_scale(Xh, Hinv, camera)
    s_tot = np.hypot(frame.blur_px, extra_px)
    sx, sy = s_tot * kx, s_tot * ky
    nwin = int(np.ceil((8 * max(sx.max(), sy.max()) + max(kx.max(), ky.max())) / cells.dot_mm)) + 2
    nwin = min(nwin, _MAX_WINDOW)
    P, Px, Py, Psx, Psy = _blurred_pattern(cells, X, sx, sy, nwin, kx, ky)
    if not need_jac:
        return P, None, None, (Px, Py, kx, ky)
    dX = _pose_derivatives(Xh, Hinv, rvec)
    J_pose = Px[:, None] * dX[:, 0, :] + Py[:, None] * dX[:, 1, :]
    # d/d log(blur): the blur enters s_tot = hypot(blur, extra).
    ds = frame.blur_px ** 2 / s_tot
    J_blur = (Psx * kx + Psy * ky) * ds
    return P, J_pose, J_blur, (Px, Py, kx, ky)


def _subset(pix: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """``n`` of the candidates ``idx`` by a fixed pseudo-random priority of their pixel, so that
    nearly the same band gives nearly the same subset whatever the start pose."""
    x, y = pix[idx, 0], pix[idx, 1]
    prio = np.modf(np.sin(x * 12.9898 + y * 78.233) * 43758.5453)[0] % 1.0
    return np.sort(idx[np.argpartition(prio, n)[:n]])


def _select(frame: _Frame, layout, cells, camera, R, t, rvec, extra_px, opts: RefineOptions) -> None:
    """Samples of a stage: candidates within ``band_sigmas`` of an edge of the model."""
    s_sel = max(np.hypot(frame.blur_px, extra_px), 0.7)
    limit = opts.max_samples if extra_px <= 0 else opts.coarse_samples
    X, Xh, Hinv = _board_points(frame.rays, R, t)
    kx, ky = _board_scale(Xh, Hinv, camera)
    # Cheap pre-selection by the distance to the nearest edge (map resolution + pixel slack).
    reach_px = opts.band_sigmas * s_sel + 1.5
    pre = np.flatnonzero((cells.distance_to_edge_mm(X) < reach_px * np.maximum(kx, ky)
                          + cells.dot_mm / _EDGE_RES)
                         & _inside_extent(layout, X, opts.margin_px * np.maximum(kx, ky)))
    if len(pre) > 3 * limit:
        pre = _subset(frame.pix, pre, 3 * limit)
    P, _, _, (Px, Py, kx, ky) = _model(frame, cells, camera, R, t, rvec, extra_px, pre, need_jac=False)
    # A unit step blurred by s has gradient phi(d/s)/s; keep d < band_sigmas * s.
    thr = np.exp(-0.5 * opts.band_sigmas ** 2) / (_SQRT_2PI * s_sel)
    keep = np.flatnonzero(np.hypot(Px * kx, Py * ky) > thr)
    if len(keep) > limit:
        keep = np.flatnonzero(np.isin(pre, _subset(frame.pix, pre[keep], limit)))
    frame.sel = pre[keep]
    img = frame.image if extra_px <= 0 else cv2.GaussianBlur(frame.image, (0, 0), extra_px,
                                                             borderType=cv2.BORDER_REPLICATE)
    p = frame.pix[frame.sel].astype(int)
    frame.values = img[p[:, 1] - frame.origin[1], p[:, 0] - frame.origin[0]].astype(float)
    if frame.coef is None:
        B = frame.basis[frame.sel]
        A = np.column_stack([B, B * P[keep][:, None]])
        frame.coef = np.linalg.lstsq(A, frame.values, rcond=None)[0]


def _frame_normal(frame: _Frame, cells, camera, R, t, rvec, extra_px, fit_blur, huber, scale=None):
    """Normal-equation blocks of one frame (pose-pose, pose-nuisance, nuisance-nuisance) and its
    Huber cost; ``scale`` of the residuals is the MAD estimate when None."""
    P, J_pose, J_blur, _ = _model(frame, cells, camera, R, t, rvec, extra_px, frame.sel)
    B = frame.basis[frame.sel]
    nb = B.shape[1]
    a, b = B @ frame.coef[:nb], B @ frame.coef[nb:]
    r = frame.values - (a + b * P)
    if scale is None:
        scale = 1.4826 * float(np.median(np.abs(r - np.median(r)))) + 1e-9
    c = huber * scale
    ar = np.abs(r)
    w = np.where(ar <= c, 1.0, c / np.maximum(ar, 1e-300))
    cost = float(np.sum(np.where(ar <= c, r * r, c * (2 * ar - c))))
    Jn = [B, B * P[:, None]]
    if fit_blur:
        Jn.append((b * J_blur)[:, None])
    Jn = np.column_stack(Jn)
    Jp = b[:, None] * J_pose
    Wp, Wn = Jp * w[:, None], Jn * w[:, None]
    return dict(App=Jp.T @ Wp, Apn=Wp.T @ Jn, Ann=Jn.T @ Wn, gp=Wp.T @ r, gn=Wn.T @ r,
                cost=cost, ssr=float(np.sum(w * r * r)), wsum=float(w.sum()),
                n=len(r), rms=float(np.sqrt(np.mean(r * r))), scale=scale, b=float(np.mean(b)))


# ---- the solver --------------------------------------------------------------------------
class _Diverged(Exception):
    pass


def _solve(frames, layout, cells, camera, R, t, opts: RefineOptions):
    """Robust Gauss-Newton over one pose shared by ``frames``; returns ((R, t, info), message)."""
    rvec = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    t = np.asarray(t, float).ravel().copy()
    total_it, converged = 0, False
    for extra, n_it in zip(opts.schedule_px, opts.iterations):
        Rm = cv2.Rodrigues(rvec)[0]
        for f in frames:
            _select(f, layout, cells, camera, Rm, t, rvec, extra, opts)
        if min(len(f.sel) for f in frames) < _MIN_SAMPLES:
            return None, f"fewer than {_MIN_SAMPLES} edge samples: marker too small or out of view"
        try:
            rvec, t, converged, n = _stage(frames, layout, cells, camera, rvec, t, extra, n_it, opts)
        except _Diverged:
            return None, "refinement diverged: start pose too far from the marker in the image"
        total_it += n
    return (cv2.Rodrigues(rvec)[0], t, _summary(frames, cells, camera, rvec, t, converged, total_it, opts)), ""


def _stage(frames, layout, cells, camera, rvec, t, extra, n_it, opts: RefineOptions):
    """Gauss-Newton iterations of one blur stage; returns (rvec, t, converged, iterations)."""
    fit_blur = extra <= 0 and not opts.fix_blur
    corners3 = _extent_corners(layout)
    centre3 = np.array([*layout.centre_mm(), 0.0])

    def normals(rv, tt, scales):
        Rm = cv2.Rodrigues(rv)[0]
        blocks = [_frame_normal(f, cells, camera, Rm, tt, rv, extra, fit_blur, opts.huber, s)
                  for f, s in zip(frames, scales)]
        return blocks, sum(b["cost"] for b in blocks)

    def restore(state):
        for f, (c0, b0) in zip(frames, state[2]):
            f.coef, f.blur_px = c0, b0

    scales, cost, prev, move = [None] * len(frames), np.inf, None, np.inf
    for it in range(n_it):
        state = (rvec, t, [(f.coef, f.blur_px) for f in frames])
        blocks, new_cost = normals(rvec, t, scales)
        scales = [b["scale"] for b in blocks]   # fixed within a stage so that costs compare
        if new_cost > cost:
            # The last step overshot: go back half way once, else stop at the previous point.
            rvec, t = (rvec + prev[0]) / 2, (t + prev[1]) / 2
            for f, (c0, b0) in zip(frames, prev[2]):
                f.coef, f.blur_px = (f.coef + c0) / 2, float(np.sqrt(f.blur_px * b0))
            blocks, new_cost = normals(rvec, t, scales)
            if new_cost > cost:
                restore(prev)
                return prev[0], prev[1], move < _STALL_PX, it   # no descent left after tiny steps
            state = (rvec, t, [(f.coef, f.blur_px) for f in frames])
        cost, prev = new_cost, state
        dp, dn, _ = _schur_step(blocks)
        rv1, t1 = rvec + dp[:3], t + dp[3:]
        R0, R1 = cv2.Rodrigues(rvec)[0], cv2.Rodrigues(rv1)[0]
        move = np.abs(camera.project(corners3, R1, t1) - camera.project(corners3, R0, t)).max()
        if not (np.isfinite(move) and move < _MAX_STEP_PX and (R1 @ centre3 + t1)[2] > 0):
            raise _Diverged()
        rvec, t = rv1, t1
        for f, d in zip(frames, dn):
            f.coef, f.blur_px = _nuisance_update(f, d, fit_blur)
        if move < opts.tol_px:
            return rvec, t, True, it + 1
    return rvec, t, False, n_it


def _summary(frames, cells, camera, rvec, t, converged, iterations, opts: RefineOptions) -> RefineInfo:
    """Covariance, residual and flags at the final pose."""
    Rm = cv2.Rodrigues(rvec)[0]
    blocks = [_frame_normal(f, cells, camera, Rm, t, rvec, 0.0, not opts.fix_blur, opts.huber)
              for f in frames]
    _, _, S_inv = _schur_step(blocks)
    dof = max(sum(b["wsum"] for b in blocks) - 6 - sum(len(b["gn"]) for b in blocks), 1.0)
    s2 = sum(b["ssr"] for b in blocks) / dof
    n = sum(b["n"] for b in blocks)
    rms = float(np.sqrt(sum(b["rms"] ** 2 * b["n"] for b in blocks) / n))
    contrast = [b["b"] for b in blocks]
    message = "converged" if converged else "iteration limit"
    robust = max(b["scale"] for b in blocks)   # MAD-based: occluded pixels do not count
    if robust > _POOR_FIT * abs(float(np.mean(contrast))):
        converged, message = False, "poor fit: residual large against the marker contrast (start pose off?)"
    return RefineInfo(bool(converged), iterations, rms, int(n), [float(f.blur_px) for f in frames],
                      contrast, s2 * S_inv * NOISE_INFLATION ** 2, message)


def _schur_step(blocks):
    """Solve the joint normal equations for the shared pose, eliminating per-frame nuisances."""
    S = sum(b["App"] for b in blocks)
    g = sum(b["gp"] for b in blocks)
    solves = []
    for b in blocks:
        Ann = b["Ann"] + 1e-9 * np.eye(len(b["Ann"])) * max(np.trace(b["Ann"]), 1e-12)
        K = np.linalg.solve(Ann, np.column_stack([b["Apn"].T, b["gn"]]))
        S = S - b["Apn"] @ K[:, :6]
        g = g - b["Apn"] @ K[:, 6]
        solves.append((Ann, K))
    S = S + 1e-12 * np.diag(np.diag(S))
    S_inv = np.linalg.inv(S)
    dp = S_inv @ g
    dn = [K[:, 6] - K[:, :6] @ dp for _, K in solves]
    return dp, dn, S_inv


def _nuisance_update(frame: _Frame, d: np.ndarray, fit_blur: bool):
    nc = len(frame.coef)
    coef = frame.coef + d[:nc]
    blur = frame.blur_px * float(np.exp(np.clip(d[nc], -0.5, 0.5))) if fit_blur else frame.blur_px
    return coef, float(np.clip(blur, 0.2, 5.0))


def _failed(R, t, message: str):
    return np.asarray(R, float), np.asarray(t, float).ravel(), RefineInfo(False, 0, float("nan"), 0,
                                                                          message=message)


# ---- public API --------------------------------------------------------------------------
def refine_pose_to_image(image, layout: Layout, camera: CameraModel, R, t, *,
                         options: RefineOptions | None = None):
    """Refine the board -> camera pose ``(R, t [mm])`` against the whole marker in ``image``.

    ``image``: the grey (or BGR) frame, uint8, uint16 or float, of the camera's size.
    Returns ``(R, t, info)`` (:class:`RefineInfo`); when the refinement cannot run (rotated
    layout, marker too small or out of view) the input pose comes back with
    ``info.converged = False`` and the reason in ``info.message``.
    """
    return refine_poses_jointly([image], layout, camera, R, t, options=options)


def refine_poses_jointly(images, layout: Layout, camera: CameraModel, R, t, *,
                         options: RefineOptions | None = None):
    """One static pose ``(R, t [mm])`` refined against the whole marker in all ``images``
    (frames of one configuration); blur and photometry are estimated per frame.

    Returns ``(R, t, info)`` as :func:`refine_pose_to_image`; ``info.blur_px`` per frame.
    """
    opts = options or RefineOptions()
    if opts.photometric not in ("affine", "constant"):
        raise UserError(f'RefineOptions: photometric must be "affine" or "constant" (got {opts.photometric!r})')
    if len(opts.schedule_px) != len(opts.iterations):
        raise UserError("RefineOptions: schedule_px and iterations need one entry per stage")
    if layout.kind != "checker":
        return _failed(R, t, "whole-marker refinement supports checker layouts only")
    R = np.asarray(R, float)
    t = np.asarray(t, float).ravel()
    cells = _cell_table(layout)
    frames = [_setup_frame(im, layout, cells, camera, R, t, opts) for im in images]
    if not frames or any(f is None for f in frames):
        return _failed(R, t, "marker out of view or behind the camera")
    try:
        out, message = _solve(frames, layout, cells, camera, R, t, opts)
    except np.linalg.LinAlgError:   # no contrast: the normal equations are singular
        out, message = None, "no marker contrast where the start pose puts the marker"
    if out is None:
        return _failed(R, t, message)
    return out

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

from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.caltag.raster import pattern_intensity
from workbench.errors import UserError
from workbench.imageio import to_grey
from workbench.pose.printed import PrintModel, print_model
from workbench.simulate.rays import normalized_rays
from workbench.stats import robust_sigma

#: Factor on the formal standard deviations of the pose: on the benchmark renders
#: (bench_refine.py, supersample 16) the RMS rotation error is then about the predicted sigma.
NOISE_INFLATION = 1.5
_SQRT_2PI = np.sqrt(2 * np.pi)
_TABLE_MARGIN_CELLS = 8
_EDGE_RES = 16  # samples per dot of the edge-distance map
_MIN_SAMPLES = 200
_MAX_STEP_PX = 20.0   # a larger pose step means divergence
_STALL_PX = 0.01      # no descent after steps smaller than this: converged
_POOR_FIT = 0.15      # robust residual sigma above this fraction of the contrast: not a fit
_MIN_CONTRAST = 0.02  # the samples' 5-95 % grey range below this (of full scale): no marker there
_MAX_WINDOW = 64
_START_SLACK_PX = 10.0  # candidates reach this much further than the bands at the start pose
_FAST_SLACK_PX = 2.0    # the same for the fast path (fine stages straight from a good start)
_FAST_START_PX = 0.5    # fast path accepted when the marker corners moved at most this from the start
_RESELECT_PX = 0.25     # a stage keeps the previous samples when the pose moved less than this
_MIN_SELECT_BLUR_PX = 0.7  # samples are selected for at least this blur sigma
_THIN_FACTOR = 1.5      # candidates kept per sample of the limit (by the fixed pixel priority)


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
    band_sigmas: float = 2.0       # samples within this many (stage) sigma of an edge
    margin_px: float = 3.0         # samples up to this far outside the printed extent
    huber: float = 2.0             # Huber threshold in robust (MAD) sigmas of the residual
    max_samples: int = 6000        # per frame in the final stage; a fixed random subset beyond
    coarse_samples: int = 3000     # per frame in the coarse stages
    tol_px: float = 3e-3           # converged when no marker corner moves more than this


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
    """The printed pattern as dot cells on the *physical* board (the print measurement's scale
    applied about the grid centre: cell sizes ``dot_x_mm``, ``dot_y_mm``)."""

    table: np.ndarray   # (ny, nx) float, 1 = paper; row 0 at the lowest y
    x0_mm: float        # board x of the left edge of column 0
    y0_mm: float
    dot_x_mm: float
    dot_y_mm: float
    edge_dist: np.ndarray  # distance to the nearest edge, dot units, _EDGE_RES samples per dot
    extent_mm: tuple       # (x0, y0, x1, y1) of everything printed, physical board mm

    @property
    def dot_mm(self) -> float:
        return min(self.dot_x_mm, self.dot_y_mm)

    def distance_to_edge_mm(self, X: np.ndarray) -> np.ndarray:
        """Distance (mm) from board points ``X`` (2, N) to the nearest colour edge (to 1/_EDGE_RES dot)."""
        q = _EDGE_RES
        ny, nx = self.edge_dist.shape
        ix = np.clip(((X[0] - self.x0_mm) * (q / self.dot_x_mm)).astype(np.intp), 0, nx - 1)
        iy = np.clip(((X[1] - self.y0_mm) * (q / self.dot_y_mm)).astype(np.intp), 0, ny - 1)
        return self.edge_dist.ravel()[iy * nx + ix] * self.dot_mm

    def inside(self, X: np.ndarray, grow_mm) -> np.ndarray:
        """Board points ``X`` (2, N) within the printed extent grown by ``grow_mm``."""
        ex0, ey0, ex1, ey1 = self.extent_mm
        return ((X[0] > ex0 - grow_mm) & (X[0] < ex1 + grow_mm)
                & (X[1] > ey0 - grow_mm) & (X[1] < ey1 + grow_mm))

    def extent_corners(self, grow_mm: float = 0.0) -> np.ndarray:
        """The 4 corners (board mm, z = 0) of the printed extent grown by ``grow_mm``."""
        x0, y0, x1, y1 = self.extent_mm
        g = grow_mm
        return np.array([[x0 - g, y0 - g, 0], [x1 + g, y0 - g, 0], [x1 + g, y1 + g, 0], [x0 - g, y1 + g, 0]])


_CELL_CACHE: dict = {}


def _cell_table(layout: Layout) -> _Cells:
    """The checker pattern sampled at dot-cell centres; every edge lies on the dot grid."""
    printed = print_model(layout)
    key = (layout.kind, layout.rows, layout.cols, layout.square_mm, layout.spec.bits,
           layout.codes.tobytes(), printed.scale_x, printed.scale_y)
    if key not in _CELL_CACHE:
        if len(_CELL_CACHE) > 8:
            _CELL_CACHE.clear()
        _CELL_CACHE[key] = _make_cell_table(layout, printed)
    return _CELL_CACHE[key]


def _make_cell_table(layout: Layout, printed: PrintModel) -> _Cells:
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
    (px0, py0), (px1, py1) = printed.board_points([[x0, y0], [ex1, ey1]])
    (qx0, qy0), = printed.board_points([[ex0, ey0]])
    return _Cells(table, float(px0), float(py0), dot * printed.scale_x, dot * printed.scale_y, dist,
                  (float(qx0), float(qy0), float(px1), float(py1)))


# ---- the blurred pattern -----------------------------------------------------------------
#: An edge's blurred step is 0 / 1 (to Phi(-4.5) = 3e-6 of the contrast) beyond this many sigma
#: (plus half the pixel box): a sample's window holds only the cells within that reach.
_Z_MAX = 4.5


# Abramowitz & Stegun 7.1.26: erf(x) = 1 - t (a1 + t (a2 + ...)) exp(-x²), t = 1 / (1 + p x), x >= 0,
# |error| <= 1.5e-7; it reuses the Gaussian's exp, 5x faster than scipy's ndtr.
_AS_P = 0.3275911
_AS_A = (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429)


def _gauss(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi(z), phi(z))``: the standard normal CDF (to 1e-7) and density."""
    e = np.exp(-0.5 * z * z)
    t = 1.0 / (1.0 + (_AS_P / np.sqrt(2.0)) * np.abs(z))
    a1, a2, a3, a4, a5 = _AS_A
    tail = 0.5 * t * (a1 + t * (a2 + t * (a3 + t * (a4 + t * a5)))) * e     # 1 - Phi(|z|)
    return np.where(z >= 0, 1.0 - tail, tail), e * (1.0 / _SQRT_2PI)


def _edge_step(z: np.ndarray, rho: float):
    """The unit step at a boundary z sigmas away (boundary - x), blurred by a Gaussian of sigma 1
    and averaged over a pixel box ``rho`` sigmas wide: ``(F, D, S)`` with F the mass left of the
    boundary, ``D = dF/dz`` and ``S = sigma dF/dsigma`` per unit sigma. Closed form."""
    if rho < 1e-3:
        cdf, pdf = _gauss(z)
        return cdf, pdf, -z * pdf
    zp, zm = z + rho / 2, z - rho / 2
    (cp, pp), (cm, pm) = _gauss(zp), _gauss(zm)
    return (zp * cp + pp - zm * cm - pm) / rho, (cp - cm) / rho, (pp - pm) / rho


def _weights_1d(xd: np.ndarray, sd: np.ndarray, rho: float):
    """Mass of each cell of a sample's window under the pixel-box-averaged Gaussian of sigma
    ``sd`` at ``xd`` (dot units), and its derivatives d/dxd and d/dsd.

    The window starts at cell ``j0`` and holds the cells within ``(_Z_MAX + rho/2) sd``; its
    outer cells are open-ended so the weights sum to one. Returns ``(w, dw, sw, j0)`` with
    ``w`` etc. lists of one ``(N,)`` array per window cell (loops over the few cells keep every
    operation on contiguous vectors)."""
    reach = (_Z_MAX + rho / 2) * sd
    j0 = np.floor(xd - reach)
    nwin = int((np.floor(xd + reach) - j0).max()) + 1 if len(xd) else 1
    inv_s = 1.0 / sd
    z0 = (j0 - xd) * inv_s
    n_in = np.floor(xd + reach) - j0     # boundaries of the sample's window inside its reach
    w: list[np.ndarray] = []
    dw: list[np.ndarray] = []
    sw: list[np.ndarray] = []
    F0 = D0 = S0 = np.zeros(len(xd))
    for k in range(1, nwin):            # the inner boundary k closes cell k - 1
        # Only samples with boundary k within reach are evaluated; beyond it the step is 1.
        F, D, S = np.ones(len(xd)), np.zeros(len(xd)), np.zeros(len(xd))
        near = np.flatnonzero(n_in >= k)
        if len(near) == len(xd):
            F, D, S = _edge_step(z0 + k * inv_s, rho)
        elif len(near):
            F[near], D[near], S[near] = _edge_step(z0[near] + k * inv_s[near], rho)
        w.append(F - F0)
        dw.append((D0 - D) * inv_s)    # moving x by +1 moves every boundary by -1
        sw.append((S - S0) * inv_s)
        F0, D0, S0 = F, D, S
    w.append(1.0 - F0)
    dw.append(D0 * inv_s)
    sw.append(-S0 * inv_s)
    return w, dw, sw, j0.astype(np.intp)


def _blurred_pattern(cells: _Cells, X: np.ndarray, sx: np.ndarray, sy: np.ndarray, rho: float = 0.0):
    """Pattern at board points ``X`` (2, N) blurred by axis-aligned Gaussians (sigma ``sx``, ``sy``
    mm per sample) convolved with boxes (the pixel) ``rho`` sigmas wide.

    Returns P and its derivatives d/dx, d/dy (per mm) and d/dsx, d/dsy (per mm).
    """
    ddx, ddy = cells.dot_x_mm, cells.dot_y_mm
    wx, dwx, swx, jx = _weights_1d((X[0] - cells.x0_mm) / ddx, sx / ddx, rho)
    wy, dwy, swy, jy = _weights_1d((X[1] - cells.y0_mm) / ddy, sy / ddy, rho)
    ny, nx = cells.table.shape
    flat = cells.table.ravel()
    cols = [np.clip(jx + b, 0, nx - 1) for b in range(len(wx))]
    P = Pdx = Psx = Py = Psy = 0.0
    for a in range(len(wy)):
        row = np.clip(jy + a, 0, ny - 1) * nx
        Wx = Wdx = Wsx = 0.0
        for b, col in enumerate(cols):
            cell = flat[row + col]
            Wx = Wx + cell * wx[b]
            Wdx = Wdx + cell * dwx[b]
            Wsx = Wsx + cell * swx[b]
        P = P + wy[a] * Wx
        Pdx = Pdx + wy[a] * Wdx
        Psx = Psx + wy[a] * Wsx
        Py = Py + dwy[a] * Wx
        Psy = Psy + swy[a] * Wx
    return P, Pdx / ddx, Py / ddy, Psx / ddx, Psy / ddy


# ---- geometry: pixels -> board points and their pose derivatives ------------------------
# Arrays over samples are component-major, (k, N): every operation runs on contiguous vectors.
def _board_points(rays: np.ndarray, R: np.ndarray, t: np.ndarray):
    """Board points ``(2, N)`` mm where the rays ``(2, N)`` (normalised x, y; z = 1) meet the
    board, and the homogeneous coordinates ``(3, N)`` and inverse homography they came from."""
    H = np.column_stack([R[:, 0], R[:, 1], t])
    Hinv = np.linalg.inv(H)
    Xh = Hinv[:, :2] @ rays + Hinv[:, 2:3]
    return Xh[:2] / Xh[2], Xh, Hinv


def _pose_blocks(Hinv: np.ndarray, rvec: np.ndarray) -> np.ndarray:
    """``Q`` (6, 3, 3): d Xh / d (rvec, t) = Q_k Xh at fixed rays (Xh = Hinv ray)."""
    _, jac = cv2.Rodrigues(rvec)   # (3, 9): row k = d R.ravel() / d rvec_k
    Q = np.zeros((6, 3, 3))
    for k in range(3):
        dR = jac[k].reshape(3, 3)
        Q[k][:, 0], Q[k][:, 1] = dR[:, 0], dR[:, 1]
        Q[3 + k][k, 2] = 1.0
    return -np.einsum("ij,kjl->kil", Hinv, Q)


def _pose_jacobian(Xh: np.ndarray, Hinv: np.ndarray, rvec: np.ndarray, Px: np.ndarray, Py: np.ndarray):
    """``Px dX/d(pose) + Py dY/d(pose)`` (6, N) at fixed pixels, per (rad, mm): with
    ``g = (Px, Py, -(Px X + Py Y)) / w`` it is ``sum_ij g_i Xh_j Q_kij``, one matmul."""
    w = Xh[2]
    g = np.stack([Px, Py, -(Px * Xh[0] + Py * Xh[1]) / w]) / w
    gx = (g[:, None, :] * Xh[None, :, :]).reshape(9, -1)
    return _pose_blocks(Hinv, rvec).reshape(6, 9) @ gx


def _board_scale(Xh: np.ndarray, Hinv: np.ndarray, camera: CameraModel):
    """Board mm per image px along board x and y for an isotropic image blur: rows of the
    2 x 2 map d X / d u (distortion neglected in this scale only)."""
    inv_w = 1.0 / Xh[2]
    X0, X1 = Xh[0] * inv_w, Xh[1] * inv_w
    a = [[(Hinv[i, j] - Xi * Hinv[2, j]) * (inv_w / f) for j, f in enumerate((camera.fx, camera.fy))]
         for i, Xi in enumerate((X0, X1))]
    return np.sqrt(a[0][0] ** 2 + a[0][1] ** 2), np.sqrt(a[1][0] ** 2 + a[1][1] ** 2)


# ---- one frame ---------------------------------------------------------------------------
@dataclass
class _Frame:
    image: np.ndarray      # float ROI, 0..1
    origin: tuple          # (x, y) of ROI pixel (0, 0) in the full image
    pix: np.ndarray        # (2, M) int candidate pixels (x, y), full-image coordinates
    rays: np.ndarray       # (2, M) undistorted normalised rays (z = 1)
    basis: np.ndarray      # (nb, M) photometric basis
    prio: np.ndarray       # (M,) fixed pseudo-random priority of each candidate pixel
    blur_px: float
    coef: np.ndarray = field(default_factory=lambda: np.zeros(0))     # photometric (a..., b...); empty: not fitted
    sel: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))  # the stage's samples (candidate indices)
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))   # image values at the samples


def _check_image(image, camera: CameraModel) -> np.ndarray:
    """``image`` as an array of the camera's size (grey or colour); UserError otherwise."""
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise UserError(f"image must be a grey or BGR frame (got shape {img.shape})")
    if img.shape[:2] != (camera.height, camera.width):
        raise UserError(f"image is {img.shape[1]} x {img.shape[0]} px but the camera model is "
                        f"{camera.width} x {camera.height}; use the camera file of this camera")
    return img


def _grey(image) -> np.ndarray:
    try:
        return to_grey(image)
    except ValueError as exc:
        raise UserError(f"image must be a grey or BGR frame: {exc}")


def _priority(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random number in [0, 1) per pixel (integer hash of x, y; broadcasts): subsets
    by it do not depend on the pose."""
    h = np.asarray(x).astype(np.uint32) * np.uint32(0x9E3779B1) ^ np.asarray(y).astype(np.uint32) * np.uint32(0x85EBCA77)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    return h.astype(np.float32) * np.float32(2.0 ** -32)


def _near_edges(cells: _Cells, camera: CameraModel, R, t, x: np.ndarray, y: np.ndarray, grow_mm: float,
                reach_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(in band, distance mm)`` of pixels ``x, y`` (1-D): inside the printed extent grown by
    ``grow_mm`` and within ``reach_mm`` of an edge (board points through the homography of the
    pose, distortion neglected: for pre-selection only)."""
    X = _board_points_px(np.stack([x, y]), camera, R, t)
    dist = cells.distance_to_edge_mm(X)
    return cells.inside(X, grow_mm) & (dist < reach_mm), dist


def _setup_frame(image, cells: _Cells, camera: CameraModel, R, t, opts: RefineOptions, centre3,
                 extra_px: float, slack_px: float) -> _Frame | None:
    """The frame's candidate pixels: near an edge of the pattern at the start pose (within the
    band of a stage blurred by ``extra_px``, plus ``slack_px`` for the start's error), thinned
    by the fixed pixel priority to about ``_THIN_FACTOR`` x the final sample limit inside the final
    band (the lowest priorities: the samples any later subset would take), with their
    undistorted rays."""
    image = _check_image(image, camera)
    depth = float((R @ centre3 + t)[2])
    if not depth > 0:
        return None
    mm_per_px = depth / camera.fx
    corners = camera.project(cells.extent_corners((opts.margin_px + slack_px) * mm_per_px), R, t)
    pad = int(np.ceil(4 * extra_px + 2))
    lo = np.floor(corners.min(axis=0)).astype(int) - pad
    hi = np.ceil(corners.max(axis=0)).astype(int) + pad
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [camera.width - 1, camera.height - 1])
    if np.any(hi - lo < 8):
        return None
    roi = _grey(image[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1])
    xs, ys = np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1)
    grow = (opts.margin_px + slack_px) * mm_per_px
    band_px = opts.band_sigmas * np.hypot(max(opts.blur_px, _MIN_SELECT_BLUR_PX), extra_px) + slack_px
    fine_px = opts.band_sigmas * max(opts.blur_px, _MIN_SELECT_BLUR_PX) + 1.5
    # The share q of pixels to keep, from the final band's pixel count on every 2nd row and column.
    sx, sy = np.meshgrid(xs[::2], ys[::2])
    inb, dist = _near_edges(cells, camera, R, t, sx.ravel(), sy.ravel(), grow, band_px * mm_per_px)
    n_fine = 4 * int(np.count_nonzero(inb & (dist < fine_px * mm_per_px)))
    q = _THIN_FACTOR * opts.max_samples / max(n_fine, 1)
    prio = _priority(xs[None, :], ys[:, None])
    iy, ix = np.nonzero(prio < q) if q < 1 else np.nonzero(np.ones_like(prio, bool))
    x, y = xs[ix], ys[iy]
    inb, _ = _near_edges(cells, camera, R, t, x, y, grow, band_px * mm_per_px)
    pix = np.stack([x[inb], y[inb]])
    prio = prio[iy[inb], ix[inb]]
    rays = _pixel_rays(camera, pix)
    if opts.photometric == "affine":
        c, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 1.0)
        basis = np.stack([np.ones(pix.shape[1]), (pix[0] - c[0]) / half[0], (pix[1] - c[1]) / half[1]])
    else:
        basis = np.ones((1, pix.shape[1]))
    return _Frame(roi, (int(lo[0]), int(lo[1])), pix, rays, basis, prio, float(opts.blur_px))


def _pixel_rays(camera: CameraModel, pix: np.ndarray) -> np.ndarray:
    """Undistorted normalised rays ``(2, N)`` of integer pixels ``(2, N)``: for a pinhole camera the
    converged rays of the camera's cached node grid, interpolated (:func:`workbench.simulate.rays.
    normalized_rays`, the renderer's; within 2e-4 px of the exact ones for the paper's camera, at a
    quarter of the cost); a fisheye's exactly (the interpolation errs by up to 3 px near its edge)."""
    if camera.is_fisheye:
        return np.ascontiguousarray(camera.normalize(pix.T.astype(float)).T)
    xn, yn = normalized_rays(camera, pix[0].astype(float), pix[1].astype(float))
    return np.stack([xn, yn])


def _board_points_px(pix: np.ndarray, camera: CameraModel, R, t) -> np.ndarray:
    """Approximate board points ``(2, N)`` of pixels ``(2, N)``, distortion neglected (for
    pre-selection only; a fisheye's distortion is far too large to neglect, so its rays are exact)."""
    if camera.is_fisheye:
        n = np.ascontiguousarray(camera.normalize(pix.T.astype(float)).T)
    else:
        n = np.stack([(pix[0] - camera.cx) / camera.fx, (pix[1] - camera.cy) / camera.fy])
    return _board_points(n, R, t)[0]


def _model(frame: _Frame, cells: _Cells, camera: CameraModel, R, t, rvec, extra_px: float,
           idx: np.ndarray | None, need_jac: bool = True):
    """Pattern value and derivatives at the frame's samples ``idx`` (all candidates if None):
    ``P (N,)``, ``J_pose (6, N)``, ``J_blur (N,)`` and ``(Px, Py, kx, ky)``."""
    rays = frame.rays if idx is None else frame.rays[:, idx]
    X, Xh, Hinv = _board_points(rays, R, t)
    kx, ky = _board_scale(Xh, Hinv, camera)
    s_tot = float(np.hypot(frame.blur_px, extra_px))
    # The pixel box is the same fraction 1 / s_tot of the blur sigma on both axes.
    P, Px, Py, Psx, Psy = _blurred_pattern(cells, X, s_tot * kx, s_tot * ky, 1.0 / s_tot)
    if not need_jac:
        return P, None, None, (Px, Py, kx, ky)
    J_pose = _pose_jacobian(Xh, Hinv, rvec, Px, Py)
    # d/d log(blur): the blur enters s_tot = hypot(blur, extra).
    ds = frame.blur_px ** 2 / s_tot
    J_blur = (Psx * kx + Psy * ky) * ds
    return P, J_pose, J_blur, (Px, Py, kx, ky)


def _subset(prio: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """``n`` of the candidates ``idx`` with the lowest fixed priority (:func:`_priority`), so that
    nearly the same band gives nearly the same subset whatever the start pose."""
    return np.sort(idx[np.argpartition(prio[idx], n)[:n]])


def _select(frame: _Frame, cells, camera, R, t, rvec, extra_px, opts: RefineOptions) -> None:
    """Samples of a stage: candidates within ``band_sigmas`` of an edge of the model."""
    s_sel = max(np.hypot(frame.blur_px, extra_px), _MIN_SELECT_BLUR_PX)
    limit = opts.max_samples if extra_px <= 0 else opts.coarse_samples
    X, Xh, Hinv = _board_points(frame.rays, R, t)
    kx, ky = _board_scale(Xh, Hinv, camera)
    # Cheap pre-selection by the distance to the nearest edge (map resolution + pixel slack).
    reach_px = opts.band_sigmas * s_sel + 1.5
    k = np.maximum(kx, ky)
    pre = np.flatnonzero((cells.distance_to_edge_mm(X) < reach_px * k + cells.dot_mm / _EDGE_RES)
                         & cells.inside(X, opts.margin_px * k))
    if len(pre) > _THIN_FACTOR * limit:
        pre = _subset(frame.prio, pre, int(_THIN_FACTOR * limit))
    P, _, _, (Px, Py, kx, ky) = _model(frame, cells, camera, R, t, rvec, extra_px, pre, need_jac=False)
    # A unit step blurred by s has gradient phi(d/s)/s; keep d < band_sigmas * s.
    thr = np.exp(-0.5 * opts.band_sigmas ** 2) / (_SQRT_2PI * s_sel)
    keep = np.flatnonzero(np.hypot(Px * kx, Py * ky) > thr)
    if len(keep) > limit:
        keep = np.searchsorted(pre, _subset(frame.prio, pre[keep], limit))
    frame.sel = pre[keep]
    img = frame.image if extra_px <= 0 else cv2.GaussianBlur(frame.image, (0, 0), extra_px,
                                                             borderType=cv2.BORDER_REPLICATE)
    p = frame.pix[:, frame.sel]
    frame.values = img[p[1] - frame.origin[1], p[0] - frame.origin[0]].astype(float)
    if frame.coef.size == 0:
        B = frame.basis[:, frame.sel]
        frame.coef = np.linalg.lstsq(np.vstack([B, B * P[keep]]).T, frame.values, rcond=None)[0]


@dataclass(frozen=True)
class _NormalBlocks:
    """One frame's Gauss-Newton normal equations in the shared pose (6) and the frame's own
    nuisances (photometry, blur), with the weighted residual figures of that linearisation."""

    App: np.ndarray     # (6, 6) pose-pose
    Apn: np.ndarray     # (6, k) pose-nuisance
    Ann: np.ndarray     # (k, k) nuisance-nuisance
    gp: np.ndarray      # (6,) pose gradient
    gn: np.ndarray      # (k,) nuisance gradient
    cost: float         # Huber cost of the residuals
    ssr: float          # weighted sum of squared residuals (grey levels^2)
    wsum: float         # sum of the Huber weights (effective sample count)
    n: int              # samples
    rms: float          # RMS residual, grey levels
    scale: float        # residual scale the Huber threshold is relative to (MAD sigma)
    contrast: float     # mean marker contrast b of the photometric model


def _frame_normal(frame: _Frame, cells, camera, R, t, rvec, extra_px, fit_blur, huber,
                  scale=None) -> _NormalBlocks:
    """Normal-equation blocks of one frame (pose-pose, pose-nuisance, nuisance-nuisance) and its
    Huber cost; ``scale`` of the residuals is the MAD estimate when None."""
    P, J_pose, J_blur, _ = _model(frame, cells, camera, R, t, rvec, extra_px, frame.sel)
    B = frame.basis[:, frame.sel]
    nb = B.shape[0]
    a, b = frame.coef[:nb] @ B, frame.coef[nb:] @ B
    r = frame.values - (a + b * P)
    if scale is None:
        scale = robust_sigma(r) + 1e-9
    c = huber * scale
    ar = np.abs(r)
    w = np.where(ar <= c, 1.0, c / np.maximum(ar, 1e-300))
    cost = float(np.sum(np.where(ar <= c, r * r, c * (2 * ar - c))))
    Jn = np.vstack([B, B * P] + ([b * J_blur] if fit_blur else []))
    Jp = J_pose * b
    Wp, Wn = Jp * w, Jn * w
    return _NormalBlocks(App=Wp @ Jp.T, Apn=Wp @ Jn.T, Ann=Wn @ Jn.T, gp=Wp @ r, gn=Wn @ r,
                         cost=cost, ssr=float(np.sum(w * r * r)), wsum=float(w.sum()),
                         n=len(r), rms=float(np.sqrt(np.mean(r * r))), scale=scale, contrast=float(np.mean(b)))


# ---- the solver --------------------------------------------------------------------------
class _Diverged(Exception):
    pass


def _corner_motion_px(camera: CameraModel, corners3, rv0, t0, rv1, t1) -> float:
    """Largest image motion of the marker's extent corners between two poses, px."""
    p0 = camera.project(corners3, cv2.Rodrigues(rv0)[0], t0)
    return float(np.abs(camera.project(corners3, cv2.Rodrigues(rv1)[0], t1) - p0).max())


def _solve(images, cells, camera, R, t, opts: RefineOptions, centre3):
    """Robust Gauss-Newton over one pose shared by the frames; returns ((R, t, info), message).

    Fast path: the fine (unblurred) stages straight from the start, with candidates for a start
    within :data:`_FAST_SLACK_PX`. Accepted when they converge within :data:`_FAST_START_PX` of
    the start; otherwise (a start further off) the full coarse-to-fine schedule runs from the
    start with candidates for it.
    """
    rvec0 = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    t0 = np.asarray(t, float).ravel().copy()
    fine = [(e, n) for e, n in zip(opts.schedule_px, opts.iterations) if e <= 0]
    if fine and len(fine) < len(opts.schedule_px):
        out, message = _run_stages(images, cells, camera, rvec0, t0, opts, centre3, fine, _FAST_SLACK_PX)
        if out is not None and out[2].converged and out[3] <= _FAST_START_PX:
            return out[:3], ""
    out, message = _run_stages(images, cells, camera, rvec0, t0, opts, centre3,
                               list(zip(opts.schedule_px, opts.iterations)), _START_SLACK_PX)
    return (None, message) if out is None else (out[:3], "")


def _run_stages(images, cells, camera, rvec, t, opts: RefineOptions, centre3, stages, slack_px: float):
    """The stages ``[(extra_px, iterations)]`` from the pose (rvec, t); returns
    ``((R, t, info, motion_px from the start) or None, message)``."""
    R = cv2.Rodrigues(rvec)[0]
    setup = [_setup_frame(im, cells, camera, R, t, opts, centre3, max(e for e, _ in stages), slack_px)
             for im in images]
    frames = [f for f in setup if f is not None]
    if not frames or len(frames) < len(setup):
        return None, "marker out of view or behind the camera"
    rvec_start, t_start = rvec.copy(), t.copy()
    corners3 = cells.extent_corners()
    total_it, converged, blocks = 0, False, None
    sel_rvec, sel_t = rvec.copy(), t.copy()   # the pose the samples were selected at
    for i, (extra, n_it) in enumerate(stages):
        keep = (i > 0 and stages[i - 1][0] == extra
                and _corner_motion_px(camera, corners3, sel_rvec, sel_t, rvec, t) <= _RESELECT_PX)
        if keep and converged:
            continue    # same blur, same samples, already converged: the result stands
        if not keep:
            Rm = cv2.Rodrigues(rvec)[0]
            for f in frames:
                _select(f, cells, camera, Rm, t, rvec, extra, opts)
            sel_rvec, sel_t = rvec.copy(), t.copy()
            if min(len(f.sel) for f in frames) < _MIN_SAMPLES:
                return None, f"fewer than {_MIN_SAMPLES} edge samples: marker too small or out of view"
            if min(float(np.ptp(np.percentile(f.values, [5, 95]))) for f in frames) < _MIN_CONTRAST:
                return None, "no marker contrast where the start pose puts the marker"
        try:
            rvec, t, converged, n, blocks = _stage(frames, cells, camera, rvec, t, extra, n_it, opts, centre3)
        except _Diverged:
            return None, "refinement diverged: start pose too far from the marker in the image"
        total_it += n
    info = _summary(frames, cells, camera, rvec, t, converged, total_it, opts, blocks if converged else None)
    motion = _corner_motion_px(camera, corners3, rvec_start, t_start, rvec, t)
    return (cv2.Rodrigues(rvec)[0], t, info, motion), ""


def _stage(frames, cells, camera, rvec, t, extra, n_it, opts: RefineOptions, centre3):
    """Gauss-Newton iterations of one blur stage; returns (rvec, t, converged, iterations, blocks
    of the last evaluation)."""
    fit_blur = extra <= 0 and not opts.fix_blur
    corners3 = cells.extent_corners()

    def normals(rv, tt, scales):
        Rm = cv2.Rodrigues(rv)[0]
        blocks = [_frame_normal(f, cells, camera, Rm, tt, rv, extra, fit_blur, opts.huber, s)
                  for f, s in zip(frames, scales)]
        return blocks, sum(b.cost for b in blocks)

    def restore(state):
        for f, (c0, b0) in zip(frames, state[2]):
            f.coef, f.blur_px = c0, b0

    scales, cost, move, blocks = [None] * len(frames), np.inf, np.inf, None
    prev = (rvec, t, [(f.coef, f.blur_px) for f in frames])   # the state before the last step
    for it in range(n_it):
        state = (rvec, t, [(f.coef, f.blur_px) for f in frames])
        blocks, new_cost = normals(rvec, t, scales)
        scales = [b.scale for b in blocks]   # fixed within a stage so that costs compare
        if new_cost > cost:
            # The last step overshot: go back half way once, else stop at the previous point.
            rvec, t = (rvec + prev[0]) / 2, (t + prev[1]) / 2
            for f, (c0, b0) in zip(frames, prev[2]):
                f.coef, f.blur_px = (f.coef + c0) / 2, float(np.sqrt(f.blur_px * b0))
            blocks, new_cost = normals(rvec, t, scales)
            if new_cost > cost:
                restore(prev)
                return prev[0], prev[1], move < _STALL_PX, it, None   # no descent left after tiny steps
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
            return rvec, t, True, it + 1, blocks
    return rvec, t, False, n_it, None


def _summary(frames, cells, camera, rvec, t, converged, iterations, opts: RefineOptions,
             blocks=None) -> RefineInfo:
    """Covariance, residual and flags at the final pose. ``blocks``: the normal equations of
    the last iteration when it converged (the pose then moved less than ``tol_px`` since)."""
    if blocks is None:
        Rm = cv2.Rodrigues(rvec)[0]
        blocks = [_frame_normal(f, cells, camera, Rm, t, rvec, 0.0, not opts.fix_blur, opts.huber)
                  for f in frames]
    _, _, S_inv = _schur_step(blocks)
    dof = max(sum(b.wsum for b in blocks) - 6 - sum(len(b.gn) for b in blocks), 1.0)
    s2 = sum(b.ssr for b in blocks) / dof
    n = sum(b.n for b in blocks)
    rms = float(np.sqrt(sum(b.rms ** 2 * b.n for b in blocks) / n))
    contrast = [b.contrast for b in blocks]
    message = "converged" if converged else "iteration limit"
    robust = max(b.scale for b in blocks)   # MAD-based: occluded pixels do not count
    if robust > _POOR_FIT * abs(float(np.mean(contrast))):
        converged, message = False, "poor fit: residual large against the marker contrast (start pose off?)"
    return RefineInfo(bool(converged), iterations, rms, int(n), [float(f.blur_px) for f in frames],
                      contrast, s2 * S_inv * NOISE_INFLATION ** 2, message)


def _schur_step(blocks):
    """Solve the joint normal equations for the shared pose, eliminating per-frame nuisances."""
    S = sum(b.App for b in blocks)
    g = sum(b.gp for b in blocks)
    solves = []
    for b in blocks:
        Ann = b.Ann + 1e-9 * np.eye(len(b.Ann)) * max(np.trace(b.Ann), 1e-12)
        K = np.linalg.solve(Ann, np.column_stack([b.Apn.T, b.gn]))
        S = S - b.Apn @ K[:, :6]
        g = g - b.Apn @ K[:, 6]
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
    centre3 = np.array([*layout.centre_mm(), 0.0])
    images = [_check_image(im, camera) for im in images]   # wrong size: the user's error, not "no marker"
    try:
        out, message = _solve(images, cells, camera, R, t, opts, centre3)
    except np.linalg.LinAlgError:   # no contrast: the normal equations are singular
        out, message = None, "no marker contrast where the start pose puts the marker"
    if out is None:
        return _failed(R, t, message)
    return out

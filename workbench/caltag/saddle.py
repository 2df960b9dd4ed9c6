"""Sub-pixel saddle-point refiners for checker corners.

Pixel convention: OpenCV's, (0, 0) is the centre of the top-left pixel; all
positions are ``(N, 2)`` float64 arrays of ``(x, y)`` px.

Two refiners with the same signature ``refine(grey, points_px, half_px)``:

* :func:`refine_quadratic` (the default): Lucchese & Mitra's saddle fit (Lucchese & Mitra
  2002), as in the original CALTag (Atcheson, Heide & Heidrich 2010). The image is smoothed with a Gaussian, a quadratic
  surface ``a x^2 + b xy + c y^2 + d x + e y + f`` is fitted by weighted least
  squares to a (2h+1)^2 patch around each estimate, and the estimate moves to
  the surface's stationary point; repeated until it stops moving. Near a
  blurred corner of two straight edges the intensity *is* such a hyperbolic
  paraboloid, so the fit is unbiased whatever the edge angles.
* :func:`refine_cornersubpix`: OpenCV's ``cv2.cornerSubPix`` (gradient
  orthogonality), kept for comparison (benchmarks/bench_detect_subpixel.py).

Both are vectorised over the points: one ``cv2.remap`` per iteration samples
every patch, one matrix product fits every surface.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from functools import lru_cache

import cv2
import numpy as np

from workbench.imageio import LazyGrey


#: A fit counts as converged when its last step is at most this (px). A window that does not
#: hold the saddle (a straight edge: no stationary point) keeps stepping along the edge.
CONVERGED_PX = 0.05


@dataclass(frozen=True)
class SaddleFit:
    """Result of refining ``N`` points: new positions (px), whether each
    converged to a saddle (``ok``), and the fitted curvature ``det``
    ``4ac - b^2`` (negative for a saddle; its magnitude scales with contrast)."""

    points_px: np.ndarray
    ok: np.ndarray
    det: np.ndarray


def smooth_sigma_px(half_px: int) -> float:
    """Gaussian pre-smoothing used with a fit window of half-width ``half_px``."""
    return max(0.7, 0.45 * half_px)


def smoothed(grey: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian-smoothed float32 copy of ``grey``."""
    return cv2.GaussianBlur(grey.astype(np.float32, copy=False), (0, 0), sigma_px)


@lru_cache(maxsize=32)
def _design(half_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Patch offsets ``(K,)`` and the weighted least-squares solver ``(6, K)``."""
    r = np.arange(-half_px, half_px + 1, dtype=np.float64)
    dy2, dx2 = np.meshgrid(r, r, indexing="ij")
    dx, dy = dx2.ravel(), dy2.ravel()
    A = np.column_stack([dx * dx, dx * dy, dy * dy, dx, dy, np.ones_like(dx)])
    sw = np.exp(-(dx * dx + dy * dy) / (2.0 * (0.6 * half_px + 0.5) ** 2)) ** 0.5
    solver = np.linalg.pinv(A * sw[:, None]) * sw[None, :]
    return dx, dy, solver


def sample(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at px positions (any matching shapes);
    outside the image the border value is replicated."""
    shape = np.shape(x)
    mx = np.ascontiguousarray(np.reshape(x, (1, -1)), dtype=np.float32)
    my = np.ascontiguousarray(np.reshape(y, (1, -1)), dtype=np.float32)
    if mx.size == 0:
        return np.zeros(shape, np.float32)
    if isinstance(image, LazyGrey):
        image = image.sampled(mx, my)  # only the pixels these samples read are converted
    n = mx.shape[1]
    if n <= 32000:
        return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(shape)
    # remap rows are limited to 32767 samples: fold long vectors into 2-D maps
    width = 4096
    pad = (-n) % width
    mx = np.pad(mx, ((0, 0), (0, pad)), mode="edge").reshape(-1, width)
    my = np.pad(my, ((0, 0), (0, pad)), mode="edge").reshape(-1, width)
    out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n].reshape(shape)


def refine_quadratic(grey: np.ndarray, points_px, half_px: int, *, smooth: np.ndarray | None = None,
                     iterations: int = 6, max_shift_px: float | None = None) -> SaddleFit:
    """Saddle-surface fit (see module doc). ``half_px``: fit window half-width;
    ``smooth``: the image already smoothed with ``smooth_sigma_px(half_px)``;
    points that end farther than ``max_shift_px`` (default ``half_px``) from
    their start, or not on a saddle, get ``ok = False``."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if smooth is None:
        smooth = smoothed(grey, smooth_sigma_px(half_px))
    max_shift = float(half_px if max_shift_px is None else max_shift_px)
    dx, dy, solver = _design(int(half_px))
    cur = pts.copy()
    det, step = np.zeros(len(pts)), np.zeros((len(pts), 2))
    for _ in range(iterations):
        v = sample(smooth, cur[:, 0:1] + dx[None, :], cur[:, 1:2] + dy[None, :]).astype(np.float64)
        a, b, c, d, e, _f = (v @ solver.T).T
        det = 4 * a * c - b * b
        safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
        step = np.column_stack([(b * e - 2 * c * d) / safe, (b * d - 2 * a * e) / safe])
        step = np.clip(step, -0.5 * half_px, 0.5 * half_px)
        cur += step
        if np.all(np.abs(step) < 1e-3):
            break
    moved = np.hypot(*(cur - pts).T)
    ok = (det < 0) & (moved <= max_shift) & np.all(np.isfinite(cur), axis=1) & _converged(step)
    return SaddleFit(cur, ok, det)


def refine_quadratic_patches(grey: np.ndarray, points_px, half_px: int, *, iterations: int = 6,
                             max_shift_px: float | None = None) -> SaddleFit:
    """:func:`refine_quadratic` on small patches around the points instead of the whole image.

    Each point gets a square patch of the (unsmoothed) float ``grey`` image large enough for its
    fit window, its allowed shift and the smoothing kernel; the patches are stacked into one
    image and smoothed at once, so the cost follows the number of points, not the area they
    are spread over (the same fit as smoothing the image, within float rounding).
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    half_px = int(half_px)
    max_shift = float(half_px if max_shift_px is None else max_shift_px)
    if not len(pts):
        return SaddleFit(np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0))
    sigma = smooth_sigma_px(half_px)
    guard = int(math.ceil(4 * sigma)) + 1      # the Gaussian kernel's reach: blurred across patches
    reach = half_px + guard                    # a fit centre must stay this far inside its patch
    radius = reach + int(math.ceil(max_shift)) + 2
    size = 2 * radius + 1
    h, w = grey.shape
    finite = np.all(np.isfinite(pts), axis=1)
    centre = np.where(finite[:, None], np.round(np.nan_to_num(pts)), 0).astype(np.int64)
    offs = np.arange(-radius, radius + 1)
    ys = _reflect101(centre[:, 1:2] + offs, h)  # the border GaussianBlur uses on a whole image
    xs = _reflect101(centre[:, 0:1] + offs, w)
    stack = grey[ys[:, :, None], xs[:, None, :]].astype(np.float32, copy=False).reshape(-1, size)
    smooth = smoothed(stack, sigma)
    origin = (centre - radius).astype(np.float64)           # patch (0, 0) in image px
    row0 = (np.arange(len(pts)) * size).astype(np.float64)  # patch k starts at this stacked row
    dx, dy, solver = _design(half_px)
    cur = np.where(finite[:, None], pts, origin + radius)
    det, step = np.zeros(len(pts)), np.zeros((len(pts), 2))
    for _ in range(iterations):
        local = np.clip(cur - origin, reach, size - 1 - reach)
        # samples beyond the image edge take the edge's value (BORDER_REPLICATE, as sample())
        sx = np.clip(origin[:, 0:1] + local[:, 0:1] + dx[None, :], 0, w - 1) - origin[:, 0:1]
        sy = np.clip(origin[:, 1:2] + local[:, 1:2] + dy[None, :], 0, h - 1) - origin[:, 1:2]
        sx = np.clip(sx, guard, size - 1 - guard)
        sy = np.clip(sy, guard, size - 1 - guard)
        v = sample(smooth, sx, row0[:, None] + sy).astype(np.float64)
        a, b, c, d, e, _f = (v @ solver.T).T
        det = 4 * a * c - b * b
        safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
        step = np.column_stack([(b * e - 2 * c * d) / safe, (b * d - 2 * a * e) / safe])
        step = np.clip(step, -0.5 * half_px, 0.5 * half_px)
        cur = origin + local + step
        if np.all(np.abs(step) < 1e-3):
            break
    moved = np.hypot(*(cur - pts).T)
    ok = finite & (det < 0) & (moved <= max_shift) & np.all(np.isfinite(cur), axis=1) & _converged(step)
    return SaddleFit(cur, ok, det)


def refine_quadratic_local(grey: np.ndarray, points_px, half_px: int, *,
                           max_shift_px: float | None = None) -> SaddleFit:
    """:func:`refine_quadratic` smoothing only what the fits can reach: one crop around all the
    points when that is smaller than their patches together (a near board), else
    :func:`refine_quadratic_patches` (points spread over the frame). Same result either way."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    half_px = int(half_px)
    max_shift = float(half_px if max_shift_px is None else max_shift_px)
    finite = np.all(np.isfinite(pts), axis=1)
    if not finite.any():
        return refine_quadratic_patches(grey, pts, half_px, max_shift_px=max_shift)
    radius = half_px + int(math.ceil(4 * smooth_sigma_px(half_px))) + 1 + int(math.ceil(max_shift)) + 2
    h, w = grey.shape
    x0, y0 = (max(0, int(math.floor(v)) - radius) for v in np.min(pts[finite], axis=0))
    x1, y1 = (min(n, int(math.ceil(v)) + radius + 1) for v, n in zip(np.max(pts[finite], axis=0), (w, h)))
    if not finite.all() or x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > len(pts) * (2 * radius + 1) ** 2:
        return refine_quadratic_patches(grey, pts, half_px, max_shift_px=max_shift)
    crop = grey[y0:y1, x0:x1]
    fit = refine_quadratic(crop, pts - [x0, y0], half_px, smooth=smoothed(crop, smooth_sigma_px(half_px)),
                           max_shift_px=max_shift)
    return SaddleFit(fit.points_px + [x0, y0], fit.ok, fit.det)


def _converged(step: np.ndarray) -> np.ndarray:
    """Fits whose last step ``(N, 2)`` px was at most :data:`CONVERGED_PX`."""
    return np.hypot(step[:, 0], step[:, 1]) <= CONVERGED_PX


def _reflect101(index: np.ndarray, n: int) -> np.ndarray:
    """Indices folded into ``[0, n)`` as OpenCV's BORDER_REFLECT_101 (``-1 -> 1``, ``n -> n - 2``)."""
    if n == 1:
        return np.zeros_like(index)
    period = 2 * (n - 1)
    i = np.mod(index, period)
    return np.where(i < n, i, period - i)


def refine_cornersubpix(grey: np.ndarray, points_px, half_px: int, *, max_shift_px: float | None = None,
                        **_ignored) -> SaddleFit:
    """OpenCV's ``cornerSubPix`` with a (2h+1)^2 window; ``det`` is not fitted (0)."""
    pts = np.asarray(points_px, dtype=np.float32).reshape(-1, 1, 2)
    if len(pts) == 0:
        return SaddleFit(np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0))
    img = grey.astype(np.float32, copy=False)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    out = cv2.cornerSubPix(img, pts.copy(), (int(half_px), int(half_px)), (-1, -1), criteria)
    out = out.reshape(-1, 2).astype(np.float64)
    moved = np.hypot(*(out - pts.reshape(-1, 2)).T)
    ok = moved <= float(half_px if max_shift_px is None else max_shift_px)
    return SaddleFit(out, ok, np.zeros(len(out)))


REFINERS = {"quadratic": refine_quadratic, "cornersubpix": refine_cornersubpix}

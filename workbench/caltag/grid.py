"""Grid points in square units: homographies, the saddle test, and growth.

A grid point is an integer ``(x, y)`` = ``(col, row)`` in units of one
square (x along the columns, y up the rows, as the board frame); a
homography here maps square units to OpenCV pixels. The same code grows a
lattice before its board placement is known (colours from the quads'
polarity) and the board's grid after it (colours from the layout).

The saddle test sees a point as genuine when the fit converged to a saddle
near the prediction and its four quadrants, sampled 1 code unit from the
point diagonally (inside the squares' plain border rings), have the expected
checker colours with a clear margin: an occluder, the paper margin or a
border cut fails it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from workbench.caltag.layout import UNITS_PER_SQUARE
from workbench.caltag.saddle import sample

# quadrant k = (+,+), (-,+), (-,-), (+,-) covers the square with lower corner (x + dx, y + dy)
_QUAD_SIGN = np.array([(1, 1), (-1, 1), (-1, -1), (1, -1)], float)
_QUAD_CELL = np.array([(0, 0), (-1, 0), (-1, -1), (0, -1)], int)
QUADRANT_OFFSET = 1.0 / UNITS_PER_SQUARE
#: One homography predicts the next ring while it fits the known points within this many
#: squares; beyond (lens distortion) each candidate gets a local homography.
GLOBAL_FIT_SQUARES = 0.02
#: A refined prediction is kept only if it moved at most this many squares (else it slid to
#: another saddle or an occluder's corner).
MAX_MOVE_SQUARES = 0.25
#: The rotated layout's bow-tie is an X only within ~1 code unit of its centre; beyond, the fit
#: finds the saddles between octagon tips and bow-ties (3.5 px off at 15 px cells).
MAX_MOVE_SQUARES_BOWTIE = 1.0 / UNITS_PER_SQUARE

#: ``dark(cx, cy, k)``: whether quadrant ``k`` (0..3 = (+,+), (-,+), (-,-), (+,-) around the
#: point) is dark, given the grid cell ``(cx, cy)`` it lies in. The checker's answer depends on
#: the cell alone; the rotated layout's bow-ties are dark in quadrants 0 and 2 of every point.
DarkFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def checker_dark(parity: int) -> DarkFn:
    """Checker quadrants: the cell ``(cx, cy)`` is dark when ``cx + cy + parity`` is odd."""
    return lambda cx, cy, _k: (cx + cy + parity) % 2 == 1


def bowtie_dark(parity: int) -> DarkFn:
    """Rotated-layout quadrants: the bow-tie fills quadrants 0 and 2 (``parity`` 0) or 1 and 3
    (``parity`` 1: a lattice turned by a quarter turn, or mirrored, relative to the board)."""
    return lambda _cx, _cy, k: (k + parity) % 2 == 0


def project(H, pts) -> np.ndarray:
    """``(N, 2)`` images of ``(N, 2)`` points under homography ``H`` (NaN or inf on its
    vanishing line: the callers' tests then fail, as they should)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    p = np.column_stack([pts, np.ones(len(pts))]) @ np.asarray(H, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3]


def square_px(H, pts) -> np.ndarray:
    """Local side (px) of one square at grid points under ``H``."""
    a = project(H, pts)
    ex = project(H, np.asarray(pts, float) + [1, 0]) - a
    ey = project(H, np.asarray(pts, float) + [0, 1]) - a
    return np.sqrt(np.abs(ex[:, 0] * ey[:, 1] - ex[:, 1] * ey[:, 0]))


def _apply_each(Hs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.einsum("nij,nj->ni", Hs, np.concatenate([pts, np.ones((len(pts), 1))], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3]


def square_px_each(Hs: np.ndarray, pts) -> np.ndarray:
    """:func:`square_px` with one homography per point, ``Hs`` ``(N, 3, 3)``."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    a = _apply_each(Hs, pts)
    ex = _apply_each(Hs, pts + [1, 0]) - a
    ey = _apply_each(Hs, pts + [0, 1]) - a
    return np.sqrt(np.abs(ex[:, 0] * ey[:, 1] - ex[:, 1] * ey[:, 0]))


def fit_homography(grid_xy, px, thresh_px: float):
    """RANSAC homography grid -> px and its inlier mask, refitted on the inliers.

    (OpenCV 5.1's USAC_MAGSAC returns degenerate models on grid-like points.)
    """
    grid_xy = np.asarray(grid_xy, np.float64).reshape(-1, 2)
    px = np.asarray(px, np.float64).reshape(-1, 2)
    if len(px) < 4 or len(np.unique(grid_xy[:, 0])) < 2 or len(np.unique(grid_xy[:, 1])) < 2:
        return None, np.zeros(len(px), bool)
    H, mask = cv2.findHomography(grid_xy, px, cv2.RANSAC if len(px) >= 6 else 0, thresh_px)
    if H is None:
        return None, np.zeros(len(px), bool)
    inl = mask.ravel().astype(bool) if mask is not None else np.ones(len(px), bool)
    if inl.sum() >= 4:
        H2, _ = cv2.findHomography(grid_xy[inl], px[inl], 0)
        H = H2 if H2 is not None else H
    return H, inl


def dlt_homography(src, dst):
    """Least-squares homography ``src -> dst`` (>= 4 points, Hartley-normalised
    DLT); ten times faster than ``cv2.findHomography`` for a handful of points."""
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)

    def norm(p):
        c = p.mean(axis=0)
        s = np.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(axis=1)).mean(), 1e-12)
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

    Ts, Td = norm(src), norm(dst)
    a = src @ Ts[:2, :2].T + Ts[:2, 2]
    b = dst @ Td[:2, :2].T + Td[:2, 2]
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1
    A[0::2, 6:8], A[0::2, 8] = -b[:, :1] * a, -b[:, 0]
    A[1::2, 3:5], A[1::2, 5] = a, 1
    A[1::2, 6:8], A[1::2, 8] = -b[:, 1:] * a, -b[:, 1]
    H = np.linalg.svd(A)[2][-1].reshape(3, 3)
    H = np.linalg.inv(Td) @ H @ Ts
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else None


def local_homography(keys: np.ndarray, px: np.ndarray, x: int, y: int):
    """Homography from the known points nearest to (x, y) on the grid
    (Chebyshev radius 2, else 3, else all; >= 4 points not on one line)."""
    dist = np.max(np.abs(keys - [x, y]), axis=1)
    for radius in (2, 3, 10 ** 6):
        sel = dist <= radius
        k = keys[sel]
        if len(k) >= 4 and len(np.unique(k[:, 0])) >= 2 and len(np.unique(k[:, 1])) >= 2:
            H = dlt_homography(k, px[sel])
            if H is not None:
                return H
    return None


def quadrant_quality(grey, keys, px, Hs, dark: DarkFn, contrast: float | None = None):
    """Saddle test figure of each point: (weakest light quadrant - strongest
    dark quadrant) / ``contrast`` (default: the median light - dark difference
    of these points, returned too). ``Hs``: one homography per point."""
    keys = np.asarray(keys, int).reshape(-1, 2)
    n = len(keys)
    if n == 0:
        return np.zeros(0), contrast or 0.0
    Hs = np.asarray(Hs, float).reshape(n, 3, 3)
    base = np.concatenate([keys, np.ones((n, 1))], axis=1)  # (n, 3)
    vals = np.empty((n, 4))
    b0 = np.einsum("nij,nj->ni", Hs, base)
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate homographies give NaN: test fails
        b0 = b0[:, :2] / b0[:, 2:3]
        for k, (sx, sy) in enumerate(_QUAD_SIGN):
            off = base + [sx * QUADRANT_OFFSET, sy * QUADRANT_OFFSET, 0]
            b = np.einsum("nij,nj->ni", Hs, off)
            b = b[:, :2] / b[:, 2:3]
            pos = np.asarray(px, float) + (b - b0)
            vals[:, k] = sample(grey, pos[:, 0], pos[:, 1])
    cx = keys[:, 0:1] + _QUAD_CELL[None, :, 0]
    cy = keys[:, 1:2] + _QUAD_CELL[None, :, 1]
    is_dark = dark(cx, cy, np.broadcast_to(np.arange(4), cx.shape))
    lo = np.where(is_dark, vals, -np.inf).max(axis=1)
    hi = np.where(~is_dark, vals, np.inf).min(axis=1)
    diff = (np.where(~is_dark, vals, 0).sum(1) - np.where(is_dark, vals, 0).sum(1)) / 2
    if contrast is None:
        contrast = float(np.median(diff))
    return (hi - lo) / max(contrast, 1e-3), contrast


@dataclass
class GridPoints:
    """Known grid points: ``keys`` (N, 2) int (x, y), ``px`` (N, 2), ``quality`` (N,)."""

    keys: np.ndarray
    px: np.ndarray
    quality: np.ndarray


def grow(grey, points: GridPoints, refine, dark: DarkFn, allowed: Callable[[np.ndarray, np.ndarray], np.ndarray],
         contrast: float, *, min_quality: float, max_rounds: int = 30,
         everywhere: np.ndarray | None = None, max_move_squares: float = MAX_MOVE_SQUARES) -> GridPoints:
    """Add the grid points next to known ones that pass the saddle test, ring by ring.

    Predictions come from one homography of all known points while it fits
    them within 2 % of a square, else (strong lens distortion) from local
    homographies of each candidate's nearest known points.
    ``refine(px, square_px) -> (px, ok)`` refines predictions;
    ``allowed(candidates, keys)`` says which ``(N, 2)`` candidates may exist (board bounds).
    ``everywhere``: all the grid points that may exist; when the rings stop
    (an occluding bar), each one still missing is tried once from the
    homography of all known points, and the rings restart from what passed.
    ``max_move_squares``: how far (squares) a refined prediction may move and still be kept.
    """
    found = {(int(x), int(y)): (p, q) for (x, y), p, q in zip(points.keys, points.px, points.quality)}
    tried: set = set()
    h, w = grey.shape
    steps = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    jumped = everywhere is None
    for _ in range(max_rounds):
        keys = np.array(list(found), int)
        pxs = np.array([found[k][0] for k in map(tuple, keys.tolist())])
        ring = {(x + dx, y + dy) for x, y in keys.tolist() for dx, dy in steps} - found.keys() - tried
        tried.update(ring)
        cand = np.array(sorted(ring), int).reshape(-1, 2)
        cand = cand[allowed(cand, keys)]
        if not len(cand) and not jumped:
            jumped = True
            cand = np.array(sorted({tuple(k) for k in np.asarray(everywhere).tolist()} - found.keys()),
                            int).reshape(-1, 2)
        if not len(cand):
            break
        H = dlt_homography(keys, pxs) if len(keys) >= 4 else None
        if H is not None and np.max(np.hypot(*(project(H, keys) - pxs).T)) <= GLOBAL_FIT_SQUARES * np.median(square_px(H, keys)):
            Hs = np.repeat(H[None], len(cand), axis=0)
        else:
            local = [local_homography(keys, pxs, x, y) for x, y in cand.tolist()]
            keep = np.array([L is not None for L in local])
            if not keep.any():
                break
            cand = cand[keep]
            Hs = np.array([L for L in local if L is not None])
        preds = _apply_each(Hs, cand.astype(float))
        sq = square_px_each(Hs, cand)
        inside = (preds[:, 0] >= 1) & (preds[:, 0] <= w - 2) & (preds[:, 1] >= 1) & (preds[:, 1] <= h - 2)
        ref_px, ok = refine(preds, sq)
        q, _ = quadrant_quality(grey, cand, ref_px, Hs, dark, contrast)
        moved = np.hypot(*(ref_px - preds).T)
        good = inside & ok & (q >= min_quality) & (moved <= max_move_squares * sq)
        for i in np.flatnonzero(good):
            found[(int(cand[i, 0]), int(cand[i, 1]))] = (ref_px[i], q[i])
        if not good.any() and jumped:
            break
    order = sorted(found)
    return GridPoints(np.array(order, int).reshape(-1, 2), np.array([found[k][0] for k in order]).reshape(-1, 2),
                      np.array([found[k][1] for k in order]))

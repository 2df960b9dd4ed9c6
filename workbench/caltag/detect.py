"""The CALTag detector: saddle points of a checker CALTag layout in one image.

Conventions: image positions are OpenCV pixels ((0, 0) = centre of the
top-left pixel, x right, y down); grid ``(row, col)`` is the original's (row 0
= bottom edge of the printed grid, col 0 = its left edge); board positions are
board-frame mm (x = col * square_mm, y = row * square_mm).

Pipeline (:func:`detect`):

1. grey float image once; 8-bit contrast-stretched copy for binarisation;
2. at several scales (full, 1/2, 1/4 resolution) a local-mean binarisation in
   both polarities gives convex quads (:mod:`workbench.caltag.quads`);
3. quads sharing corners grow into lattices; their corners are refined to
   sub-pixel saddles (:mod:`workbench.caltag.saddle`);
4. the code dots of every cell are sampled through the cell's homography and
   the whole lattice is placed on the board jointly - all markers, four
   rotations, all offsets - accepting only unambiguous placements
   (:mod:`workbench.caltag.boardmatch`);
5. a robust homography (RANSAC; USAC_MAGSAC in OpenCV 5.1 fails on grid-like points) from the placed points predicts every missing
   grid point (local homographies from found neighbours once some are
   found); each prediction is refined and kept only if it passes a saddle test
   - the fit is a saddle, it stayed near the prediction, and its four
   quadrants have the checker's colours - which is what survives occlusion
   and border cuts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from workbench.caltag.boardmatch import Placement, match_board, sample_cells
from workbench.caltag.layout import UNITS_PER_SQUARE, Layout
from workbench.caltag.quads import find_quads, grow_lattices, to_grey, to_uint8
from workbench.caltag.saddle import REFINERS, sample, smooth_sigma_px, smoothed
from workbench.errors import UserError


@dataclass(frozen=True)
class DetectOptions:
    """Detector settings (defaults are the benchmarked ones).

    ``scales``: downsampling factors at which quads are searched (1 = full
    resolution); ``block_px``/``offset``: local-mean window (px at that scale)
    and grey-level margin of the binarisation; ``refiner``: ``quadratic`` or
    ``cornersubpix``; ``window_frac``: saddle-fit half-window as a fraction of
    the local square size (clipped to ``[2, max_window_px]`` px);
    ``min_quality``: saddle test - weakest light/dark quadrant difference as a
    fraction of the board's contrast; ``max_error_rate``/``z_chance``: joint
    board-match acceptance (see :func:`workbench.caltag.boardmatch.match_board`);
    ``grow``: predict and test the grid points not seen on a quad.
    """

    scales: tuple[int, ...] = (1, 2, 4)
    block_px: int = 31
    offset: int = 6
    refiner: str = "quadratic"
    window_frac: float = 0.12
    max_window_px: int = 10
    min_quality: float = 0.3
    max_error_rate: float = 0.25
    z_chance: float = 6.0
    grow: bool = True

    def __post_init__(self):
        if self.refiner not in REFINERS:
            raise UserError(f"refiner must be one of {', '.join(REFINERS)} (got {self.refiner!r})")


@dataclass
class Detection:
    """Saddle points found in one image (see module doc for conventions).

    ``rows``/``cols`` (N,) int grid indices, ``image_px`` (N, 2) px,
    ``board_mm`` (N, 2) mm, ``quality`` (N,) in [0, 1] (weakest quadrant
    contrast relative to the board's); ``ids`` marker IDs read exactly (CRC
    equivalent); ``rotation`` quarter turns (counter-clockwise, image y up) of
    the board's +x axis from the image's +x axis, or None; ``homography`` 3x3
    board mm -> px or None; ``n_inliers`` points within the homography's
    threshold; ``residual_px`` RMS distance of those points to it.
    """

    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    board_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    quality: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ids: list[int] = field(default_factory=list)
    rotation: int | None = None
    homography: np.ndarray | None = None
    n_inliers: int = 0
    residual_px: float = float("nan")

    @property
    def ok(self) -> bool:
        return len(self.rows) >= 4

    def __len__(self) -> int:
        return len(self.rows)

    def to_json(self, image_path: str) -> dict:
        """The issue's JSON object for one image."""
        points = [{"row": int(r), "col": int(c), "x": float(p[0]), "y": float(p[1]),
                   "x_mm": float(m[0]), "y_mm": float(m[1]), "quality": round(float(q), 4)}
                  for r, c, p, m, q in zip(self.rows, self.cols, self.image_px, self.board_mm, self.quality)]
        return {"image": str(image_path), "ok": self.ok, "points": points, "ids": list(self.ids), "error": None}


def detect(image: np.ndarray, layout: Layout, options: DetectOptions | None = None) -> Detection:
    """Detect the checker CALTag ``layout`` in ``image`` (grey or BGR, 8/16-bit or float).

    Returns an empty :class:`Detection` when the marker is not found.
    """
    opts = options or DetectOptions()
    if layout.kind != "checker":
        raise UserError(f"the detector reads checker layouts only (this layout is {layout.kind!r}); "
                        "make one with `workbench marker create --layout checker`")
    grey = to_grey(image)
    grey8 = to_uint8(grey)
    placements = _placements(grey, grey8, layout, opts)
    if not placements:
        return Detection()
    return _grid_points(grey, layout, placements, opts)


# ---- candidate placements -------------------------------------------------------
def _window_px(square_px, opts: DetectOptions) -> np.ndarray:
    return np.clip(np.round(np.asarray(square_px, float) * opts.window_frac), 2, opts.max_window_px).astype(int)


def _placements(grey, grey8, layout: Layout, opts: DetectOptions) -> list[Placement]:
    found = []
    for s in opts.scales:
        small = grey8 if s == 1 else cv2.resize(grey8, None, fx=1 / s, fy=1 / s, interpolation=cv2.INTER_AREA)
        if min(small.shape) < 16:
            continue
        quads = find_quads(small, block_px=opts.block_px, offset=opts.offset, scale=s)
        for lat in grow_lattices(quads):
            refined = refine_points(grey, lat.points_px, np.full(len(lat.points), lat.cell_px), opts)
            pts = np.where(refined.ok[:, None], refined.points_px, lat.points_px)
            lat = type(lat)(lat.cells, lat.dark, lat.points, pts, lat.cell_px)
            placed = match_board(lat, sample_cells(grey, lat, layout.spec.side), layout,
                                 max_error_rate=opts.max_error_rate, z_chance=opts.z_chance)
            if placed is not None and len(placed.rows):
                found.append(placed)
    found.sort(key=lambda p: p.errors - p.n_dots)  # most well-read dots first
    return found


@dataclass(frozen=True)
class _Refined:
    points_px: np.ndarray
    ok: np.ndarray


def refine_points(grey, points_px, square_px, opts: DetectOptions) -> _Refined:
    """Refine saddles with windows sized by each point's square size (px)."""
    pts = np.asarray(points_px, float).reshape(-1, 2)
    out, ok = pts.copy(), np.zeros(len(pts), bool)
    windows = _window_px(square_px, opts)
    refiner = REFINERS[opts.refiner]
    h, w = grey.shape
    for hw in np.unique(windows):
        sel = windows == hw
        p = pts[sel]
        pad = int(4 * hw + 8)
        x0 = int(max(0, math.floor(p[:, 0].min()) - pad))
        y0 = int(max(0, math.floor(p[:, 1].min()) - pad))
        x1 = int(min(w, math.ceil(p[:, 0].max()) + pad + 1))
        y1 = int(min(h, math.ceil(p[:, 1].max()) + pad + 1))
        if x1 <= x0 or y1 <= y0:
            continue
        crop = grey[y0:y1, x0:x1]
        kwargs = {"smooth": smoothed(crop, smooth_sigma_px(int(hw)))} if opts.refiner == "quadratic" else {}
        fit = refiner(crop, p - [x0, y0], int(hw), max_shift_px=0.3 * float(np.median(np.asarray(square_px)[sel])),
                      **kwargs)
        out[sel] = fit.points_px + [x0, y0]
        inside = (out[sel][:, 0] >= 0) & (out[sel][:, 0] <= w - 1) & (out[sel][:, 1] >= 0) & (out[sel][:, 1] <= h - 1)
        ok[sel] = fit.ok & inside
    return _Refined(out, ok)


# ---- grid points --------------------------------------------------------------
def _project(H, pts_mm) -> np.ndarray:
    p = np.column_stack([pts_mm, np.ones(len(pts_mm))]) @ np.asarray(H).T
    return p[:, :2] / p[:, 2:3]


def _square_px(H, pts_mm, square_mm) -> np.ndarray:
    """Local square side (px) at board points under homography H."""
    a = _project(H, pts_mm)
    bx = _project(H, pts_mm + [square_mm, 0])
    by = _project(H, pts_mm + [0, square_mm])
    ex, ey = bx - a, by - a
    return np.sqrt(np.abs(ex[:, 0] * ey[:, 1] - ex[:, 1] * ey[:, 0]))


def _fit_homography(board_mm, px, thresh_px):
    if len(px) < 4:
        return None, np.zeros(len(px), bool)
    H, mask = cv2.findHomography(board_mm, px, cv2.RANSAC if len(px) >= 6 else 0, thresh_px)
    if H is None:
        return None, np.zeros(len(px), bool)
    inl = mask.ravel().astype(bool) if mask is not None else np.ones(len(px), bool)
    if inl.sum() >= 4:
        H2, _ = cv2.findHomography(board_mm[inl], px[inl], 0)
        H = H2 if H2 is not None else H
    return H, inl


def _quadrant_quality(grey, layout: Layout, rows, cols, px, H_list, contrast=None):
    """Saddle test: (weakest light - strongest dark quadrant) / board contrast.

    Quadrants are sampled 1.5 code units diagonally from the point, inside the
    border rings of the four squares, through each point's homography.
    """
    s = layout.square_mm
    d = 1.5 * s / UNITS_PER_SQUARE
    offs = np.array([(d, d), (-d, d), (-d, -d), (d, -d)])
    mm = layout.point_mm(rows, cols)
    samples = np.empty((len(rows), 4))
    for k, (ox, oy) in enumerate(offs):
        pos = np.empty((len(rows), 2))
        for i, H in enumerate(H_list):
            a = _project(H, mm[i:i + 1])[0]
            b = _project(H, mm[i:i + 1] + [ox, oy])[0]
            pos[i] = px[i] + (b - a)
        samples[:, k] = sample(grey, pos[:, 0], pos[:, 1])
    # quadrant k covers square (row + dr, col + dc); dark when (r + c) is odd
    dr = np.array([0, 0, -1, -1])
    dc = np.array([0, -1, -1, 0])
    dark = ((rows[:, None] + dr[None, :] + cols[:, None] + dc[None, :]) % 2) == 1
    lo = np.where(dark, samples, -np.inf).max(axis=1)
    hi = np.where(~dark, samples, np.inf).min(axis=1)
    mean_diff = np.where(~dark, samples, 0).sum(1) / 2 - np.where(dark, samples, 0).sum(1) / 2
    if contrast is None:
        contrast = float(np.median(mean_diff)) if len(mean_diff) else 0.0
    return (hi - lo) / max(contrast, 1e-3), contrast


def _merge_placements(placements: list[Placement], layout: Layout):
    """Grid points of the best placement plus those of others that agree with it."""
    best = placements[0]
    found = {(int(r), int(c)): p for r, c, p in zip(best.rows, best.cols, best.points_px)}
    ids, rotation = set(best.exact_ids), best.rotation
    for other in placements[1:]:
        keys = list(found)
        mm = layout.point_mm(*np.array(keys).T)
        H, _ = _fit_homography(mm, np.array([found[k] for k in keys]), 1e9) if len(keys) >= 4 else (None, None)
        o_mm = layout.point_mm(other.rows, other.cols)
        if H is None:
            shared = [(found[(r, c)], p) for r, c, p in zip(other.rows, other.cols, other.points_px) if (r, c) in found]
            agree = len(shared) > 0 and all(np.hypot(*(a - b)) < 3 for a, b in shared)
        else:
            tol = 0.25 * np.median(_square_px(H, o_mm, layout.square_mm))
            agree = np.median(np.hypot(*(_project(H, o_mm) - other.points_px).T)) < tol
        if agree:
            for r, c, p in zip(other.rows, other.cols, other.points_px):
                found.setdefault((int(r), int(c)), p)
            ids |= set(other.exact_ids)
    return found, sorted(ids)


def _grid_points(grey, layout: Layout, placements, opts: DetectOptions) -> Detection:
    found, ids = _merge_placements(placements, layout)
    keys = np.array(sorted(found), int)
    rows, cols = keys[:, 0], keys[:, 1]
    px = np.array([found[(r, c)] for r, c in keys])
    mm = layout.point_mm(rows, cols)
    H, _ = _fit_homography(mm, px, 3.0)
    if H is None:
        return Detection()
    sq = _square_px(H, mm, layout.square_mm)
    ref = refine_points(grey, px, sq, opts)
    quality, contrast = _quadrant_quality(grey, layout, rows, cols, ref.points_px, [H] * len(rows))
    keep = ref.ok & (quality >= opts.min_quality)
    rows, cols, px, quality = rows[keep], cols[keep], ref.points_px[keep], quality[keep]
    if opts.grow and len(rows) >= 4:
        rows, cols, px, quality = _grow(grey, layout, rows, cols, px, quality, contrast, opts)
    mm = layout.point_mm(rows, cols)
    sq_px = float(np.median(_square_px(H, mm, layout.square_mm))) if len(rows) else 1.0
    H, inl = _fit_homography(mm, px, max(1.0, 0.05 * sq_px))
    if H is not None:
        res = np.hypot(*(_project(H, mm[inl]) - px[inl]).T)
        residual = float(np.sqrt(np.mean(res ** 2))) if len(res) else float("nan")
    else:
        residual = float("nan")
    order = np.lexsort((cols, rows))
    return Detection(rows[order].astype(int), cols[order].astype(int), px[order], mm[order], np.clip(quality[order], 0, 1),
                     ids, _rotation(H, layout), H, int(inl.sum()), residual)


def _rotation(H, layout: Layout) -> int | None:
    if H is None:
        return None
    c = layout.centre_mm()[None, :]
    d = _project(H, c + [layout.square_mm, 0]) - _project(H, c)
    return int(round(math.degrees(math.atan2(-d[0, 1], d[0, 0])) / 90.0)) % 4


def _grow(grey, layout: Layout, rows, cols, px, quality, contrast, opts: DetectOptions):
    """Predict, refine and saddle-test the missing grid points, ring by ring."""
    found = {(int(r), int(c)): (p, q) for r, c, p, q in zip(rows, cols, px, quality)}
    all_r, all_c = layout.grid_indices()
    tried = set()
    for _ in range(layout.rows + layout.cols + 2):
        cand, preds, Hs = [], [], []
        keys = np.array(list(found), int)
        for r, c in zip(all_r.tolist(), all_c.tolist()):
            if (r, c) in found or (r, c) in tried:
                continue
            near = np.max(np.abs(keys - [r, c]), axis=1)
            if near.min() > 1:
                continue
            H = _local_homography(layout, keys, found, r, c)
            if H is None:
                continue
            cand.append((r, c))
            preds.append(_project(H, layout.point_mm([r], [c]))[0])
            Hs.append(H)
        if not cand:
            break
        tried.update(cand)
        cr, cc = np.array(cand).T
        preds = np.array(preds)
        mm = layout.point_mm(cr, cc)
        sq = np.array([_square_px(H, mm[i:i + 1], layout.square_mm)[0] for i, H in enumerate(Hs)])
        inside = (preds[:, 0] >= 0) & (preds[:, 0] <= grey.shape[1] - 1) & (preds[:, 1] >= 0) & \
                 (preds[:, 1] <= grey.shape[0] - 1)
        ref = refine_points(grey, preds, sq, opts)
        q, _ = _quadrant_quality(grey, layout, cr, cc, ref.points_px, Hs, contrast)
        moved = np.hypot(*(ref.points_px - preds).T)
        good = inside & ref.ok & (q >= opts.min_quality) & (moved <= 0.25 * sq)
        for i in np.flatnonzero(good):
            found[(int(cr[i]), int(cc[i]))] = (ref.points_px[i], q[i])
        if not good.any():
            break
    keys = sorted(found)
    rows = np.array([k[0] for k in keys], int)
    cols = np.array([k[1] for k in keys], int)
    return rows, cols, np.array([found[k][0] for k in keys]), np.array([found[k][1] for k in keys])


def _local_homography(layout: Layout, keys, found, r, c):
    """Homography from the found points nearest to (r, c) in the grid (>= 4, not on one line)."""
    dist = np.max(np.abs(keys - [r, c]), axis=1)
    for radius in (2, 3, max(layout.rows, layout.cols) + 1):
        sel = keys[dist <= radius]
        if len(sel) >= 4 and len(np.unique(sel[:, 0])) >= 2 and len(np.unique(sel[:, 1])) >= 2:
            mm = layout.point_mm(sel[:, 0], sel[:, 1])
            px = np.array([found[(int(a), int(b))][0] for a, b in sel])
            H, _ = cv2.findHomography(mm, px, 0)
            if H is not None:
                return H
    return None

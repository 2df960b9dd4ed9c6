"""The printed pattern as a function of board position, and raster images of it.

:func:`pattern_intensity` is the single definition of what a layout looks like
(0 = ink, 1 = paper, before the layout's black/white levels); the PDF writer's
vector shapes, the raster renderer and the scene renderer all agree with it.
"""

from __future__ import annotations

import numpy as np

from workbench.caltag.layout import BOWTIE_LEG_UNITS, OCTAGON_HALF_WIDTH_UNITS, UNITS_PER_SQUARE, Layout


def _code_bit(layout: Layout, r: np.ndarray, c: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For cell-local units (u right, v up, 0..8), whether a point is on a code dot
    of marker (r, c) and the dot's bit value."""
    n = layout.spec.side
    lo = (UNITS_PER_SQUARE - n) / 2
    j = np.floor(u - lo).astype(int)
    ib = np.floor(v - lo).astype(int)
    inside = (j >= 0) & (j < n) & (ib >= 0) & (ib < n) & (r >= 0) & (r < layout.rows) & (c >= 0) & (c < layout.cols)
    grids = layout.code_grids()
    rr, cc = np.clip(r, 0, layout.rows - 1), np.clip(c, 0, layout.cols - 1)
    bit = grids[rr, cc, np.clip(n - 1 - ib, 0, n - 1), np.clip(j, 0, n - 1)]
    return inside, bit.astype(bool)


def _checker(layout: Layout, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    s = layout.square_mm
    fx, fy = x / s, y / s
    c, r = np.floor(fx).astype(int), np.floor(fy).astype(int)
    white = (r + c) % 2 == 0  # marker (r, c) is black when (r + 1) + (c + 1) is odd
    on_dot, bit = _code_bit(layout, r, c, (fx - c) * UNITS_PER_SQUARE, (fy - r) * UNITS_PER_SQUARE)
    white = np.where(on_dot, bit, white)
    x0, y0, x1, y1 = layout.extent_mm()
    inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    return np.where(inside, white, True)


def _rotated(layout: Layout, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    unit = layout.dot_mm
    ux, uy = x / unit, y / unit
    c = np.floor(ux / UNITS_PER_SQUARE).astype(int)
    r = np.floor(uy / UNITS_PER_SQUARE).astype(int)
    dx = ux - (UNITS_PER_SQUARE * c + 4)
    dy = uy - (UNITS_PER_SQUARE * r + 4)
    in_cell = (r >= 0) & (r < layout.rows) & (c >= 0) & (c < layout.cols)
    octagon = in_cell & (np.abs(dx) + np.abs(dy) <= 4) & (np.abs(dx) <= OCTAGON_HALF_WIDTH_UNITS) \
        & (np.abs(dy) <= OCTAGON_HALF_WIDTH_UNITS)
    # Diamond frame: a along the bottom-right edge, b along the bottom-left, 0..8 each.
    a = (dx + dy + 4)
    b = (dy - dx + 4)
    on_dot, bit = _code_bit(layout, r, c, a, b)
    black = octagon & ~(on_dot & bit)
    # Bow-ties: lower-left and upper-right right triangles at every grid point.
    gx = np.clip(np.round(ux / UNITS_PER_SQUARE), 0, layout.cols)
    gy = np.clip(np.round(uy / UNITS_PER_SQUARE), 0, layout.rows)
    ex, ey = ux - UNITS_PER_SQUARE * gx, uy - UNITS_PER_SQUARE * gy
    same_sign = ((ex >= 0) & (ey >= 0)) | ((ex <= 0) & (ey <= 0))
    bowtie = same_sign & (np.abs(ex) + np.abs(ey) <= BOWTIE_LEG_UNITS)
    return ~(black | bowtie)


def pattern_intensity(layout: Layout, x_mm, y_mm) -> np.ndarray:
    """Paper (True) or ink (False) at board-frame points; outside the pattern is paper."""
    x = np.asarray(x_mm, dtype=float)
    y = np.asarray(y_mm, dtype=float)
    return (_checker if layout.kind == "checker" else _rotated)(layout, x, y)


def rasterize(layout: Layout, px_per_mm: float, *, margin_mm: float = 0.0, supersample: int = 1,
              levels: bool = False) -> np.ndarray:
    """The pattern as an image, top row = top of the printed page.

    Pixel ``(i, j)`` has its centre at board ``x = x_min + (j + 0.5)/px_per_mm``,
    ``y = y_max - (i + 0.5)/px_per_mm`` over the extent grown by ``margin_mm``.
    With ``supersample = n`` each pixel averages n x n samples (anti-aliasing);
    with 1 every pixel takes the colour at its centre (exact edges). Returns
    float32 in [0, 1]; with ``levels`` the layout's black/white levels apply.
    """
    x0, y0, x1, y1 = layout.extent_mm()
    x0, y0, x1, y1 = x0 - margin_mm, y0 - margin_mm, x1 + margin_mm, y1 + margin_mm
    w = int(round((x1 - x0) * px_per_mm))
    h = int(round((y1 - y0) * px_per_mm))
    n = max(1, int(supersample))
    offs = (np.arange(n) + 0.5) / n
    xs = x0 + (np.arange(w)[:, None] + offs[None, :]).ravel() / px_per_mm
    ys = y1 - (np.arange(h)[:, None] + offs[None, :]).ravel() / px_per_mm
    img = pattern_intensity(layout, xs[None, :], ys[:, None]).astype(np.float32)
    img = img.reshape(h, n, w, n).mean(axis=(1, 3))
    if levels:
        img = layout.black_level + (layout.white_level - layout.black_level) * img
    return img

"""What is printed on the board plane: the CALTag pattern or any raster texture,
with the cell keys that make adaptive super-sampling exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from workbench.caltag.layout import BOWTIE_LEG_UNITS, UNITS_PER_SQUARE, Layout
from workbench.caltag.raster import pattern_intensity
from workbench.errors import UserError
from workbench.simulate.options import SceneOptions


@dataclass(frozen=True)
class PrintedSheet:
    """What is printed on the board plane: the sheet's box ``(x0, y0, x1, y1)`` mm,
    its grey ``intensity(x_mm, y_mm)`` (0 ink .. 1 paper) and ``cell_keys(x_mm, y_mm)``:
    integer cell indices of line families on whose cells the print is constant
    (for exact adaptive super-sampling)."""

    box_mm: tuple
    intensity: Callable[[np.ndarray, np.ndarray], np.ndarray]
    cell_keys: Callable[[np.ndarray, np.ndarray], list[np.ndarray]]


def caltag_sheet(layout: Layout, options: SceneOptions) -> PrintedSheet:
    """The CALTag pattern with its layout's grey levels, on paper of ``sheet_margin_mm``."""
    margin = layout.square_mm / 2 if options.sheet_margin_mm is None else float(options.sheet_margin_mm)
    x0, y0, x1, y1 = layout.extent_mm()
    lo, hi = layout.black_level, layout.white_level
    return PrintedSheet((x0 - margin, y0 - margin, x1 + margin, y1 + margin),
                        lambda x, y: lo + (hi - lo) * pattern_intensity(layout, x, y),
                        lambda x, y: _cell_keys(layout, x, y))


def texture_sheet(texture, extent_mm, margin_mm: float = 0.0) -> PrintedSheet:
    """A raster image printed over ``extent_mm = (x0, y0, x1, y1)`` (board mm) with
    ``margin_mm`` of paper around it. ``texture`` is 2-D grey (uint8 or 0..1 float),
    row 0 at the top (y = y1), column 0 at the left (x = x0); every texel is a
    uniform square of ink (nearest lookup: exact for board images such as
    ``cv2.aruco.CharucoBoard.generateImage``)."""
    tex = np.asarray(texture)
    if tex.ndim != 2 or min(tex.shape) < 1:
        raise UserError("texture: a 2-D grey image is needed (convert colour images to grey first)")
    tex = tex.astype(float) / 255.0 if tex.dtype == np.uint8 else tex.astype(float)
    x0, y0, x1, y1 = (float(v) for v in extent_mm)
    if not (x1 > x0 and y1 > y0):
        raise UserError(f"texture extent must have x1 > x0 and y1 > y0 (got {extent_mm})")
    rows, cols = tex.shape
    sx, sy = cols / (x1 - x0), rows / (y1 - y0)

    def intensity(x, y):
        j = np.floor((x - x0) * sx).astype(np.intp)
        i = np.floor((y1 - y) * sy).astype(np.intp)
        inside = (j >= 0) & (j < cols) & (i >= 0) & (i < rows)
        return np.where(inside, tex[np.clip(i, 0, rows - 1), np.clip(j, 0, cols - 1)], 1.0)

    def keys(x, y):
        return [np.floor((x - x0) * sx), np.floor((y1 - y) * sy)]
    m = float(margin_mm)
    return PrintedSheet((x0 - m, y0 - m, x1 + m, y1 + m), intensity, keys)


def _cell_keys(layout: Layout, bx: np.ndarray, by: np.ndarray) -> list[np.ndarray]:
    """Integer cell indices, one array per family of parallel lines, such that
    the pattern is constant on each intersection of cells (all are convex).

    Checker: square edges and code dots lie on the dot grid (half-dot grid
    when the code is offset by half a dot, e.g. 9-bit codes). Rotated (in dot
    units): cell edges, bow-tie legs and the bow-ties' nearest-point switch on
    multiples of 4; the octagons' cut tips at 8k +- 0.5; octagon edges and code
    dots on the dot (or half-dot) grid of both diagonals; the bow-ties'
    hypotenuses at x + y = 8k +- leg."""
    lo = (UNITS_PER_SQUARE - layout.spec.side) / 2
    k = 1.0 if lo == int(lo) else 2.0
    ux, uy = bx / layout.dot_mm, by / layout.dot_mm
    if layout.kind == "checker":
        return [np.floor(k * ux), np.floor(k * uy)]
    d, e = ux + uy, uy - ux
    eighth = lambda v: np.floor(v / UNITS_PER_SQUARE)  # noqa: E731
    return [np.floor(ux / 4), np.floor(uy / 4), eighth(ux - 0.5), eighth(ux + 0.5), eighth(uy - 0.5),
            eighth(uy + 0.5), np.floor(k * d), np.floor(k * e), eighth(d - BOWTIE_LEG_UNITS),
            eighth(d + BOWTIE_LEG_UNITS)]

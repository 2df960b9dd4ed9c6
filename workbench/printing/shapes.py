"""The pattern as vector shapes, in board-frame millimetres.

The shapes agree with :func:`workbench.caltag.raster.pattern_intensity`: the
ink is the *even-odd* union of the returned polygons (holes are polygons lying
inside a larger one, e.g. white code dots on a black square). Each polygon is a
list of ``(x, y)`` mm vertices.
"""

from __future__ import annotations

from workbench.caltag.layout import BOWTIE_LEG_UNITS, OCTAGON_HALF_WIDTH_UNITS, UNITS_PER_SQUARE, Layout

Polygon = list[tuple[float, float]]


def _rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def _runs(flags) -> list[tuple[int, int]]:
    """``(start, stop)`` index ranges of consecutive True values."""
    runs, start = [], None
    for i, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            runs.append((start, i))
            start = None
    return runs


def _dot_runs(layout: Layout, r: int, c: int, square_white: bool):
    """For marker (r, c): runs ``(ib, j0, j1)`` of code dots whose colour differs
    from the square (dot row ib counted from the bottom, columns j0..j1-1)."""
    n = layout.spec.side
    grid = layout.code_grids()[r, c]
    for ib in range(n):
        row_bits = grid[n - 1 - ib]
        for j0, j1 in _runs(bool(b) != square_white for b in row_bits):
            yield ib, j0, j1


def checker_polygons(layout: Layout) -> list[Polygon]:
    """Black squares (clipped to the extent), white dots on them, black dots on white squares."""
    s, unit = layout.square_mm, layout.dot_mm
    x0, y0, x1, y1 = layout.extent_mm()
    lo = (UNITS_PER_SQUARE - layout.spec.side) / 2
    polys = []
    for r in range(-1, layout.rows + 1):
        for c in range(-1, layout.cols + 1):
            white = (r + c) % 2 == 0
            if not white:
                polys.append(_rect(max(c * s, x0), max(r * s, y0), min((c + 1) * s, x1), min((r + 1) * s, y1)))
            if 0 <= r < layout.rows and 0 <= c < layout.cols:
                for ib, j0, j1 in _dot_runs(layout, r, c, white):
                    polys.append(_rect(c * s + (lo + j0) * unit, r * s + (lo + ib) * unit,
                                       c * s + (lo + j1) * unit, r * s + (lo + ib + 1) * unit))
    return polys


def _octagon(cx: float, cy: float, unit: float) -> Polygon:
    a, b = OCTAGON_HALF_WIDTH_UNITS * unit, (4 - OCTAGON_HALF_WIDTH_UNITS) * unit
    pts = [(a, -b), (a, b), (b, a), (-b, a), (-a, b), (-a, -b), (-b, -a), (b, -a)]
    return [(cx + dx, cy + dy) for dx, dy in pts]


def rotated_polygons(layout: Layout) -> list[Polygon]:
    """Black octagons with their white code dots (diamonds) and a bow-tie at every grid point."""
    unit, n = layout.dot_mm, layout.spec.side
    lo = (UNITS_PER_SQUARE - n) / 2
    half = UNITS_PER_SQUARE / 2
    polys = []
    for r in range(layout.rows):
        for c in range(layout.cols):
            cx, cy = (UNITS_PER_SQUARE * c + half) * unit, (UNITS_PER_SQUARE * r + half) * unit
            polys.append(_octagon(cx, cy, unit))
            # Diamond frame: a = dx + dy + 4, b = dy - dx + 4 (units), so dx = (a - b)/2, dy = (a + b)/2 - 4.
            for ib, j0, j1 in _dot_runs(layout, r, c, square_white=False):
                corners = [(lo + j0, lo + ib), (lo + j1, lo + ib), (lo + j1, lo + ib + 1), (lo + j0, lo + ib + 1)]
                polys.append([(cx + (a - b) / 2 * unit, cy + ((a + b) / 2 - half) * unit) for a, b in corners])
    leg = BOWTIE_LEG_UNITS * unit
    for gy in range(layout.rows + 1):
        for gx in range(layout.cols + 1):
            x, y = gx * layout.square_mm, gy * layout.square_mm
            polys.append([(x, y), (x - leg, y), (x, y - leg)])
            polys.append([(x, y), (x + leg, y), (x, y + leg)])
    return polys


def pattern_polygons(layout: Layout) -> list[Polygon]:
    """Ink polygons of ``layout`` (even-odd fill), board-frame mm."""
    return checker_polygons(layout) if layout.kind == "checker" else rotated_polygons(layout)


def origin_dot_mm(layout: Layout) -> tuple[float, float, float]:
    """``(x, y, radius)`` mm of the dot marking the origin saddle, placed as the
    original generator does: 1/8 square in from the half-square box's corner."""
    s = layout.square_mm
    return (-0.375 * s, -0.375 * s, s / 40)


"""Page sizes and the plan that places a pattern on one page or tiles it over several.

All sizes are millimetres. Page coordinates: origin at the bottom-left corner
of the (oriented) page, x right, y up, as in PDF. Board coordinates follow the
board frame (origin at the bottom-left saddle, y up the rows), so a tile is a
plain translation from board to page.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from workbench.caltag.layout import Layout
from workbench.errors import UserError

PAGE_SIZES_MM = {"a4": (210.0, 297.0), "a3": (297.0, 420.0), "letter": (215.9, 279.4)}
PAGE_MARGIN_MM = 6.0      # most office printers reach to within ~5 mm of the edge
CROP_SPACE_MM = 5.0       # crop and alignment marks live in this strip around the printed area
BAND_MM = 26.0            # bottom band: print instruction, scale bar, description
TILED_BAND_MM = 36.0      # ... and on tiled sheets the assembly instructions and the page map
TILE_OVERLAP_MM = 10.0    # printed on both neighbouring sheets, for taping them together
MIN_QUIET_MM = 3.0
#: White border around the printed pattern, in squares. Half a square is what every detector
#: figure in docs/benchmarks.md was measured with (the simulator's sheet margin); the detector's
#: own measurement of the minimum it needs will replace it.
QUIET_ZONE_SQUARES = 0.5
MIN_PAGE_MM = 148.0       # room for the 100 mm scale bar and the page map
MAX_PAGE_MM = 5000.0
MAX_PAGES = 64            # beyond this, printing by tiles is not a sensible way to make the marker
_CUSTOM = re.compile(r"^\s*(\d+(?:\.\d*)?)\s*x\s*(\d+(?:\.\d*)?)\s*mm\s*$", re.IGNORECASE)


def parse_page(page: str) -> tuple[float, float]:
    """``(width_mm, height_mm)`` of ``a4``, ``a3``, ``letter`` or a custom ``WxHmm`` (portrait order kept)."""
    key = str(page).strip().lower()
    if key in PAGE_SIZES_MM:
        return PAGE_SIZES_MM[key]
    match = _CUSTOM.match(key)
    if not match:
        raise UserError(f"--page {page!r} is unknown; use a4, a3, letter or a custom size like 600x900mm")
    w, h = float(match.group(1)), float(match.group(2))
    if not (MIN_PAGE_MM <= min(w, h) and max(w, h) <= MAX_PAGE_MM):
        raise UserError(f"--page {page!r}: each side must be between {MIN_PAGE_MM:g} and {MAX_PAGE_MM:g} mm")
    return w, h


def quiet_zone_mm(layout: Layout) -> float:
    """White border kept around the pattern: ``QUIET_ZONE_SQUARES`` of a square (at least 3 mm)."""
    return max(QUIET_ZONE_SQUARES * layout.square_mm, MIN_QUIET_MM)


def printed_box_mm(layout: Layout) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` board mm of the pattern plus its quiet zone: the cut line."""
    x0, y0, x1, y1 = layout.extent_mm()
    q = quiet_zone_mm(layout)
    return (x0 - q, y0 - q, x1 + q, y1 + q)


def to_sheet_frame(x: float, y: float, turned: bool) -> tuple[float, float]:
    """Board mm -> sheet-frame mm: the same, or turned 90 degrees clockwise
    (board x runs down the sheet, board y to the right) when ``turned``."""
    return (y, -x) if turned else (x, y)


def sheet_box_mm(layout: Layout, turned: bool) -> tuple[float, float, float, float]:
    """:func:`printed_box_mm` in the sheet frame (see :func:`to_sheet_frame`)."""
    x0, y0, x1, y1 = printed_box_mm(layout)
    return (y0, -x1, y1, -x0) if turned else (x0, y0, x1, y1)


@dataclass(frozen=True)
class Tile:
    """One sheet: the rectangle of the pattern it shows (sheet frame, see
    :func:`to_sheet_frame`) and where that lands on the page."""

    index: int            # 0-based page number
    row: int              # tile row counted from the top of the pattern
    col: int              # tile column counted from the left
    board_mm: tuple[float, float, float, float]  # (x0, y0, x1, y1) shown on this page, sheet frame
    offset_mm: tuple[float, float]               # page = sheet frame + offset

    @property
    def label(self) -> str:
        """Sheet name: row letter from the top, column number from the left (A1, A2, B1 ...)."""
        return f"{chr(ord('A') + self.row)}{self.col + 1}"


@dataclass(frozen=True)
class PagePlan:
    """How a layout is printed: oriented page size, whether the pattern is turned
    90 degrees on the sheet, and one :class:`Tile` per page. ``reason`` says in
    words why this many sheets (printed by ``marker create`` and the TUI)."""

    page_mm: tuple[float, float]
    landscape: bool
    tiles_x: int
    tiles_y: int
    overlap_mm: float
    tiles: tuple[Tile, ...]
    turned: bool = False
    reason: str = ""

    @property
    def n_pages(self) -> int:
        return len(self.tiles)

    @property
    def tiled(self) -> bool:
        return self.n_pages > 1


def band_height_mm(plan: "PagePlan") -> float:
    """Height of the text band at the bottom of the plan's sheets."""
    return TILED_BAND_MM if plan.tiled else BAND_MM


def content_area_mm(page_mm: tuple[float, float], tiled: bool = False) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` page mm where the pattern may go (inside margins, crop space and band)."""
    w, h = page_mm
    m, c = PAGE_MARGIN_MM, CROP_SPACE_MM
    return (m + c, m + (TILED_BAND_MM if tiled else BAND_MM) + c, w - m - c, h - m - c)


def _tile_count(box: float, area: float, overlap: float) -> int:
    if box <= area + 1e-9:
        return 1
    return math.ceil((box - overlap) / (area - overlap) - 1e-9)


def _sheets(box: tuple[float, float, float, float], page_mm: tuple[float, float], overlap: float) -> tuple[int, int]:
    """``(nx, ny)`` sheets across and down for a sheet-frame box (counted, not built):
    one sheet if it fits, else tiles of the smaller content area of tiled sheets."""
    for tiled in (False, True):
        ax0, ay0, ax1, ay1 = content_area_mm(page_mm, tiled)
        nx = _tile_count(box[2] - box[0], ax1 - ax0, overlap)
        ny = _tile_count(box[3] - box[1], ay1 - ay0, overlap)
        if nx * ny == 1:
            return 1, 1
    return nx, ny


def _tiles(box, page_mm: tuple[float, float], nx: int, ny: int, overlap: float) -> tuple[Tile, ...]:
    bx0, by0, bx1, by1 = box
    ax0, ay0, ax1, ay1 = content_area_mm(page_mm, tiled=nx * ny > 1)
    aw, ah = ax1 - ax0, ay1 - ay0
    if nx == ny == 1:  # centre the single sheet's box in the content area
        off = (ax0 + (aw - (bx1 - bx0)) / 2 - bx0, ay0 + (ah - (by1 - by0)) / 2 - by0)
        return (Tile(0, 0, 0, (bx0, by0, bx1, by1), off),)
    tiles: list[Tile] = []  # equal tiles, each centred on its sheet
    tw = (bx1 - bx0 + (nx - 1) * overlap) / nx
    th = (by1 - by0 + (ny - 1) * overlap) / ny
    for row in range(ny):
        for col in range(nx):
            x0 = bx0 + col * (tw - overlap)
            y1 = by1 - row * (th - overlap)  # rows from the top, as the sheets are laid out
            off = (ax0 + (aw - tw) / 2 - x0, ay0 + (ah - th) / 2 - (y1 - th))
            tiles.append(Tile(len(tiles), row, col, (x0, y1 - th, x0 + tw, y1), off))
    return tuple(tiles)


PAGE_NAMES = {"a4": "A4", "a3": "A3", "letter": "US Letter"}


def _reason(layout: Layout, page: str, portrait: tuple[float, float], n: int, turned: bool, landscape: bool) -> str:
    x0, y0, x1, y1 = printed_box_mm(layout)
    ax0, ay0, ax1, ay1 = content_area_mm(portrait)
    q = round(quiet_zone_mm(layout), 1)
    name = PAGE_NAMES.get(page.strip().lower(), page)
    size = (f"the {layout.width_mm:.0f} x {layout.height_mm:.0f} mm pattern with its {q:g} mm quiet zone "
            f"({x1 - x0:.0f} x {y1 - y0:.0f} mm)")
    if n == 1:
        how = "turned 90 degrees on a " if turned else "on a "
        return f"{size} fits {how}{'landscape' if landscape else 'portrait'} {name} sheet"
    return (f"{size} does not fit the {ax1 - ax0:.0f} x {ay1 - ay0:.0f} mm printable area of one {name} sheet "
            "(inside the printer margin, crop marks and text band) either way round, so it is tiled; "
            "a larger --page needs fewer sheets")


def plan_pages(layout: Layout, page: str = "a4", overlap_mm: float = TILE_OVERLAP_MM) -> PagePlan:
    """The plan with the fewest sheets over both page orientations and both
    pattern orientations (the pattern turned 90 degrees only when that saves a
    sheet; portrait on a tie). Tiling is the last resort.

    Raises :class:`UserError` for an unknown page or a pattern that would need
    more than ``MAX_PAGES`` sheets; sheets are counted before any is built, so
    an absurd size fails at once.
    """
    w, h = parse_page(page)
    portrait = (min(w, h), max(w, h))
    options = []
    for turned in (False, True):
        box = sheet_box_mm(layout, turned)
        for landscape, page_mm in ((False, portrait), (True, portrait[::-1])):
            nx, ny = _sheets(box, page_mm, overlap_mm)
            options.append((nx * ny, turned, landscape, page_mm, nx, ny, box))
    n, turned, landscape, page_mm, nx, ny, box = min(options, key=lambda o: o[:3])
    if n > MAX_PAGES:
        raise UserError(
            f"the {layout.width_mm:.0f} x {layout.height_mm:.0f} mm pattern needs {n} {page} sheets "
            f"(at most {MAX_PAGES}); choose a larger --page (e.g. a custom 900x1200mm) or a smaller --square-mm")
    tiles = _tiles(box, page_mm, nx, ny, overlap_mm)
    return PagePlan(page_mm, landscape, nx, ny, overlap_mm if n > 1 else 0.0, tiles, turned,
                    _reason(layout, page, portrait, n, turned, landscape))

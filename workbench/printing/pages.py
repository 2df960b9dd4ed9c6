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
BAND_MM = 24.0            # bottom band: scale bar, print instructions, description, page map
TILE_OVERLAP_MM = 10.0    # printed on both neighbouring sheets, for taping them together
MIN_QUIET_MM = 3.0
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
    """White border kept around the pattern: half a square (at least 3 mm)."""
    return max(layout.square_mm / 2, MIN_QUIET_MM)


def printed_box_mm(layout: Layout) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` board mm of the pattern plus its quiet zone: the cut line."""
    x0, y0, x1, y1 = layout.extent_mm()
    q = quiet_zone_mm(layout)
    return (x0 - q, y0 - q, x1 + q, y1 + q)


@dataclass(frozen=True)
class Tile:
    """One sheet: the board rectangle it shows and where that lands on the page."""

    index: int            # 0-based page number
    row: int              # tile row counted from the top of the pattern
    col: int              # tile column counted from the left
    board_mm: tuple[float, float, float, float]  # (x0, y0, x1, y1) shown on this page
    offset_mm: tuple[float, float]               # page = board + offset

    @property
    def label(self) -> str:
        """Sheet name: row letter from the top, column number from the left (A1, A2, B1 ...)."""
        return f"{chr(ord('A') + self.row)}{self.col + 1}"


@dataclass(frozen=True)
class PagePlan:
    """How a layout is printed: oriented page size and one :class:`Tile` per page."""

    page_mm: tuple[float, float]
    landscape: bool
    tiles_x: int
    tiles_y: int
    overlap_mm: float
    tiles: tuple[Tile, ...]

    @property
    def n_pages(self) -> int:
        return len(self.tiles)

    @property
    def tiled(self) -> bool:
        return self.n_pages > 1


def content_area_mm(page_mm: tuple[float, float]) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` page mm where the pattern may go (inside margins, crop space and band)."""
    w, h = page_mm
    m, c = PAGE_MARGIN_MM, CROP_SPACE_MM
    return (m + c, m + BAND_MM + c, w - m - c, h - m - c)


def _tile_count(box: float, area: float, overlap: float) -> int:
    if box <= area + 1e-9:
        return 1
    return math.ceil((box - overlap) / (area - overlap) - 1e-9)


def _plan_for(layout: Layout, page_mm: tuple[float, float], landscape: bool, overlap: float) -> PagePlan:
    bx0, by0, bx1, by1 = printed_box_mm(layout)
    ax0, ay0, ax1, ay1 = content_area_mm(page_mm)
    aw, ah = ax1 - ax0, ay1 - ay0
    nx, ny = _tile_count(bx1 - bx0, aw, overlap), _tile_count(by1 - by0, ah, overlap)
    tiles = []
    if nx == ny == 1:  # centre the single sheet's box in the content area
        off = (ax0 + (aw - (bx1 - bx0)) / 2 - bx0, ay0 + (ah - (by1 - by0)) / 2 - by0)
        tiles.append(Tile(0, 0, 0, (bx0, by0, bx1, by1), off))
    else:  # equal tiles, each centred on its sheet
        tw = (bx1 - bx0 + (nx - 1) * overlap) / nx
        th = (by1 - by0 + (ny - 1) * overlap) / ny
        for row in range(ny):
            for col in range(nx):
                x0 = bx0 + col * (tw - overlap)
                y1 = by1 - row * (th - overlap)  # rows from the top, as the sheets are laid out
                off = (ax0 + (aw - tw) / 2 - x0, ay0 + (ah - th) / 2 - (y1 - th))
                tiles.append(Tile(len(tiles), row, col, (x0, y1 - th, x0 + tw, y1), off))
    return PagePlan(page_mm, landscape, nx, ny, overlap if len(tiles) > 1 else 0.0, tuple(tiles))


def plan_pages(layout: Layout, page: str = "a4", overlap_mm: float = TILE_OVERLAP_MM) -> PagePlan:
    """The plan with the fewest sheets over both orientations (portrait on a tie).

    Raises :class:`UserError` for an unknown page or a pattern that would need
    more than ``MAX_PAGES`` sheets.
    """
    w, h = parse_page(page)
    portrait = (min(w, h), max(w, h))
    options = [_plan_for(layout, portrait, False, overlap_mm),
               _plan_for(layout, portrait[::-1], True, overlap_mm)]
    best = min(options, key=lambda p: (p.n_pages, p.landscape))
    if best.n_pages > MAX_PAGES:
        raise UserError(
            f"the {layout.width_mm:.0f} x {layout.height_mm:.0f} mm pattern needs {best.n_pages} {page} sheets "
            f"(at most {MAX_PAGES}); choose a larger --page (e.g. a custom 900x1200mm) or a smaller --square-mm")
    return best

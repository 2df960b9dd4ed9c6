"""Printable CALTag marker PDFs (reportlab, vector, exact physical scale).

Everything is drawn in page millimetres (the canvas is scaled once), the
pattern itself from :func:`workbench.printing.shapes.pattern_polygons` so it
agrees with :func:`workbench.caltag.raster.pattern_intensity`. A page carries
the pattern with its white quiet zone (turned 90 degrees when that saves a
sheet), crop marks at the cut line, the origin dot, a horizontal and a
vertical 100 mm scale bar, a framed "PRINT AT 100 %" line and a description of
the layout (also in the PDF metadata). Patterns larger than the page are tiled
with overlap, alignment marks, a page map and assembly instructions.
"""

from __future__ import annotations

import datetime as _dt
import io
from dataclasses import dataclass
from pathlib import Path

from reportlab.lib.utils import simpleSplit
from reportlab.pdfgen.canvas import FILL_EVEN_ODD, Canvas

from workbench import __version__
from workbench.caltag.layout import Layout, save_layout
from workbench.errors import UserError
from workbench.fileio import check_overwrite, write_bytes_atomic
from workbench.parallel import ProgressCallback
from workbench.printing.pages import (CROP_SPACE_MM, PAGE_MARGIN_MM, PagePlan, Tile, band_height_mm, plan_pages,
                                      sheet_box_mm)
from workbench.printing.shapes import origin_dot_mm, pattern_polygons

PT_PER_MM = 72.0 / 25.4
SCALE_BAR_MM = 100.0
FONT_MM = 2.2          # ~6.2 pt: small enough for the band, large enough to read
LINE_FACTOR = 1.27     # baseline to baseline, in font sizes
PRINT_SIZE_MM = 3.6    # ~10 pt bold: the one line nobody may miss
BAR_WIDTH_MM = 2.5
PAGE_MAP_MM = 34.0     # width of the page map on tiled sheets
CROP_GAP_MM = 1.0
PRINT_INSTRUCTION = "PRINT AT 100 % / ACTUAL SIZE - NO FIT TO PAGE"


def mm_text(value: float) -> str:
    """A length for print: at most 2 decimals, no trailing zeros (5.4125 -> "5.41", 45.60 -> "45.6")."""
    return f"{value:.2f}".rstrip("0").rstrip(".")


def plural(n: int, word: str) -> str:
    """``1 row``, ``2 rows``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


@dataclass(frozen=True)
class MarkerText:
    """What a marker page says about itself (also the PDF metadata)."""

    title: str
    instruction: str
    description: str
    origin: str
    made: str


def marker_text(layout: Layout, date: str | None = None, name: str = "") -> MarkerText:
    """The printed and metadata description of ``layout``."""
    date = date or _dt.date.today().isoformat()
    spec = layout.spec
    ids = layout.ids
    square, dot = mm_text(layout.square_mm), mm_text(layout.dot_mm)
    title = f"CALTag {layout.kind} {layout.rows}x{layout.cols}, square {square} mm"
    return MarkerText(
        title=title,
        instruction=(f"Check with a ruler: both scale bars are {SCALE_BAR_MM:g} mm, the pattern "
                     f"{mm_text(layout.width_mm)} x {mm_text(layout.height_mm)} mm."),
        description=(f"CALTag {layout.kind} layout, {layout.rows} x {layout.cols} markers "
                     f"({layout.rows + 1} x {layout.cols + 1} = {layout.n_points} saddle points), "
                     f"square {square} mm, code dot {dot} mm; "
                     f"IDs {int(ids.min())}-{int(ids.max())} (code-set offset {layout.offset}); "
                     f"codes {spec.bits} bits, {spec.crc_bits} CRC bits, min Hamming {spec.min_hamming}."),
        origin=("Origin: the saddle point next to the dot (row 0, col 0); x along the columns, y up the rows. "
                "Cut along the crop marks, keep the white border, mount flat."),
        made=f"Made {date} by workbench {__version__}" + (f"; layout file {name}" if name else "") + ".",
    )


def assembly_text(plan: PagePlan, tile: Tile) -> str:
    """The sheet's name and how to join the sheets (tiled plans only)."""
    return (f"Sheet {tile.label}: {tile.index + 1} of {plan.n_pages} ({plural(plan.tiles_y, 'row')} x "
            f"{plural(plan.tiles_x, 'column')} of sheets). Sheets overlap by {plan.overlap_mm:g} mm: trim each "
            "sheet along the triangles at its left and top edges, lay it over its neighbours so the trimmed "
            "edges meet the matching triangles, and tape.")


# ---- drawing -------------------------------------------------------------------
def _fill_polygons(c: Canvas, polygons) -> None:
    path = c.beginPath()
    for poly in polygons:
        path.moveTo(*poly[0])
        for xy in poly[1:]:
            path.lineTo(*xy)
        path.close()
    c.drawPath(path, stroke=0, fill=1, fillMode=FILL_EVEN_ODD)


def _within(polygons, rect):
    """The polygons whose bounding box meets ``rect`` (x0, y0, x1, y1): a tile's share.
    Holes lie inside their outer polygon, so they are kept or dropped with it."""
    x0, y0, x1, y1 = rect
    keep = []
    for poly in polygons:
        xs, ys = [p[0] for p in poly], [p[1] for p in poly]
        if min(xs) < x1 and max(xs) > x0 and min(ys) < y1 and max(ys) > y0:
            keep.append(poly)
    return keep


def _board_rect(rect, turned: bool):
    """A sheet-frame rectangle back in board mm (inverse of :func:`to_sheet_frame`)."""
    x0, y0, x1, y1 = rect
    return (-y1, x0, -y0, x1) if turned else rect


def _draw_pattern(c: Canvas, layout: Layout, plan: PagePlan, tile: Tile, polygons) -> None:
    x0, y0, x1, y1 = tile.board_mm
    ox, oy = tile.offset_mm
    c.saveState()
    clip = c.beginPath()
    clip.rect(x0 + ox, y0 + oy, x1 - x0, y1 - y0)
    c.clipPath(clip, stroke=0, fill=0)
    c.translate(ox, oy)
    if plan.turned:
        c.rotate(-90)  # board (x, y) lands at sheet (y, -x)
    c.setFillGray(0)
    _fill_polygons(c, polygons)
    dx, dy, radius = origin_dot_mm(layout)
    c.circle(dx, dy, radius, stroke=0, fill=1)
    c.restoreState()


def _crop_corners(layout: Layout, plan: PagePlan, tile: Tile) -> list[tuple[float, float, int, int]]:
    """Page ``(x, y, sx, sy)`` of the cut-line corners on this sheet; ``sx, sy``: outward."""
    bx0, by0, bx1, by1 = sheet_box_mm(layout, plan.turned)
    tx0, ty0, tx1, ty1 = tile.board_mm
    ox, oy = tile.offset_mm
    return [(x + ox, y + oy, sx, sy) for x, sx in ((bx0, -1), (bx1, 1)) for y, sy in ((by0, -1), (by1, 1))
            if tx0 - 1e-6 <= x <= tx1 + 1e-6 and ty0 - 1e-6 <= y <= ty1 + 1e-6]


def _draw_crop_marks(c: Canvas, layout: Layout, plan: PagePlan, tile: Tile) -> None:
    """Corner marks on the cut line (the quiet zone's edge), pointing outward."""
    gap, end = CROP_GAP_MM, CROP_SPACE_MM
    c.setLineWidth(0.15)
    for px, py, sx, sy in _crop_corners(layout, plan, tile):
        c.line(px + sx * gap, py, px + sx * end, py)
        c.line(px, py + sy * gap, px, py + sy * end)


def _triangle(c: Canvas, tip, direction) -> None:
    """A small filled triangle whose tip touches ``tip`` and points along ``direction``."""
    (x, y), (ux, uy) = tip, direction
    size = CROP_SPACE_MM - CROP_GAP_MM
    bx, by = x - ux * size, y - uy * size
    path = c.beginPath()
    path.moveTo(x, y)
    path.lineTo(bx - uy * size / 3, by + ux * size / 3)
    path.lineTo(bx + uy * size / 3, by - ux * size / 3)
    path.close()
    c.drawPath(path, stroke=0, fill=1)


def _seam_marks(plan: PagePlan, tile: Tile) -> list[tuple[tuple[float, float], tuple[int, int]]]:
    """``(tip, direction)`` page mm of the triangles outside the tile at every seam
    line it shows: the left edge of each tile column and the top edge of each
    tile row. The same line is marked on both sheets of a seam."""
    tx0, ty0, tx1, ty1 = tile.board_mm
    ox, oy = tile.offset_mm
    gap = CROP_GAP_MM
    marks: list[tuple[tuple[float, float], tuple[int, int]]] = []
    for other in plan.tiles:
        sx, sy = other.board_mm[0], other.board_mm[3]
        if other.row == 0 and other.col > 0 and tx0 - 1e-6 <= sx <= tx1 + 1e-6:
            marks += [((sx + ox, ty1 + oy + gap), (0, -1)), ((sx + ox, ty0 + oy - gap), (0, 1))]
        if other.col == 0 and other.row > 0 and ty0 - 1e-6 <= sy <= ty1 + 1e-6:
            marks += [((tx0 + ox - gap, sy + oy), (1, 0)), ((tx1 + ox + gap, sy + oy), (-1, 0))]
    return marks


def _draw_alignment_marks(c: Canvas, plan: PagePlan, tile: Tile) -> None:
    c.setFillGray(0)
    for tip, direction in _seam_marks(plan, tile):
        _triangle(c, tip, direction)


def _draw_scale_bar(c: Canvas, x: float, y: float, length_mm: float = SCALE_BAR_MM) -> None:
    """A horizontal bar of 10 mm segments; ``(x, y)`` its bottom-left corner."""
    c.setLineWidth(0.15)
    for i in range(int(length_mm // 10)):
        c.setFillGray(0 if i % 2 == 0 else 1)
        c.rect(x + 10 * i, y, 10, BAR_WIDTH_MM, stroke=1, fill=1)
    c.setFillGray(0)
    c.setFont("Helvetica", 1.8)
    for mm in (0, length_mm / 2, length_mm):
        c.drawCentredString(x + mm, y - 2.2, f"{mm:g} mm" if mm == length_mm else f"{mm:g}")


def vertical_bar_mm(layout: Layout, plan: PagePlan, tile: Tile) -> tuple[float, float, float]:
    """``(x, y, length)`` page mm of the vertical scale bar: in the strip beside the
    printed area (left, else right), clear of the crop and seam marks; 100 mm
    long, or 50 mm on a sheet where no clear 100 mm stretch exists."""
    w, h = plan.page_mm
    m = PAGE_MARGIN_MM
    lo, hi = m + band_height_mm(plan) + 3.0, h - m
    strip = CROP_SPACE_MM + 2.0  # bar plus labels, from the page margin inwards
    marks = [(px, py) for px, py, _, _ in _crop_corners(layout, plan, tile)]
    marks += [tip for tip, _ in _seam_marks(plan, tile)]
    for x, near in ((m, lambda px: px - CROP_SPACE_MM < m + strip), (w - m - BAR_WIDTH_MM,
                                                                    lambda px: px + CROP_SPACE_MM > w - m - strip)):
        blocked = [py for px, py in marks if near(px)]
        for length in (SCALE_BAR_MM, SCALE_BAR_MM / 2):
            y = lo
            while y + length <= hi:
                hit = [py for py in blocked if y - 2 <= py <= y + length + 2]
                if not hit:
                    return x, y, length
                y = max(hit) + 2.5
    return m, lo, SCALE_BAR_MM / 2  # unreachable for pages >= MIN_PAGE_MM; drawn anyway


def _draw_vertical_bar(c: Canvas, x: float, y: float, length_mm: float) -> None:
    c.setLineWidth(0.15)
    for i in range(int(length_mm // 10)):
        c.setFillGray(0 if i % 2 == 0 else 1)
        c.rect(x, y + 10 * i, BAR_WIDTH_MM, 10, stroke=1, fill=1)
    c.setFillGray(0)
    c.saveState()
    c.translate(x + BAR_WIDTH_MM + 2.0, y)
    c.rotate(90)
    c.setFont("Helvetica", 1.8)
    for mm in (0, length_mm / 2, length_mm):
        c.drawCentredString(mm, 0, f"{mm:g} mm" if mm == length_mm else f"{mm:g}")
    c.restoreState()


def _draw_page_map(c: Canvas, plan: PagePlan, tile: Tile, x0: float, y0: float, w: float, h: float) -> None:
    cell = min(w / plan.tiles_x, (h - 2.5) / plan.tiles_y)
    c.setFont("Helvetica", 1.8)
    c.setFillGray(0)
    c.drawString(x0, y0 + plan.tiles_y * cell + 0.8, "page map (as laid out)")
    c.setLineWidth(0.15)
    for t in plan.tiles:
        cx, cy = x0 + t.col * cell, y0 + (plan.tiles_y - 1 - t.row) * cell
        c.setFillGray(0.6 if t.index == tile.index else 1)
        c.rect(cx, cy, cell, cell, stroke=1, fill=1)
        c.setFillGray(0)
        c.setFont("Helvetica", min(2.2, cell / 2.5))
        c.drawCentredString(cx + cell / 2, cy + cell / 2 - 0.6, t.label)


@dataclass(frozen=True)
class BandLine:
    """One line of the text band: font, size (mm) and baseline height (page mm)."""

    font: str
    size_mm: float
    y_mm: float
    text: str


def band_lines(plan: PagePlan, tile: Tile, text: MarkerText) -> list[BandLine]:
    """Every line of the band, wrapped to its width, with the largest font
    (2.2 mm down to 1.6 mm) at which all of them fit above the page margin.
    Raises ``RuntimeError`` (a bug in :data:`BAND_MM`) if even 1.6 mm does not."""
    w, _ = plan.page_mm
    m = PAGE_MARGIN_MM
    top = m + band_height_mm(plan)
    map_w = PAGE_MAP_MM if plan.tiled else 0.0
    text_w = w - 2 * m - (map_w + 3 if map_w else 0)
    paragraphs = [("Helvetica-Bold", text.instruction), ("Helvetica", text.description),
                  ("Helvetica", text.origin), ("Helvetica", text.made)]
    if plan.tiled:
        paragraphs.insert(0, ("Helvetica-Bold", assembly_text(plan, tile)))
    first = top - PRINT_SIZE_MM - 1.5 - BAR_WIDTH_MM - 6.2  # below the instruction and the scale bar
    for size in (FONT_MM, 2.0, 1.8, 1.6):
        lines, y = [], first
        for font, paragraph in paragraphs:
            for part in simpleSplit(paragraph, font, size, text_w):
                lines.append(BandLine(font, size, y, part))
                y -= size * LINE_FACTOR
        if lines[-1].y_mm >= m:
            return lines
    raise RuntimeError(f"the band text does not fit a {w:g} mm wide sheet; raise BAND_MM")


def horizontal_bar_mm(plan: PagePlan) -> tuple[float, float]:
    """``(x, y)`` page mm of the horizontal scale bar's bottom-left corner (under the instruction)."""
    top = PAGE_MARGIN_MM + band_height_mm(plan)
    return PAGE_MARGIN_MM, top - PRINT_SIZE_MM - 1.5 - BAR_WIDTH_MM - 1.0


def _draw_band(c: Canvas, plan: PagePlan, tile: Tile, text: MarkerText) -> None:
    w, _ = plan.page_mm
    m = PAGE_MARGIN_MM
    top = m + band_height_mm(plan)
    # the instruction first, large and framed: printer dialogs scale by default
    c.setFillGray(0)
    c.setFont("Helvetica-Bold", PRINT_SIZE_MM)
    c.drawString(m + 1.5, top - PRINT_SIZE_MM, PRINT_INSTRUCTION)
    c.setLineWidth(0.5)
    width = c.stringWidth(PRINT_INSTRUCTION, "Helvetica-Bold", PRINT_SIZE_MM)
    c.rect(m, top - PRINT_SIZE_MM - 1.3, width + 3, PRINT_SIZE_MM + 1.9, stroke=1, fill=0)
    _draw_scale_bar(c, *horizontal_bar_mm(plan))
    for line in band_lines(plan, tile, text):
        c.setFont(line.font, line.size_mm)
        c.drawString(m, line.y_mm, line.text)
    if plan.tiled:
        _draw_page_map(c, plan, tile, w - m - PAGE_MAP_MM, m, PAGE_MAP_MM, band_height_mm(plan) - 9)


def render_marker_pdf(layout: Layout, page: str = "a4", *, date: str | None = None, name: str = "",
                      progress: ProgressCallback | None = None) -> tuple[bytes, PagePlan]:
    """The PDF of ``layout`` on ``page`` sheets, as bytes, and its :class:`PagePlan`.

    ``progress(done, total)`` is called after each sheet.
    """
    plan = plan_pages(layout, page)
    text = marker_text(layout, date, name)
    buf = io.BytesIO()
    w, h = plan.page_mm
    c = Canvas(buf, pagesize=(w * PT_PER_MM, h * PT_PER_MM), invariant=1, pageCompression=1)
    c.setTitle(text.title)
    c.setAuthor(f"workbench {__version__}")
    c.setCreator(f"workbench {__version__}")
    c.setSubject(" ".join([text.description, PRINT_INSTRUCTION + ".", text.instruction, text.made]))
    c.setKeywords(f"CALTag, {layout.kind}, grid {layout.rows}x{layout.cols}, square_mm {layout.square_mm:g}, "
                  f"dot_mm {layout.dot_mm:g}, ids {int(layout.ids.min())}-{int(layout.ids.max())}, "
                  f"bits {layout.spec.bits}, crc_bits {layout.spec.crc_bits}, "
                  f"min_hamming {layout.spec.min_hamming}, offset {layout.offset}, "
                  f"date {date or _dt.date.today().isoformat()}, workbench {__version__}")
    polygons = pattern_polygons(layout)
    for tile in plan.tiles:
        c.scale(PT_PER_MM, PT_PER_MM)
        shown = _within(polygons, _board_rect(tile.board_mm, plan.turned)) if plan.tiled else polygons
        _draw_pattern(c, layout, plan, tile, shown)
        _draw_crop_marks(c, layout, plan, tile)
        if plan.tiled:
            _draw_alignment_marks(c, plan, tile)
        _draw_vertical_bar(c, *vertical_bar_mm(layout, plan, tile))
        _draw_band(c, plan, tile, text)
        c.showPage()
        if progress:
            progress(tile.index + 1, plan.n_pages)
    c.save()
    return buf.getvalue(), plan


def write_marker_pdf(layout: Layout, path: str | Path, page: str = "a4", *, force: bool = False,
                     date: str | None = None, name: str = "", progress: ProgressCallback | None = None) -> PagePlan:
    """Write the marker PDF atomically; refuses to overwrite without ``force``."""
    check_overwrite(path, force)
    data, plan = render_marker_pdf(layout, page, date=date, name=name, progress=progress)
    write_bytes_atomic(path, data, force)
    return plan


def marker_paths(prefix: str | Path) -> tuple[Path, Path]:
    """``(PREFIX.pdf, PREFIX.json)``; a trailing .pdf or .json on the prefix is dropped."""
    prefix = Path(prefix)
    if prefix.suffix.lower() in (".pdf", ".json"):
        prefix = prefix.with_suffix("")
    if not prefix.name:
        raise UserError(f"--out {prefix!s}: give a file prefix such as markers/m228")
    return prefix.with_name(prefix.name + ".pdf"), prefix.with_name(prefix.name + ".json")


def write_marker(layout: Layout, prefix: str | Path, page: str = "a4", *, force: bool = False,
                 date: str | None = None, progress: ProgressCallback | None = None) -> tuple[Path, Path, PagePlan]:
    """Write ``PREFIX.pdf`` and ``PREFIX.json``: both or neither.

    Every check (page, tiling, existing files) runs before anything is written.
    """
    pdf_path, json_path = marker_paths(prefix)
    check_overwrite(pdf_path, force)
    check_overwrite(json_path, force)
    data, plan = render_marker_pdf(layout, page, date=date, name=json_path.name, progress=progress)
    existed = json_path.exists()
    save_layout(layout, json_path, force)
    try:
        write_bytes_atomic(pdf_path, data, force)
    except BaseException:
        if not existed:
            json_path.unlink(missing_ok=True)
        raise
    return pdf_path, json_path, plan

"""Printable CALTag marker PDFs (reportlab, vector, exact physical scale).

Everything is drawn in page millimetres (the canvas is scaled once), the
pattern itself from :func:`workbench.printing.shapes.pattern_polygons` so it
agrees with :func:`workbench.caltag.raster.pattern_intensity`. A page carries
the pattern with its white quiet zone, crop marks at the cut line, the origin
dot, a 100 mm scale bar, "print at 100 %" instructions and a description of
the layout (also in the PDF metadata). Patterns larger than the page are tiled
with overlap, alignment marks and a page map.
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
from workbench.printing.pages import BAND_MM, CROP_SPACE_MM, PAGE_MARGIN_MM, PagePlan, Tile, plan_pages, printed_box_mm
from workbench.printing.shapes import origin_dot_mm, pattern_polygons

PT_PER_MM = 72.0 / 25.4
SCALE_BAR_MM = 100.0
FONT_MM = 2.2          # ~6.2 pt: small enough for the band, large enough to read
LINE_MM = 2.8
CROP_GAP_MM = 1.0
PRINT_INSTRUCTION = "PRINT AT 100 % / ACTUAL SIZE - NO FIT TO PAGE"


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
    title = f"CALTag {layout.kind} {layout.rows}x{layout.cols}, square {layout.square_mm:g} mm"
    return MarkerText(
        title=title,
        instruction=(f"{PRINT_INSTRUCTION}. Check with a ruler: the scale bar is {SCALE_BAR_MM:g} mm, "
                     f"the pattern {layout.width_mm:.1f} x {layout.height_mm:.1f} mm."),
        description=(f"CALTag {layout.kind} layout, {layout.rows} x {layout.cols} markers "
                     f"({layout.rows + 1} x {layout.cols + 1} = {layout.n_points} saddle points), "
                     f"square {layout.square_mm:g} mm, code dot {layout.dot_mm:g} mm; "
                     f"IDs {int(ids.min())}-{int(ids.max())} (code-set offset {layout.offset}); "
                     f"codes {spec.bits} bits, {spec.crc_bits} CRC bits, min Hamming {spec.min_hamming}."),
        origin=("Origin: the saddle point next to the dot (row 0, col 0); x along the columns, y up the rows. "
                "Cut along the crop marks, keep the white border, mount flat."),
        made=f"Made {date} by workbench {__version__}" + (f"; layout file {name}" if name else "") + ".",
    )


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


def _draw_pattern(c: Canvas, layout: Layout, tile: Tile, polygons) -> None:
    x0, y0, x1, y1 = tile.board_mm
    ox, oy = tile.offset_mm
    c.saveState()
    clip = c.beginPath()
    clip.rect(x0 + ox, y0 + oy, x1 - x0, y1 - y0)
    c.clipPath(clip, stroke=0, fill=0)
    c.translate(ox, oy)
    c.setFillGray(0)
    _fill_polygons(c, polygons)
    dx, dy, radius = origin_dot_mm(layout)
    c.circle(dx, dy, radius, stroke=0, fill=1)
    c.restoreState()


def _draw_crop_marks(c: Canvas, layout: Layout, tile: Tile) -> None:
    """Corner marks on the cut line (the quiet zone's edge), pointing outward."""
    bx0, by0, bx1, by1 = printed_box_mm(layout)
    tx0, ty0, tx1, ty1 = tile.board_mm
    ox, oy = tile.offset_mm
    gap, end = CROP_GAP_MM, CROP_SPACE_MM
    c.setLineWidth(0.15)
    for x, sx in ((bx0, -1), (bx1, 1)):
        for y, sy in ((by0, -1), (by1, 1)):
            if tx0 - 1e-6 <= x <= tx1 + 1e-6 and ty0 - 1e-6 <= y <= ty1 + 1e-6:
                px, py = x + ox, y + oy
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


def _draw_alignment_marks(c: Canvas, plan: PagePlan, tile: Tile) -> None:
    """Triangles outside the tile at every seam line it shows: the left edge of
    each tile column and the top edge of each tile row. The same board line is
    marked on both sheets of a seam, so trimmed edges can be matched."""
    tx0, ty0, tx1, ty1 = tile.board_mm
    ox, oy = tile.offset_mm
    gap = CROP_GAP_MM
    c.setFillGray(0)
    for other in plan.tiles:
        sx, sy = other.board_mm[0], other.board_mm[3]
        if other.row == 0 and other.col > 0 and tx0 - 1e-6 <= sx <= tx1 + 1e-6:
            _triangle(c, (sx + ox, ty1 + oy + gap), (0, -1))
            _triangle(c, (sx + ox, ty0 + oy - gap), (0, 1))
        if other.col == 0 and other.row > 0 and ty0 - 1e-6 <= sy <= ty1 + 1e-6:
            _triangle(c, (tx0 + ox - gap, sy + oy), (1, 0))
            _triangle(c, (tx1 + ox + gap, sy + oy), (-1, 0))


def _draw_scale_bar(c: Canvas, x: float, y: float) -> None:
    """A 100 mm bar of 10 mm segments; ``(x, y)`` its bottom-left corner."""
    height = 2.5
    c.setLineWidth(0.15)
    for i in range(int(SCALE_BAR_MM // 10)):
        c.setFillGray(0 if i % 2 == 0 else 1)
        c.rect(x + 10 * i, y, 10, height, stroke=1, fill=1)
    c.setFillGray(0)
    c.setFont("Helvetica", 1.8)
    for mm in (0, 50, 100):
        c.drawCentredString(x + mm, y - 2.2, f"{mm} mm" if mm == 100 else str(mm))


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


def _draw_band(c: Canvas, plan: PagePlan, tile: Tile, text: MarkerText) -> None:
    w, _ = plan.page_mm
    m = PAGE_MARGIN_MM
    top = m + BAND_MM
    _draw_scale_bar(c, m, top - 3.5)
    map_w = min(40.0, w - 2 * m - SCALE_BAR_MM - 8) if plan.tiled else 0.0
    text_w = w - 2 * m - (map_w + 3 if map_w else 0)
    lines = [("Helvetica-Bold", text.instruction), ("Helvetica", text.description),
             ("Helvetica", text.origin), ("Helvetica", text.made)]
    if plan.tiled:
        lines.append(("Helvetica-Bold",
                      f"Sheet {tile.label} ({tile.index + 1} of {plan.n_pages}; {plan.tiles_y} rows x "
                      f"{plan.tiles_x} columns). Sheets overlap by {plan.overlap_mm:g} mm: trim each sheet along "
                      "the triangles at its left and top edges, lay it over its neighbours so the trimmed edges "
                      "meet the matching triangles, and tape."))
    y = top - 8.5
    c.setFillGray(0)
    for font, line in lines:
        for part in simpleSplit(line, font, FONT_MM, text_w):
            if y < m:
                break
            c.setFont(font, FONT_MM)
            c.drawString(m, y, part)
            y -= LINE_MM
    if map_w:
        _draw_page_map(c, plan, tile, w - m - map_w, m, map_w, BAND_MM - 5)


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
    c.setSubject(" ".join([text.description, text.instruction, text.made]))
    c.setKeywords(f"CALTag, {layout.kind}, grid {layout.rows}x{layout.cols}, square_mm {layout.square_mm:g}, "
                  f"dot_mm {layout.dot_mm:g}, ids {int(layout.ids.min())}-{int(layout.ids.max())}, "
                  f"bits {layout.spec.bits}, crc_bits {layout.spec.crc_bits}, "
                  f"min_hamming {layout.spec.min_hamming}, offset {layout.offset}, "
                  f"date {date or _dt.date.today().isoformat()}, workbench {__version__}")
    polygons = pattern_polygons(layout)
    for tile in plan.tiles:
        c.scale(PT_PER_MM, PT_PER_MM)
        _draw_pattern(c, layout, tile, _within(polygons, tile.board_mm) if plan.tiled else polygons)
        _draw_crop_marks(c, layout, tile)
        if plan.tiled:
            _draw_alignment_marks(c, plan, tile)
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

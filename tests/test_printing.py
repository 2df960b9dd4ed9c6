"""Marker PDFs (scale, shapes, tiling, metadata), marker fit and the shipped default."""

import json

import cv2
import numpy as np
import pypdfium2 as pdfium
import pytest

from workbench import __version__
from workbench.caltag.layout import create_layout, load_layout
from workbench.caltag.raster import pattern_intensity
from workbench.camera import paper_camera
from workbench.errors import UserError
from workbench.printing import (DEFAULT_MARKER, fit_candidates, parse_page, plan_pages, recommended_layout,
                                render_marker_pdf, write_marker)
from workbench.printing.pages import PAGE_MARGIN_MM, TILE_OVERLAP_MM, printed_box_mm
from workbench.printing.pdf import BAR_WIDTH_MM, horizontal_bar_mm, vertical_bar_mm
from workbench.printing.shapes import origin_dot_mm

MM_PER_INCH = 25.4


def render_ink(pdf_bytes_or_path, dpi, page=0):
    """Ink coverage (1 = black) of one page at ``dpi``."""
    doc = pdfium.PdfDocument(pdf_bytes_or_path)
    g = doc[page].render(scale=dpi / 72, grayscale=True).to_numpy()
    g = g if g.ndim == 2 else g[..., 0]
    return 1.0 - g.astype(np.float32) / 255


def pattern_box_px(ink, dpi):
    """``(x0, y0, x1, y1)`` px of the pattern: thin lines, text and the origin dot
    are opened away, then the largest cluster of what is left is the pattern."""
    k = max(3, int(round(dpi * 1.6 / MM_PER_INCH)))
    opened = cv2.morphologyEx((ink > 0.5).astype(np.uint8), cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    grown = cv2.dilate(opened, np.ones((3 * k, 3 * k), np.uint8))
    _, labels, stats, _ = cv2.connectedComponentsWithStats(grown, connectivity=8)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(opened & (labels == biggest))
    return xs.min(), ys.min(), xs.max() + 1, ys.max() + 1


def pixel_board_mm(shape, dpi, page_h_mm, offset_mm):
    """Board-frame mm of every pixel centre of a page rendered at ``dpi``."""
    h, w = shape
    x_page = (np.arange(w) + 0.5) * MM_PER_INCH / dpi
    y_page = page_h_mm - (np.arange(h) + 0.5) * MM_PER_INCH / dpi
    return x_page[None, :] - offset_mm[0], y_page[:, None] - offset_mm[1]


# ---- exact scale -----------------------------------------------------------------
def test_pattern_and_scale_bar_are_printed_at_exact_size():
    layout = DEFAULT_MARKER.layout()
    data, plan = render_marker_pdf(layout, "a3")
    assert plan.n_pages == 1 and plan.page_mm == (297.0, 420.0)
    dpi = 300
    ink = render_ink(data, dpi)
    x0, y0, x1, y1 = pattern_box_px(ink, dpi)
    assert (x1 - x0) * MM_PER_INCH / dpi == pytest.approx(layout.width_mm, abs=0.2)
    assert (y1 - y0) * MM_PER_INCH / dpi == pytest.approx(layout.height_mm, abs=0.2)
    # white quiet zone of half a square all round, crop marks only outside it
    q_px = int(layout.square_mm / 2 * dpi / MM_PER_INCH) - 2
    ring = ink[y0 - q_px:y1 + q_px, x0 - q_px:x1 + q_px].copy()
    ring[q_px - 1:1 - q_px, q_px - 1:1 - q_px] = 0  # the pattern and its anti-aliased edge
    assert ring.max() < 0.05
    wider = ink[y0 - q_px - 20:y1 + q_px + 20, x0 - q_px - 20:x1 + q_px + 20].copy()
    wider[20:-20, 20:-20] = 0
    assert wider.max() > 0.5  # the crop marks
    # The scale bars: horizontal along the band from the left margin, vertical beside the
    # printed area; each 100 mm long (measured along its middle line).
    px = dpi / MM_PER_INCH
    hx, hy = horizontal_bar_mm(plan)
    dark = np.nonzero(ink[int(round((plan.page_mm[1] - hy - BAR_WIDTH_MM / 2) * px))] > 0.5)[0]
    assert (dark.max() + 1 - dark.min()) / px == pytest.approx(100.0, abs=0.2)
    assert dark.min() / px == pytest.approx(PAGE_MARGIN_MM, abs=0.2)
    vx, vy, length = vertical_bar_mm(layout, plan, plan.tiles[0])
    assert length == 100.0
    column = ink[:, int(round((vx + BAR_WIDTH_MM / 2) * px))] > 0.5
    top, bottom = (int((plan.page_mm[1] - y) * px) for y in (vy + length + 1.5, vy - 1.5))
    column[:top] = column[bottom:] = False  # crop marks and the horizontal bar, beyond its ends
    dark = np.nonzero(column)[0]
    assert (dark.max() + 1 - dark.min()) / px == pytest.approx(100.0, abs=0.2)
    assert (plan.page_mm[1] - (dark.max() + 1) / px) == pytest.approx(vy, abs=0.2)


@pytest.mark.parametrize("kind,page", [("checker", "a4"), ("rotated", "a4"), ("checker", "letter")])
def test_vector_shapes_agree_with_pattern_intensity(kind, page):
    layout = create_layout(3, 4, 30.0, kind=kind, offset=40)
    data, plan = render_marker_pdf(layout, page)
    assert plan.n_pages == 1
    dpi = 200
    tile = plan.tiles[0]
    ink = render_ink(data, dpi) > 0.5
    bx, by = pixel_board_mm(ink.shape, dpi, plan.page_mm[1], tile.offset_mm)
    x0, y0, x1, y1 = printed_box_mm(layout)
    inside = (bx > x0) & (bx < x1) & (by > y0) & (by < y1)
    dx, dy, radius = origin_dot_mm(layout)
    inside &= np.hypot(bx - dx, by - dy) > radius + 0.5
    expected_ink = ~pattern_intensity(layout, bx, by)
    diff = (ink != expected_ink) & inside
    assert diff.sum() / inside.sum() < 0.005
    # only edge pixels may differ: no blob survives a 3 x 3 opening
    assert cv2.morphologyEx(diff.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).sum() == 0
    # the origin dot is printed where the original puts it
    j, i = int(round((dx + tile.offset_mm[0]) * dpi / MM_PER_INCH - 0.5)), \
        int(round((plan.page_mm[1] - dy - tile.offset_mm[1]) * dpi / MM_PER_INCH - 0.5))
    assert ink[i, j]


def test_tiled_pages_cover_the_pattern_with_overlap_and_agree_with_it():
    layout = create_layout(5, 5, 45.0)  # 270 mm + quiet zone: too big for A4
    calls = []
    data, plan = render_marker_pdf(layout, "a4", progress=lambda done, total: calls.append((done, total)))
    assert calls == [(i + 1, plan.n_pages) for i in range(plan.n_pages)]
    assert plan.tiled and plan.n_pages == len(pdfium.PdfDocument(data)) == plan.tiles_x * plan.tiles_y
    bx0, by0, bx1, by1 = printed_box_mm(layout)
    rects = np.array([t.board_mm for t in plan.tiles])
    assert rects[:, 0].min() == pytest.approx(bx0) and rects[:, 2].max() == pytest.approx(bx1)
    assert rects[:, 1].min() == pytest.approx(by0) and rects[:, 3].max() == pytest.approx(by1)
    by_pos = {(t.row, t.col): t for t in plan.tiles}
    for (r, c), t in by_pos.items():
        if (r, c + 1) in by_pos:
            assert t.board_mm[2] - by_pos[r, c + 1].board_mm[0] == pytest.approx(TILE_OVERLAP_MM)
        if (r + 1, c) in by_pos:
            assert by_pos[r + 1, c].board_mm[3] - t.board_mm[1] == pytest.approx(TILE_OVERLAP_MM)
    dpi = 100
    for t in plan.tiles:
        ink = render_ink(data, dpi, t.index) > 0.5
        bx, by = pixel_board_mm(ink.shape, dpi, plan.page_mm[1], t.offset_mm)
        x0, y0, x1, y1 = t.board_mm
        inside = (bx > x0 + 0.5) & (bx < x1 - 0.5) & (by > y0 + 0.5) & (by < y1 - 0.5)
        dx, dy, radius = origin_dot_mm(layout)
        inside &= np.hypot(bx - dx, by - dy) > radius + 0.5
        diff = (ink != ~pattern_intensity(layout, bx, by)) & inside
        assert diff.sum() / inside.sum() < 0.005, t.label


# ---- against the original generator -------------------------------------------------
def _compare_with_original(ref_pdf, ours_pdf, dpi=200):
    """Fraction of differing pixels after aligning the pattern extents (bounding
    boxes, then ink centroids, then a +-0.5 px search) and the largest blob of
    differences away from the original's crop crosses at the extent corners."""
    a, b = render_ink(ref_pdf, dpi), render_ink(ours_pdf, dpi)
    (ax0, ay0, ax1, ay1), (bx0, by0, _, _) = pattern_box_px(a, dpi), pattern_box_px(b, dpi)
    pad = 4
    h, w = ay1 - ay0 + 2 * pad, ax1 - ax0 + 2 * pad
    ca = a[ay0 - pad:ay0 - pad + h, ax0 - pad:ax0 - pad + w]
    cb = b[by0 - pad:by0 - pad + h, bx0 - pad:bx0 - pad + w]

    def centroid(img):
        m = cv2.moments(img.astype(np.float64))
        return np.array([m["m10"], m["m01"]]) / m["m00"]

    shift = centroid(cb) - centroid(ca)
    best = None
    for ex in np.arange(-0.5, 0.51, 0.25):
        for ey in np.arange(-0.5, 0.51, 0.25):
            moved = cv2.warpAffine(cb, np.float32([[1, 0, -shift[0] - ex], [0, 1, -shift[1] - ey]]), (w, h),
                                   flags=cv2.INTER_LINEAR)
            diff = ((ca > 0.5) != (moved > 0.5))[pad:-pad, pad:-pad]
            if best is None or diff.mean() < best.mean():
                best = diff
    corner = int(round(7 * dpi / MM_PER_INCH))
    blobs = cv2.morphologyEx(best.astype(np.uint8), cv2.MORPH_OPEN, np.ones((4, 4), np.uint8))
    for ys in (slice(0, corner), slice(-corner, None)):
        for xs in (slice(0, corner), slice(-corner, None)):
            blobs[ys, xs] = 0
    return best.mean(), int(blobs.sum()), (ax1 - ax0, ay1 - ay0)


def test_same_picture_as_the_original_output_pdf(caltag_ref):
    data, _ = render_marker_pdf(create_layout(8, 4, 25.4), "a3")
    frac, blob_px, size = _compare_with_original(caltag_ref / "output.pdf", data)
    assert size == pytest.approx((5 * 200, 9 * 200), abs=2)  # 5 x 9 inch squares at 200 dpi
    assert frac < 0.005 and blob_px == 0


def test_same_picture_as_the_original_rotated_pdf(caltag_ref):
    data, _ = render_marker_pdf(create_layout(6, 4, 25.4, kind="rotated"), "a3")
    frac, blob_px, _ = _compare_with_original(caltag_ref / "rotated-6x4.pdf", data)
    assert frac < 0.005 and blob_px == 0


def test_a_wrong_bit_is_noticed_by_the_comparison(caltag_ref):
    data, _ = render_marker_pdf(create_layout(8, 4, 25.4, offset=1), "a3")  # every code shifted
    frac, blob_px, _ = _compare_with_original(caltag_ref / "output.pdf", data)
    assert blob_px > 1000


# ---- page text and metadata -------------------------------------------------------
def test_page_text_and_metadata_describe_the_marker():
    layout = create_layout(4, 4, 45.6)
    data, _ = render_marker_pdf(layout, "a3", date="2026-01-02", name="m.json")
    doc = pdfium.PdfDocument(data)
    meta = doc.get_metadata_dict()
    for key in ("Subject", "Keywords"):
        for needle in ("4 x 4" if key == "Subject" else "grid 4x4", "45.6", "3-21", "2026-01-02", __version__):
            assert needle in meta[key], (key, needle)
    assert "checker" in meta["Title"] and meta["Creator"] == f"workbench {__version__}"
    text = doc[0].get_textpage().get_text_range()
    for needle in ("PRINT AT 100 % / ACTUAL SIZE - NO FIT TO PAGE", "both scale bars are 100 mm", "5 x 5 = 25 saddle",
                   "square 45.6 mm", "code dot 5.7 mm", "IDs 3-21", "16 bits, 6 CRC bits, min Hamming 2",
                   "2026-01-02", f"workbench {__version__}", "100 mm"):
        assert needle in " ".join(text.split()), needle


# ---- pages ------------------------------------------------------------------------
def test_page_sizes_and_orientation():
    assert parse_page("A4") == (210.0, 297.0) and parse_page("letter") == (215.9, 279.4)
    assert parse_page("600x900mm") == (600.0, 900.0)
    wide = create_layout(2, 6, 30.0)  # 210 x 90 mm pattern
    plan = plan_pages(wide, "a4")
    assert plan.n_pages == 1 and plan.landscape and plan.page_mm == (297.0, 210.0)
    assert not plan_pages(create_layout(6, 2, 30.0), "a4").landscape
    assert plan_pages(create_layout(10, 10, 50.0), "a4").n_pages == 12
    for bad in ("b5", "100x100mm", "axbmm", "10x10"):
        with pytest.raises(UserError, match="--page"):
            parse_page(bad)
    with pytest.raises(UserError, match="sheets"):
        plan_pages(create_layout(20, 20, 100.0), "a4")


# ---- marker fit ---------------------------------------------------------------------
def test_fit_paper_case_recommends_the_228mm_4x4_marker():
    # the paper's 228 mm 4 x 4 pattern cut with its quiet zone (half a square) is a 273.6 mm plate
    result = fit_candidates(273.6)
    grids = [(c.rows, c.square_mm, c.n_points) for c in result.candidates]
    assert grids[:5] == [(2, 68.4, 9), (3, 54.7, 16), (4, 45.6, 25), (5, 39.0, 36), (6, 34.2, 49)]
    assert all(c.plate_width_mm <= 273.6 + 1e-9 for c in result.candidates)
    assert (result.recommended.rows, result.recommended.square_mm) == (4, 45.6)
    # decoded to 1.5 px per dot (12.1 m) it serves 9 m with the 1.25 tilt headroom; 11 m needs 3 x 3
    assert fit_candidates(273.6, camera=paper_camera(), max_depth_m=11.0).recommended.rows == 3
    with_cam = fit_candidates(273.6, camera=paper_camera(), max_depth_m=9.0)
    four = with_cam.recommended
    assert (four.rows, four.cols) == (4, 4)
    assert four.px_per_dot == pytest.approx(3172.2 * 5.7 / 9000, rel=1e-9)
    assert four.max_decode_depth_m == pytest.approx(3172.2 * 5.7 / 1.5 / 1000, rel=1e-9)   # the study's 1.5 px/dot
    assert recommended_layout(with_cam).width_mm == pytest.approx(228.0)
    # the predicted budget at 9 m: the paper camera has no calibration covariance, and says so
    pred = four.predicted
    assert pred["unknown_terms"] == ["camera"] and "calibration covariance" in with_cam.camera_note
    assert pred["sigma"]["depth_mm"] > pred["sigma_terms"]["corners"]["depth_mm"] > 0


def test_fit_respects_width_margin_sheet_and_threshold():
    result = fit_candidates(300.0, 20.0)
    assert all(259.0 < c.plate_width_mm <= 260.0 + 1e-9 for c in result.candidates)
    on_a4 = fit_candidates(300.0, 20.0, page="a4")   # the cut plate must also fit one A4 sheet
    assert all(c.plate_width_mm < 200 and c.square_mm < w.square_mm
               for c, w in zip(on_a4.candidates, result.candidates))
    # a stricter detector (2 px per dot) at 9 m pushes the choice to bigger dots
    strict = fit_candidates(300.0, 20.0, camera=paper_camera(), max_depth_m=9.0, min_px_per_dot=2.0)
    assert strict.recommended.max_decode_depth_m >= 9.0 * 1.25 and strict.recommended.rows == 2
    assert all(not c.reaches_depth for c in strict.candidates if c.n_points > strict.recommended.n_points)
    rotated = fit_candidates(228.0, kind="rotated")
    assert all(c.plate_width_mm <= 228.0 for c in rotated.candidates)
    for kwargs, match in [(dict(manipulator_width_mm=-1), "manipulator"), (dict(manipulator_width_mm=100, margin_mm=50), "margin"),
                          (dict(manipulator_width_mm=228, max_depth_m=11), "--camera"),
                          (dict(manipulator_width_mm=228, min_px_per_dot=0), "px-per-dot")]:
        with pytest.raises(UserError, match=match):
            fit_candidates(**kwargs)


# ---- shipped default ----------------------------------------------------------------
def test_shipped_default_regenerates_identically(tmp_path):
    paths = DEFAULT_MARKER.write(tmp_path)
    assert paths["layout"].read_bytes() == DEFAULT_MARKER.json_path.read_bytes()
    shipped = load_layout(DEFAULT_MARKER.json_path)
    assert (shipped.rows, shipped.cols, shipped.square_mm, shipped.dot_mm) == (4, 4, 45.6, 5.7)
    assert shipped.width_mm == pytest.approx(228.0) and shipped.kind == "checker"
    assert DEFAULT_MARKER.pdf_path.is_file() and DEFAULT_MARKER.pdf_a4_path.is_file()
    assert len(pdfium.PdfDocument(DEFAULT_MARKER.pdf_path)) == 1
    assert len(pdfium.PdfDocument(DEFAULT_MARKER.pdf_a4_path)) == 2
    assert json.loads(paths["layout"].read_text())["ids"][0] == [3, 5, 6, 7]
    with pytest.raises(UserError, match="already exists"):
        DEFAULT_MARKER.write(tmp_path)


def test_write_marker_writes_both_or_neither(tmp_path):
    layout = create_layout(2, 2, 30.0)
    (tmp_path / "m.json").write_text("keep")
    with pytest.raises(UserError, match="already exists"):
        write_marker(layout, tmp_path / "m")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"] and (tmp_path / "m.json").read_text() == "keep"
    with pytest.raises(UserError, match="sheets"):
        write_marker(create_layout(20, 20, 100.0), tmp_path / "big")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
    pdf, js, _ = write_marker(layout, tmp_path / "m", force=True)
    assert pdf.read_bytes().startswith(b"%PDF") and load_layout(js).square_mm == 30.0


# ---- sheets, bars and text as printed -------------------------------------------------
def test_classic_8x4_inch_pattern_prints_on_one_letter_sheet_turned(tmp_path):
    """The original's output.pdf pattern (8 x 4 markers of 1 inch) on one US Letter sheet:
    turned 90 degrees, every shape where the board frame says, at exact scale."""
    layout = create_layout(8, 4, 25.4)
    data, plan = render_marker_pdf(layout, "letter")
    assert plan.n_pages == 1 and plan.turned and plan.landscape
    assert "fits turned 90 degrees on a landscape US Letter sheet" in plan.reason
    dpi = 300
    ink = render_ink(data, dpi) > 0.5
    sx, sy = pixel_board_mm(ink.shape, dpi, plan.page_mm[1], plan.tiles[0].offset_mm)  # sheet frame
    bx, by = -sy, sx  # sheet (y, -x) of the board point (x, y)
    x0, y0, x1, y1 = layout.extent_mm()
    inside = (bx > x0 + 0.5) & (bx < x1 - 0.5) & (by > y0 + 0.5) & (by < y1 - 0.5)
    dx, dy, radius = origin_dot_mm(layout)
    inside &= np.hypot(bx - dx, by - dy) > radius + 0.5
    diff = (ink != ~pattern_intensity(layout, bx, by)) & inside
    assert inside.sum() > 3e6 and diff.sum() / inside.sum() < 0.005


def test_every_sheet_has_its_text_inside_the_page_and_the_assembly_instructions_whole():
    """No sheet size cuts the band: all text on the page, the assembly paragraph complete."""
    from pdfcheck import page_texts

    cases = [(create_layout(4, 4, 45.6), "a4"), (create_layout(5, 5, 60.0), "148x210mm"),
             (create_layout(8, 4, 25.4), "letter"), (create_layout(3, 3, 40.0), "148x148mm"),
             (create_layout(6, 6, 50.0), "a3")]
    for layout, page in cases:
        data, plan = render_marker_pdf(layout, page)
        pages = page_texts(data)
        assert len(pages) == plan.n_pages
        for sheet in pages:
            assert not len(sheet.outside(margin_pt=1.0)), (page, sheet.outside(1.0)[:3])
            assert "PRINT AT 100 % / ACTUAL SIZE - NO FIT TO PAGE" in sheet.text
            assert "both scale bars are 100 mm" in sheet.text
            if plan.tiled:
                assert "matching triangles, and tape." in sheet.text, page


def test_numbers_on_the_sheet_are_tidy():
    from pdfcheck import page_texts

    data, plan = render_marker_pdf(create_layout(4, 4, 43.3), "a4")  # dot 5.4125 mm; 2 rows x 1 column
    text = page_texts(data)[0].text
    assert "code dot 5.41 mm" in text and "5.4125" not in text
    assert "(2 rows x 1 column of sheets)" in text and "1 columns" not in text


def test_an_absurd_size_is_refused_before_any_sheet_is_built():
    """1e5 mm squares would need millions of A4 tiles: counted, refused, nothing built."""
    import time

    start = time.process_time()
    with pytest.raises(UserError, match="sheets"):
        plan_pages(create_layout(4, 4, 1e5), "a4")
    with pytest.raises(UserError, match="sheets"):
        plan_pages(create_layout(4, 4, 1e7), "a3")
    assert time.process_time() - start < 1.0  # building the tiles took minutes and gigabytes

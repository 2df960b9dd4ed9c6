"""Marker PDFs: physical scale, agreement with the original generator, and speed.

Prints, for our PDFs and the original CALTag PDFs measured the same way in the
same run: the pattern extent error (mm) on a 600 dpi rendering, the share of
pixels that differ from the original's picture, and the time to make a PDF
against the time to rasterise the same pattern at 300 dpi (workbench's own
raster renderer, the peer).

    nice .venv/bin/python benchmarks/bench_printing.py [--shared DIR]   (default $WORKBENCH_SHARED, else ../shared)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # reuse the test helpers that render and measure PDFs

from reference_data import shared_dir  # noqa: E402
from test_printing import MM_PER_INCH, _compare_with_original, pattern_box_px, render_ink  # noqa: E402

from workbench.caltag.layout import create_layout  # noqa: E402
from workbench.caltag.raster import rasterize  # noqa: E402
from workbench.printing import DEFAULT_MARKER, render_marker_pdf  # noqa: E402


def extent_error_mm(pdf, width_mm, height_mm, dpi=600, page=0):
    x0, y0, x1, y1 = pattern_box_px(render_ink(pdf, dpi, page), dpi)
    return (x1 - x0) * MM_PER_INCH / dpi - width_mm, (y1 - y0) * MM_PER_INCH / dpi - height_mm


def best_time(func, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", default=str(shared_dir()), help="reference data folder (default "
                        "%(default)s: $WORKBENCH_SHARED, else ../shared)")
    args = parser.parse_args()
    ref = Path(args.shared) / "reference" / "caltag-original"

    print("1. pattern extent on a 600 dpi rendering (target: within 0.2 mm)")
    cases = [("default 4x4 45.6 mm, A3", DEFAULT_MARKER.layout(), "a3"),
             ("checker 8x4 25.4 mm, A3", create_layout(8, 4, 25.4), "a3"),
             ("checker 3x7 30 mm, A4", create_layout(3, 7, 30.0), "a4")]
    for name, layout, page in cases:
        data, plan = render_marker_pdf(layout, page)
        ex, ey = extent_error_mm(data, layout.width_mm, layout.height_mm)
        print(f"   ours     {name:<28} width {ex:+.3f} mm  height {ey:+.3f} mm  ({plan.n_pages} page)")
    if ref.is_dir():
        ex, ey = extent_error_mm(ref / "output.pdf", 127.0, 228.6)
        print(f"   original {'output.pdf 8x4 1 in':<28} width {ex:+.3f} mm  height {ey:+.3f} mm")

        print("2. same picture as the original (target: < 0.5 % of pixels differ after alignment)")
        for dpi in (200, 300):
            for name, layout, pdf in [("checker 8x4", create_layout(8, 4, 25.4), "output.pdf"),
                                      ("rotated 6x4", create_layout(6, 4, 25.4, kind="rotated"), "rotated-6x4.pdf")]:
                data, _ = render_marker_pdf(layout, "a3")
                frac, blob_px, _ = _compare_with_original(ref / pdf, data, dpi)
                print(f"   {name} vs {pdf:<16} {dpi} dpi: {100 * frac:.3f} % differ, {blob_px} px in blobs")
    else:
        print(f"   (reference data not found at {ref}: skipping the comparisons with the original)")

    print("3. speed (best of 5)")
    layout = DEFAULT_MARKER.layout()
    t_pdf = best_time(lambda: render_marker_pdf(layout, "a3"))
    t_pdf_a4 = best_time(lambda: render_marker_pdf(layout, "a4"))
    t_raster = best_time(lambda: rasterize(layout, 300 / MM_PER_INCH), repeat=3)
    print(f"   PDF of the default marker, A3: {1000 * t_pdf:.1f} ms; tiled A4 (2 pages): {1000 * t_pdf_a4:.1f} ms")
    print(f"   peer: rasterize() of the same pattern at 300 dpi: {1000 * t_raster:.1f} ms "
          f"(PDF / raster = {t_pdf / t_raster:.3f})")
    big = create_layout(20, 20, 40.0)
    t_big = best_time(lambda: render_marker_pdf(big, "a4"), repeat=3)
    data, plan = render_marker_pdf(big, "a4")
    print(f"   20x20 markers, 840 mm, on A4: {plan.n_pages} pages in {1000 * t_big:.0f} ms, {len(data) / 1024:.0f} KiB")


if __name__ == "__main__":
    main()

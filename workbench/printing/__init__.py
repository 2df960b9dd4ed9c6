"""Printable CALTag markers: vector PDFs at exact scale, tiling, and sizing a marker to the machine.

``DEFAULT_MARKER`` is the shipped default (``markers/``): the paper's 228 mm
wide 4 x 4 checker marker (square 45.6 mm, code dot 5.7 mm).

The PDF writers (:mod:`workbench.printing.pdf`, which loads reportlab) are
imported on first use, so that sizing and page planning stay light for the
command line's start-up.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.fileio import check_overwrite
from workbench.printing.fit import DEFAULT_MIN_PX_PER_DOT, MarkerDesign, FitResult, fit_candidates, recommended_layout
from workbench.printing.pages import PAGE_SIZES_MM, PagePlan, parse_page, plan_pages

if TYPE_CHECKING:
    from workbench.printing.pdf import marker_paths, render_marker_pdf, write_marker, write_marker_pdf

_FROM_PDF = ("marker_paths", "render_marker_pdf", "write_marker", "write_marker_pdf")


def __getattr__(name: str):
    if name in _FROM_PDF:
        return getattr(importlib.import_module("workbench.printing.pdf"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

MARKERS_DIR = Path(__file__).resolve().parents[2] / "markers"


@dataclass(frozen=True)
class DefaultMarker:
    """Parameters and shipped files of the default marker."""

    rows: int = 4
    cols: int = 4
    square_mm: float = 45.6
    kind: str = "checker"
    page: str = "a3"          # fits on one A3 sheet with its quiet zone; a tiled A4 copy is shipped too
    name: str = "caltag-4x4-228mm"

    @property
    def json_path(self) -> Path:
        return MARKERS_DIR / f"{self.name}.json"

    @property
    def pdf_path(self) -> Path:
        return MARKERS_DIR / f"{self.name}.pdf"

    @property
    def pdf_a4_path(self) -> Path:
        return MARKERS_DIR / f"{self.name}-a4.pdf"

    def layout(self):
        """The default :class:`workbench.caltag.layout.Layout` (code-set defaults, offset 0)."""
        from workbench.caltag.layout import create_layout
        return create_layout(self.rows, self.cols, self.square_mm, kind=self.kind)

    def write(self, out_dir: str | Path, *, force: bool = False, date: str | None = None) -> dict[str, Path]:
        """Write the default's layout JSON, A3 PDF and tiled A4 PDF into ``out_dir``.

        Returns ``{"layout": ..., "pdf": ..., "pdf_a4": ...}`` paths. This is how
        ``markers/`` was made and what ``workbench demo`` calls.
        """
        from workbench.printing.pdf import write_marker, write_marker_pdf

        out_dir = Path(out_dir)
        layout = self.layout()
        pdf_a4 = out_dir / f"{self.name}-a4.pdf"
        check_overwrite(pdf_a4, force)
        pdf, json_path, _ = write_marker(layout, out_dir / self.name, self.page, force=force, date=date)
        write_marker_pdf(layout, pdf_a4, "a4", force=force, date=date, name=json_path.name)
        return {"layout": json_path, "pdf": pdf, "pdf_a4": pdf_a4}


DEFAULT_MARKER = DefaultMarker()

__all__ = ["DEFAULT_MARKER", "DEFAULT_MIN_PX_PER_DOT", "MarkerDesign", "DefaultMarker", "FitResult",
           "MARKERS_DIR", "PAGE_SIZES_MM", "PagePlan", "fit_candidates", "marker_paths", "parse_page",
           "plan_pages", "recommended_layout", "render_marker_pdf", "write_marker", "write_marker_pdf"]

"""Checks of rendered PDFs as a reader sees them (pypdfium2): the text of each
page, where every character sits, and whether anything runs off the page.

Shared by the marker and report tests. Positions are PDF points, origin at the
bottom-left of the page.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pypdfium2 as pdfium


@dataclass
class PageText:
    """One page: its size (pt), its text (whitespace collapsed) and every character's box."""

    width: float
    height: float
    text: str
    boxes: np.ndarray  # (n, 4) left, bottom, right, top of each non-space character, pt

    def outside(self, margin_pt: float = 0.0) -> np.ndarray:
        """Boxes of characters that are not wholly inside the page (less ``margin_pt``)."""
        b = self.boxes
        bad = ((b[:, 0] < margin_pt) | (b[:, 1] < margin_pt) | (b[:, 2] > self.width - margin_pt)
               | (b[:, 3] > self.height - margin_pt))
        return b[bad]


def page_texts(pdf) -> list[PageText]:
    """Every page of ``pdf`` (bytes or path) as :class:`PageText`."""
    doc = pdfium.PdfDocument(pdf)
    out = []
    for page in doc:
        tp = page.get_textpage()
        n = tp.count_chars()
        raw = tp.get_text_range()
        boxes = [tp.get_charbox(i) for i in range(n) if not raw[i:i + 1].isspace()] if n else []
        w, h = page.get_size()
        out.append(PageText(w, h, " ".join(raw.split()), np.array(boxes, dtype=float).reshape(-1, 4)))
    return out


def render_grey(pdf, page: int = 0, dpi: float = 100) -> np.ndarray:
    """A page rendered in grey (0 ink .. 255 paper), rows top first."""
    g = pdfium.PdfDocument(pdf)[page].render(scale=dpi / 72, grayscale=True).to_numpy()
    return g if g.ndim == 2 else g[..., 0]

"""Overlay images of a detection: points coloured by grid position, IDs at marker centres."""

from __future__ import annotations

import cv2
import numpy as np

from workbench.caltag.detect import Detection
from workbench.caltag.grid import project
from workbench.caltag.layout import Layout
from workbench.caltag.quads import to_uint8
from workbench.imageio import to_grey
from workbench.imageio import write_image


def draw_detection(image: np.ndarray, det: Detection, layout: Layout) -> np.ndarray:
    """BGR uint8 copy of ``image`` with every found saddle point as a circle
    (hue from its grid position: row sets the hue band, col the shade),
    its (row, col) label, and the decoded IDs at marker centres."""
    canvas = cv2.cvtColor(to_uint8(to_grey(image)), cv2.COLOR_GRAY2BGR)
    if not len(det):
        return canvas
    size = max(2, int(round(max(canvas.shape[:2]) / 400)))
    n_rows = int(det.rows.max()) + 1
    n_cols = int(det.cols.max()) + 1
    for r, c, (x, y) in zip(det.rows, det.cols, det.image_px):
        hue = int(170 * r / max(n_rows, 1)) % 180
        hsv = np.array([[[hue, 255, 150 + int(105 * c / max(n_cols, 1))]]], np.uint8)
        colour = tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])
        centre = (int(round(x * 16)), int(round(y * 16)))
        cv2.circle(canvas, centre, size * 3 * 16, colour, max(1, size // 2), cv2.LINE_AA, 4)
        cv2.putText(canvas, f"{r},{c}", (int(x) + 2 * size, int(y) - 2 * size), cv2.FONT_HERSHEY_PLAIN,
                    0.35 * size, colour, 1, cv2.LINE_AA)
    if det.homography is not None and det.ids:
        _label_ids(canvas, det, layout, size)
    return canvas


def _label_ids(canvas: np.ndarray, det: Detection, layout: Layout, size: int) -> None:
    decoded = set(det.ids)
    for (r, c), marker_id in np.ndenumerate(layout.ids):
        if int(marker_id) not in decoded:
            continue
        centre_mm = np.array([[(c + 0.5) * layout.square_mm, (r + 0.5) * layout.square_mm]])
        x, y = project(det.homography, centre_mm)[0]
        text = str(int(marker_id))
        (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.25 * size, max(1, size // 2))
        cv2.putText(canvas, text, (int(x - w / 2), int(y + h / 2)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.25 * size, (0, 0, 255), max(1, size // 2), cv2.LINE_AA)


def write_overlay(path, image: np.ndarray, det: Detection, layout: Layout, force: bool = False):
    """Write :func:`draw_detection` as a PNG, atomically."""
    return write_image(path, draw_detection(image, det, layout), force)

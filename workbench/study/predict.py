"""What a marker design will do with a given camera: one model for ``marker fit`` and ``study
marker-size`` (and anything else that predicts before measuring).

* **Decode range**: a code dot of ``dot_mm`` at depth ``Z`` spans ``fx dot / Z`` px; the detector
  decodes down to :data:`MIN_PX_PER_DOT` px per dot (measured by the marker-size study, the 4x4
  grids' ranges end at 1.29-1.49 px per dot: docs/benchmarks.md), so the range is
  ``fx dot / MIN_PX_PER_DOT``.
* **Cut plate**: the pattern plus its quiet zone (:func:`workbench.printing.pages.printed_box_mm`)
  is what is mounted, so it is the plate that must fit the manipulator width and, when a sheet
  is chosen, one sheet of it.
* **Accuracy**: the pose error budget of :mod:`workbench.pose.estimate` at the design's pose:
  corners (``CORNER_SIGMA_PX`` per coordinate), camera (the camera file's calibration
  covariance; unknown without one) and print (a 0.5 mm ruler read over the 100 mm scale bar,
  :data:`ASSUMED_PRINT`), each term and the total, with the dominant term. The planar ambiguity
  of a frontal far board is not included (it depends on the noise of the frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from workbench.caltag.layout import Layout, PrintMeasurement

if TYPE_CHECKING:   # the pose core (OpenCV, scipy) is imported where a prediction is made
    from workbench.camera import CameraModel
    from workbench.pose.printed import PrintModel

#: Pixels per code dot the detector needs to decode (measured: docs/benchmarks.md, marker-size study).
MIN_PX_PER_DOT = 1.5
#: Corner noise assumed by the prediction, px per coordinate: the corner pose's residual on the
#: benchmark renders is 0.02-0.05 px (docs/benchmarks.md); real photos are rarely better.
CORNER_SIGMA_PX = 0.05
#: The print as the user will measure it: the 100 mm bar with a ruler read to 0.5 mm.
ASSUMED_PRINT = PrintMeasurement(100.0, None, 100.0, 0.5)
#: The n x n CALTag grids ``marker fit`` proposes and ``study marker-size`` simulates.
GRID_SIZES = (2, 3, 4, 5, 6)
QUANTITIES = ("depth_mm", "pitch_deg", "rotation_deg")
TERMS = ("corners", "camera", "print")   # workbench.pose.estimate.TERMS (a test checks they agree)
SQUARE_STEP_MM = 0.1


def decode_depth_mm(camera: "CameraModel", dot_mm: float, min_px_per_dot: float = MIN_PX_PER_DOT) -> float:
    """Farthest depth (mm) at which a code dot of ``dot_mm`` still spans ``min_px_per_dot`` px."""
    return camera.fx * dot_mm / min_px_per_dot


def px_per_dot(camera: CameraModel, dot_mm: float, depth_mm: float) -> float:
    """Image size (px) of a code dot of ``dot_mm`` at ``depth_mm``, frontal."""
    return camera.fx * dot_mm / depth_mm


def plate_mm(layout: Layout) -> tuple[float, float]:
    """``(width, height)`` of the cut plate: pattern plus quiet zone, mm."""
    from workbench.printing.pages import printed_box_mm

    x0, y0, x1, y1 = printed_box_mm(layout)
    return x1 - x0, y1 - y0


def fits_one_sheet(layout: Layout, page: str) -> bool:
    """Whether the cut plate prints on one sheet of ``page`` (either orientation)."""
    from workbench.printing.pages import plan_pages

    return plan_pages(layout, page).n_pages == 1


def largest_square_mm(unit: Layout, width_mm: float, page: str | None = None) -> float:
    """The largest square size (rounded down to 0.1 mm) of ``unit``'s grid whose cut plate is at
    most ``width_mm`` wide and, with ``page``, fits one sheet of it; 0 when none does."""
    def fits(square: float) -> bool:
        lay = replace(unit, square_mm=square)
        return plate_mm(lay)[0] <= width_mm + 1e-9 and (page is None or fits_one_sheet(lay, page))

    hi = width_mm / unit.width_mm * unit.square_mm   # the pattern alone as wide as the limit
    lo = 0.0
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    square = math.floor(lo / SQUARE_STEP_MM + 1e-9) * SQUARE_STEP_MM
    return round(square, 6) if square > 0 and fits(square) else 0.0


@dataclass(frozen=True)
class PredictedAccuracy:
    """The budget of a design at one pose: 1-sigma per term (``corners``, ``camera``, ``print``)
    and total for depth (mm), pitch and rotation (deg); ``unknown_terms`` are NaN and left out of
    the total; ``dominant`` names the largest known term per quantity; ``note`` says why a term
    is unknown."""

    depth_mm: float
    pitch_deg: float
    sigma_terms: dict
    sigma: dict
    unknown_terms: tuple
    dominant: dict
    note: str = ""

    def to_dict(self) -> dict:
        return {"depth_mm": self.depth_mm, "pitch_deg": self.pitch_deg, "sigma": self.sigma,
                "sigma_terms": {t: None if t in self.unknown_terms else s for t, s in self.sigma_terms.items()},
                "unknown_terms": list(self.unknown_terms), "dominant": self.dominant, "note": self.note}


def predict_accuracy(camera: CameraModel, board_mm, centre_mm, depth_mm: float, pitch_deg: float = 0.0, *,
                     corner_sigma_px: float = CORNER_SIGMA_PX, printed: PrintModel | None = None,
                     camera_file: str = "the camera file") -> PredictedAccuracy:
    """The error budget of a board with points ``board_mm`` (N x 2, board frame) seen at
    ``depth_mm`` (of ``centre_mm``) and ``pitch_deg``, frontal otherwise, centred in the image."""
    import cv2

    from workbench.pose.angles import R_FACING_CAMERA, pose_looking_at_centre
    from workbench.pose.budget_notes import camera_term_note
    from workbench.pose.estimate import budget, pose_covariance, total_sigma

    pts = np.asarray(board_mm, float)
    centre = np.asarray(centre_mm, float)
    pts3 = np.column_stack([pts, np.zeros(len(pts))])
    if printed is not None and printed.known:
        pts3 = printed.board_points(pts3)
    R, t = pose_looking_at_centre(centre, depth_mm, 0.0, pitch_deg, 0.0)
    px = camera.project(pts3, R, t)
    x = np.concatenate([cv2.Rodrigues(R)[0].ravel(), t])
    corner = pose_covariance(x[:3], x[3:], pts3, px, camera, sigma_floor_px=corner_sigma_px)
    terms, _, unknown = budget(x, pts3, px, camera, np.array([*centre, 0.0]), R_FACING_CAMERA,
                               corner_cov6=corner, printed=printed)
    sigma_terms = {term: {q: terms[term][q] for q in QUANTITIES} for term in TERMS}
    total = total_sigma(terms, unknown)
    known = [term for term in TERMS if term not in unknown]
    dominant = {q: max(known, key=lambda term: sigma_terms[term][q]) for q in QUANTITIES}
    notes = [n for n in (camera_term_note(camera, camera_file),) if n]
    if "print" in unknown:
        notes.append("print term unknown (no print measurement assumed)")
    return PredictedAccuracy(float(depth_mm), float(pitch_deg), sigma_terms, {q: total[q] for q in QUANTITIES},
                             unknown, dominant, "; ".join(notes))


def predict_layout(camera: CameraModel, layout: Layout, depth_mm: float, pitch_deg: float = 0.0, *,
                   camera_file: str = "the camera file", measured: bool = True) -> PredictedAccuracy:
    """:func:`predict_accuracy` of a CALTag layout, its print measured as :data:`ASSUMED_PRINT`
    (or as recorded in the layout) unless ``measured`` is False."""
    from workbench.pose.printed import print_model

    printed = None
    if measured:
        printed = print_model(layout if layout.measured is not None else replace(layout, measured=ASSUMED_PRINT))
    return predict_accuracy(camera, layout.points_mm(), layout.centre_mm(), depth_mm, pitch_deg,
                            printed=printed, camera_file=camera_file)


def assumed_print(extent_mm: tuple[float, float, float, float], centre_mm) -> "PrintModel":
    """The print model of any board (printed extent, the point posed) measured as
    :data:`ASSUMED_PRINT`."""
    from workbench.pose.printed import measured_print

    x0, y0, x1, y1 = extent_mm
    return measured_print((float(centre_mm[0]), float(centre_mm[1])), ((x1 - x0) / 2, (y1 - y0) / 2), ASSUMED_PRINT)

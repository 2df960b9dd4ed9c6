"""Sizing a CALTag marker to the manipulator it is fixed on (`workbench marker fit`).

A candidate is an n x n grid (2..6) whose cut plate (pattern plus quiet zone) fills the
manipulator width minus a margin on each side and, when a sheet is chosen, fits on one sheet.
With a camera, the code dots' image size sets how far the marker can be decoded and the pose
error budget its accuracy there: one model with ``study marker-size``
(:mod:`workbench.study.predict`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from workbench.caltag.layout import LAYOUT_KINDS, create_layout
from workbench.errors import UserError
from workbench.study.predict import (GRID_SIZES, MIN_PX_PER_DOT, decode_depth_mm, largest_square_mm, plate_mm,
                                     predict_layout)

if TYPE_CHECKING:  # the camera is passed in; importing it would load OpenCV (the prediction imports it when used)
    from workbench.camera import CameraModel

#: Pixels per code dot below which the detector stops decoding: the study's measurement
#: (workbench.study.predict.MIN_PX_PER_DOT, one decode model for fit and study).
DEFAULT_MIN_PX_PER_DOT = MIN_PX_PER_DOT
#: Headroom on the decode depth: a marker pitched by 37 deg shows its dots
#: cos(37 deg) = 0.8 times as long, so the level-marker range must exceed the
#: required depth by 1 / 0.8.
DEPTH_HEADROOM = 1.25
#: Without a camera: the smallest code dot recommended. The paper's 5.7 mm dots
#: read beyond 11 m with fx = 3172 px; 5 mm keeps 1.5 px per dot to about 10.5 m.
MIN_DOT_MM_NO_CAMERA = 5.0


@dataclass(frozen=True)
class MarkerDesign:
    """One marker design: an ``rows x cols`` grid of ``square_mm`` squares."""

    kind: str
    rows: int
    cols: int
    square_mm: float
    dot_mm: float
    pattern_width_mm: float
    pattern_height_mm: float
    n_points: int
    n_markers: int
    plate_width_mm: float = 0.0              # the cut plate: pattern plus quiet zone
    plate_height_mm: float = 0.0
    px_per_dot: float | None = None         # at the required depth, with a camera
    max_decode_depth_m: float | None = None  # fx * dot_mm / min_px_per_dot
    reaches_depth: bool | None = None        # max_decode_depth_m >= depth * DEPTH_HEADROOM
    predicted: dict | None = None            # error budget at the required depth (PredictedAccuracy.to_dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class FitResult:
    """All candidates, the recommended one and why."""

    manipulator_width_mm: float
    margin_mm: float
    max_depth_m: float | None
    min_px_per_dot: float
    fx_px: float | None
    candidates: tuple[MarkerDesign, ...]
    recommended: MarkerDesign
    reason: str
    page: str | None = None      # the sheet the plate must fit on one of (None: any, tiled)
    camera_note: str = ""        # why a term of the predicted budget is unknown

    def to_dict(self) -> dict:
        return {"manipulator_width_mm": self.manipulator_width_mm, "margin_mm": self.margin_mm,
                "max_depth_m": self.max_depth_m, "min_px_per_dot": self.min_px_per_dot,
                "depth_headroom": DEPTH_HEADROOM, "fx_px": self.fx_px, "page": self.page,
                "camera_note": self.camera_note,
                "candidates": [c.to_dict() for c in self.candidates],
                "recommended": self.recommended.to_dict(), "reason": self.reason}


def _check_inputs(width_mm, margin_mm, camera, max_depth_m, min_px_per_dot, kind) -> None:
    if kind not in LAYOUT_KINDS:
        raise UserError(f"--layout must be one of {', '.join(LAYOUT_KINDS)} (got {kind!r})")
    if not (math.isfinite(width_mm) and width_mm > 0):
        raise UserError(f"--manipulator-width-mm must be a positive width in mm (got {width_mm})")
    if not (math.isfinite(margin_mm) and margin_mm >= 0):
        raise UserError(f"--margin-mm must be >= 0 (got {margin_mm})")
    if width_mm - 2 * margin_mm <= 0:
        raise UserError(f"--margin-mm {margin_mm:g} on both sides leaves no room on a {width_mm:g} mm "
                        "manipulator; use a smaller margin")
    if not (math.isfinite(min_px_per_dot) and min_px_per_dot > 0):
        raise UserError(f"--min-px-per-dot must be positive (got {min_px_per_dot})")
    if (camera is None) != (max_depth_m is None):
        raise UserError("give --camera CAM.yaml and --max-depth-m D together (the depth the marker must "
                        "be read at with that camera)")
    if max_depth_m is not None and not (math.isfinite(max_depth_m) and max_depth_m > 0):
        raise UserError(f"--max-depth-m must be a positive depth in metres (got {max_depth_m})")


def _candidate(kind: str, n: int, usable_mm: float, camera, depth_m: float | None,
               min_px_per_dot: float, page: str | None) -> MarkerDesign | None:
    unit = create_layout(n, n, 1.0, kind=kind)
    square = largest_square_mm(unit, usable_mm, page)
    if square <= 0:
        return None
    layout = create_layout(n, n, square, kind=kind)
    plate_w, plate_h = plate_mm(layout)
    extra = {}
    if camera is not None and depth_m is not None:
        max_depth = decode_depth_mm(camera, layout.dot_mm, min_px_per_dot) / 1000.0
        extra = {"px_per_dot": camera.fx * layout.dot_mm / (depth_m * 1000.0), "max_decode_depth_m": max_depth,
                 "reaches_depth": max_depth >= depth_m * DEPTH_HEADROOM,
                 "predicted": predict_layout(camera, layout, depth_m * 1000.0).to_dict()}
    return MarkerDesign(kind, n, n, square, layout.dot_mm, layout.width_mm, layout.height_mm,
                     (n + 1) ** 2, n * n, plate_w, plate_h, **extra)


def fit_candidates(manipulator_width_mm: float, margin_mm: float = 0.0, *, camera: CameraModel | None = None,
                   max_depth_m: float | None = None, min_px_per_dot: float = DEFAULT_MIN_PX_PER_DOT,
                   kind: str = "checker", page: str | None = None) -> FitResult:
    """Marker designs for a manipulator ``manipulator_width_mm`` wide, with one recommended.

    The rule: the most saddle points (more points, better pose) among the
    grids that can still be decoded at ``max_depth_m`` x ``DEPTH_HEADROOM``
    with ``camera`` (pixels per dot = fx * dot_mm / depth); without a camera,
    among the grids whose code dot is at least ``MIN_DOT_MM_NO_CAMERA``. When
    no grid qualifies, the one with the largest dots is recommended.
    """
    _check_inputs(manipulator_width_mm, margin_mm, camera, max_depth_m, min_px_per_dot, kind)
    usable = manipulator_width_mm - 2 * margin_mm
    fx = camera.fx if camera is not None else None
    cands = [c for n in GRID_SIZES if (c := _candidate(kind, n, usable, camera, max_depth_m, min_px_per_dot, page))]
    if not cands:
        raise UserError(f"a {usable:g} mm wide plate is too small for any grid; give a wider "
                        "--manipulator-width-mm or a smaller --margin-mm")
    if fx is not None and max_depth_m is not None:
        ok = [c for c in cands if c.reaches_depth]
        need = max_depth_m * DEPTH_HEADROOM
        why_ok = (f"most saddle points whose {min_px_per_dot:g} px-per-dot decode limit (fx {fx:.0f} px) "
                  f"reaches {max_depth_m:g} m x {DEPTH_HEADROOM:g} headroom for tilt = {need:.2f} m")
        why_none = (f"no grid decodes at {need:.2f} m ({max_depth_m:g} m x {DEPTH_HEADROOM:g}); "
                    "the largest dots go farthest - consider a wider marker or a longer lens")
    else:
        ok = [c for c in cands if c.dot_mm >= MIN_DOT_MM_NO_CAMERA - 1e-9]
        why_ok = (f"most saddle points with code dots >= {MIN_DOT_MM_NO_CAMERA:g} mm (no camera given; "
                  "the paper's 5.7 mm dots decoded beyond 11 m); pass --camera and --max-depth-m to check the range")
        why_none = f"no grid keeps code dots >= {MIN_DOT_MM_NO_CAMERA:g} mm; the largest dots are recommended"
    if ok:
        best, reason = max(ok, key=lambda c: c.n_points), why_ok
    else:
        best, reason = max(cands, key=lambda c: c.dot_mm), why_none
    note = (best.predicted or {}).get("note", "")
    return FitResult(float(manipulator_width_mm), float(margin_mm), max_depth_m, float(min_px_per_dot), fx,
                     tuple(cands), best, f"{best.rows} x {best.cols}: {reason}", page, note)


def recommended_layout(result: FitResult, *, bits: int = 16, crc_bits: int = 6, min_hamming: int = 2,
                       offset: int = 0):
    """The :class:`workbench.caltag.layout.Layout` of the recommended candidate."""
    c = result.recommended
    return create_layout(c.rows, c.cols, c.square_mm, kind=c.kind, bits=bits, crc_bits=crc_bits,
                         min_hamming=min_hamming, offset=offset)

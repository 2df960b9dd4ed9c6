"""Marker candidates of the size study: CALTag grids of a given outer size,
and the references of the same outer size read by OpenCV's own detectors —
a single AprilTag 36h11 and a ChArUco board.

Board frame for every candidate (as for CALTag): origin at the bottom-left
point, x right, y up the printed face, mm. ``size_mm`` is the printed
pattern's outer width (CALTag: (cols + 1) squares with the boundary strips;
AprilTag: the black border square; ChArUco: the chessboard).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from workbench.caltag.layout import Layout, create_layout
from workbench.errors import UserError
from workbench.study.predict import plate_mm

KINDS = ("caltag", "apriltag", "charuco")
APRILTAG_CELLS = 8  # 36h11: 6 x 6 data cells inside a one-cell black border
CHARUCO_SQUARES = 5
CHARUCO_MARKER_FRACTION = 0.7
CHARUCO_DICT = cv2.aruco.DICT_5X5_100


@dataclass(frozen=True)
class StudyCandidate:
    """One marker design. ``rows`` x ``cols`` is the CALTag grid (unused for the references)."""

    kind: str
    size_mm: float
    rows: int = 0
    cols: int = 0

    @property
    def name(self) -> str:
        if self.kind == "caltag":
            return f"CALTag {self.rows}x{self.cols} {self.size_mm:g} mm"
        return f"{'AprilTag 36h11' if self.kind == 'apriltag' else 'ChArUco 5x5'} {self.size_mm:g} mm"

    @property
    def family(self) -> str:
        return f"CALTag {self.rows}x{self.cols}" if self.kind == "caltag" else \
            ("AprilTag 36h11" if self.kind == "apriltag" else "ChArUco 5x5")

    def layout(self) -> Layout:
        """The CALTag layout (checker kind) whose printed width is ``size_mm``."""
        return create_layout(self.rows, self.cols, self.size_mm / (self.cols + 1))

    @property
    def feature_mm(self) -> float:
        """The smallest printed feature that must be resolved to read it: a
        CALTag code dot, an AprilTag cell, a ChArUco marker cell (mm)."""
        if self.kind == "caltag":
            return self.layout().dot_mm
        if self.kind == "apriltag":
            return self.size_mm / APRILTAG_CELLS
        return self.size_mm / CHARUCO_SQUARES * CHARUCO_MARKER_FRACTION / 7  # 5 x 5 bits + border

    @property
    def n_points(self) -> int:
        if self.kind == "caltag":
            return (self.rows + 1) * (self.cols + 1)
        return 4 if self.kind == "apriltag" else (CHARUCO_SQUARES - 1) ** 2

    def centre_mm(self) -> np.ndarray:
        """The point whose depth is reported (the centre of the point grid), mm."""
        if self.kind == "caltag":
            return self.layout().centre_mm()
        return np.array([self.size_mm / 2, self.size_mm / 2])

    def extent_mm(self) -> tuple[float, float, float, float]:
        """Printed extent ``(x0, y0, x1, y1)`` in the board frame, mm."""
        if self.kind == "caltag":
            return self.layout().extent_mm()
        return (0.0, 0.0, self.size_mm, self.size_mm)

    @property
    def plate_mm(self) -> float:
        """Width of the cut plate, mm: CALTag's pattern plus its quiet zone
        (:func:`workbench.study.predict.plate_mm`, as printed), an AprilTag plus a one-cell white
        border, a ChArUco board plus half a square."""
        if self.kind == "caltag":
            return plate_mm(self.layout())[0]
        border = self.size_mm / APRILTAG_CELLS if self.kind == "apriltag" else self.size_mm / CHARUCO_SQUARES / 2
        return self.size_mm + 2 * border

    def points_mm(self) -> np.ndarray:
        """Board-frame (x, y) mm of every point the candidate's detector returns."""
        if self.kind == "caltag":
            return self.layout().points_mm()
        return reference_points_mm(self.kind, self.size_mm)


def parse_sizes(text: str) -> tuple[float, ...]:
    """``"150,228,300"`` -> sizes in mm."""
    try:
        sizes = tuple(float(s) for s in str(text).split(",") if s.strip())
    except ValueError:
        raise UserError(f"--sizes-mm {text!r}: give millimetres separated by commas, e.g. 150,228,300")
    if not sizes or any(not (20 <= s <= 2000) for s in sizes):
        raise UserError(f"--sizes-mm {text!r}: sizes must lie between 20 and 2000 mm")
    return sizes


def parse_grids(text: str) -> tuple[tuple[int, int], ...]:
    """``"2x2,3x3,4x4"`` -> ((2, 2), (3, 3), (4, 4))."""
    out = []
    for part in str(text).split(","):
        part = part.strip().lower()
        if not part:
            continue
        try:
            r, c = (int(v) for v in part.split("x"))
        except ValueError:
            raise UserError(f"--grids {text!r}: give ROWSxCOLS separated by commas, e.g. 3x3,4x4")
        if not (1 <= r <= 12 and 1 <= c <= 12):
            raise UserError(f"--grids {part}: rows and cols must be 1..12")
        out.append((r, c))
    if not out:
        raise UserError("--grids: give at least one grid, e.g. 4x4")
    return tuple(out)


def candidates(sizes_mm, grids, references: bool = True) -> list[StudyCandidate]:
    out = [StudyCandidate("caltag", s, r, c) for s in sizes_mm for r, c in grids]
    if references:
        out += [StudyCandidate(k, s) for s in sizes_mm for k in ("apriltag", "charuco")]
    return out


# ---- the references as printed textures ---------------------------------------------
@lru_cache(maxsize=4)
def _apriltag_dictionary():
    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


@lru_cache(maxsize=8)
def charuco_board(size_mm: float):
    square = size_mm / CHARUCO_SQUARES
    return cv2.aruco.CharucoBoard((CHARUCO_SQUARES, CHARUCO_SQUARES), square, square * CHARUCO_MARKER_FRACTION,
                                  cv2.aruco.getPredefinedDictionary(CHARUCO_DICT))


@lru_cache(maxsize=8)
def texture(kind: str, size_mm: float) -> np.ndarray:
    """The printed reference as an image, 0 = ink, 1 = paper; row 0 at the top (y = size_mm)."""
    if kind == "apriltag":
        img = cv2.aruco.generateImageMarker(_apriltag_dictionary(), 0, APRILTAG_CELLS * 40, borderBits=1)
    else:
        side = CHARUCO_SQUARES * 140
        img = charuco_board(size_mm).generateImage((side, side), marginSize=0, borderBits=1)
    return img.astype(np.float32) / 255.0


def reference_points_mm(kind: str, size_mm: float) -> np.ndarray:
    """Board-frame (x, y) mm of the reference's points, by point id (AprilTag:
    its corners in OpenCV's order top-left, top-right, bottom-right, bottom-left)."""
    if kind == "apriltag":
        s = size_mm
        return np.array([[0.0, s], [s, s], [s, 0.0], [0.0, 0.0]])
    pts = np.asarray(charuco_board(size_mm).getChessboardCorners(), float)[:, :2]
    return np.column_stack([pts[:, 0], size_mm - pts[:, 1]])  # OpenCV's board y runs down the page

"""Parse target spec strings and find the target's points in an image (see package doc)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any
from pathlib import Path

import cv2
import numpy as np

from workbench.errors import UserError
from workbench.imageio import grey8, read_image

KINDS = ("caltag", "chessboard", "charuco", "circles", "acircles")
SPEC_HELP = ("use caltag:LAYOUT.json, caltag:PATTERN.mat:SQUARE_MM, chessboard:COLSxROWS:SQUARE_MM, "
             "charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT, circles:COLSxROWS:SPACING_MM or "
             "acircles:COLSxROWS:SPACING_MM (e.g. chessboard:9x6:25)")
MIN_CHARUCO_CORNERS = 6  # fewer corners than this do not constrain a view's pose well


@dataclass(frozen=True)
class TargetPoints:
    """The target seen in one image: ``image_px (N, 2)`` OpenCV pixels,
    ``object_mm (N, 3)`` target-frame mm, ``ids (N,)`` stable point numbers."""

    image_px: np.ndarray
    object_mm: np.ndarray
    ids: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Target:
    """A parsed target spec. ``cols``/``rows`` are OpenCV's pattern size
    (inner corners, circles; squares for ChArUco); ``pitch_mm`` the square or
    circle spacing."""

    spec: str
    kind: str
    cols: int = 0
    rows: int = 0
    pitch_mm: float = 0.0
    marker_mm: float = 0.0
    dictionary: str = ""
    layout: Any = None  # workbench.caltag.layout.Layout for caltag targets

    def object_points(self) -> np.ndarray:
        """Every point of the target, ``(N, 3)`` mm, in ``ids`` order."""
        s = self.pitch_mm
        if self.kind == "caltag":
            return self.layout.points_3d_mm()
        if self.kind == "charuco":
            return np.asarray(self._charuco_board().getChessboardCorners(), float).reshape(-1, 3)
        i, j = np.divmod(np.arange(self.rows * self.cols), self.cols)
        x = (2 * j + i % 2) * s if self.kind == "acircles" else j * s
        return np.column_stack([x, i * s, np.zeros(len(i))]).astype(float)

    def find(self, gray: np.ndarray) -> TargetPoints | None:
        """The target's points in a grey-scale uint8 image, or None when not found."""
        if self.kind == "caltag":
            return self._find_caltag(gray)
        if self.kind == "charuco":
            return self._find_charuco(gray)
        size = (self.cols, self.rows)
        px = find_chessboard(gray, size) if self.kind == "chessboard" else find_circles(gray, size, self.kind)
        if px is None:
            return None
        ids = np.arange(self.rows * self.cols)
        return TargetPoints(px, self.object_points(), ids)

    def swapped(self) -> "Target | None":
        """The same grid target with COLS and ROWS exchanged (None for other kinds)."""
        if self.kind not in ("chessboard", "circles", "acircles") or self.cols == self.rows:
            return None
        head, _, tail = self.spec.partition(":")
        size, _, rest = tail.partition(":")
        return Target(f"{head}:{self.rows}x{self.cols}:{rest}", self.kind, self.rows, self.cols, self.pitch_mm)

    # ---- per kind ---------------------------------------------------------------
    def _charuco_board(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.pitch_mm, self.marker_mm, dictionary)

    def _find_charuco(self, gray):
        board = self._charuco_board()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
            return None
        ids = ids.ravel().astype(int)
        return TargetPoints(corners.reshape(-1, 2).astype(float), self.object_points()[ids], ids)

    def _find_caltag(self, gray):
        from workbench.caltag.detect import detect
        det = detect(gray, self.layout)
        if det.mirrored:  # a mirror image has no camera pose: calibration would be wrong-handed
            raise UserError("the CALTag marker is seen mirrored; turn off mirroring in the camera or app "
                            "(or flip the images left-right) and calibrate again")
        if len(np.asarray(det.image_px)) == 0:
            return None
        board = np.asarray(det.board_mm, float).reshape(-1, 2)
        ids = np.asarray(det.rows, int) * (self.layout.cols + 1) + np.asarray(det.cols, int)
        obj = np.column_stack([board, np.zeros(len(board))])
        return TargetPoints(np.asarray(det.image_px, float).reshape(-1, 2), obj, ids)


# ---- grid finders ---------------------------------------------------------------
#: findChessboardCornersSB flag sets, most accurate first; then the classic detector.
_SB_FLAGS = (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY,
             cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE,
             cv2.CALIB_CB_NORMALIZE_IMAGE,
             0)
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FILTER_QUADS
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def find_chessboard(gray: np.ndarray, size: tuple[int, int]) -> np.ndarray | None:
    """Inner corners ``(N, 2)`` px of a COLS x ROWS chessboard, or None. Tries
    ``findChessboardCornersSB`` with each of :data:`_SB_FLAGS`, then the classic
    ``findChessboardCorners`` refined by ``cornerSubPix`` (OpenCV's sample left05.jpg
    needs the fallback), so a fully visible board is not dropped."""
    for flags in _SB_FLAGS:
        ok, px = cv2.findChessboardCornersSB(gray, size, flags=flags)
        if ok and px is not None:
            return px.reshape(-1, 2).astype(float)
    ok, px = cv2.findChessboardCorners(gray, size, flags=_CLASSIC_FLAGS)
    if not ok or px is None:
        return None
    pts = px.reshape(-1, 2).astype(np.float32)
    spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(size[1], size[0], 2), axis=1), axis=2)))
    half = int(np.clip(round(spacing / 4), 2, 11))
    px = cv2.cornerSubPix(gray, px, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return px.reshape(-1, 2).astype(float)


def find_circles(gray: np.ndarray, size: tuple[int, int], kind: str) -> np.ndarray | None:
    """Centres ``(N, 2)`` px of a symmetric or asymmetric (``kind``) circle grid, or None."""
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if kind == "acircles" else cv2.CALIB_CB_SYMMETRIC_GRID
    ok, px = cv2.findCirclesGrid(gray, size, flags=flags)
    return px.reshape(-1, 2).astype(float) if ok and px is not None else None


# ---- parsing ----------------------------------------------------------------------
def _bad(spec: str, why: str) -> UserError:
    return UserError(f"target spec {spec!r}: {why}; {SPEC_HELP}")


def _size(spec: str, text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise _bad(spec, f"size {text!r} is not COLSxROWS with both at least 2")
    return int(m.group(1)), int(m.group(2))


def _mm(spec: str, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _bad(spec, f"{what} {text!r} is not a number of mm") from None
    if not np.isfinite(value) or value <= 0:
        raise _bad(spec, f"{what} must be a positive number of mm")
    return value


def parse_target(spec: str) -> Target:
    """Parse a target spec string; raises :class:`UserError` naming the spec and the fix."""
    kind, _, rest = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS or not rest:
        raise _bad(spec, f"unknown target kind {kind!r}" if kind not in KINDS else "missing parameters")
    if kind == "caltag":
        return _parse_caltag(spec, rest)
    parts = rest.split(":")
    want = 4 if kind == "charuco" else 2
    if len(parts) != want:
        raise _bad(spec, f"{kind} takes {want} fields after the kind, got {len(parts)}")
    cols, rows = _size(spec, parts[0])
    pitch = _mm(spec, parts[1], "square size" if kind in ("chessboard", "charuco") else "spacing")
    if kind != "charuco":
        return Target(spec, kind, cols, rows, pitch)
    marker = _mm(spec, parts[2], "marker size")
    if marker >= pitch:
        raise _bad(spec, "the marker must be smaller than the square")
    name = parts[3].strip().upper()
    name = name if name.startswith("DICT_") else "DICT_" + name
    if not isinstance(getattr(cv2.aruco, name, None), int):
        raise _bad(spec, f"unknown ArUco dictionary {parts[3]!r} (e.g. DICT_4X4_50, DICT_5X5_100)")
    return Target(spec, kind, cols, rows, pitch, marker, name)


def _parse_caltag(spec: str, rest: str) -> Target:
    """``caltag:LAYOUT.json`` or ``caltag:PATTERN.mat:SQUARE_MM`` (original CALTag pattern file)."""
    from workbench.caltag.matfile import load_marker
    path, square = rest, None
    head, sep, tail = rest.rpartition(":")
    if sep and head and not Path(rest).is_file():
        path, square = head, _mm(spec, tail, "square size")
    if not Path(path).is_file():
        raise UserError(f"target spec {spec!r}: layout file {path} not found; make one with "
                        "`workbench marker create` or give the right path")
    if Path(path).suffix.lower() == ".mat" and square is None:
        raise UserError(f"target spec {spec!r}: a .mat pattern file does not carry the printed square size; "
                        f"give it in mm: caltag:{path}:SQUARE_MM (e.g. caltag:{path}:30)")
    if Path(path).suffix.lower() != ".mat" and square is not None:
        raise _bad(spec, "a square size is given only with a .mat pattern (a .json layout has its own)")
    return Target(spec, "caltag", layout=load_marker(path, square_mm=square))


# ---- images -----------------------------------------------------------------------
def find_in_file(job: tuple[Target, str]) -> tuple[tuple[int, int], TargetPoints | None]:
    """``((width, height), points or None)`` for one image file; for ``imap_ordered``."""
    target, path = job
    gray = grey8(read_image(path, fix="check the path or the glob"))
    try:
        return (gray.shape[1], gray.shape[0]), target.find(gray)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None

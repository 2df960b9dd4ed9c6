"""CALTag marker layouts (Atcheson, Heide & Heidrich 2010): geometry, board frame and layout files.

Board frame (everywhere in workbench): origin at the bottom-left saddle point
of the printed grid (grid row 0, col 0), x along increasing columns, y along
increasing rows (up the page), z out of the printed face; millimetres.

Grids of markers (``ids``, ``codes``) are stored with index ``[r, c]``,
``r = 0`` the *bottom* row of markers, so that marker ``(r, c)`` covers
``[c*s, (c+1)*s] x [r*s, (r+1)*s]`` mm with ``s = square_mm``. Saddle point
``(row, col)`` sits at ``(col*s, row*s)`` mm; an R x C pattern has
(R+1) x (C+1) of them.

Two kinds, as in the original generator:

* ``checker`` (layout 1): markers are alternating black/white squares, each
  with its 4 x 4 code centred in an 8 x 8-unit cell; half-square strips and
  quarter corners continue the checker around the outside, so the pattern
  spans (C+1) x (R+1) squares.
* ``rotated`` (layout 2): each marker is a black octagon (a 45-degree diamond
  with its tips cut) carrying its code turned 45 degrees; a black bow-tie sits
  on every grid point. No boundary strips.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.caltag.codes import CodeSpec, code_set, code_to_grid
from workbench.errors import UserError
from workbench.jsonio import write_json

LAYOUT_FORMAT = 1
LAYOUT_KINDS = ("checker", "rotated")
BOARD_FRAME = (
    "origin at the bottom-left saddle point (grid row 0, col 0); x along increasing columns, "
    "y along increasing rows (up the page), z out of the printed face; millimetres"
)
GRID_ORDER = "ids[r][c] and codes[r][c]: r = 0 is the bottom row of markers, c = 0 the left column"
UNITS_PER_SQUARE = 8  # a marker cell is 8 x 8 units; the code occupies units 2..6
BOWTIE_LEG_UNITS = 2 * math.sqrt(2)
OCTAGON_HALF_WIDTH_UNITS = 3.5  # diamond |dx|+|dy| <= 4 with its tips cut at 3.5


@dataclass(frozen=True)
class PrintMeasurement:
    """What the user measured on the printed marker (``workbench marker measured``), mm.

    ``bar_x_mm`` / ``bar_y_mm``: measured length of a printed ``nominal_mm`` length along the
    board's x (the scale bar) and y (None: not measured); ``read_mm``: the ruler's reading
    resolution; ``flatness_mm``: flatness tolerance of the mounted plate (peak to valley, None:
    not measured). Stored as the layout file's optional ``"measured"`` object; what pose makes
    of it is :mod:`workbench.pose.printed`.
    """

    bar_x_mm: float
    bar_y_mm: float | None = None
    nominal_mm: float = 100.0
    read_mm: float = 0.5
    flatness_mm: float | None = None
    date: str = ""

    def to_dict(self) -> dict:
        return {"bar_x_mm": self.bar_x_mm, "bar_y_mm": self.bar_y_mm, "nominal_mm": self.nominal_mm,
                "read_mm": self.read_mm, "flatness_mm": self.flatness_mm, "date": self.date}

    @staticmethod
    def from_dict(data: dict) -> "PrintMeasurement":
        opt = lambda k: None if data.get(k) is None else float(data[k])  # noqa: E731
        return PrintMeasurement(float(data["bar_x_mm"]), opt("bar_y_mm"), float(data.get("nominal_mm", 100.0)),
                                float(data.get("read_mm", 0.5)), opt("flatness_mm"), str(data.get("date", "")))


@dataclass(frozen=True)
class Layout:
    """A CALTag pattern: R x C markers of ``square_mm`` each, with their codes."""

    kind: str
    rows: int
    cols: int
    square_mm: float
    spec: CodeSpec
    offset: int
    ids: np.ndarray = field(repr=False)    # (rows, cols) int, row 0 at the bottom
    codes: np.ndarray = field(repr=False)  # (rows, cols) int
    black_level: float = 0.0  # printed grey levels, 0 = black ink, 1 = paper white
    white_level: float = 1.0
    measured: PrintMeasurement | None = None  # the print as measured, None when not recorded

    # ---- sizes -----------------------------------------------------------------
    @property
    def dot_mm(self) -> float:
        """Side of one code dot (1/8 of a square), mm."""
        return self.square_mm / UNITS_PER_SQUARE

    @property
    def n_points(self) -> int:
        return (self.rows + 1) * (self.cols + 1)

    def extent_mm(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of everything printed, board frame, mm."""
        s = self.square_mm
        pad = s / 2 if self.kind == "checker" else BOWTIE_LEG_UNITS * self.dot_mm
        return (-pad, -pad, self.cols * s + pad, self.rows * s + pad)

    @property
    def width_mm(self) -> float:
        x0, _, x1, _ = self.extent_mm()
        return x1 - x0

    @property
    def height_mm(self) -> float:
        _, y0, _, y1 = self.extent_mm()
        return y1 - y0

    # ---- points ----------------------------------------------------------------
    def grid_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` int arrays of every saddle point, row-major from (0, 0)."""
        r, c = np.mgrid[0:self.rows + 1, 0:self.cols + 1]
        return r.ravel(), c.ravel()

    def point_mm(self, row, col) -> np.ndarray:
        """Board-frame (x, y) mm of saddle points given by grid (row, col); ``(..., 2)``."""
        row = np.asarray(row, dtype=float)
        col = np.asarray(col, dtype=float)
        return np.stack([col * self.square_mm, row * self.square_mm], axis=-1)

    def points_mm(self) -> np.ndarray:
        """All saddle points, ``(N, 2)`` mm, in :meth:`grid_indices` order."""
        return self.point_mm(*self.grid_indices())

    def points_3d_mm(self) -> np.ndarray:
        """All saddle points as ``(N, 3)`` board-frame mm (z = 0)."""
        p = self.points_mm()
        return np.column_stack([p, np.zeros(len(p))])

    def centre_mm(self) -> np.ndarray:
        """Centre of the saddle-point grid (the point whose depth we report), mm."""
        return np.array([self.cols * self.square_mm / 2, self.rows * self.square_mm / 2])

    def code_grids(self) -> np.ndarray:
        """``(rows, cols, n, n)`` bit grids in printed orientation (see codes module)."""
        return code_to_grid(self.codes, self.spec.side)

    # ---- files -----------------------------------------------------------------
    def to_dict(self) -> dict:
        x0, y0, x1, y1 = self.extent_mm()
        return {
            "format": LAYOUT_FORMAT,
            "type": "caltag-layout",
            "kind": self.kind,
            "rows": self.rows,
            "cols": self.cols,
            "square_mm": self.square_mm,
            "dot_mm": self.dot_mm,
            "code": {"bits": self.spec.bits, "crc_bits": self.spec.crc_bits,
                     "min_hamming": self.spec.min_hamming, "offset": self.offset},
            "ids": self.ids.tolist(),
            "codes": self.codes.tolist(),
            "grid_order": GRID_ORDER,
            "black_level": self.black_level,
            "white_level": self.white_level,
            "board_frame": BOARD_FRAME,
            "saddle_points": {"rows": self.rows + 1, "cols": self.cols + 1, "count": self.n_points,
                              "position_mm": "x = col * square_mm, y = row * square_mm, z = 0"},
            "extent_mm": {"x_min": x0, "y_min": y0, "x_max": x1, "y_max": y1},
            **({"measured": self.measured.to_dict()} if self.measured is not None else {}),
        }


#: Square sizes a layout may state, mm: below 1 mm a code dot (1/8 square) is finer than any
#: printer's dot; the upper bound only keeps the arithmetic finite (what fits on sheets is the
#: printer's check: it counts the sheets first).
MIN_SQUARE_MM, MAX_SQUARE_MM = 1.0, 1e9


def check_grid(rows, cols, square_mm, kind: str) -> None:
    """Raise :class:`UserError` unless ``rows`` x ``cols`` markers of ``square_mm`` of ``kind``
    make a layout: whole numbers >= 1 (4.5 is refused, not truncated) and a printable square."""
    if kind not in LAYOUT_KINDS:
        raise UserError(f"--layout must be one of {', '.join(LAYOUT_KINDS)} (got {kind!r})")
    if not all(_whole(v) and v >= 1 for v in (rows, cols)):
        raise UserError(f"--rows and --cols must be whole numbers >= 1 (got {rows} x {cols})")
    if not (isinstance(square_mm, (int, float, np.number)) and not isinstance(square_mm, bool)
            and np.isfinite(square_mm) and MIN_SQUARE_MM <= square_mm <= MAX_SQUARE_MM):
        raise UserError(f"--square-mm must be a printed square size from {MIN_SQUARE_MM:g} to "
                        f"{MAX_SQUARE_MM:g} mm (got {square_mm})")


def _whole(value) -> bool:
    """An integer-valued number (3 or 3.0; not 4.5, True, NaN or a string)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    if isinstance(value, (int, np.integer)):
        return True  # np.isfinite refuses a Python int beyond 64 bits
    return bool(np.isfinite(value)) and float(value) == int(value)


def create_layout(rows: int, cols: int, square_mm: float, *, kind: str = "checker", bits: int = 16,
                  crc_bits: int = 6, min_hamming: int = 2, offset: int = 0) -> Layout:
    """A new layout with IDs assigned as the original: from the code set position
    ``offset`` on, bottom row first, left to right."""
    check_grid(rows, cols, square_mm, kind)
    spec = CodeSpec(bits, crc_bits, min_hamming)
    ids, codes = code_set(spec).take(rows * cols, offset)
    return Layout(kind, int(rows), int(cols), float(square_mm), spec, int(offset),
                  ids.reshape(rows, cols), codes.reshape(rows, cols))


def layout_from_dict(data: dict, source: str = "layout") -> Layout:
    """Parse and validate a layout file's content; errors name ``source``."""
    try:
        if data.get("type") != "caltag-layout" or data.get("format") != LAYOUT_FORMAT:
            raise UserError(f"{source}: not a workbench CALTag layout file (format {LAYOUT_FORMAT}); "
                            "make one with `workbench marker create` or `workbench marker import-mat`")
        kind, rows, cols, square_mm = data["kind"], data["rows"], data["cols"], data["square_mm"]
        check_grid(rows, cols, square_mm, kind)
        rows, cols, square_mm = int(rows), int(cols), float(square_mm)
        code = data["code"]
        spec = CodeSpec(int(code["bits"]), int(code["crc_bits"]), int(code["min_hamming"]))
        ids = np.asarray(data["ids"], dtype=np.int64)
        codes = np.asarray(data["codes"], dtype=np.int64)
        offset = code.get("offset", 0)
        if not (_whole(offset) and offset >= 0):
            raise UserError(f"code offset must be a whole number >= 0 (got {offset!r})")
        black, white = float(data.get("black_level", 0.0)), float(data.get("white_level", 1.0))
        if not 0.0 <= black < white <= 1.0:
            raise UserError(f"black_level and white_level must be grey levels 0 <= black < white <= 1 "
                            f"(got {black}, {white})")
        measured = PrintMeasurement.from_dict(data["measured"]) if data.get("measured") else None
    except UserError as exc:
        raise UserError(f"{source}: {exc}") if not str(exc).startswith(source) else exc
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise UserError(f"{source}: invalid layout file ({exc.__class__.__name__}: {exc}); "
                        "regenerate it with `workbench marker create`")
    if ids.shape != (rows, cols) or codes.shape != (rows, cols):
        raise UserError(f"{source}: ids and codes must be {rows} x {cols} grids")
    valid = dict(zip(code_set(spec).ids.tolist(), code_set(spec).codes.tolist()))
    for i, c in zip(ids.ravel().tolist(), codes.ravel().tolist()):
        if valid.get(i) != c:
            raise UserError(f"{source}: marker ID {i} with code {c} is not in the {spec.bits}-bit code set")
    return Layout(kind, rows, cols, square_mm, spec, int(offset), ids, codes, black, white, measured)


def load_layout(path: str | Path) -> Layout:
    """Read a layout JSON file (errors are :class:`UserError` naming the file)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such layout file; create one with `workbench marker create`")
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise UserError(f"{path}: not valid JSON ({exc}); pass a layout .json from `workbench marker create`")
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a workbench CALTag layout file")
    return layout_from_dict(data, str(path))


def save_layout(layout: Layout, path: str | Path, force: bool = False) -> Path:
    """Write ``layout`` as JSON, atomically; refuses to overwrite without ``force``."""
    return write_json(path, layout.to_dict(), force, indent=1)

"""The printed marker as measured: scale correction and the print term of the error budget.

A printer never prints exactly at 100 %: the pattern is scaled by ``s_x``, ``s_y`` (typically
0.1-0.5 %, different along and across the paper feed) and the mounted plate is not perfectly
flat. ``workbench marker measured`` records what the user measured (a
:class:`~workbench.caltag.layout.PrintMeasurement` in the layout file); this module turns it
into

* the **scale correction**: the physical board point of nominal point ``X`` is
  ``c + S (X - c)``, ``S = diag(s_x, s_y)``, ``c`` the grid centre (whose depth is reported, so
  it does not move), ``s = measured / nominal``;
* the **print parameters** ``p = (s_x, s_y, a_bx, a_by, a_tw)`` and their covariance: the
  scales with the ruler's reading uncertainty ``u = read_mm / sqrt(6)`` (two ends, each read to
  ``read_mm`` with a uniform error, GUM) over the nominal length, fully correlated when only
  the x bar was measured (``s_y = s_x``); the plate's flatness as three low-order shapes (bow
  along x ``u²``, bow along y ``v²``, twist ``uv / 2`` with ``u, v`` in [-1, 1] over the pattern,
  each zero at the centre and 1 mm peak to valley), amplitudes uniform within the flatness
  tolerance, ``sigma = flatness / sqrt(3)`` each, independent;
* ``point_derivatives``: ``d X_board / d p`` per point, which the pose core propagates through
  the pose solution exactly as the camera term (docs/pose.md).

Without a measurement the scale is 1 and the print term is unknown (``known`` False).
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.caltag.layout import Layout, PrintMeasurement, layout_from_dict, load_layout
from workbench.errors import UserError
from workbench.fileio import write_text_atomic

PARAM_NAMES = ("scale_x", "scale_y", "bow_x_mm", "bow_y_mm", "twist_mm")
#: A measured length further than this from nominal is not a printer's error but a scaled print.
MAX_SCALE_ERROR = 0.05


@dataclass(frozen=True)
class PrintModel:
    """Scale correction and print-parameter covariance of one marker (see module doc)."""

    scale_x: float = 1.0
    scale_y: float = 1.0
    centre_mm: tuple[float, float] = (0.0, 0.0)
    half_extent_mm: tuple[float, float] = (1.0, 1.0)
    cov: np.ndarray | None = None   # 5 x 5 over PARAM_NAMES; None: not measured (term unknown)
    note: str = "print not measured: run `workbench marker measured`"

    @property
    def known(self) -> bool:
        return self.cov is not None

    @property
    def sigma_scale(self) -> tuple[float, float]:
        """1-sigma of (s_x, s_y), NaN when unknown."""
        if self.cov is None:
            return (float("nan"), float("nan"))
        return (float(np.sqrt(self.cov[0, 0])), float(np.sqrt(self.cov[1, 1])))

    def board_points(self, board_mm) -> np.ndarray:
        """Physical board points ``(N, 2|3)`` of nominal ones (the scale correction), mm."""
        pts = np.array(board_mm, dtype=float)
        c = np.asarray(self.centre_mm)
        pts[:, 0] = c[0] + self.scale_x * (pts[:, 0] - c[0])
        pts[:, 1] = c[1] + self.scale_y * (pts[:, 1] - c[1])
        return pts

    def point_derivatives(self, board3_mm) -> np.ndarray:
        """``d X / d p``, ``(N, 3, 5)`` mm per unit of each of :data:`PARAM_NAMES`, at the physical
        (corrected) board points ``(N, 3)``."""
        X = np.asarray(board3_mm, float)
        c, h = np.asarray(self.centre_mm), np.asarray(self.half_extent_mm)
        dx, dy = X[:, 0] - c[0], X[:, 1] - c[1]
        u, v = dx / h[0], dy / h[1]
        D = np.zeros((len(X), 3, len(PARAM_NAMES)))
        D[:, 0, 0] = dx / self.scale_x
        D[:, 1, 1] = dy / self.scale_y
        D[:, 2, 2], D[:, 2, 3], D[:, 2, 4] = u * u, v * v, u * v / 2
        return D


def reading_sigma_mm(read_mm: float) -> float:
    """Standard uncertainty of a length read with a ruler of resolution ``read_mm`` at both ends."""
    return float(read_mm) / np.sqrt(6.0)


def check_measurement(m: PrintMeasurement, source: str = "marker measured") -> None:
    """Raise :class:`UserError` unless the measurement is physically sensible."""
    for name, v in (("--bar-mm", m.bar_x_mm), ("--bar-y-mm", m.bar_y_mm), ("--nominal-mm", m.nominal_mm),
                    ("--read-mm", m.read_mm)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise UserError(f"{source}: {name} must be a positive length in mm (got {v})")
    if m.flatness_mm is not None and not (np.isfinite(m.flatness_mm) and m.flatness_mm >= 0):
        raise UserError(f"{source}: --flatness-mm must be >= 0 mm (got {m.flatness_mm})")
    for name, v in (("--bar-mm", m.bar_x_mm), ("--bar-y-mm", m.bar_y_mm)):
        if v is not None and abs(v / m.nominal_mm - 1) > MAX_SCALE_ERROR:
            raise UserError(f"{source}: {name} {v:g} is {100 * (v / m.nominal_mm - 1):+.1f} % off the nominal "
                            f"{m.nominal_mm:g} mm: the sheet was printed scaled; reprint at 100 % "
                            "('actual size', no 'fit to page')")


def print_model(layout: Layout) -> PrintModel:
    """The :class:`PrintModel` of ``layout`` from its recorded measurement (or the unknown one)."""
    x0, y0, x1, y1 = layout.extent_mm()
    cx, cy = layout.centre_mm()
    return measured_print((float(cx), float(cy)), ((x1 - x0) / 2, (y1 - y0) / 2), layout.measured, "layout file")


def measured_print(centre_mm: tuple[float, float], half_extent_mm: tuple[float, float],
                   m: PrintMeasurement | None, source: str = "print measurement") -> PrintModel:
    """The :class:`PrintModel` of a board (grid centre, half the printed extent, mm) printed and
    measured as ``m`` (None: not measured, the term unknown)."""
    if m is None:
        return PrintModel(centre_mm=centre_mm, half_extent_mm=half_extent_mm)
    check_measurement(m, source)
    sx = m.bar_x_mm / m.nominal_mm
    sy = sx if m.bar_y_mm is None else m.bar_y_mm / m.nominal_mm
    ss = reading_sigma_mm(m.read_mm) / m.nominal_mm
    cov = np.zeros((5, 5))
    cov[0, 0] = cov[1, 1] = ss ** 2
    if m.bar_y_mm is None:
        cov[0, 1] = cov[1, 0] = ss ** 2   # one bar sets both scales
    sf2 = (m.flatness_mm or 0.0) ** 2 / 3.0
    cov[2, 2] = cov[3, 3] = cov[4, 4] = sf2
    notes = [f"scale x {sx:.5f}" + (f", y {sy:.5f}" if m.bar_y_mm is not None else " (y assumed equal: not measured)"),
             f"ruler read to {m.read_mm:g} mm over {m.nominal_mm:g} mm (sigma {100 * ss:.2f} %)",
             "flatness not measured" if m.flatness_mm is None else f"flatness {m.flatness_mm:g} mm"]
    return PrintModel(sx, sy, centre_mm, half_extent_mm, cov, "; ".join(notes))


def record_measurement(layout_path: str | Path, measurement: PrintMeasurement, *, force: bool = False) -> Layout:
    """Write ``measurement`` into the layout file (its ``"measured"`` object), atomically, keeping
    every other key of the file; a file that already holds a measurement needs ``force``.
    Returns the layout as now recorded."""
    path = Path(layout_path)
    if path.suffix.lower() != ".json":
        raise UserError(f"{path}: record the measurement in a layout .json (convert an original .mat "
                        "pattern with `workbench marker import-mat`)")
    check_measurement(measurement, str(path))
    old = load_layout(path)   # validates the file and names it in any error
    if old.measured is not None and not force:
        raise UserError(f"{path}: already holds a print measurement (bar {old.measured.bar_x_mm:g} mm, "
                        f"{old.measured.date or 'undated'}); pass --force to replace it")
    data = json.loads(path.read_text(encoding="utf-8"))
    m = measurement if measurement.date else PrintMeasurement(
        **{**measurement.__dict__, "date": _dt.date.today().isoformat()})
    data["measured"] = m.to_dict()
    layout = layout_from_dict(data, str(path))
    write_text_atomic(path, json.dumps(data, indent=1) + "\n", force=True)
    return layout


def depth_effect_mm(printed: PrintModel, depth_mm: float) -> tuple[float, float]:
    """``(correction, sigma)`` of a depth ``depth_mm`` from the print scale, mm: a board printed
    ``s`` times its nominal size is ``s`` times as far as a nominal one of the same image (the
    mean of both scales; the exact effect comes from the pose solution)."""
    s = (printed.scale_x + printed.scale_y) / 2
    sx, sy = printed.sigma_scale
    sigma = depth_mm * float(np.sqrt((sx ** 2 + sy ** 2 + 2 * (printed.cov[0, 1] if printed.cov is not None else np.nan))
                                     / 4))
    return depth_mm * (s - 1), sigma

"""The ground-truth instruments of a session (session.toml ``[truth]``): how well the reference
that an acceptance test compares against is itself known.

    [truth]
    depth_sigma_mm = 1.0            # e.g. a laser rangefinder, 1-sigma
    angle_sigma_deg = 0.0333        # e.g. an angle ruler read to 1/30 deg, 1-sigma per angle
    depth_instrument = "laser rangefinder"
    angle_instrument = "angle ruler"

Not declared: the truth is taken as exact and the report says so. Used by the error budget
(:mod:`workbench.analysis.budget`) and the acceptance margins.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Instruments:
    """1-sigma of the ground-truth instruments (session.toml ``[truth]``): depth (mm, e.g. a laser
    rangefinder) and angles (deg per angle, e.g. an angle ruler). None: not declared (unknown)."""

    depth_sigma_mm: float | None = None
    angle_sigma_deg: float | None = None
    depth_instrument: str = ""
    angle_instrument: str = ""

    def sigma(self, quantity: str) -> float:
        """1-sigma of the truth of ``quantity`` (depth, pitch, rotation; rotation: the RMS angle of
        three independently measured angles); NaN when not declared."""
        if quantity == "depth":
            return math.nan if self.depth_sigma_mm is None else float(self.depth_sigma_mm)
        if self.angle_sigma_deg is None:
            return math.nan
        return float(self.angle_sigma_deg) * (math.sqrt(3.0) if quantity == "rotation" else 1.0)

    @property
    def declared(self) -> bool:
        return self.depth_sigma_mm is not None or self.angle_sigma_deg is not None

    def to_dict(self) -> dict:
        return asdict(self)


#: The paper's instruments (Zhao, Hu & Tian 2021): laser rangefinder +-1 mm, angle ruler 1/30 deg.
PAPER_INSTRUMENTS = Instruments(1.0, 1.0 / 30.0, "laser rangefinder", "angle ruler")
#: Nothing declared: the truth taken as exact.
UNDECLARED = Instruments()
TRUTH_KEYS = ("depth_sigma_mm", "angle_sigma_deg", "depth_instrument", "angle_instrument")


def instruments_from_table(table: dict, bad) -> Instruments:
    """An :class:`Instruments` from a ``[truth]`` table; ``bad(key, why)`` makes the error naming the
    file and line."""
    values: dict = {}
    for key, v in table.items():
        if key not in TRUTH_KEYS:
            raise bad(key, f"is not a [truth] key; use {', '.join(TRUTH_KEYS)}")
        if key.endswith("_instrument"):
            if not isinstance(v, str):
                raise bad(key, "must be a quoted string")
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise bad(key, "must be a positive number (the instrument's 1-sigma)")
        values[key] = v if key.endswith("_instrument") else float(v)
    return Instruments(**values)


def instruments_table(instruments: Instruments) -> dict:
    """The ``[truth]`` table of :func:`instruments_from_table` (declared keys only)."""
    return {k: v for k, v in instruments.to_dict().items() if v not in (None, "")}

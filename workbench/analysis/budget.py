"""The error budget of a session: which uncertainty explains how much of the error, where.

Every pose carries independent 1-sigma terms (docs/pose.md, "Error budget"): ``corners`` (image
noise, planar ambiguity), ``camera`` (calibration covariance), ``print`` (printed scale and
flatness); results.csv holds them per frame as ``sigma_<term>_<quantity>``. The acceptance
comparison adds a fourth, ``truth``: the ground-truth instruments declared in session.toml
(:class:`Instruments`, e.g. the paper's laser rangefinder 1 mm and angle ruler 1/30 deg), since an
error is measured against a reference that is itself uncertain.

:func:`error_budget` gives, for near / mid / far depth (thirds of the frames by true depth) and
for depth, pitch and rotation, each term's RMS sigma, the total, the dominant term and what
would shrink it; :func:`instrument_allowance_k2` the part of an error the instrument can explain.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from workbench.sessions.instruments import PAPER_INSTRUMENTS, UNDECLARED, Instruments

__all__ = ["PAPER_INSTRUMENTS", "Instruments", "BudgetRow", "ErrorBudget", "error_budget", "instrument_allowance_k2",
           "sigma_column", "REMEDY", "UNKNOWN_REASON", "POSE_TERMS", "TERMS"]

POSE_TERMS = ("corners", "camera", "print")   # workbench.pose.estimate.TERMS (a test checks they agree)
TERMS = POSE_TERMS + ("truth",)
QUANTITIES = {"depth": ("depth_mm", "mm"), "pitch": ("pitch_deg", "deg"), "rotation": ("rotation_deg", "deg")}
BANDS = ("near", "mid", "far")

#: What shrinks each term, in the words of the report.
REMEDY = {
    "corners": "more frames per configuration (the joint estimate), or more pixels on the marker: a larger "
               "marker, a longer lens or a closer camera",
    "camera": "a better calibration: 20 or more views covering the image corners, tilted 30-45 degrees",
    "print": "a finer measurement of the print: over a longer length (the pattern's width) or with a caliper, "
             "both axes (`workbench marker measured`), and a flatter plate",
    "truth": "a more precise reference instrument",
}


def instrument_allowance_k2(instruments: Instruments, quantity: str) -> float:
    """The part of an error the reference instrument can explain, k = 2 (95 %): ``2 sigma_truth``;
    0 when the instrument is not declared (the comparison then trusts the truth as exact)."""
    s = instruments.sigma(quantity)
    return 0.0 if not math.isfinite(s) else 2.0 * s


def sigma_column(term: str, quantity: str) -> str:
    """results.csv column of one term's 1-sigma, e.g. ``sigma_camera_depth_mm``."""
    return f"sigma_{term}_{QUANTITIES[quantity][0]}"


#: Why a term is unknown, in the words of the report.
UNKNOWN_REASON = {
    "corners": "the results carry no per-term sigmas (a run from before the error budget): rerun the session "
               "with `workbench run SESSION --force`",
    "camera": "the camera file has no calibration covariance (e.g. from `camera from-values`): calibrate with "
              "`workbench calibrate` to include the camera term",
    "print": "the marker's layout records no print measurement: measure the scale bars and run "
             "`workbench marker measured` to include the print term",
    "truth": "session.toml declares no [truth] instruments: the ground truth is taken as exact",
}


@dataclass(frozen=True)
class BudgetRow:
    """One depth band and quantity: RMS 1-sigma of each term (NaN: unknown), the total of the known
    terms, the dominant term and its remedy."""

    band: str
    depth_mm: float          # median true depth of the band's frames
    quantity: str
    unit: str
    sigma: dict = field(default_factory=dict)   # term -> RMS sigma
    total: float = math.nan
    dominant: str = ""
    remedy: str = ""

    def share(self, term: str) -> float:
        """The term's share of the total variance (0..1; NaN when unknown)."""
        s = self.sigma.get(term, math.nan)
        return s * s / self.total ** 2 if math.isfinite(s) and self.total > 0 else math.nan


@dataclass(frozen=True)
class ErrorBudget:
    """The session's budget table and the terms no frame could compute."""

    rows: tuple[BudgetRow, ...]
    unknown_terms: tuple[str, ...]
    instruments: Instruments

    def to_dict(self) -> dict:
        return {"rows": [asdict(r) for r in self.rows], "unknown_terms": list(self.unknown_terms),
                "instruments": self.instruments.to_dict(), "remedies": dict(REMEDY)}

    def row(self, band: str, quantity: str) -> BudgetRow | None:
        return next((r for r in self.rows if r.band == band and r.quantity == quantity), None)


def _rms(values: pd.Series) -> float:
    v = values.astype(float).to_numpy()
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if len(v) else math.nan


def _bands(ok: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """Thirds of the frames by true depth (estimated depth where no truth), near to far."""
    depth = ok["true_depth_mm"].where(ok["true_depth_mm"].notna(), ok["depth_mm"]).astype(float)
    order = np.argsort(depth.to_numpy(), kind="stable")
    parts = np.array_split(order, 3)
    return [(name, ok.iloc[idx]) for name, idx in zip(BANDS, parts) if len(idx)]


def error_budget(frames: pd.DataFrame, instruments: Instruments = UNDECLARED) -> ErrorBudget:
    """The budget table of a session's results (rows with ``ok == 1`` and the per-term sigma
    columns of :func:`sigma_column`). Terms missing from every frame are unknown."""
    ok = frames[frames["ok"] == 1] if "ok" in frames else frames
    present = [t for t in POSE_TERMS if sigma_column(t, "depth") in ok.columns
               and ok[sigma_column(t, "depth")].notna().any()]
    unknown = tuple([t for t in POSE_TERMS if t not in present] + ([] if instruments.declared else ["truth"]))
    rows = []
    for band, part in _bands(ok):
        depth_mm = float(part["true_depth_mm"].where(part["true_depth_mm"].notna(), part["depth_mm"]).median())
        for q, (_, unit) in QUANTITIES.items():
            sigma = {t: _rms(part[sigma_column(t, q)]) if t in present else math.nan for t in POSE_TERMS}
            sigma["truth"] = instruments.sigma(q)
            known = {t: s for t, s in sigma.items() if math.isfinite(s)}
            total = float(math.sqrt(sum(s * s for s in known.values()))) if known else math.nan
            dominant = max(known, key=lambda term: known[term]) if known else ""
            rows.append(BudgetRow(band, depth_mm, q, unit, sigma, total, dominant, REMEDY.get(dominant, "")))
    return ErrorBudget(tuple(rows), unknown, instruments)

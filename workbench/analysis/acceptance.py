"""Site-acceptance criteria: thresholds (session.toml or a TOML/JSON file)
-> one PASS/FAIL row per criterion with the measured value and the margin.

Accuracy criteria are measured over the detected frames of the
configurations inside the working range: true depth <= ``required_depth_mm``
when it is set, else up to each pitch group's maximum detectable depth.
The margin is positive when the criterion passes (threshold - measured for
"<=" criteria, measured - threshold for ">="). An error is measured against a reference
that is itself uncertain: with the instruments declared (session.toml ``[truth]``) each error
criterion carries the part of the error the instrument can explain (``allowance``, 2 sigma of
the truth) and is ``conclusive`` only when its margin exceeds it (ISO 14253-1's guard band: a
smaller margin passes or fails within the reference's own uncertainty).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.analysis.configs import config_labels, group_label
from workbench import defaults
from workbench.analysis.maxdepth import MaxDepth, MaxDepthRule
from workbench.errors import UserError
from workbench.sessions.instruments import UNDECLARED, Instruments

#: The three verdicts of an acceptance test. INCOMPLETE: the run has not processed every frame
#: (or its results no longer match the session's inputs), so no PASS can be given.
PASS, FAIL, INCOMPLETE = "PASS", "FAIL", "INCOMPLETE"


@dataclass(frozen=True)
class Thresholds:
    """Acceptance thresholds. Defaults: the paper's results (:mod:`workbench.defaults`: max
    pitch error 8.5 deg, max depth error 22 mm) and a 7 m working depth. ``None`` turns a
    criterion off. The last four feed the maximum-depth rule."""

    max_pitch_error_deg: float | None = defaults.MAX_PITCH_ERROR_DEG
    max_depth_error_mm: float | None = defaults.MAX_DEPTH_ERROR_MM
    required_depth_mm: float | None = defaults.REQUIRED_DEPTH_MM
    mean_pitch_error_deg: float | None = None
    mean_depth_error_mm: float | None = None
    max_roll_error_deg: float | None = None
    max_yaw_error_deg: float | None = None
    min_detection_rate: float = defaults.MIN_DETECTION_RATE
    depth_tolerance_mm: float = 100.0
    k_mad: float = 6.0
    jump_floor_mm: float = 10.0

    def rule(self) -> MaxDepthRule:
        return MaxDepthRule(min_detection_rate=self.min_detection_rate, tolerance_mm=self.depth_tolerance_mm,
                            k_mad=self.k_mad, jump_floor_mm=self.jump_floor_mm)

    def to_dict(self) -> dict:
        return asdict(self)


#: other spellings accepted in session.toml / threshold files
ALIASES = {
    "orientation_deg": "max_pitch_error_deg",  # session.toml [acceptance] (workbench.sessions.config)
    "depth_mm": "max_depth_error_mm",
    "max_orientation_error_deg": "max_pitch_error_deg",
    "pitch_error_deg": "max_pitch_error_deg",
    "depth_error_mm": "max_depth_error_mm",
    "working_depth_mm": "required_depth_mm",
    "required_working_depth_mm": "required_depth_mm",
    "max_depth_tolerance_mm": "depth_tolerance_mm",
}
FIELDS = {f.name for f in fields(Thresholds)}


def acceptance_table(th: Thresholds) -> dict[str, float | bool]:
    """``th`` as the ``[acceptance]`` table of session.toml (the session's own spellings
    ``orientation_deg`` / ``depth_mm`` for the two criteria a new session has; false = off)."""
    spelling = {"max_pitch_error_deg": "orientation_deg", "max_depth_error_mm": "depth_mm"}
    return {spelling.get(k, k): (False if v is None else float(v)) for k, v in asdict(th).items()}


def thresholds_from_mapping(data: dict, source: str, base: Thresholds = Thresholds(),
                            strict: bool = True) -> Thresholds:
    """Thresholds from a mapping (a ``[thresholds]`` or ``[acceptance]`` table, or the top level).

    Values are numbers, or ``false``/``"none"`` to turn a criterion off.
    With ``strict`` an unknown key is an error (a typo must not silently
    keep a default).
    """
    for table in ("thresholds", "acceptance"):
        if isinstance(data.get(table), dict):
            data = data[table]
            break
    changes: dict[str, float | None] = {}
    for key, value in data.items():
        name = ALIASES.get(key, key)
        if name not in FIELDS:
            if strict:
                raise UserError(f"{source}: unknown threshold '{key}'; use one of {', '.join(sorted(FIELDS))}")
            continue
        if value is False or (isinstance(value, str) and value.strip().lower() in ("none", "off", "")):
            if name in ("min_detection_rate", "depth_tolerance_mm", "k_mad", "jump_floor_mm"):
                raise UserError(f"{source}: threshold '{key}' needs a number")
            changes[name] = None
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise UserError(f"{source}: threshold '{key}' must be a number (got {value!r})")
        if value <= 0:
            raise UserError(f"{source}: threshold '{key}' must be positive (got {value!r}); "
                            "write false to turn a criterion off")
        changes[name] = float(value)
    rate = changes.get("min_detection_rate")
    if rate is not None and rate > 1:
        rate = changes["min_detection_rate"] = rate / 100.0  # given in percent
        if rate > 1:
            raise UserError(f"{source}: min_detection_rate must be a share (0..1) or a percentage (1..100)")
    return replace(base, **changes)  # type: ignore[arg-type]  # None only for the optional criteria


def load_thresholds(path: str | Path, base: Thresholds = Thresholds()) -> Thresholds:
    """Read a thresholds file: TOML, or JSON when it ends in ``.json``."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such thresholds file; give a TOML or JSON file (see docs/reports.md)")
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise UserError(f"{path}: not valid {kind} ({str(exc).splitlines()[0]}); fix the file (see docs/reports.md)")
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a table of thresholds, e.g. max_depth_error_mm = 22")
    return thresholds_from_mapping(data, str(path), base)


@dataclass(frozen=True)
class Criterion:
    """One acceptance row: ``measured <comparison> threshold``."""

    name: str
    measured: float
    threshold: float
    comparison: str  # "<=" or ">="
    unit: str
    margin: float
    passed: bool
    note: str = ""
    allowance: float = 0.0    # the part of the measured error the reference instrument can explain (2 sigma)
    conclusive: bool = True   # |margin| > allowance: the verdict does not hang on the instrument

    def to_dict(self) -> dict:
        return asdict(self)


def _criterion(name, measured, threshold, comparison, unit, note="", allowance: float = 0.0) -> Criterion:
    measured = float(measured) if measured is not None else float("nan")
    if not np.isfinite(measured):
        return Criterion(name, measured, threshold, comparison, unit, float("nan"), False,
                         note or "nothing measured", allowance, False)
    margin = threshold - measured if comparison == "<=" else measured - threshold
    conclusive = bool(abs(margin) > allowance)
    if allowance > 0:
        note = (f"{note}; " if note else "") + (
            f"the reference instrument explains up to {allowance:.3g} {unit} (2 sigma)"
            + ("" if conclusive else ": the margin is within it, the comparison cannot tell"))
    return Criterion(name, measured, threshold, comparison, unit, float(margin), bool(margin >= 0), note,
                     float(allowance), conclusive)


def in_range_frames(frames: pd.DataFrame, configs: pd.DataFrame, max_depths: list[MaxDepth],
                    thresholds: Thresholds) -> pd.DataFrame:
    """Detected frames of the configurations inside the working range (module docstring)."""
    if thresholds.required_depth_mm is not None:
        keep = configs["depth_mm"] <= thresholds.required_depth_mm * (1 + 1e-9)
    else:
        limit = {m.pitch_group_deg: (np.inf if m.beyond_tested else m.depth_mm) for m in max_depths}
        keep = [np.isfinite(d) and d <= limit.get(p, -np.inf) for d, p in
                zip(configs["depth_mm"], configs["pitch_group_deg"])]
    names = set(configs.loc[keep, "config"])
    labels = config_labels(frames)
    return frames[labels.isin(names) & (frames["ok"].astype(int) == 1)]


def _worst(frames: pd.DataFrame, col: str) -> str:
    v = frames[col].astype(float)
    if not v.notna().any():
        return ""
    i = v.idxmax()
    return f"worst frame {int(frames.at[i, 'frame'])} ({config_labels(frames.loc[[i]]).iloc[0]})"


def evaluate_acceptance(frames: pd.DataFrame, configs: pd.DataFrame, max_depths: list[MaxDepth],
                        thresholds: Thresholds, instruments: Instruments = UNDECLARED) -> list[Criterion]:
    """PASS/FAIL rows for every criterion that is switched on; error criteria carry the
    ``instruments``' allowance (module docstring)."""
    sel = in_range_frames(frames, configs, max_depths, thresholds)
    rows = []
    for field_name, col, stat, label, unit, quantity in (
            ("max_pitch_error_deg", "err_pitch_deg", "max", "max |pitch error|", "deg", "pitch"),
            ("max_depth_error_mm", "err_depth_mm", "max", "max |depth error|", "mm", "depth"),
            ("mean_pitch_error_deg", "err_pitch_deg", "mean", "mean |pitch error|", "deg", "pitch"),
            ("mean_depth_error_mm", "err_depth_mm", "mean", "mean |depth error|", "mm", "depth"),
            ("max_roll_error_deg", "err_roll_deg", "max", "max |roll error|", "deg", "roll"),
            ("max_yaw_error_deg", "err_yaw_deg", "max", "max |yaw error|", "deg", "yaw")):
        threshold = getattr(thresholds, field_name)
        if threshold is None:
            continue
        values = sel[col].astype(float).dropna()
        measured = getattr(values, stat)() if len(values) else float("nan")
        note = f"{len(values)} frames in range; " + (_worst(sel, col) if stat == "max" else "")
        sigma = instruments.sigma(quantity)
        rows.append(_criterion(label, measured, threshold, "<=", unit, note.strip("; "),
                               2.0 * sigma if math.isfinite(sigma) else 0.0))
    if thresholds.required_depth_mm is not None:
        for m in max_depths:
            note = f"ended by {m.ended_by}: {m.reason}" if not m.beyond_tested else \
                "no configuration failed: at least the deepest tested"
            rows.append(_criterion(f"max detectable depth, {group_label(m.pitch_group_deg)}", m.depth_mm,
                                   thresholds.required_depth_mm, ">=", "mm", note))
    return rows


def overall_pass(criteria: list[Criterion]) -> bool:
    """True only when there is at least one criterion and every one passes."""
    return bool(criteria) and all(c.passed for c in criteria)


def verdict(criteria: list[Criterion], complete: bool = True) -> str:
    """The one acceptance verdict: :data:`INCOMPLETE` for an incomplete or stale run (never
    PASS on partial data), else :data:`PASS` when :func:`overall_pass`, else :data:`FAIL`."""
    if not complete:
        return INCOMPLETE
    return PASS if overall_pass(criteria) else FAIL

"""Plain-words findings for the people who read a run or sign a report: what
"ambiguous" means, which working range the accuracy figures cover, and what
to do after a FAIL. Shared by the CLI, the TUI and the acceptance PDF, so they
say the same thing. Depths in mm, angles in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from workbench.calibration.verdict import MARGINAL, REDO

#: Mirrors workbench.pose.estimate.AMBIGUITY_RATIO (checked equal in tests/test_advice.py);
#: not imported, so that this module stays free of OpenCV and scipy.
AMBIGUITY_RATIO = 1.2


def ambiguous_text(n_ambiguous: int, flagged_in: str = "column ambiguous of results.csv") -> str:
    """One line on what ``n_ambiguous`` ambiguous frames are and what was done with them
    (``flagged_in``: where the flag can be found by the reader)."""
    if n_ambiguous <= 0:
        return "no frame was ambiguous"
    frames = "frame" if n_ambiguous == 1 else "frames"
    return (f"{n_ambiguous} ambiguous {frames}: a second, clearly different pose (the marker tilted the other "
            f"way) fitted the points almost as well (re-projection RMS within {AMBIGUITY_RATIO:g}x); the better "
            f"fit was kept and the frame flagged ({flagged_in}); it counts as detected, and "
            "its error is in the statistics")


def max_depth_words(depth_mm: float, beyond_tested: bool, reason: str, first_failing_depth_mm: float) -> str:
    """A maximum-detectable-depth finding in words, m: "at least 8.0 m (the deepest
    configuration tested)", "6.0 m; the next configuration (6.5 m) failed: <rule>",
    or "none: <rule>" when even the nearest configuration failed."""
    if not math.isfinite(depth_mm):
        return f"none: {reason}"
    if beyond_tested:
        return f"at least {depth_mm / 1000:.1f} m (the deepest configuration tested)"
    return f"{depth_mm / 1000:.1f} m; the next configuration ({first_failing_depth_mm / 1000:.1f} m) failed: {reason}"


def working_range_text(required_depth_mm: float | None) -> str:
    """Which frames the accuracy figures use, in words (see
    :func:`workbench.analysis.acceptance.in_range_frames`)."""
    if required_depth_mm is not None and math.isfinite(required_depth_mm):
        return (f"configurations with true depth up to {required_depth_mm / 1000:.1f} m "
                "(the required working depth)")
    return "configurations up to each pitch group's maximum detectable depth"


def is_synthetic(info: dict) -> bool:
    """True for a session written by ``workbench simulate session`` (its session.toml
    says ``operator = "workbench simulate"`` and notes starting "synthetic")."""
    return (str(info.get("operator", "")).strip() == "workbench simulate"
            or str(info.get("notes", "")).lstrip().lower().startswith("synthetic"))


def _table_names(table) -> set:
    """Threshold names (aliases resolved) of a [thresholds] / [acceptance] table or a flat mapping."""
    from workbench.analysis.acceptance import ALIASES

    if not isinstance(table, dict):
        return set()
    for key in ("thresholds", "acceptance"):
        if isinstance(table.get(key), dict):
            table = table[key]
            break
    return {ALIASES.get(k, k) for k in table}


def threshold_source(name: str, session_table: dict, thresholds_file: str | Path | None,
                     overrides: dict | None) -> str:
    """Where the threshold ``name`` in force came from, in words (the last one wins:
    the default, then session.toml's [acceptance], then the thresholds file, then the form)."""
    if overrides and name in _table_names(dict(overrides)):
        return "entered for this report"
    if thresholds_file:
        import json
        import tomllib

        path = Path(thresholds_file)
        text = path.read_text(encoding="utf-8", errors="replace")
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
        if name in _table_names(data):
            return f"the thresholds file {path.name}"
    if name in _table_names(session_table):
        return "the session's acceptance table (session.toml)"
    return "the workbench default"


@dataclass(frozen=True)
class CameraQuality:
    """What the camera file says about its own calibration: the one calibration verdict
    (:mod:`workbench.calibration.verdict`: ``GOOD`` / ``MARGINAL`` / ``REDO``, recorded by
    ``workbench calibrate``; ``not recorded`` for files made from values or by older
    versions) and the figures behind it."""

    verdict: str
    rms_px: float | None
    coverage: float | None
    cross_validation_max_px: float | None
    views_used: int | None
    reasons: tuple[str, ...]


def camera_quality(camera) -> CameraQuality:
    """The calibration verdict and figures stored in a :class:`workbench.camera.CameraModel`.

    The verdict is read, never re-judged: one verdict, the calibration's own."""
    extra = camera.extra or {}
    cover, cross = extra.get("coverage"), extra.get("cross_validation_max_px")
    views = extra.get("views_used")
    if camera.rms_px is None:
        return CameraQuality("not recorded", None, None, None, None,
                             ("the camera file has no calibration figures; it was made from values",))
    verdict = str(extra.get("verdict") or "not recorded")
    reasons = tuple(r.strip() for r in str(extra.get("verdict_reasons") or "").split(";") if r.strip())
    if verdict == "not recorded":
        reasons = ("the camera file records no verdict (written before workbench judged calibrations); "
                   "recalibrate to get one",)
    return CameraQuality(verdict, float(camera.rms_px), None if cover is None else float(cover),
                         None if cross is None else float(cross), None if views is None else int(views), reasons)


MIN_FRAMES_PER_CONFIG = 5  # fewer and a configuration's median is a guess


def next_steps(analysis, camera=None, layout=None) -> list[str]:
    """What to do after a FAIL (or a weak PASS), worked out from the numbers: a bigger
    marker or a closer camera for range, recalibration, more frames. Empty when
    nothing calls for action."""
    steps: list[str] = []
    th = analysis.thresholds
    required = th.required_depth_mm
    for m in analysis.max_depths:
        if required is None or m.beyond_tested or (math.isfinite(m.depth_mm) and m.depth_mm >= required):
            continue
        reached = m.depth_mm if math.isfinite(m.depth_mm) else float("nan")
        where = f"at pitch {m.pitch_group_deg:g}°"
        if math.isfinite(reached) and reached > 0:
            factor = required / reached
            bigger = (f" (squares of {layout.square_mm * factor:.0f} mm instead of {layout.square_mm:g} mm)"
                      if layout is not None else "")
            steps.append(f"Range {where}: the marker is read to {reached / 1000:.1f} m, {required / 1000:.1f} m "
                         f"is required. Use a marker {factor:.2f}x larger{bigger}, a lens with {factor:.2f}x the "
                         f"focal length, or place the camera within {reached / 1000:.1f} m "
                         "(workbench marker fit sizes the marker).")
        else:
            steps.append(f"Range {where}: even the nearest configuration failed ({m.reason}); check focus, "
                         "lighting and the marker layout file before anything else.")
    worst_cfg = _worst_config(analysis)
    for c in analysis.criteria:
        if c.passed or "max detectable depth" in c.name:
            continue
        if not math.isfinite(c.measured):
            steps.append(f"{c.name}: nothing was measured; record frames with ground truth inside the working "
                         "range.")
            continue
        unit = "°" if c.unit == "deg" else f" {c.unit}"
        steps.append(f"{c.name} is {c.measured:.1f}{unit}, limit {c.threshold:g}{unit}"
                     + (f" (worst in {worst_cfg})" if worst_cfg else "")
                     + ": errors grow with the square of depth, so a closer camera or a bigger marker "
                       "lowers them; if the error is the same sign in every configuration, recalibrate.")
    if camera is not None:
        q = camera_quality(camera)
        if q.verdict in (MARGINAL, REDO):
            steps.append(f"Recalibrate the camera (its calibration was judged {q.verdict}): "
                         + "; ".join(q.reasons) + ".")
    few = analysis.configs[analysis.configs["frames"] < MIN_FRAMES_PER_CONFIG]
    if len(few) and (steps or not analysis.passed):
        steps.append(f"Record more frames: {len(few)} of {len(analysis.configs)} configurations have fewer than "
                     f"{MIN_FRAMES_PER_CONFIG} (the fewest: {int(analysis.configs['frames'].min())}).")
    return steps


def _worst_config(analysis) -> str:
    col = "err_depth_mm_max"
    if col not in analysis.configs or not analysis.configs[col].notna().any():
        return ""
    row = analysis.configs.loc[analysis.configs[col].idxmax()]
    return f"{row['config']}, {float(row['depth_mm']) / 1000:.1f} m"

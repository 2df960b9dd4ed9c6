"""The TUI's only doorway into the core: each function calls the same library
function as the matching CLI command and turns its result into rows and
strings to show. No computation happens here beyond formatting.

Core packages are written in parallel with the TUI; a function that has not
landed raises :class:`NotAvailable`, which the app shows as a notification.
"""

from __future__ import annotations

from pathlib import Path

from workbench.tui.widgets import NotAvailable, core_function  # noqa: F401  (re-exported)


# ---- markers -------------------------------------------------------------------------
def parse_page(page: str):
    """Page size ``(w, h)`` mm of ``a4|a3|letter|WxHmm`` (UserError otherwise)."""
    return core_function("workbench.printing.pages", "parse_page")(page)


def marker_paths(prefix: Path) -> tuple[Path, Path]:
    """``(PREFIX.pdf, PREFIX.json)`` as ``workbench marker create --out PREFIX`` writes them."""
    return core_function("workbench.printing", "marker_paths")(prefix)


def write_marker(layout, prefix: Path, page: str, force: bool, progress=None):
    """PDF + layout JSON, both or neither: ``(pdf, json, page plan)``."""
    return core_function("workbench.printing", "write_marker")(layout, prefix, page, force=force,
                                                                progress=progress)


def fit_marker(width_mm: float, margin_mm: float, camera_file: str | None, max_depth_m: float | None,
               kind: str):
    """``workbench marker fit``: a FitResult (candidates, recommended, reason)."""
    from workbench.camera import load_camera
    camera = load_camera(camera_file) if camera_file else None
    return core_function("workbench.printing", "fit_candidates")(
        width_mm, margin_mm, camera=camera, max_depth_m=max_depth_m, kind=kind)


# ---- calibration ---------------------------------------------------------------------
def parse_target(spec: str):
    return core_function("workbench.targets", "parse_target")(spec)


def calibrate(images: list[str], spec: str, options: dict, progress=None, cancel=None):
    """Detection (both cores) + Zhang + diagnostics, as ``workbench calibrate``;
    ``options``: the CalibrationOptions flags, ``guess`` a camera file or None."""
    from workbench.camera import load_camera
    calib = core_function("workbench.calibration", "calibrate_images")
    opts = core_function("workbench.calibration", "CalibrationOptions")
    guess = options.get("guess")
    chosen = {k: v for k, v in options.items() if k != "guess"}
    return calib(images, spec, opts(**chosen, guess=load_camera(guess) if guess else None),
                 progress=progress, cancel=cancel)


def calibration_view(result) -> dict:
    """What the Calibration tab shows of a ``CalibrationResult``."""
    s = result.summary()
    cv = s["cross_validation_px"]
    cam = result.camera
    lines = [f"RMS {s['rms_px']:.4f} px from {s['views_used']} views ({cam.width}x{cam.height} px); "
             f"coverage {s['coverage']:.0%}; projection uncertainty max {result.uncertainty['max_px']:.3f} px",
             "cross-validation: " + (f"max {cv['max']:.3f} px, RMS {cv['rms']:.3f} px" if cv["max"] is not None
                                     else "too few views to split")]
    if result.dropped:
        lines.append("dropped: " + ", ".join(f"{Path(n).name} ({e:.3f} px)" for n, e in result.dropped))
    if result.missing:
        lines.append("target not found: " + ", ".join(Path(n).name for n in result.missing))
    params = [(name, value, result.std.get(name)) for name, value in cam.params().items()]
    dropped = {n: e for n, e in result.dropped}
    views = [(Path(v.name).name, float(e), len(v.image_px), "used")
             for v, e in zip(result.views, result.fit.per_view_rms_px)]
    views += [(Path(n).name, e, "", "dropped") for n, e in dropped.items()]
    views += [(Path(n).name, "", "", "no target") for n in result.missing]
    advice = "\n".join(f"- {line}" for line in result.recommendations) or "- no figure is poor"
    return {"summary": "\n".join(lines), "params": params, "views": views,
            "advice": "Recommendations:\n" + advice,
            "log": f"RMS {s['rms_px']:.4f} px from {s['views_used']} views, {len(result.dropped)} dropped"}


def save_calibration(result, path: Path, force: bool) -> Path:
    from workbench.camera import save_camera
    return save_camera(result.camera, path, force=force)


def write_calibration_report(result, path: Path, force: bool) -> Path:
    return core_function("workbench.reports.calibration", "build_calibration_report")(result, path, force=force)


# ---- sessions ------------------------------------------------------------------------
LIVE_COLUMNS = ["frame", "image", "ok", "pts", "depth mm", "pitch °", "roll °", "yaw °", "rms px"]


def live_cells(row: dict) -> list:
    """A results row (``workbench.sessions.results`` schema) as live-table cells."""
    return [row.get("frame"), Path(str(row.get("image", ""))).name, "yes" if row.get("ok") else "no",
            row.get("n_points"), row.get("depth_mm"), row.get("pitch_deg"), row.get("roll_deg"),
            row.get("yaw_deg"), row.get("rms_px")]


def list_sessions(folder: Path) -> list[dict]:
    raise NotAvailable("workbench.sessions listing is not available yet")


def create_session(folder: Path, camera: str, marker: str, frames: str, truth: str | None):
    raise NotAvailable("workbench session new is not available yet")


def simulation_presets() -> list[str]:
    raise NotAvailable("workbench.simulate.session presets are not available yet")


def simulate_session(preset: str, out: Path, frames_per_config: int, seed: int, force: bool, progress=None):
    raise NotAvailable("workbench.simulate.session is not available yet")


def run_session(folder: Path, force: bool, progress, cancel, on_row):
    raise NotAvailable("workbench.sessions.run_session is not available yet")


def run_message(folder: Path, outcome, cancelled: bool) -> str:
    return f"{folder}: {'cancelled' if cancelled else 'done'}"


# ---- reports -------------------------------------------------------------------------
def default_report_path(session: Path) -> Path:
    return session / "report.pdf"


def build_report(session: Path, out: Path, thresholds_file, thresholds: dict, force: bool, progress=None):
    raise NotAvailable("workbench.reports.acceptance is not available yet")


def report_view(outcome) -> dict:
    raise NotAvailable("workbench.reports.acceptance is not available yet")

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
    """Detection + Zhang calibration + diagnostics, as ``workbench calibrate``."""
    raise NotAvailable("workbench.calibration.calibrate_images is not available yet")


def calibration_view(result) -> dict:
    raise NotAvailable("workbench.calibration is not available yet")


def save_calibration(result, path: Path, force: bool) -> Path:
    raise NotAvailable("workbench.calibration is not available yet")


def write_calibration_report(result, path: Path, force: bool) -> Path:
    raise NotAvailable("workbench.reports.calibration is not available yet")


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

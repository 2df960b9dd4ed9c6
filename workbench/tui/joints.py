"""Joints tab: a rig session's joint angles - run it with a live table of the latest frames
(angle ± sigma per joint, gaps and why), its per-joint summary (errors, 3-sigma share,
working range) and a gauge of every joint's angle in its range; calibrate the rig's mounts
from the session.

The same core calls as ``workbench run`` (rig sessions), ``workbench rig calibrate``:
:func:`workbench.sessions.rig_run.run_rig_session`, :func:`workbench.rig.calibrate.calibrate_rig`.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Checkbox, Input, Label, ProgressBar, Static

from workbench.errors import UserError
from workbench.tui.widgets import Field, Pane, SortableTable, text_value

LIVE_ROWS = 12
GAUGE_WIDTH = 40


def joint_cells(row: dict, joints: list[str]) -> list:
    """Cells of one live-table row: frame, then per joint 'angle ± sigma' or the gap."""
    cells: list = [int(row["frame"])]
    for j in joints:
        a, s = row.get(f"{j}_deg", math.nan), row.get(f"sigma_{j}_deg", math.nan)
        cells.append(f"{a:.3f} ± {s:.3f}" if isinstance(a, float) and math.isfinite(a) else "gap")
    cells.append(int(row.get("n_markers", 0)))
    return cells


def gauge(angle: float, lo: float, hi: float, width: int = GAUGE_WIDTH) -> str:
    """A text bar with the angle's place in ``[lo, hi]`` marked (``?`` outside or unknown)."""
    if not (math.isfinite(angle) and math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        return "?" + "·" * (width - 1)
    k = int(round((angle - lo) / (hi - lo) * (width - 1)))
    if not 0 <= k < width:
        return ("◀" if k < 0 else "") + "·" * (width - 1) + ("▶" if k >= width else "")
    return "·" * k + "█" + "·" * (width - 1 - k)


class JointsPane(Pane):
    """A rig session: run, joint table, gauges, calibrate."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.cancel_event: threading.Event | None = None
        self.live_rows: list[dict] = []
        self.joints: list[str] = []
        self.ranges: dict[str, tuple[float, float]] = {}

    def compose(self) -> ComposeResult:
        yield Field("Rig session", Input("", id="joints-session", placeholder="sessions/rig-test"))
        yield Checkbox("force: redo frames already in results.csv", id="joints-force", compact=True)
        yield Checkbox("track video frames (off: detect every frame, --no-track)", id="joints-track",
                       value=True, compact=True)
        with Horizontal(classes="buttons"):
            yield Button("Run ^R", compact=True, id="joints-run", variant="primary")
            yield Button("Cancel ^T", compact=True, id="joints-cancel", disabled=True)
            yield Button("Summary ^L", compact=True, id="joints-load")
            yield Button("Calibrate rig", compact=True, id="joints-calibrate")
        yield ProgressBar(id="joints-progress", total=1, show_eta=True)
        yield Label("", id="joints-status")
        yield Static("", id="joints-gauges")
        yield SortableTable(id="joints-live")
        yield Label("Per joint", classes="caption")
        yield SortableTable(id="joints-summary")

    def folder(self) -> Path:
        text = text_value(self.query_one("#joints-session"))
        if not text:
            raise UserError("enter the folder of a rig session (session.toml with rig = \"rig.toml\")")
        return self.resolve(text)

    def set_session(self, path: str) -> None:
        """Take a session picked elsewhere (the Sessions tab) when it is a rig session."""
        from workbench.sessions.rig_run import session_rig_file
        if session_rig_file(path):
            self.query_one("#joints-session", Input).value = str(path)

    def _rig(self, folder: Path):
        from workbench.sessions.rig_run import load_rig_session
        session = load_rig_session(folder)
        self.joints = [j.name for j in session.rig.joints]
        self.ranges = {j.name: j.range_deg or (math.nan, math.nan) for j in session.rig.joints}
        return session

    # ---- summary -------------------------------------------------------------------------
    @on(Button.Pressed, "#joints-load")
    def action_refresh(self) -> None:
        try:
            folder = self.folder()
            self._rig(folder)
            path = folder / "summary.json"
            if not path.is_file():
                raise UserError(f"{folder}: not run yet (no summary.json); press Run")
            summary = json.loads(path.read_text(encoding="utf-8"))
            if summary.get("type") != "workbench-rig-session-summary":
                raise UserError(f"{path}: not a rig session summary; run the session again with force")
        except UserError as exc:
            self.app.show_error(exc, "joints")
            return
        self.show_summary(summary)
        self.app.log_action(f"joints: summary of {folder}")

    def show_summary(self, summary: dict) -> None:
        rows = []
        for name, j in summary["joints"].items():
            lo, hi = j["range_deg"]
            rows.append((name, j["n"], j["n_gap"], _f(j["error_deg_mean"], 4), _f(j["error_deg_max"], 4),
                         _f(None if j["within_3sigma"] is None else 100 * j["within_3sigma"], 0),
                         f"{_f(lo, 1)} … {_f(hi, 1)}"))
        self.query_one("#joints-summary", SortableTable).fill(
            ["joint", "frames", "gaps", "mean err °", "max err °", "% in 3σ", "range °"], rows)
        from workbench.reports.rig import rig_verdict
        from workbench.sessions.rig_run import calibration_note

        verdict = rig_verdict(summary)
        tip = summary["tip"]
        self.query_one("#joints-status", Label).update(
            f"{summary['n_processed']}/{summary['n_frames']} frames; tip error mean {_f(tip['error_mm_mean'], 1)} mm, "
            f"max {_f(tip['error_mm_max'], 1)} mm; {verdict}" + calibration_note(summary))

    # ---- run -----------------------------------------------------------------------------
    @on(Button.Pressed, "#joints-run")
    def action_run(self) -> None:
        try:
            folder = self.folder()
            self._rig(folder)
        except UserError as exc:
            self.app.show_error(exc, "run")
            return
        track = self.query_one("#joints-track", Checkbox).value
        self.app.start_run(self.query_one("#joints-force", Checkbox).value, [folder / "results.csv"],
                           lambda force: self._start(folder, force, track))

    def _start(self, folder: Path, force: bool, track: bool = True) -> None:
        self.cancel_event = threading.Event()
        self.live_rows = []
        self.query_one("#joints-live", SortableTable).fill(["frame"] + self.joints + ["markers"], [])
        self._run(folder, force, self.cancel_event, track)

    @on(Button.Pressed, "#joints-cancel")
    def action_cancel(self) -> None:
        if self.cancel_event is not None:
            self.cancel_event.set()
            self.query_one("#joints-status", Label).update("cancelling: finishing the frames in flight ...")

    def _busy(self, busy: bool, message: str) -> None:
        for bid in ("#joints-run", "#joints-calibrate"):
            self.query_one(bid, Button).disabled = busy
        self.query_one("#joints-cancel", Button).disabled = not busy
        self.query_one("#joints-status", Label).update(message)

    def _add_row(self, row: dict) -> None:
        self.live_rows = (self.live_rows + [row])[-LIVE_ROWS:]
        self.query_one("#joints-live", SortableTable).fill(
            ["frame"] + self.joints + ["markers"], [joint_cells(r, self.joints) for r in reversed(self.live_rows)])
        lines = []
        for j in self.joints:
            lo, hi = self.ranges[j]
            a = row.get(f"{j}_deg", math.nan)
            shown = f"{a:8.2f}°" if math.isfinite(a) else "     gap "
            lines.append(f"{j:>8} {shown} {_f(lo, 0):>5} {gauge(a, lo, hi)} {_f(hi, 0)}")
        self.query_one("#joints-gauges", Static).update("\n".join(lines))

    @work(thread=True, exclusive=True, group="joints")
    def _run(self, folder: Path, force: bool, cancel: threading.Event, track: bool = True) -> None:
        from workbench.sessions.rig_run import run_rig_session

        self.app.ui(self._busy, True, f"running {folder} ...")
        try:
            result = run_rig_session(folder, force=force, cancel=cancel, track=track,
                                     on_row=lambda r: self.app.ui(self._add_row, r),
                                     progress=self.app.progress_callback("joints-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "run")
            self.app.ui(self._busy, False, "")
            return
        state = "cancelled; Run again to resume" if result.cancelled else "done"
        self.app.log_action(f"run: {result.n_done}/{result.n_frames} frames of {folder} ({state}); "
                            f"wrote {result.results_path}, {result.summary_path}")
        self.app.ui(self._busy, False, state)
        self.app.ui(self.show_summary, result.summary)

    # ---- calibrate ---------------------------------------------------------------------------
    @on(Button.Pressed, "#joints-calibrate")
    def calibrate(self) -> None:
        try:
            folder = self.folder()
            from workbench.sessions.rig_run import session_rig_file
            rig_path = session_rig_file(folder)
            if rig_path is None:
                raise UserError(f"{folder}: names no rig file; not a rig session")
        except UserError as exc:
            self.app.show_error(exc, "rig calibrate")
            return
        def then(force: bool) -> None:
            if force:  # the rig file always exists: calibrating overwrites it only when confirmed
                self._calibrate(folder, rig_path, force)

        self.app.confirm_overwrite([rig_path], then)

    @work(thread=True, exclusive=True, group="joints")
    def _calibrate(self, folder: Path, rig_path: Path, force: bool) -> None:
        from workbench.rig.calibrate import calibrate_rig
        from workbench.rig.rigfile import save_rig
        from workbench.sessions.rig_run import calibration_frames, load_rig_session, truth_angles

        self.app.ui(self._busy, True, f"calibrating {rig_path} from {folder} ...")
        try:
            session = load_rig_session(folder)
            frames = calibration_frames(session, progress=self.app.progress_callback("joints-progress"))
            result = calibrate_rig(session.rig, frames, session.camera, truth_angles(session),
                                   session=str(folder.resolve()))
            save_rig(result.rig, rig_path, force=force)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "rig calibrate")
            self.app.ui(self._busy, False, "")
            return
        message = (f"calibrated {rig_path}: {result.n_frames} frames, RMS {result.rms_px:.3f} px, zero from "
                   f"{result.angle_source}")
        message += result.calibration.not_calibrated_note()
        self.app.log_action(f"rig calibrate: {message}")
        self.app.ui(self._busy, False, message + "; run with force to use it")


def _f(v, digits: int) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"

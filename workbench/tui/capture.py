"""Capture tab: record frames into a session (camera index, stream URL or video
file, without a live preview), and enter or edit its ground truth.

Same core calls as ``workbench capture`` (:func:`workbench.sessions.capture.capture`)
and the session's ground-truth reader and writer (:mod:`workbench.sessions.truth`),
through :mod:`workbench.tui.adapters`.
"""

from __future__ import annotations

import threading
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Integer, Number
from textual.widgets import Button, Checkbox, Input, Label, ProgressBar

from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import Field, Pane, SortableTable

TRUTH_LABELS = ("config", "frames", "depth mm", "pitch °", "roll °", "yaw °")


class CapturePane(Pane):
    """Record frames into a session folder and keep its ground_truth.csv."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.cancel_event: threading.Event | None = None
        self.truth_rows: list[dict] = []

    def compose(self) -> ComposeResult:
        yield Field("Session", Input("", id="cap-session", placeholder="sessions/yard-1 (Sessions tab fills it)"))
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                yield Label("Capture frames (no live view yet)", classes="caption")
                yield Field("Source", Input("0", id="cap-source", placeholder="camera index, URL or video file"))
                yield Field("Every N-th", Input("1", id="cap-every", validators=[Integer(minimum=1)]))
                yield Field("Count", Input("", id="cap-count", placeholder="optional; end of video",
                                           validators=[Integer(minimum=1)], valid_empty=True))
                yield Checkbox("force: replace frames already captured", id="cap-force", compact=True)
                with Horizontal(classes="buttons"):
                    yield Button("Capture ^R", compact=True, id="cap-run", variant="primary")
                    yield Button("Stop ^T", compact=True, id="cap-cancel", disabled=True)
                yield ProgressBar(id="cap-progress", total=1, show_eta=False)
                yield Label("", id="cap-status")
            with Vertical(classes="form"):
                yield Label("Ground truth: one row per configuration", classes="caption")
                yield Field("Config", Input("", id="gt-config", placeholder="d2000_p00"))
                yield Field("Frames", Input("", id="gt-frames", placeholder="0-9 or 0-4;7"))
                yield Field("Depth mm", Input("", id="gt-depth", validators=[Number()], placeholder="laser, mm"))
                yield Field("Pitch °", Input("", id="gt-pitch", validators=[Number()], placeholder="angle ruler"))
                yield Field("Roll °", Input("", id="gt-roll", validators=[Number()], valid_empty=True,
                                            placeholder="optional"))
                yield Field("Yaw °", Input("", id="gt-yaw", validators=[Number()], valid_empty=True,
                                           placeholder="optional"))
                with Horizontal(classes="buttons"):
                    yield Button("Add/update", compact=True, id="gt-put")
                    yield Button("Delete", compact=True, id="gt-delete")
                    yield Button("Save ^S", compact=True, id="gt-save", variant="primary")
        yield Label("Rows (Enter on a row loads it into the form)", classes="caption")
        yield SortableTable(id="gt-table")

    def on_mount(self) -> None:
        self.query_one("#gt-table", SortableTable).fill(list(TRUTH_LABELS), [])

    def session(self) -> Path:
        if not self.value("cap-session"):
            raise UserError("enter the session folder (or pick a session in the Sessions tab)")
        return self.path("cap-session")

    def set_session(self, path: str) -> None:
        """Show the session picked elsewhere, with its ground truth."""
        self.query_one("#cap-session", Input).value = path
        self.load_truth(quiet=True)

    # ---- capture ---------------------------------------------------------------
    @on(Button.Pressed, "#cap-run")
    def action_run(self) -> None:
        try:
            out = self.session()
            every = int(self.value("cap-every") or 1)
            count = int(self.value("cap-count")) if self.value("cap-count") else None
        except ValueError:
            self.app.show_error(UserError("--every and --count must be whole numbers >= 1"), "capture")
            return
        except UserError as exc:
            self.app.show_error(exc, "capture")
            return
        force = self.query_one("#cap-force", Checkbox).value
        self.cancel_event = threading.Event()
        self._busy(True, f"capturing from {self.value('cap-source')} into {out} ...")
        self._capture(self.value("cap-source"), out, every, count, force, self.cancel_event)

    @on(Button.Pressed, "#cap-cancel")
    def action_cancel(self) -> None:
        if self.cancel_event is not None:
            self.cancel_event.set()

    def _busy(self, busy: bool, message: str) -> None:
        self.query_one("#cap-run", Button).disabled = busy
        self.query_one("#cap-cancel", Button).disabled = not busy
        self.query_one("#cap-status", Label).update(message)

    @work(thread=True, exclusive=True, group="capture")
    def _capture(self, source: str, out: Path, every: int, count, force: bool, cancel: threading.Event) -> None:
        try:
            n = adapters.capture(source, out, every, count, force, cancel=cancel,
                                 progress=self.app.progress_callback("cap-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "capture")
            self.app.ui(self._busy, False, "")
            return
        message = f"{out}: {n} frames in frames/ with timestamps.csv; enter the ground truth, then Run"
        self.app.log_action(f"capture: {message}")
        self.app.ui(self._captured, message, str(out))

    def _captured(self, message: str, out: str) -> None:
        self._busy(False, message)
        self.query_one("#cap-force", Checkbox).value = False
        self.app.session_selected(out)

    # ---- ground truth --------------------------------------------------------------
    def load_truth(self, quiet: bool = False) -> None:
        try:
            self.truth_rows = adapters.read_truth_rows(adapters.truth_path(self.session()))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.truth_rows = []
            if not quiet:
                self.app.show_error(exc, "ground truth")
        self._show_rows()

    def _show_rows(self) -> None:
        self.query_one("#gt-table", SortableTable).fill(
            list(TRUTH_LABELS), [[r[k] for k in adapters.TRUTH_FIELDS] for r in self.truth_rows])

    def form_row(self) -> dict:
        row = {key: self.value(fid) for key, fid in zip(adapters.TRUTH_FIELDS, (
            "gt-config", "gt-frames", "gt-depth", "gt-pitch", "gt-roll", "gt-yaw"))}
        for key in ("config", "frames", "true_depth_mm", "true_pitch_deg"):
            if not row[key]:
                raise UserError(f"ground truth: {key} is empty; give the configuration's label, frames, "
                                "measured depth (mm) and pitch (deg)")
        return row

    @on(Button.Pressed, "#gt-put")
    def put_row(self) -> None:
        try:
            row = self.form_row()
        except UserError as exc:
            self.app.show_error(exc, "ground truth")
            return
        same = [i for i, r in enumerate(self.truth_rows) if r["config"] == row["config"]]
        if same:
            self.truth_rows[same[0]] = row
        else:
            self.truth_rows.append(row)
        self._show_rows()

    @on(Button.Pressed, "#gt-delete")
    def delete_row(self) -> None:
        label = self.value("gt-config")
        self.truth_rows = [r for r in self.truth_rows if r["config"] != label]
        self._show_rows()

    @on(SortableTable.RowSelected, "#gt-table")
    def _load_row(self, event: SortableTable.RowSelected) -> None:
        label = str(event.data_table.get_row(event.row_key)[0])
        row = next((r for r in self.truth_rows if r["config"] == label), None)
        if row is not None:
            for key, fid in zip(adapters.TRUTH_FIELDS, ("gt-config", "gt-frames", "gt-depth", "gt-pitch",
                                                        "gt-roll", "gt-yaw")):
                self.query_one(f"#{fid}", Input).value = row[key]

    @on(Button.Pressed, "#gt-save")
    def action_save(self) -> None:
        try:
            session = self.session()
            path = adapters.truth_path(session)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "ground truth")
            return
        rows = list(self.truth_rows)
        self.app.confirm_overwrite([path], lambda force: self._save(session, rows, force))

    def _save(self, session: Path, rows: list[dict], force: bool) -> None:
        try:
            path = adapters.save_truth_rows(session, rows, force)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "ground truth")
            return
        self.app.log_action(f"ground truth: wrote {path} ({len(rows)} configurations); Run picks it up")
        self.app.notify(f"wrote {path}", title="ground truth")

"""Sessions tab: list the sessions of a folder, create one, Simulate a preset,
Run with a progress bar and a live table of the latest frames, Cancel, resume.

Same core calls as ``workbench session new``, ``workbench simulate session`` and
``workbench run`` (through :mod:`workbench.tui.adapters`).
"""

from __future__ import annotations

import threading
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Integer
from textual.widgets import Button, Checkbox, Input, Label, ProgressBar, Select

from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import Field, Pane, SortableTable

LIVE_ROWS = 12  # latest frames kept in the live table
QUICK_PRESET = "smoke"  # renders in seconds: the default of the Simulate form


class SessionsPane(Pane):
    """Session folders: list, create, simulate, run."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.cancel_event: threading.Event | None = None
        self.session_paths: list[str] = []
        self.live_rows: list[dict] = []

    def compose(self) -> ComposeResult:
        yield Field("Sessions folder", Input(str(self.start_dir / "sessions"), id="sessions-folder"))
        with Horizontal(classes="buttons"):
            yield Button("List ^L", compact=True, id="sessions-refresh")
        yield SortableTable(id="sessions-table")
        yield Field("Session", Input("", id="session-dir", placeholder="folder of the session to run"))
        yield Checkbox("force: redo frames already in results.csv", id="session-force", compact=True)
        yield Checkbox("track video frames (off: detect every frame, --no-track)", id="session-track",
                       value=True, compact=True)
        with Horizontal(classes="buttons"):
            yield Button("Run ^R", compact=True, id="session-run", variant="primary")
            yield Button("Cancel ^T", compact=True, id="session-cancel", disabled=True)
        yield ProgressBar(id="session-progress", total=1, show_eta=True)
        yield Label("", id="session-status")
        yield SortableTable(id="session-live")
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                yield Label("Simulate a session", classes="caption")
                yield Field("Preset", Select([], id="sim-preset", prompt="preset"))
                yield Field("Out folder", Input("", id="sim-out", placeholder="sessions/sim-1"))
                yield Field("Frames/config", Input("2", id="sim-frames", validators=[Integer(minimum=1)]))
                yield Field("Seed", Input("0", id="sim-seed", validators=[Integer(minimum=0)]))
                yield Button("Simulate", compact=True, id="sim-run")
            with Vertical(classes="form"):
                yield Label("New session", classes="caption")
                yield Field("Folder", Input("", id="new-folder", placeholder="sessions/yard-1"))
                yield Field("Camera", Input("", id="new-camera", placeholder="camera.yaml"))
                yield Field("Marker", Input("", id="new-marker", placeholder="markers/m228.json"))
                yield Field("Frames", Input("", id="new-frames", placeholder="frames/*.png or video.avi"))
                yield Field("Ground truth", Input("", id="new-truth", placeholder="optional .csv"))
                yield Button("Create", compact=True, id="new-create")

    def on_mount(self) -> None:
        presets = adapters.simulation_presets()
        select = self.query_one("#sim-preset", Select)
        select.set_options([(p, p) for p in presets])
        if presets:
            select.value = QUICK_PRESET if QUICK_PRESET in presets else presets[0]
        self.action_refresh(quiet=True)

    def select(self, path: str) -> None:
        """Make ``path`` the session to run and the Reports / Capture tabs' session."""
        self.query_one("#session-dir", Input).value = path
        self.app.session_selected(path)

    # ---- list ------------------------------------------------------------------
    @on(Button.Pressed, "#sessions-refresh")
    def _list_pressed(self) -> None:
        self.action_refresh()

    def action_refresh(self, quiet: bool = False) -> None:
        folder = self.resolve(self.value("sessions-folder"))
        try:
            rows = adapters.list_sessions(folder)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            if not quiet:
                self.app.show_error(exc, "sessions")
            return
        self.session_paths = [r["path"] for r in rows]
        table = self.query_one("#sessions-table", SortableTable)
        table.fill(["session", "frames", "done", "status"],
                   [(r["name"], r["frames"], r["done"], r["status"]) for r in rows])
        if not quiet:
            self.app.log_action(f"sessions: {len(rows)} sessions in {folder}")

    @on(SortableTable.RowHighlighted, "#sessions-table")
    @on(SortableTable.RowSelected, "#sessions-table")
    def _pick(self, event) -> None:
        if isinstance(event, SortableTable.RowHighlighted) and not event.data_table.has_focus:
            return  # the table was refilled, not a choice of the user
        row = event.data_table.get_row_index(event.row_key) if event.row_key is not None else None
        if row is not None and row < len(self.session_paths):
            self.select(self.session_paths[int(row)])

    # ---- create / simulate ---------------------------------------------------------
    @on(Button.Pressed, "#new-create")
    def create(self) -> None:
        folder = self.resolve(self.value("new-folder")) if self.value("new-folder") else None
        try:
            if folder is None:
                raise UserError("enter the folder of the new session, e.g. sessions/yard-1")
            camera, marker, truth = (str(self.resolve(self.value(f))) if self.value(f) else ""
                                     for f in ("new-camera", "new-marker", "new-truth"))
            out = adapters.create_session(folder, camera=camera, marker=marker, frames=self.value("new-frames"),
                                          truth=truth or None)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "session new")
            return
        self.app.log_action(f"session new: wrote {out}")
        self.select(str(folder))
        self.action_refresh(quiet=True)

    @on(Button.Pressed, "#sim-run")
    def simulate(self) -> None:
        preset = self.query_one("#sim-preset", Select).value
        out = self.resolve(self.value("sim-out")) if self.value("sim-out") else None
        try:
            if out is None:
                raise UserError("enter the output folder of the simulated session, e.g. sessions/sim-1")
            if preset in (Select.BLANK, None):
                raise UserError("choose a simulation preset")
            frames, seed = int(self.value("sim-frames")), int(self.value("sim-seed"))
        except ValueError:
            self.app.show_error(UserError("--frames-per-config and --seed must be whole numbers"), "simulate")
            return
        except UserError as exc:
            self.app.show_error(exc, "simulate session")
            return
        self.app.confirm_overwrite([out / "session.toml"],
                                   lambda force: self._simulate(str(preset), out, frames, seed, force))

    @work(thread=True, exclusive=True, group="session")
    def _simulate(self, preset: str, out: Path, frames: int, seed: int, force: bool) -> None:
        self.app.ui(self._busy, True, f"simulating {preset} into {out} ...")
        try:
            adapters.simulate_session(preset, out, frames_per_config=frames, seed=seed, force=force,
                                      progress=self.app.progress_callback("session-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "simulate session")
            self.app.ui(self._busy, False, "")
            return
        self.app.log_action(f"simulate session: wrote {out} (preset {preset}, {frames} frames per config)")
        self.app.ui(self._simulated, out)

    def _simulated(self, out: Path) -> None:
        self._busy(False, f"simulated {out}; Run it (Ctrl+R), then build its report in Reports")
        self.select(str(out))
        if out.parent == self.resolve(self.value("sessions-folder")):
            self.action_refresh(quiet=True)

    # ---- run -------------------------------------------------------------------
    @on(Button.Pressed, "#session-run")
    def action_run(self) -> None:
        if not self.value("session-dir"):
            self.app.show_error(UserError("pick a session in the list or enter its folder"), "run")
            return
        folder = self.resolve(self.value("session-dir"))
        self.app.start_run(self.query_one("#session-force", Checkbox).value, [folder / "results.csv"],
                           lambda force: self._start(folder, force))

    def _start(self, folder: Path, force: bool) -> None:
        self.cancel_event = threading.Event()
        self.live_rows = []
        self.query_one("#session-live", SortableTable).fill(adapters.LIVE_COLUMNS, [])
        self._run(folder, force, self.cancel_event, self.query_one("#session-track", Checkbox).value)

    @on(Button.Pressed, "#session-cancel")
    def action_cancel(self) -> None:
        if self.cancel_event is not None:
            self.cancel_event.set()
            self.query_one("#session-status", Label).update("cancelling: finishing the frames in flight ...")

    def _row(self, row: dict) -> None:
        self.app.ui(self._add_live_row, row)

    def _add_live_row(self, row: dict) -> None:
        self.live_rows = (self.live_rows + [row])[-LIVE_ROWS:]
        self.query_one("#session-live", SortableTable).fill(
            adapters.LIVE_COLUMNS, [adapters.live_cells(r) for r in reversed(self.live_rows)])

    def _unforce(self) -> None:
        self.query_one("#session-force", Checkbox).value = False

    def _busy(self, busy: bool, message: str) -> None:
        self.query_one("#session-run", Button).disabled = busy
        self.query_one("#sim-run", Button).disabled = busy
        self.query_one("#session-cancel", Button).disabled = not busy
        self.query_one("#session-status", Label).update(message)

    @work(thread=True, exclusive=True, group="session")
    def _run(self, folder: Path, force: bool, cancel: threading.Event, track: bool = True) -> None:
        self.app.ui(self._busy, True, f"running {folder} ...")
        try:
            outcome = adapters.run_session(folder, force=force, cancel=cancel, on_row=self._row,
                                           progress=self.app.progress_callback("session-progress"),
                                           track=track)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "run")
            self.app.ui(self._busy, False, "")
            self.app.ui(self._unforce)
            return
        message = adapters.run_message(outcome)
        self.app.log_action(f"run: {message}")
        self.app.ui(self._finished, folder, message)

    def _finished(self, folder: Path, message: str) -> None:
        """After a run (finished or cancelled): force is off again, so Run resumes."""
        self._busy(False, message)
        self.query_one("#session-force", Checkbox).value = False
        self.select(str(folder))
        self.action_refresh(True)

"""The terminal workbench: markers, calibration, sessions and reports in one app.

The app only gathers input, calls the same core functions as the CLI and shows
their results; :class:`workbench.errors.UserError` messages appear as error
notifications with the CLI's one-line text, and every action is recorded in
the log panel with the files it wrote.
"""

from __future__ import annotations

import threading
import traceback
from pathlib import Path
from typing import Callable, Iterable

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.widgets import Footer, Header, ProgressBar, RichLog, TabbedContent, TabPane, Tabs

from workbench import __version__
from workbench.errors import UserError
from workbench.tui.calibration import CalibrationPane
from workbench.tui.capture import CapturePane
from workbench.tui.detect import DetectPane
from workbench.tui.joints import JointsPane
from workbench.tui.live import LivePane
from workbench.tui.markers import MarkersPane
from workbench.tui.reports import ReportsPane
from workbench.tui.sessions import SessionsPane
from workbench.tui.study import StudyPane
from workbench.tui.widgets import ConfirmScreen, existing, open_in_viewer

#: (id, title, pane class, key): the tabs in the order of the job, F1-F8 and F10 (F9 is the log).
TABS = (("markers", "Markers", MarkersPane, "f1"), ("calibration", "Calibration", CalibrationPane, "f2"),
        ("sessions", "Sessions", SessionsPane, "f3"), ("reports", "Reports", ReportsPane, "f4"),
        ("capture", "Capture", CapturePane, "f5"), ("detect", "Detect", DetectPane, "f6"),
        ("study", "Study", StudyPane, "f7"), ("joints", "Joints", JointsPane, "f8"),
        ("live", "Live", LivePane, "f10"))


class WorkbenchApp(App):
    """``workbench`` with no arguments. ``start_dir`` is where default paths point; ``live`` (a
    :class:`workbench.live.process.LiveRequest`, from ``workbench live``) opens the Live tab with
    it and starts watching."""

    CSS_PATH = "workbench.tcss"
    TITLE = "workbench"
    SUB_TITLE = f"v{__version__} · F1-F8,F10 tabs · Tab next field · F9 log · q quit"
    BINDINGS = [
        # The tab's own actions first (the footer is cut at 80 columns); each shows
        # only on the tab that has it (see check_action).
        Binding("ctrl+g", "pane('generate')", "Generate"),
        Binding("ctrl+f", "pane('fit')", "Fit"),
        Binding("ctrl+r", "pane('run')", "Run"),
        Binding("ctrl+t", "pane('cancel')", "Cancel"),
        Binding("ctrl+s", "pane('save')", "Save"),
        Binding("ctrl+o", "pane('report')", "Write report"),
        Binding("ctrl+l", "pane('refresh')", "List"),
        Binding("ctrl+b", "pane('build')", "Build report"),
        Binding("ctrl+n", "pane('open_pdf')", "Open PDF"),
        Binding("ctrl+e", "pane('record')", "Record"),
        Binding("q", "quit", "Quit"),
        Binding("f9", "toggle_log", "Log"),
        *(Binding(key, f"tab('{tab_id}')", title, show=False) for tab_id, title, _, key in TABS),
        Binding("ctrl+q", "quit", "Quit", show=False, priority=True),
    ]

    def __init__(self, start_dir: str | Path | None = None, live=None):
        super().__init__()
        self.start_dir = Path(start_dir or Path.cwd()).resolve()
        self.live_request = live
        self.history: list[str] = []  # every line of the log panel, unwrapped

    def compose(self) -> ComposeResult:
        yield Header()
        with TabbedContent(initial="markers", id="tabs"):
            for tab_id, title, pane, _ in TABS:
                with TabPane(title, id=tab_id):
                    yield pane(self.start_dir, id=f"{tab_id}-pane")
        yield RichLog(id="log", wrap=True, markup=False, highlight=False, max_lines=500)
        yield Footer()

    def active_pane(self):
        return self.query_one(f"#{self.query_one(TabbedContent).active}-pane")

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        """Focus goes to the tab bar (``q`` quits, Tab moves into the form) and the
        footer shows the new tab's keys."""
        self.query_one(Tabs).focus()
        self.refresh_bindings()

    def on_mount(self) -> None:
        self.query_one(Tabs).focus()
        self.log_action(f"workbench {__version__} in {self.start_dir}  (F1-F8, F10 tabs, F9 log, q quit)")
        if self.live_request is not None:
            self.action_tab("live")
            pane = self.query_one(LivePane)
            pane.prefill(self.live_request)
            pane.action_run()

    # ---- actions ---------------------------------------------------------------
    def action_tab(self, tab_id: str) -> None:
        self.query_one(TabbedContent).active = tab_id

    def action_pane(self, name: str) -> None:
        """A key of the active tab (Ctrl+R on Calibration runs the calibration, ...)."""
        action = getattr(self.active_pane(), f"action_{name}", None)
        if action is not None and self.screen is self.screen_stack[0]:  # not under a dialog
            action()

    def check_action(self, action: str, parameters: tuple) -> bool | None:
        if action == "pane":
            try:
                return hasattr(self.active_pane(), f"action_{parameters[0]}")
            except Exception:  # noqa: BLE001 - before the tabs are mounted
                return False
        return True

    def action_toggle_log(self) -> None:
        log = self.query_one("#log", RichLog)
        log.display = not log.display

    def session_selected(self, path: str) -> None:
        """A session picked, simulated or run in the Sessions tab (or recorded into in the Live
        tab) becomes the session of the Reports, Capture and Live tabs."""
        self.query_one(ReportsPane).set_session(path)
        self.query_one(CapturePane).set_session(path)
        self.query_one(JointsPane).set_session(path)
        self.query_one(LivePane).set_session(path)

    def open_pdf(self, path: str | Path, title: str = "workbench") -> None:
        """Open a finished PDF in the system viewer (``xdg-open`` / ``open``), or
        show where it is when there is none (over SSH, in a container)."""
        message = open_in_viewer(path)
        self.log_action(f"{title}: {message}")
        self.notify(message, title=title, timeout=10)

    # ---- services for the panes (safe from worker threads) ----------------------
    def ui(self, func: Callable, *args, **kwargs) -> None:
        """Call ``func`` on the UI thread (workers call this); a no-op once the app
        has closed, so that a run stopping after ``q`` ends quietly."""
        if threading.get_ident() == self._thread_id:
            func(*args, **kwargs)
            return
        try:
            self.call_from_thread(func, *args, **kwargs)
        except RuntimeError:  # the app is no longer running
            pass

    def progress_callback(self, bar_id: str) -> Callable[[int, int], None]:
        """A core ``progress(done, total)`` callback that moves the ProgressBar ``#bar_id``."""
        def progress(done: int, total: int) -> None:
            self.ui(self._move_bar, bar_id, done, total)
        return progress

    def _move_bar(self, bar_id: str, done: int, total: int) -> None:
        self.query_one(f"#{bar_id}", ProgressBar).update(total=total, progress=done)

    async def action_quit(self) -> None:
        """Quit; running calibrations, session runs and the live view are told to stop first
        (frames already done stay in results.csv, recorded frames are all written)."""
        for pane in self.query("#calibration-pane, #sessions-pane, #capture-pane, #joints-pane, #live-pane"):
            event = getattr(pane, "cancel_event", None)
            if event is not None:
                event.set()
        self.exit()

    def log_action(self, message: str) -> None:
        """One line in the log panel: what an action did and where it wrote."""
        self.ui(self._write_log, message)

    def _write_log(self, message: str) -> None:
        self.history.append(message)
        self.query_one("#log", RichLog).write(message)

    def show_error(self, exc: BaseException, title: str = "workbench") -> None:
        """A UserError as a notification (the same one line as the CLI); a missing
        library as "not available yet"; anything else is a bug and shows its type
        too, with the traceback in the log. The app stays up in every case."""
        if isinstance(exc, UserError):
            text = str(exc)
        elif isinstance(exc, (ImportError, NotImplementedError)):
            text = f"not available yet: {exc}"
        else:  # a bug: keep the app alive, but show the traceback in the log
            text = f"{type(exc).__name__}: {exc} (a bug; traceback in the log)"
            trace = "".join(traceback.format_exception(exc))
            self.ui(self.query_one("#log", RichLog).write, trace)
        self.ui(self._notify_error, text, title)

    def _notify_error(self, text: str, title: str) -> None:
        self.notify(text, title=title, severity="error", timeout=10)
        self._write_log(f"error: {text}")

    def start_run(self, force: bool, paths: Iterable[str | Path], start: Callable[[bool], object]) -> None:
        """``start(False)`` at once; with ``force`` (redo every frame), ``start(True)`` only after
        the user agrees to replace ``paths`` (the Sessions and Joints tabs' Run)."""
        if force:
            self.confirm_overwrite(paths, lambda _: start(True))
        else:
            start(False)

    def confirm_overwrite(self, paths: Iterable[str | Path], then: Callable[[bool], object]) -> None:
        """Call ``then(force)``: at once with False when none of ``paths`` exists,
        otherwise after asking, and only when the user says yes (force=True)."""
        present = existing(paths)
        if not present:
            then(False)
            return
        shown = ", ".join(present[:3]) + (" ..." if len(present) > 3 else "")

        def answered(yes: bool | None) -> None:
            if yes:
                then(True)
            else:
                self.log_action(f"kept {shown} (not overwritten)")

        self.push_screen(ConfirmScreen(f"Overwrite {shown}?"), answered)

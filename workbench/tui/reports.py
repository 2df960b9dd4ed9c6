"""Reports tab: pick a session and thresholds, Build report with a progress bar,
then the acceptance table, the headline figures and the PDF's path.

Same core calls as ``workbench report`` (through :mod:`workbench.tui.adapters`).
"""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Number
from textual.widgets import Button, Checkbox, Input, Label, ProgressBar, Static

from workbench import defaults
from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import Field, Pane, SortableTable

# (Thresholds field, label, placeholder): blank keeps the session's / the default value.
THRESHOLD_FIELDS = (
    ("max_pitch_error_deg", "Max pitch err °", f"{defaults.MAX_PITCH_ERROR_DEG:g}"),
    ("max_depth_error_mm", "Max depth err mm", f"{defaults.MAX_DEPTH_ERROR_MM:g}"),
    ("required_depth_mm", "Work depth mm", f"{defaults.REQUIRED_DEPTH_MM:g}"),
    ("min_detection_rate", "Min detect rate", f"{defaults.MIN_DETECTION_RATE:g}"),
)


class ReportsPane(Pane):
    """Build the site-acceptance report of a session that has been run."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.outcome = None

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                yield Field("Session", Input("", id="report-session", placeholder="sessions/yard-1"))
                yield Field("Report PDF", Input("", id="report-out",
                                                placeholder="default: SESSION/report/acceptance.pdf"))
                yield Field("Threshold file", Input("", id="report-thresholds",
                                                    placeholder="optional .toml/.json"))
                yield Checkbox("allow an incomplete run (report marked INCOMPLETE)", id="report-allow-incomplete",
                               compact=True)
            with Vertical(classes="form"):
                for key, label, placeholder in THRESHOLD_FIELDS:
                    yield Field(label, Input("", id=f"th-{key}", placeholder=placeholder,
                                             validators=[Number(minimum=0)], valid_empty=True))
        with Horizontal(classes="buttons"):
            yield Button("Build report ^B", compact=True, id="report-build", variant="primary")
            yield Button("Open PDF ^N", compact=True, id="report-open", disabled=True)
        yield ProgressBar(id="report-progress", total=1, show_eta=False)
        yield Static("", id="report-headline")
        yield SortableTable(id="report-criteria")
        yield Label("", id="report-path")

    def set_session(self, path: str) -> None:
        self.query_one("#report-session", Input).value = path

    def thresholds(self) -> dict:
        """Thresholds typed in the form (the core validates and merges them)."""
        out = {}
        for key, _, _ in THRESHOLD_FIELDS:
            text = self.value(f"th-{key}")
            if text:
                try:
                    out[key] = float(text)
                except ValueError:
                    raise UserError(f"threshold {key} must be a number (got {text!r})")
        return out

    @on(Button.Pressed, "#report-build")
    def action_build(self) -> None:
        try:
            if not self.value("report-session"):
                raise UserError("pick a session (Sessions tab) or enter its folder")
            session = self.resolve(self.value("report-session"))
            out = self.optional_path("report-out") or adapters.default_report_path(session)
            thresholds_file = self.optional_path("report-thresholds")
            thresholds = self.thresholds()
        except UserError as exc:
            self.app.show_error(exc, "report")
            return
        allow_incomplete = self.query_one("#report-allow-incomplete", Checkbox).value
        self.app.confirm_overwrite(adapters.report_outputs(out),
                                   lambda force: self._build(session, out, thresholds_file, thresholds, force,
                                                             allow_incomplete))

    @work(thread=True, exclusive=True, group="report")
    def _build(self, session: Path, out: Path, thresholds_file, thresholds: dict, force: bool,
               allow_incomplete: bool = False) -> None:
        self.app.ui(self._busy, True)
        try:
            outcome = adapters.build_report(session, out, thresholds_file, thresholds, force=force,
                                            progress=self.app.progress_callback("report-progress"),
                                            allow_incomplete=allow_incomplete)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "report")
            self.app.ui(self._busy, False)
            return
        self.app.ui(self.show_outcome, outcome)

    def _busy(self, busy: bool) -> None:
        self.query_one("#report-build", Button).disabled = busy

    def show_outcome(self, outcome) -> None:
        self.outcome = outcome
        self._busy(False)
        view = adapters.report_view(outcome)
        self.query_one("#report-headline", Static).update(view["headline"])
        self.query_one("#report-criteria", SortableTable).fill(view["columns"], view["rows"])
        self.query_one("#report-path", Label).update(f"PDF: {view['pdf']}")
        self.query_one("#report-open", Button).disabled = False
        self.app.log_action(f"report: wrote {view['pdf']} ({view['overall']})" +
                            (f"; also {', '.join(view['also'])}" if view["also"] else ""))
        self.app.notify(f"{view['overall']}: wrote {view['pdf']}; Open PDF (Ctrl+N) shows it", title="report")

    @on(Button.Pressed, "#report-open")
    def action_open_pdf(self) -> None:
        if self.outcome is not None:
            self.app.open_pdf(self.outcome[1].pdf, "report")

"""Study tab: the marker-size study (which marker reaches the working depth with
the best accuracy under this camera), with its table, recommendation and PDF.

Same core call as ``workbench study marker-size`` (through :mod:`workbench.tui.adapters`).
"""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Number
from textual.widgets import Button, Checkbox, Input, Label, ProgressBar, Static

from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import Field, Pane, SortableTable


class StudyPane(Pane):
    """Simulate candidate markers and recommend one (minutes on two cores)."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.result = None

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                yield Field("Camera", Input("", id="st-camera", placeholder="default: the paper's camera"))
                yield Field("Manipulator mm", Input("300", id="st-width", validators=[Number(minimum=1)]))
                yield Field("Sizes mm", Input("150,228,300", id="st-sizes"))
                yield Field("Grids", Input("2x2,3x3,4x4", id="st-grids"))
            with Vertical(classes="form"):
                yield Field("Work depth mm", Input("7000", id="st-depth", validators=[Number(minimum=1)]))
                yield Field("Out folder", Input(str(self.start_dir / "reports" / "marker-size"), id="st-out"))
                yield Checkbox("full sweep (tens of minutes)", id="st-full", compact=True)
                yield Checkbox("AprilTag and ChArUco references", id="st-refs", value=True, compact=True)
        with Horizontal(classes="buttons"):
            yield Button("Run study ^R", compact=True, id="st-run", variant="primary")
            yield Button("Open PDF ^N", compact=True, id="st-open", disabled=True)
        yield ProgressBar(id="st-progress", total=1, show_eta=True)
        yield Static("", id="st-recommendation")
        yield SortableTable(id="st-table")
        yield Label("", id="st-path")

    @on(Button.Pressed, "#st-run")
    def action_run(self) -> None:
        try:
            width, depth = float(self.value("st-width")), float(self.value("st-depth"))
        except ValueError:
            self.app.show_error(UserError("manipulator width and working depth must be numbers (mm)"), "study")
            return
        out = self.path("st-out")
        args = (self.optional_path("st-camera"), width, self.value("st-sizes"), self.value("st-grids"), depth,
                self.query_one("#st-full", Checkbox).value, self.query_one("#st-refs", Checkbox).value, out)
        self.app.confirm_overwrite(adapters.study_outputs(out), lambda force: self._start(args, force))

    def _start(self, args: tuple, force: bool) -> None:
        """``args``: the positional arguments of :func:`adapters.run_study` (camera .. out)."""
        self.query_one("#st-run", Button).disabled = True
        self.app.log_action(f"study marker-size: sizes {args[2]} mm, grids {args[3]} into {args[7]} ...")
        self._run(args, force)

    @work(thread=True, exclusive=True, group="study")
    def _run(self, args: tuple, force: bool) -> None:
        try:
            camera, width, sizes, grids, depth, full, refs, out = args
            result = adapters.run_study(camera, width, sizes, grids, depth, full, refs, out, force=force,
                                        progress=self.app.progress_callback("st-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "study")
            result = None
        self.app.ui(self.show_result, result)

    def show_result(self, result) -> None:
        self.query_one("#st-run", Button).disabled = False
        if result is None:
            return
        self.result = result
        self.query_one("#st-recommendation", Static).update(result.recommendation_text())
        self.query_one("#st-table", SortableTable).fill([c for c, _, _ in adapters.STUDY_COLUMNS],
                                                       adapters.study_rows(result))
        pdf = result.files.get("pdf", "")
        self.query_one("#st-path", Label).update(f"PDF: {pdf}")
        self.query_one("#st-open", Button).disabled = not pdf
        self.app.log_action(f"study marker-size: {result.recommendation}; wrote {', '.join(map(str, result.files.values()))}")

    @on(Button.Pressed, "#st-open")
    def action_open_pdf(self) -> None:
        if self.result is not None and self.result.files.get("pdf"):
            self.app.open_pdf(self.result.files["pdf"], "study")

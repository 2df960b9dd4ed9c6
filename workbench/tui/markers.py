"""Markers tab: the marker form, the fit table, the half-block preview, Generate.

Same core calls as ``workbench marker create`` / ``marker fit``:
:func:`workbench.caltag.layout.create_layout` (validation as you type and the
preview), ``workbench.printing`` ``parse_page``, ``write_marker`` (PDF + layout
JSON) and ``fit_candidates``, through :mod:`workbench.tui.adapters`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Integer, Number
from textual.widgets import Button, DataTable, Input, Label, ProgressBar, Select

from workbench.caltag.codes import SUPPORTED_BITS
from workbench.caltag.layout import LAYOUT_KINDS, create_layout
from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import Field, MarkerPreview, Pane, cell

# (id, label, default, validator): the form of `workbench marker create` and `marker fit`.
FIT_FIELDS = (
    ("manipulator-width-mm", "Manipulator mm", "300", Number(minimum=1)),
    ("margin-mm", "Margin mm", "20", Number(minimum=0)),
)
# (candidate field, column title, format): short enough for 100 columns (and 80 with a scroll)
FIT_COLUMNS = (("square_mm", "square mm", ".1f"), ("dot_mm", "dot mm", ".2f"),
               ("pattern_width_mm", "width mm", ".0f"), ("n_points", "points", "d"),
               ("px_per_dot", "px/dot", ".2f"), ("max_decode_depth_m", "max m", ".1f"))
GRID_FIELDS = (
    ("rows", "Rows", "4", Integer(minimum=1)),
    ("cols", "Cols", "4", Integer(minimum=1)),
    ("square-mm", "Square mm", "45.6", Number(minimum=0.1)),
)
CODE_FIELDS = (
    ("crc-bits", "CRC bits", "6", Integer(minimum=1)),
    ("min-hamming", "Min Hamming", "2", Integer(minimum=1, maximum=4)),
    ("offset", "ID offset", "0", Integer(minimum=0)),
)


def _number(text: str, name: str, kind=float):
    try:
        return kind(text)
    except ValueError:
        raise UserError(f"--{name} must be a number (got {text!r})")


def candidate_dict(candidate) -> dict:
    """A fit candidate (dataclass, dict or object) as a flat dict for the table."""
    if dataclasses.is_dataclass(candidate) and not isinstance(candidate, type):
        data = dataclasses.asdict(candidate)
    elif isinstance(candidate, dict):
        data = dict(candidate)
    else:
        data = dict(vars(candidate))
    return {k: v for k, v in data.items() if isinstance(v, (int, float, str, bool)) or v is None}


def fit_cells(cand: dict, recommended: bool) -> list[str]:
    """One row of the fit table: mark, grid, then :data:`FIT_COLUMNS` formatted."""
    cells = ["*" if recommended else "", f"{cand['rows']}x{cand['cols']}"]
    for key, _, spec in FIT_COLUMNS:
        value = cand.get(key)
        cells.append("-" if value is None else format(value, spec))
    return cells


class MarkersPane(Pane):
    """Design a marker: form on the left, preview on the right, the fit table below."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.marker_layout = None
        self.page_mm: tuple[float, float] | None = None
        self.status_message = ""
        self.candidates: list[dict] = []

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns"):
            with Vertical(classes="form"):
                for fid, label, default, validator in FIT_FIELDS:
                    yield Field(label, Input(default, id=fid, validators=[validator]))
                yield Field("Fit camera", Input("", id="fit-camera", placeholder="optional CAM.yaml"))
                yield Field("Max depth m", Input("", id="fit-depth", placeholder="with a camera",
                                                 validators=[Number(minimum=0.1)], valid_empty=True))
                for fid, label, default, validator in GRID_FIELDS:
                    yield Field(label, Input(default, id=fid, validators=[validator]))
                yield Field("Layout", Select([(k, k) for k in LAYOUT_KINDS], value="checker",
                                             allow_blank=False, id="kind"))
                yield Field("Page", Input("a4", id="page", placeholder="a4|a3|letter|WxHmm"))
                yield Field("Code bits", Select([(str(b), b) for b in SUPPORTED_BITS], value=16,
                                                allow_blank=False, id="bits"))
                for fid, label, default, validator in CODE_FIELDS:
                    yield Field(label, Input(default, id=fid, validators=[validator]))
                yield Field("Output prefix", Input(str(self.start_dir / "markers" / "marker"), id="out"))
                yield Label("", id="marker-status")
                yield ProgressBar(id="marker-progress", total=1, show_eta=False)
                with Horizontal(classes="buttons"):
                    yield Button("Fit ^F", compact=True, id="fit")
                    yield Button("Generate ^G", compact=True, id="generate", variant="primary")
            with Vertical(classes="side"):
                yield MarkerPreview(id="preview")
        yield Label("Fit candidates: press Fit (Ctrl+F); Enter on a row fills the form", id="fit-reason",
                    classes="caption")
        yield DataTable(id="fit-table", cursor_type="row", zebra_stripes=True)

    def on_mount(self) -> None:
        self.refresh_layout()

    # ---- form -> layout --------------------------------------------------------
    def layout_from_form(self):
        """The layout the form describes (UserError with the CLI's message if not)."""
        return create_layout(
            _number(self.value("rows"), "rows", int), _number(self.value("cols"), "cols", int),
            _number(self.value("square-mm"), "square-mm"), kind=self.query_one("#kind", Select).value,
            bits=int(self.query_one("#bits", Select).value),
            crc_bits=_number(self.value("crc-bits"), "crc-bits", int),
            min_hamming=_number(self.value("min-hamming"), "min-hamming", int),
            offset=_number(self.value("offset"), "offset", int))

    def refresh_layout(self) -> None:
        """Validate as you type: show the core's message or the new layout."""
        status = self.query_one("#marker-status", Label)
        try:
            self.marker_layout = self.layout_from_form()
            self.page_mm = adapters.parse_page(self.value("page"))
        except UserError as exc:
            self.marker_layout = None
            self.status_message = str(exc)
            status.update(self.status_message)
            status.set_class(True, "error")
            self.query_one("#generate", Button).disabled = True
            return
        lay = self.marker_layout
        assert lay is not None and self.page_mm is not None
        self.status_message = (f"{lay.rows}x{lay.cols} {lay.kind}, {lay.width_mm:.1f} x {lay.height_mm:.1f} mm, "
                               f"dot {lay.dot_mm:.2f} mm, IDs {int(lay.ids.min())}-{int(lay.ids.max())}, "
                               f"page {self.page_mm[0]:g} x {self.page_mm[1]:g} mm")
        status.update(self.status_message)
        status.set_class(False, "error")
        self.query_one("#generate", Button).disabled = False
        self.query_one("#preview", MarkerPreview).show_layout(lay)

    @on(Input.Changed, "#rows, #cols, #square-mm, #crc-bits, #min-hamming, #offset, #page")
    @on(Select.Changed, "#kind, #bits")
    def _form_changed(self, event) -> None:
        self.refresh_layout()

    # ---- fit -------------------------------------------------------------------
    @on(Button.Pressed, "#fit")
    def action_fit(self) -> None:
        try:
            width = _number(self.value("manipulator-width-mm"), "manipulator-width-mm")
            margin = _number(self.value("margin-mm"), "margin-mm")
            depth = _number(self.value("fit-depth"), "max-depth-m") if self.value("fit-depth") else None
            result = adapters.fit_marker(width, margin, self.value("fit-camera") or None, depth,
                                         str(self.query_one("#kind", Select).value))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "marker fit")
            return
        self.show_candidates(result)
        self.apply_candidate(candidate_dict(result.recommended))
        self.app.log_action(f"marker fit: {len(self.candidates)} candidates for a {width:g} mm manipulator "
                            f"with {margin:g} mm margin; recommended {result.recommended.rows}x"
                            f"{result.recommended.cols} of {result.recommended.square_mm:g} mm: {result.reason}")

    def show_candidates(self, result) -> None:
        self.candidates = [candidate_dict(c) for c in result.candidates]
        table = self.query_one("#fit-table", DataTable)
        table.clear(columns=True)
        table.add_columns("", "grid", *(label for _, label, _ in FIT_COLUMNS))
        best = candidate_dict(result.recommended)
        for cand in self.candidates:
            table.add_row(*fit_cells(cand, cand == best))
        self.query_one("#fit-reason", Label).update(f"* recommended (now in the form): {result.reason}. "
                                                    "Enter on another row uses it instead.")

    @on(DataTable.RowSelected, "#fit-table")
    def _use_candidate(self, event: DataTable.RowSelected) -> None:
        self.apply_candidate(self.candidates[event.cursor_row])

    def apply_candidate(self, cand: dict) -> None:
        """Put a fit candidate's grid, square and layout kind into the create form."""
        for key, fid in (("rows", "rows"), ("cols", "cols"), ("square_mm", "square-mm")):
            self.query_one(f"#{fid}", Input).value = cell(cand[key])
        self.query_one("#kind", Select).value = cand["kind"]
        self.app.log_action(f"marker fit: using {cand['rows']}x{cand['cols']} of {cand['square_mm']:g} mm squares")

    # ---- generate --------------------------------------------------------------
    def prefix(self) -> Path:
        prefix = Path(self.value("out")).expanduser()
        return prefix if prefix.is_absolute() else self.start_dir / prefix

    @on(Button.Pressed, "#generate")
    def action_generate(self) -> None:
        self.refresh_layout()
        try:
            if self.marker_layout is None:
                raise UserError(self.status_message)
            paths = adapters.marker_paths(self.prefix())
        except UserError as exc:
            self.app.show_error(exc, "marker create")
            return
        layout, page, prefix = self.marker_layout, self.value("page"), self.prefix()
        self.app.confirm_overwrite(paths, lambda force: self._generate(layout, page, prefix, force))

    @work(thread=True, exclusive=True, group="marker")
    def _generate(self, layout, page: str, prefix: Path, force: bool) -> None:
        try:
            pdf, js, plan = adapters.write_marker(layout, prefix, page, force=force,
                                                  progress=self.app.progress_callback("marker-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "marker create")
            return
        self.app.log_action(f"marker create: wrote {pdf} ({plan.n_pages} page{'s' * (plan.n_pages > 1)}: "
                            f"{plan.reason}) and {js}")
        self.app.ui(self.app.notify, f"wrote {pdf} and {js}", title="marker create")

"""Calibration tab: image folder, target spec, model options, Run, results, Save.

Same core calls as ``workbench calibrate``: :func:`workbench.targets.parse_target`
for the spec, the calibration package for detection + Zhang + diagnostics,
:func:`workbench.camera.save_camera` and the calibration report writer.
"""

from __future__ import annotations

import glob
import threading
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.validation import Integer, Number
from textual.widgets import Button, Checkbox, DirectoryTree, Input, Label, ProgressBar, Static

from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import IMAGE_SUFFIXES, Field, FolderTree, Pane, SortableTable

MODEL_OPTIONS = (("fix_aspect_ratio", "fix aspect ratio"), ("fix_principal_point", "principal point at centre"),
                 ("zero_tangent", "zero tangential"), ("fix_k3", "fix k3"), ("rational", "rational k4-k6"))


def image_files(folder: Path, pattern: str) -> list[str]:
    """Image files of ``folder`` matching the glob ``pattern`` (sorted), as the shell would expand them."""
    return sorted(p for p in glob.glob(str(folder / pattern)) if Path(p).suffix.lower() in IMAGE_SUFFIXES)


class CalibrationPane(Pane):
    """Calibrate a camera from a folder of target images, or write one from known values."""

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(start_dir, **kwargs)
        self.result = None
        self.report_path: Path | None = None
        self.cancel_event = threading.Event()

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns"):
            with Vertical(classes="form"):
                yield Field("Image folder", Input(str(self.start_dir), id="calib-folder"))
                yield Field("Images", Input("*.png", id="calib-glob", placeholder="glob, e.g. *.png"))
                yield Field("Target", Input("", id="calib-target",
                                            placeholder="chessboard:9x6:25 | caltag:LAYOUT.json"))
                yield Field("Guess camera", Input("", id="calib-guess", placeholder="optional CAM.yaml"))
                for key, label in MODEL_OPTIONS:
                    yield Checkbox(label, id=f"opt-{key}", compact=True)
                yield Label("", id="calib-status")
                with Horizontal(classes="buttons"):
                    yield Button("Run ^R", compact=True, id="calib-run", variant="primary")
                    yield Button("Cancel ^T", compact=True, id="calib-cancel", disabled=True)
            with Vertical(classes="side"):
                yield FolderTree(str(self.start_dir), id="calib-tree", classes="tree")
                yield Button("Parent folder (Backspace)", compact=True, id="calib-up")
        yield ProgressBar(id="calib-progress", total=1, show_eta=False)
        yield Static("", id="calib-summary")
        with Horizontal(classes="columns"):
            yield SortableTable(id="calib-params", classes="half")
            yield SortableTable(id="calib-views", classes="half")
        yield Static("", id="calib-advice")
        yield Field("Camera file", Input(str(self.start_dir / "camera.yaml"), id="calib-out"))
        yield Field("Report PDF", Input(str(self.start_dir / "calib.pdf"), id="calib-report"))
        with Horizontal(classes="buttons"):
            yield Button("Save camera ^S", compact=True, id="calib-save", disabled=True)
            yield Button("Write report ^O", compact=True, id="calib-write-report", disabled=True)
            yield Button("Open PDF ^N", compact=True, id="calib-open", disabled=True)
        yield Label("Camera from known values (workbench camera from-values), px", classes="caption")
        with Horizontal(classes="columns pair"):
            with Vertical(classes="form"):
                for name in adapters.CAMERA_VALUE_FIELDS[:4]:
                    yield Field(name, Input("", id=f"cv-{name}", validators=[Number()], placeholder="px"))
                yield Field("width px", Input("", id="cv-width", validators=[Integer(minimum=1)]))
                yield Field("height px", Input("", id="cv-height", validators=[Integer(minimum=1)]))
            with Vertical(classes="form"):
                for name in adapters.CAMERA_VALUE_FIELDS[4:]:
                    yield Field(name, Input("0", id=f"cv-{name}", validators=[Number()]))
                yield Checkbox("one-based cx, cy (MATLAB)", id="cv-one-based", compact=True)
        yield Field("Camera file", Input(str(self.start_dir / "camera-from-values.yaml"), id="cv-out"))
        with Horizontal(classes="buttons"):
            yield Button("Write camera file", compact=True, id="cv-save")

    def on_mount(self) -> None:
        self._validate()

    # ---- input -----------------------------------------------------------------
    @on(Button.Pressed, "#calib-up")
    def _tree_up(self) -> None:
        self.query_one("#calib-tree", FolderTree).action_parent()

    @on(DirectoryTree.DirectorySelected, "#calib-tree")
    def _folder_picked(self, event: DirectoryTree.DirectorySelected) -> None:
        self.query_one("#calib-folder", Input).value = str(event.path)

    @on(Input.Changed, "#calib-folder, #calib-glob, #calib-target")
    def _validate(self) -> None:
        """Validate as you type: image count and the target parser's own message."""
        status = self.query_one("#calib-status", Label)
        try:
            n = len(self.images())
            spec = self.value("calib-target")
            if spec:
                adapters.parse_target(spec)
            status.update(f"{n} images" + ("" if spec else "; enter a target spec"))
            status.set_class(False, "error")
        except UserError as exc:
            status.update(str(exc))
            status.set_class(True, "error")

    def images(self) -> list[str]:
        folder = self.path("calib-folder")
        if not folder.is_dir():
            raise UserError(f"{folder}: no such image folder; pick one in the tree")
        return image_files(folder, self.value("calib-glob") or "*")

    def options(self) -> dict:
        opts: dict[str, object] = {key: self.query_one(f"#opt-{key}", Checkbox).value for key, _ in MODEL_OPTIONS}
        opts["guess"] = str(self.path("calib-guess")) if self.value("calib-guess") else None
        return opts

    # ---- run -------------------------------------------------------------------
    @on(Button.Pressed, "#calib-run")
    def action_run(self) -> None:
        try:
            images = self.images()
            spec = self.value("calib-target")
            if not spec:
                raise UserError("--target is required, e.g. chessboard:9x6:25 or caltag:markers/m228.json")
        except UserError as exc:
            self.app.show_error(exc, "calibrate")
            return
        self._busy(True)
        self.cancel_event = threading.Event()
        self.app.log_action(f"calibrate: {len(images)} images from {self.value('calib-folder')}, target {spec}")
        self._run(images, spec, self.options(), self.cancel_event)

    @on(Button.Pressed, "#calib-cancel")
    def action_cancel(self) -> None:
        self.cancel_event.set()

    @work(thread=True, exclusive=True, group="calibrate")
    def _run(self, images: list[str], spec: str, options: dict, cancel: threading.Event) -> None:
        try:
            result = adapters.calibrate(images, spec, options, cancel=cancel,
                                        progress=self.app.progress_callback("calib-progress"))
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "calibrate")
            self.app.ui(self._busy, False)
            return
        self.app.ui(self.show_result, result)

    def _busy(self, busy: bool) -> None:
        self.query_one("#calib-run", Button).disabled = busy
        self.query_one("#calib-cancel", Button).disabled = not busy

    def show_result(self, result) -> None:
        """Present a calibration result (see :func:`adapters.calibration_view`)."""
        self.result = result
        self._busy(False)
        view = adapters.calibration_view(result)
        self.query_one("#calib-summary", Static).update(view["summary"])
        self.query_one("#calib-params", SortableTable).fill(["param", "value", "± σ"], view["params"])
        views = self.query_one("#calib-views", SortableTable)
        views.fill(["view", "RMS px", "points", "status"], view["views"])
        self.query_one("#calib-advice", Static).update(view["advice"])
        self.query_one("#calib-save", Button).disabled = False
        self.query_one("#calib-write-report", Button).disabled = False
        self.app.log_action(f"calibrate: {view['log']}")

    # ---- outputs ---------------------------------------------------------------
    @on(Button.Pressed, "#calib-save")
    def action_save(self) -> None:
        if self.result is None:
            self.app.show_error(UserError("run a calibration first (Ctrl+R)"), "calibrate")
            return
        path = self.path("calib-out")
        self.app.confirm_overwrite([path], lambda force: self._save(path, force))

    def _save(self, path: Path, force: bool) -> None:
        try:
            out = adapters.save_calibration(self.result, path, force)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "calibrate")
            return
        self.app.log_action(f"calibrate: wrote camera file {out}")
        self.app.notify(f"wrote {out}", title="calibrate")

    @on(Button.Pressed, "#calib-write-report")
    def action_report(self) -> None:
        if self.result is None:
            self.app.show_error(UserError("run a calibration first (Ctrl+R)"), "calibrate")
            return
        path = self.path("calib-report")
        self.app.confirm_overwrite([path], lambda force: self._report(path, force))

    @work(thread=True, exclusive=True, group="calib-report")
    def _report(self, path: Path, force: bool) -> None:
        try:
            out = adapters.write_calibration_report(self.result, path, force)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "calibrate")
            return
        self.app.log_action(f"calibrate: wrote report {out}")
        self.app.ui(self._reported, out)

    def _reported(self, out: Path) -> None:
        self.report_path = out
        self.query_one("#calib-open", Button).disabled = False
        self.app.notify(f"wrote {out}; Open PDF (Ctrl+N) shows it", title="calibrate")

    @on(Button.Pressed, "#calib-open")
    def action_open_pdf(self) -> None:
        if self.report_path is not None:
            self.app.open_pdf(self.report_path, "calibrate")

    # ---- camera from values ------------------------------------------------------
    @on(Button.Pressed, "#cv-save")
    def save_from_values(self) -> None:
        try:
            values = {}
            for name in adapters.CAMERA_VALUE_FIELDS:
                text = self.value(f"cv-{name}") or ("" if name in ("fx", "fy", "cx", "cy") else "0")
                try:
                    values[name] = float(text)
                except ValueError:
                    raise UserError(f"--{name} must be a number in px (got {text!r})")
            try:
                width, height = int(self.value("cv-width")), int(self.value("cv-height"))
            except ValueError:
                raise UserError("--width and --height must be whole numbers of pixels")
        except UserError as exc:
            self.app.show_error(exc, "camera from-values")
            return
        path = self.path("cv-out")
        one_based = self.query_one("#cv-one-based", Checkbox).value
        self.app.confirm_overwrite([path], lambda force: self._write_values(values, width, height, one_based,
                                                                           path, force))

    def _write_values(self, values: dict, width: int, height: int, one_based: bool, path: Path, force: bool) -> None:
        try:
            out = adapters.camera_from_values(values, width, height, one_based, path, force)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "camera from-values")
            return
        self.app.log_action(f"camera from-values: wrote {out}")
        self.app.notify(f"wrote {out}", title="camera from-values")

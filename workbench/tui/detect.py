"""Detect tab: one photo, one marker layout (and optionally a camera file):
the saddle points found, drawn over the photo, the IDs read and the pose.

Same core calls as ``workbench detect IMAGE --marker LAYOUT`` and, with a
camera, ``workbench pose`` (through :mod:`workbench.tui.adapters`).
"""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DirectoryTree, Input, Static

from workbench.errors import UserError
from workbench.tui import adapters
from workbench.tui.widgets import IMAGE_SUFFIXES, Field, FolderTree, ImagePreview, Pane


class ImageTree(FolderTree):
    """Folders and image files (pick the photo); Backspace goes one folder up."""

    def filter_paths(self, paths):
        return [p for p in paths if not p.name.startswith(".") and (p.is_dir() or p.suffix.lower() in IMAGE_SUFFIXES)]


class DetectPane(Pane):
    """Check a marker in a single photo before a whole session depends on it."""

    def compose(self) -> ComposeResult:
        with Horizontal(classes="columns"):
            with Vertical(classes="form"):
                yield Field("Image", Input("", id="det-image", placeholder="photo.png (or pick it)"))
                yield Field("Marker", Input("", id="det-marker", placeholder="markers/m228.json or .mat"))
                yield Field("Camera", Input("", id="det-camera", placeholder="optional CAM.yaml: pose too"))
                with Horizontal(classes="buttons"):
                    yield Button("Detect ^R", compact=True, id="det-run", variant="primary")
                yield Static("", id="det-result")
            yield ImageTree(str(self.start_dir), id="det-tree", classes="side tree")
        yield ImagePreview(id="det-preview")

    @on(DirectoryTree.FileSelected, "#det-tree")
    def _image_picked(self, event: DirectoryTree.FileSelected) -> None:
        self.query_one("#det-image", Input).value = str(event.path)

    @on(Button.Pressed, "#det-run")
    def action_run(self) -> None:
        try:
            if not self.value("det-image") or not self.value("det-marker"):
                raise UserError("enter an image and the marker layout (.json from `workbench marker create`)")
            image, marker, camera = self.path("det-image"), self.path("det-marker"), self.optional_path("det-camera")
        except UserError as exc:
            self.app.show_error(exc, "detect")
            return
        self.query_one("#det-run", Button).disabled = True
        self._detect(image, marker, camera)

    @work(thread=True, exclusive=True, group="detect")
    def _detect(self, image: Path, marker: Path, camera: Path | None) -> None:
        try:
            found = adapters.detect_image(image, marker, camera)
        except Exception as exc:  # noqa: BLE001 - shown; the app stays up
            self.app.show_error(exc, "detect")
            found = None
        self.app.ui(self._show, found)

    def _show(self, found: dict | None) -> None:
        self.query_one("#det-run", Button).disabled = False
        if found is None:
            return
        self.query_one("#det-result", Static).update(found["text"])
        self.query_one("#det-preview", ImagePreview).show(found["grey"], found["points"])
        self.app.log_action(f"detect: {found['text'].splitlines()[0]}")

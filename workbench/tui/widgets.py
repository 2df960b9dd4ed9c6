"""Widgets shared by the tabs: the overwrite dialog, the half-block marker preview,
labelled one-line form fields, a folder-only tree, a sortable table, and the
lookup of core functions that may not exist yet.

Presentation only: every number shown comes from a core function.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Grid, Horizontal, VerticalScroll
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Button, DataTable, DirectoryTree, Input, Label, Select, Static

if TYPE_CHECKING:
    from workbench.tui.app import WorkbenchApp

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")
HALF_BLOCK = "▀"  # top half in the foreground colour, bottom half in the background colour


def half_block_text(image: np.ndarray) -> Text:
    """Rich text drawing an image (floats 0..1, rows top to bottom; grey ``(H, W)``
    or RGB ``(H, W, 3)``) with one character per 1 x 2 pixels: ``▀`` with the top
    pixel as foreground colour and the bottom pixel as background colour."""
    img = np.clip(np.asarray(image, dtype=float), 0.0, 1.0)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.shape[0] % 2:
        img = np.concatenate([img, np.ones((1, *img.shape[1:]))])
    rgb = np.round(img * 255).astype(int)
    text = Text(no_wrap=True, overflow="crop")
    for top, bottom in zip(rgb[0::2], rgb[1::2]):
        for (tr, tg, tb), (br, bg, bb) in zip(top.tolist(), bottom.tolist()):
            text.append(HALF_BLOCK, style=f"rgb({tr},{tg},{tb}) on rgb({br},{bg},{bb})")
        text.append("\n")
    text.rstrip()
    return text


def fit_pixels_per_mm(width_mm: float, height_mm: float, cols: int, rows: int) -> float:
    """Scale that fits a ``width_mm x height_mm`` drawing into ``cols`` characters
    by ``rows`` lines of half blocks (2 pixels per line)."""
    return max(min(cols / width_mm, 2 * rows / height_mm), 1e-6)


class MarkerPreview(Static):
    """A layout drawn in the terminal with half blocks, redrawn on resize."""

    def __init__(self, *args, **kwargs):
        super().__init__("(no marker yet)", *args, **kwargs)
        self._layout = None

    def show_layout(self, layout) -> None:
        self._layout = layout
        self._redraw()

    def on_resize(self) -> None:
        self._redraw()

    def _redraw(self) -> None:
        if self._layout is None:
            return
        from workbench.caltag.raster import rasterize
        cols, rows = max(self.content_size.width, 8), max(self.content_size.height, 4)
        margin_mm = self._layout.square_mm / 2
        w = self._layout.width_mm + 2 * margin_mm
        h = self._layout.height_mm + 2 * margin_mm
        scale = fit_pixels_per_mm(w, h, cols, rows)
        self.update(half_block_text(rasterize(self._layout, scale, margin_mm=margin_mm, supersample=3)))


class ImagePreview(Static):
    """A photo drawn with half blocks, with points marked in colour; redrawn on resize.
    ``show(grey, points_px)``: grey image (any dtype, rows top first), points
    ``(N, 2)`` OpenCV pixels, each marked by the cell it falls in."""

    MARK = (1.0, 0.1, 0.1)  # red: visible on black and on white squares

    def __init__(self, *args, **kwargs):
        super().__init__("(no image yet)", *args, **kwargs)
        self._grey: np.ndarray | None = None
        self._points = np.zeros((0, 2))

    def show(self, grey: np.ndarray, points_px) -> None:
        g = np.asarray(grey, dtype=float)
        self._grey = g / max(float(g.max()), 1.0) if g.max() > 1 else g
        self._points = np.asarray(points_px, dtype=float).reshape(-1, 2)
        self._redraw()

    def on_resize(self) -> None:
        self._redraw()

    def _redraw(self) -> None:
        if self._grey is None:
            return
        import cv2
        h, w = self._grey.shape[:2]
        cols, rows = max(self.content_size.width, 8), max(self.content_size.height, 4)
        scale = min(cols / w, 2 * rows / h)
        size = (max(int(w * scale), 1), max(int(h * scale), 1))
        small = cv2.resize(self._grey.astype(np.float32), size, interpolation=cv2.INTER_AREA)
        rgb = np.repeat(small[..., None], 3, axis=2)
        for x, y in self._points * scale:
            i, j = int(np.clip(y, 0, size[1] - 1)), int(np.clip(x, 0, size[0] - 1))
            rgb[i, j] = self.MARK
        self.update(half_block_text(rgb))


class Pane(VerticalScroll):
    """A tab's content: scrolls (so every button and message is reachable at 80 x 24),
    knows the app's start folder, and reads its form fields. The pane itself takes no
    focus: Tab from the tab bar goes straight to its first field (a focused pane let
    the ``q`` of a typed path quit the app)."""

    can_focus = False

    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(**kwargs)
        self.start_dir = start_dir

    if TYPE_CHECKING:  # the app the panes live in, with its services (ui, show_error, ...)
        app: WorkbenchApp

    def value(self, fid: str) -> str:
        """The stripped text of the field ``#fid``."""
        return text_value(self.query_one(f"#{fid}"))

    def resolve(self, text: str) -> Path:
        """A typed path; relative paths are taken from the app's folder."""
        path = Path(text).expanduser()
        return path if path.is_absolute() else self.start_dir / path

    def path(self, fid: str) -> Path:
        return self.resolve(self.value(fid))

    def optional_path(self, fid: str) -> Path | None:
        return self.resolve(self.value(fid)) if self.value(fid) else None


class FolderTree(DirectoryTree):
    """A directory tree of folders only (pick where the images are); ``Backspace``
    (or the "Parent folder" button beside it) moves its root one folder up."""

    BINDINGS = [Binding("backspace", "parent", "Parent folder")]

    def filter_paths(self, paths):
        return [p for p in paths if p.is_dir() and not p.name.startswith(".")]

    def action_parent(self) -> None:
        parent = Path(self.path).resolve().parent
        if parent != Path(self.path).resolve():
            self.path = parent


def viewer_command(platform: str = sys.platform) -> list[str] | None:
    """The system's "open this file" command (``open`` on macOS, ``xdg-open``
    elsewhere), or None when it is not installed (SSH, containers)."""
    name = "open" if platform == "darwin" else "xdg-open"
    found = shutil.which(name)
    return [found] if found else None


def open_in_viewer(path: str | Path, command: list[str] | None = None) -> str:
    """Open ``path`` with the system viewer, detached; returns what happened in one line
    (the path itself when there is no viewer or the file is missing)."""
    path = Path(path)
    if not path.is_file():
        return f"{path} does not exist (build it first)"
    command = command if command is not None else viewer_command()
    if not command:
        return f"no PDF viewer here (xdg-open/open not found); the file is {path}"
    try:
        subprocess.Popen([*command, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        return f"could not start {command[0]} ({exc.strerror}); the file is {path}"
    return f"opened {path} with {Path(command[0]).name}"


class Field(Horizontal):
    """A label and a compact (one line) input or select, so forms fit 80 x 24."""

    def __init__(self, label: str, input_widget: Input | Select, **kwargs):
        super().__init__(**kwargs)
        input_widget.compact = True
        self._label = label
        self._input = input_widget

    def compose(self) -> ComposeResult:
        yield Label(self._label)
        yield self._input


class ConfirmScreen(ModalScreen[bool]):
    """Ask before overwriting: ``y``/Enter confirms, ``n``/Escape cancels."""

    BINDINGS = [("y", "answer(True)", "Yes"), ("n", "answer(False)", "No"),
                ("escape", "answer(False)", "Cancel")]

    def __init__(self, question: str):
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Grid(id="confirm-dialog"):
            yield Label(self.question, id="confirm-question")
            yield Button("Overwrite (y)", variant="error", id="confirm-yes")
            yield Button("Cancel (n)", variant="primary", id="confirm-no")

    def on_mount(self) -> None:
        self.query_one("#confirm-no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "confirm-yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)


def existing(paths) -> list[str]:
    """The paths among ``paths`` that already exist (for the overwrite question)."""
    return [str(p) for p in paths if Path(p).exists()]


def text_value(widget: Widget) -> str:
    return str(getattr(widget, "value", "")).strip()


def sort_key(value):
    """Numbers before text, numbers by value (cells are shown as strings)."""
    text = str(value).strip()
    try:
        return (0, float(text.split()[0]), "")
    except (ValueError, IndexError):
        return (1, 0.0, text)


def cell(value) -> str:
    """A table cell: floats to 4 significant digits, None as blank."""
    if isinstance(value, float):
        return "" if value != value else f"{value:.4g}"
    if hasattr(value, "item") and not isinstance(value, str):  # numpy scalar
        return cell(value.item())
    return "" if value is None else str(value)


class SortableTable(DataTable):
    """A DataTable sorted by clicking a column header or pressing ``s`` (next
    column) / ``r`` (reverse), numbers by value."""

    BINDINGS = [Binding("s", "sort_next", "Sort"), Binding("r", "sort_reverse", "Reverse")]

    def __init__(self, **kwargs):
        kwargs.setdefault("cursor_type", "row")
        kwargs.setdefault("zebra_stripes", True)
        super().__init__(**kwargs)
        self.sorted_by: int | None = None
        self.sort_reversed = False

    def fill(self, columns: list[str], rows) -> None:
        """Replace columns and rows (values shown through :func:`cell`)."""
        self.clear(columns=True)
        self.add_columns(*columns)
        for row in rows:
            self.add_row(*(cell(v) for v in row))
        self.sorted_by, self.sort_reversed = None, False

    def sort_by(self, index: int, reverse: bool = False) -> None:
        columns = list(self.columns)
        if not columns:
            return
        self.sorted_by, self.sort_reversed = index % len(columns), reverse
        self.sort(columns[self.sorted_by], key=sort_key, reverse=reverse)

    def on_data_table_header_selected(self, event: DataTable.HeaderSelected) -> None:
        event.stop()
        same = self.sorted_by == event.column_index
        self.sort_by(event.column_index, reverse=(not self.sort_reversed) if same else False)

    def action_sort_next(self) -> None:
        self.sort_by(0 if self.sorted_by is None else self.sorted_by + 1)

    def action_sort_reverse(self) -> None:
        self.sort_by(self.sorted_by or 0, reverse=not self.sort_reversed)

"""Widgets shared by the tabs: the overwrite dialog, the half-block marker preview,
labelled one-line form fields, a folder-only tree, a sortable table, and the
lookup of core functions that may not exist yet.

Presentation only: every number shown comes from a core function.
"""

from __future__ import annotations


import numpy as np
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Grid, Horizontal
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Button, DataTable, DirectoryTree, Label, Static

HALF_BLOCK = "▀"  # top half in the foreground colour, bottom half in the background colour


def half_block_text(image: np.ndarray) -> Text:
    """Rich text drawing a grey image (floats 0..1, rows top to bottom) with one
    character per 1 x 2 pixels: ``▀`` with the top pixel as foreground colour
    and the bottom pixel as background colour."""
    img = np.clip(np.asarray(image, dtype=float), 0.0, 1.0)
    if img.shape[0] % 2:
        img = np.vstack([img, np.ones((1, img.shape[1]))])
    grey = np.round(img * 255).astype(int)
    text = Text(no_wrap=True, overflow="crop")
    for top, bottom in zip(grey[0::2], grey[1::2]):
        for t, b in zip(top.tolist(), bottom.tolist()):
            text.append(HALF_BLOCK, style=f"rgb({t},{t},{t}) on rgb({b},{b},{b})")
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


class FolderTree(DirectoryTree):
    """A directory tree of folders only (pick where the images are)."""

    def filter_paths(self, paths):
        return [p for p in paths if p.is_dir() and not p.name.startswith(".")]


class Field(Horizontal):
    """A label and a compact (one line) input or select, so forms fit 80 x 24."""

    def __init__(self, label: str, input_widget: Widget, **kwargs):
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
    from pathlib import Path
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

"""Calibration tab (wired to its core package as it lands)."""

from __future__ import annotations

from pathlib import Path

from textual.app import ComposeResult
from textual.containers import VerticalScroll
from textual.widgets import Label


class CalibrationPane(VerticalScroll):
    def __init__(self, start_dir: Path, **kwargs):
        super().__init__(**kwargs)
        self.start_dir = start_dir

    def compose(self) -> ComposeResult:
        yield Label("Calibration: not available yet")

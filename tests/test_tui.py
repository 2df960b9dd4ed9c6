"""The terminal UI driven by Textual's pilot: app shell and the Markers tab.

Each test runs the real app headless at 80 x 24 and asserts on what the
widgets show and on the files written.
"""

from __future__ import annotations

import asyncio
import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench.tui.app import WorkbenchApp
from workbench.tui.widgets import half_block_text

SIZE = (80, 24)


def run_app(tmp_path: Path, script, size=SIZE):
    """Run ``await script(app, pilot)`` inside a headless app rooted at ``tmp_path``."""
    async def main():
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=size) as pilot:
            await pilot.pause()
            await script(app, pilot)
    asyncio.run(main())


def notifications(app) -> list[str]:
    return [n.message for n in app._notifications]


def log_text(app) -> str:
    return "\n".join(app.history)


async def settle(app, pilot) -> None:
    """Wait for the app's own workers (not Textual's internal ones, e.g. the tree loader)."""
    ours = [w for w in app.workers if not w.name.startswith("_")]
    if ours:  # an empty list would mean "all workers" to Textual
        await app.workers.wait_for_complete(ours)
    await pilot.pause()


async def set_value(app, pilot, selector: str, value: str) -> None:
    app.query_one(selector).value = value
    await pilot.pause()


def test_half_block_text_draws_top_and_bottom_pixels():
    text = half_block_text([[0.0, 1.0], [1.0, 0.0]])
    assert text.plain == "▀▀"
    styles = [str(span.style) for span in text.spans]
    assert styles == ["rgb(0,0,0) on rgb(255,255,255)", "rgb(255,255,255) on rgb(0,0,0)"]


def test_markers_validation_error_shows_the_core_message(tmp_path):
    async def script(app, pilot):
        await set_value(app, pilot, "#rows", "0")
        status = app.query_one("#markers-pane").status_message
        assert status == "--rows and --cols must be whole numbers >= 1 (got 0 x 4)"
        assert app.query_one("#generate").disabled
        assert app.query_one("#rows").has_class("-invalid")  # the Input's own validator agrees
        await set_value(app, pilot, "#rows", "40")
        await set_value(app, pilot, "#cols", "40")  # 1600 markers: more than the 16-bit set holds
        assert "holds 692 codes" in app.query_one("#markers-pane").status_message
        app.query_one("#markers-pane").action_generate()
        await pilot.pause()
        assert any("holds 692 codes" in m for m in notifications(app))
        await set_value(app, pilot, "#rows", "3")
        await set_value(app, pilot, "#cols", "5")
        assert not app.query_one("#generate").disabled
        assert app.query_one("#markers-pane").marker_layout.ids.shape == (3, 5)
    run_app(tmp_path, script)


def test_markers_preview_is_drawn_in_half_blocks(tmp_path):
    async def script(app, pilot):
        preview = app.query_one("#preview")
        text = preview.render()
        plain = str(text)
        assert set(plain.replace("\n", "")) == {"▀"}
        # The checker pattern has both ink and paper in it.
        styles = {str(s.style) for s in preview.content.spans} if hasattr(preview, "content") else set()
        assert any("rgb(0,0,0)" in s for s in styles) and any("rgb(255,255,255)" in s for s in styles)
    run_app(tmp_path, script)


def test_generate_writes_pdf_and_layout_and_asks_before_overwriting(tmp_path):
    async def script(app, pilot):
        await set_value(app, pilot, "#rows", "3")
        await set_value(app, pilot, "#cols", "4")
        await set_value(app, pilot, "#square-mm", "30")
        await set_value(app, pilot, "#out", str(tmp_path / "m1"))
        await pilot.press("ctrl+g")  # an app key, dispatched to the active tab
        await settle(app, pilot)
        pdf, js = tmp_path / "m1.pdf", tmp_path / "m1.json"
        assert pdf.read_bytes().startswith(b"%PDF")
        layout = json.loads(js.read_text())
        assert (layout["rows"], layout["cols"], layout["square_mm"]) == (3, 4, 30.0)
        assert str(pdf) in log_text(app)
        # Second time: a confirmation dialog; "n" keeps the files.
        before = js.stat().st_mtime_ns
        await set_value(app, pilot, "#square-mm", "31")
        app.query_one("#markers-pane").action_generate()
        await pilot.pause()
        assert type(app.screen).__name__ == "ConfirmScreen"
        await pilot.press("n")
        await pilot.pause()
        assert js.stat().st_mtime_ns == before
        app.query_one("#markers-pane").action_generate()
        await pilot.pause()
        await pilot.press("y")
        await settle(app, pilot)
        assert json.loads(js.read_text())["square_mm"] == 31.0
    run_app(tmp_path, script)


def test_fit_table_lists_candidates_and_fills_the_form(tmp_path):
    async def script(app, pilot):
        await set_value(app, pilot, "#manipulator-width-mm", "300")
        await set_value(app, pilot, "#margin-mm", "20")
        app.query_one("#markers-pane").action_fit()
        await pilot.pause()
        table = app.query_one("#fit-table")
        assert table.row_count >= 1
        pane = app.query_one("#markers-pane")
        first = pane.candidates[0]
        table.focus()
        await pilot.press("enter")
        await pilot.pause()
        assert int(app.query_one("#rows").value) == int(first["rows"])
        assert float(app.query_one("#square-mm").value) == pytest.approx(float(first["square_mm"]), rel=1e-3)
    run_app(tmp_path, script)


def test_workbench_without_arguments_starts_the_app_and_quits_on_q(tmp_path):
    """`python -m workbench` in a pseudo-terminal: the UI appears, `q` ends it with code 0."""
    master, slave = pty.openpty()
    import fcntl
    import struct
    import termios
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "80", "LINES": "24"}
    proc = subprocess.Popen([sys.executable, "-m", "workbench"], stdin=slave, stdout=slave, stderr=slave,
                            cwd=tmp_path, env=env, close_fds=True)
    os.close(slave)
    seen = b""
    try:
        deadline = time.monotonic() + 40
        while b"Calibration" not in seen and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    seen += os.read(master, 65536)
                except OSError:
                    break
        assert b"Calibration" in seen, seen[-2000:]
        time.sleep(0.5)
        os.write(master, b"q")
        deadline = time.monotonic() + 20
        while proc.poll() is None and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    os.read(master, 65536)
                except OSError:
                    pass
        assert proc.poll() == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)


def test_preview_grows_with_the_terminal(tmp_path):
    widths = {}
    for size in ((80, 24), (160, 50)):
        async def script(app, pilot, size=size):
            preview = app.query_one("#preview")
            lines = str(preview.render()).splitlines()
            widths[size] = (len(lines), max(len(line) for line in lines))
            # the 4 x 4 checker marker plus its quiet zone is square: as many pixels across as down
            rows, cols = widths[size]
            assert abs(2 * rows - cols) <= 2
        run_app(tmp_path, script, size=size)
    assert widths[(160, 50)][1] > widths[(80, 24)][1]


def test_core_errors_are_notified_with_the_cli_message(tmp_path, capsys):
    """Run on a folder that is not a session: the notification is the CLI's error line."""
    from workbench.cli import main
    missing = tmp_path / "not-a-session"
    assert main(["run", str(missing)]) == 2
    cli_line = capsys.readouterr().err.strip()
    assert cli_line.startswith("workbench: error: ")
    message = cli_line.removeprefix("workbench: error: ")

    async def script(app, pilot):
        await pilot.press("f3")
        app.query_one("#session-dir").value = str(missing)
        await pilot.press("ctrl+r")
        await settle(app, pilot)
        assert message in notifications(app)
        assert f"error: {message}" in log_text(app)
        assert not app.query_one("#session-run").disabled  # ready for another try
    run_app(tmp_path, script)


def test_tui_dir_that_does_not_exist_is_refused_before_the_app_starts(tmp_path, capsys):
    from workbench.cli import main

    missing = tmp_path / "nonexistent"
    assert main(["tui", "--dir", str(missing)]) == 2  # the app would block here if it started
    err = capsys.readouterr().err.strip()
    assert str(missing) in err and "--dir" in err and len(err.splitlines()) == 1
    afile = tmp_path / "f.txt"
    afile.write_text("x")
    assert main(["tui", "--dir", str(afile)]) == 2
    assert not missing.exists()

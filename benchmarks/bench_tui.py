"""How responsive the terminal UI is, headless at 80 x 24.

Prints, each against a peer measured in the same run:
- start-up to the first idle screen: WorkbenchApp vs a bare Textual app with the same header,
  tabs and footer (the cost of our four panes);
- one keystroke in the Markers form (validation + layout + half-block preview redraw) vs the
  core's own create_layout call alone (the UI's overhead per keystroke);
- a tab switch.

    nice .venv/bin/python benchmarks/bench_tui.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import tempfile
import time

from textual.app import App
from textual.widgets import Footer, Header, Label, TabbedContent, TabPane

from workbench.caltag.layout import create_layout
from workbench.caltag.raster import rasterize
from workbench.tui.app import WorkbenchApp
from workbench.tui.widgets import half_block_text


class BareApp(App):
    def compose(self):
        yield Header()
        with TabbedContent():
            for name in ("Markers", "Calibration", "Sessions", "Reports"):
                with TabPane(name):
                    yield Label(name)
        yield Footer()


async def startup_s(make) -> tuple[float, float]:
    """(wall, CPU) seconds from construction to the first idle screen."""
    t0, c0 = time.perf_counter(), time.process_time()
    app = make()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        return time.perf_counter() - t0, time.process_time() - c0


async def keystrokes(root: str, n: int) -> tuple[float, float]:
    """Median CPU seconds per form change (rows 3 <-> 4) and per tab switch (CPU time,
    so that the other engineers' load on the shared machine does not count)."""
    app = WorkbenchApp(start_dir=root)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        rows = app.query_one("#rows")
        edit, switch = [], []
        for i in range(n):
            t0 = time.process_time()
            rows.value = "3" if i % 2 == 0 else "4"
            await pilot.pause()
            edit.append(time.process_time() - t0)
        for i in range(n):
            t0 = time.process_time()
            await pilot.press("f2" if i % 2 == 0 else "f1")
            await pilot.pause()
            switch.append(time.process_time() - t0)
        assert app.query_one("#markers-pane").marker_layout is not None
        return statistics.median(edit), statistics.median(switch)


def core_preview_s(n: int) -> float:
    """The core work behind one form change: layout + raster of the preview (CPU s)."""
    times = []
    for i in range(n):
        t0 = time.process_time()
        layout = create_layout(3 + i % 2, 4, 45.6)
        half_block_text(rasterize(layout, 0.09, margin_mm=22.8, supersample=3))
        times.append(time.process_time() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as root:
        ours = [asyncio.run(startup_s(lambda: WorkbenchApp(start_dir=root))) for _ in range(args.repeat)]
        bare = [asyncio.run(startup_s(BareApp)) for _ in range(args.repeat)]
        edit_s, switch_s = asyncio.run(keystrokes(root, 4 * args.repeat))
    core_s = core_preview_s(4 * args.repeat)
    for label, i in (("wall", 0), ("CPU", 1)):
        o, b = statistics.median(r[i] for r in ours), statistics.median(r[i] for r in bare)
        print(f"start-up to first idle screen, {label} (median of {args.repeat}): WorkbenchApp {o * 1000:.0f} ms, "
              f"bare Textual app with the same header/tabs/footer {b * 1000:.0f} ms (x{o / b:.2f})")
    print(f"form change -> validated layout + preview redrawn, CPU: {edit_s * 1000:.1f} ms; "
          f"its core work (create_layout + rasterize + half blocks) {core_s * 1000:.1f} ms (x{edit_s / core_s:.1f})")
    print(f"tab switch (focus on the tab bar), CPU: {switch_s * 1000:.1f} ms")


if __name__ == "__main__":
    main()

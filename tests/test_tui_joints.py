"""Joints tab: run a rig session with live joint angles and gauges, then its per-joint summary."""

from __future__ import annotations

import asyncio
from dataclasses import replace

from workbench.simulate.presets import SMOKE_OPTIONS
from workbench.simulate.rig_session import rig_preset, simulate_rig_session
from workbench.tui.app import WorkbenchApp
from workbench.tui.joints import gauge, joint_cells


def test_gauge_and_cells():
    assert gauge(0.0, -10.0, 10.0, 21) == "·" * 10 + "█" + "·" * 10
    assert gauge(float("nan"), -10.0, 10.0, 5).startswith("?")
    assert gauge(20.0, -10.0, 10.0, 5).endswith("▶")
    row = {"frame": 3, "boom_deg": 12.3456, "sigma_boom_deg": 0.0123, "stick_deg": float("nan"),
           "sigma_stick_deg": float("nan"), "n_markers": 2}
    assert joint_cells(row, ["boom", "stick"]) == [3, "12.346 ± 0.012", "gap", 2]


def test_run_a_rig_session_in_the_joints_tab(tmp_path):
    folder = simulate_rig_session(replace(rig_preset(frames=3), options=SMOKE_OPTIONS), tmp_path / "rig", seed=5,
                                  workers=1)

    async def main():
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=(100, 40)) as pilot:
            await pilot.pause()
            await pilot.press("f8")
            pane = app.query_one("#joints-pane")
            app.query_one("#joints-session").value = str(folder)
            pane.action_run()
            await pilot.pause()
            workers = [w for w in app.workers if w.group == "joints"]
            await app.workers.wait_for_complete(workers)
            await pilot.pause()
            assert (folder / "summary.json").is_file(), [n.message for n in app._notifications]
            assert app.query_one("#joints-live").row_count == 3
            summary = app.query_one("#joints-summary")
            assert summary.row_count == 3 and summary.get_row_at(0)[0] == "boom"
            assert "boom" in str(app.query_one("#joints-gauges").content)
            assert "3/3 frames" in str(app.query_one("#joints-status").content)
            pane.action_refresh()  # the same summary from summary.json
            await pilot.pause()
            assert app.query_one("#joints-summary").row_count == 3

    asyncio.run(main())

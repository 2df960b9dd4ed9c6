"""Sessions and Reports tabs: simulate the smoke preset, run it (rows appear live),
cancel and resume, list it, create one, and build its acceptance report."""

from __future__ import annotations

import asyncio

import pytest

from workbench.sessions.results import read_results_csv
from workbench.tui.app import WorkbenchApp


def notes(app) -> list[str]:
    return [n.message for n in app._notifications]


async def finish(app, pilot, group: str) -> None:
    workers = [w for w in app.workers if w.group == group]
    if workers:
        await app.workers.wait_for_complete(workers)
    await pilot.pause()


def test_simulate_run_cancel_resume_list_and_report(tmp_path):
    sessions = tmp_path / "sessions"
    sim = sessions / "sim-1"

    async def main():
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause()
            await pilot.press("f3")
            pane = app.query_one("#sessions-pane")
            from workbench.simulate.presets import PRESET_NAMES
            preset = app.query_one("#sim-preset")
            assert preset.value == "smoke" and "smoke" in PRESET_NAMES  # the quick preset by default
            app.query_one("#sim-out").value = str(sim)
            app.query_one("#sim-frames").value = "1"
            pane.simulate()
            await finish(app, pilot, "session")
            assert (sim / "session.toml").is_file(), notes(app)
            assert app.query_one("#session-dir").value == str(sim)
            assert app.query_one("#report-session").value == str(sim)  # Reports follows
            assert app.query_one("#cap-session").value == str(sim)  # and Capture
            # run (force ticked: nothing to overwrite yet), cancelled after the first new row:
            # the frames done are kept and force is unticked, so Run resumes without a question
            app.query_one("#session-force").value = True
            show_row = pane._row

            def row_then_cancel(row):  # Cancel pressed as the first row shows (no race with a fast run)
                show_row(row)
                pane.cancel_event.set()  # what Cancel does, from the run's thread

            pane._row = row_then_cancel
            pane.action_run()
            await finish(app, pilot, "session")
            pane._row = show_row
            kept = read_results_csv(sim / "results.csv")
            assert 1 <= len(kept) < 3, len(kept)
            assert "Run again to resume" in str(app.query_one("#session-status").content)
            assert app.query_one("#session-force").value is False
            # resume: the rest is done, earlier rows are not redone
            pane.action_run()
            await pilot.pause()
            assert type(app.screen).__name__ != "ConfirmScreen"
            await finish(app, pilot, "session")
            df = read_results_csv(sim / "results.csv")
            assert list(df["frame"]) == [0, 1, 2]
            live = app.query_one("#session-live")
            assert live.row_count == 3 - len(kept)  # only the new frames of this run
            shown = {int(live.get_row_at(i)[0]) for i in range(live.row_count)}
            assert shown == set(range(3)) - set(kept["frame"])
            ok = df[df["ok"] == 1]
            assert len(ok) >= 2
            for i in range(live.row_count):
                frame, _, okcell, _, depth = live.get_row_at(i)[:5]
                row = df[df["frame"] == int(frame)].iloc[0]
                if okcell == "yes":
                    assert float(depth) == pytest.approx(row["depth_mm"], rel=1e-3)
                    assert abs(row["depth_mm"] - row["true_depth_mm"]) < 30
            # the session list shows it as done
            app.query_one("#sessions-folder").value = str(sessions)
            pane.action_refresh()
            await pilot.pause()
            table = app.query_one("#sessions-table")
            assert table.row_count == 1 and table.get_row_at(0)[1:3] == ["3", "3"]
            # forcing a rerun asks first; "n" keeps results.csv
            before = (sim / "results.csv").stat().st_mtime_ns
            app.query_one("#session-force").value = True
            pane.action_run()
            await pilot.pause()
            await pilot.press("n")
            await pilot.pause()
            assert (sim / "results.csv").stat().st_mtime_ns == before

            # create a new session from the simulated one's camera and marker
            app.query_one("#new-folder").value = str(sessions / "yard-1")
            app.query_one("#new-camera").value = str(sim / "camera.yaml")
            app.query_one("#new-marker").value = str(sim / "marker.json")
            app.query_one("#new-frames").value = "frames/*.png"
            app.query_one("#new-truth").value = str(sim / "ground_truth.csv")
            pane.create()
            await pilot.pause()
            assert (sessions / "yard-1" / "session.toml").is_file(), notes(app)
            assert (sessions / "yard-1" / "ground_truth.csv").read_bytes() == (sim / "ground_truth.csv").read_bytes()
            assert table.row_count == 2

            # Reports tab: the picked session, a threshold, Build report
            await pilot.press("f4")
            reports = app.query_one("#reports-pane")
            reports.set_session(str(sim))
            app.query_one("#th-max_depth_error_mm").value = "abc"
            await pilot.pause()
            assert app.query_one("#th-max_depth_error_mm").has_class("-invalid")
            reports.action_build()
            await pilot.pause()
            assert any("max_depth_error_mm must be a number" in m for m in notes(app))
            app.query_one("#th-max_depth_error_mm").value = "0.001"  # impossible: must FAIL
            app.query_one("#th-required_depth_mm").value = "3000"
            reports.action_build()
            await finish(app, pilot, "report")
            outcome = reports.outcome
            assert outcome is not None, notes(app)
            pdf = sim / "report" / "acceptance.pdf"
            assert pdf.read_bytes().startswith(b"%PDF")
            assert str(pdf) in str(app.query_one("#report-path").content)
            crit = app.query_one("#report-criteria")
            rows = [crit.get_row_at(i) for i in range(crit.row_count)]
            depth_row = next(r for r in rows if "depth error" in r[0].lower() and "max" in r[0].lower())
            assert depth_row[-1] == "FAIL"
            assert "FAIL" in str(app.query_one("#report-headline").content)
            headline = str(app.query_one("#report-headline").content)
            assert "configurations with true depth up to 3.0 m (the required working depth)" in headline
            # the finished PDF opens in the system viewer, or its path is shown
            reports.action_open_pdf()
            await pilot.pause()
            assert str(pdf) in notes(app)[-1]
    asyncio.run(main())


def test_reports_tab_refuses_an_incomplete_run_unless_allowed_and_then_says_incomplete(tmp_path):
    import threading

    from workbench.cli import main as cli_main
    from workbench.sessions.run import run_session

    sim = tmp_path / "smoke"
    assert cli_main(["simulate", "session", "--preset", "smoke", "--out", str(sim), "--seed", "2"]) == 0
    toml = sim / "session.toml"
    toml.write_text(toml.read_text().replace('refine = "auto"', 'refine = "off"'))
    cancel = threading.Event()
    assert run_session(sim, workers=1, cancel=cancel, on_row=lambda row: cancel.set()).cancelled

    async def main():
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=(100, 40)) as pilot:
            await pilot.pause()
            await pilot.press("f4")
            reports = app.query_one("#reports-pane")
            reports.set_session(str(sim))
            reports.action_build()
            await finish(app, pilot, "report")
            assert reports.outcome is None
            assert any(m.startswith("INCOMPLETE") and "--allow-incomplete" in m for m in notes(app)), notes(app)
            assert not (sim / "report").exists()
            app.query_one("#report-allow-incomplete").value = True
            reports.action_build()
            await finish(app, pilot, "report")
            assert reports.outcome is not None, notes(app)
            assert reports.outcome[0].verdict == "INCOMPLETE"
            assert "INCOMPLETE" in str(app.query_one("#report-headline").content)
            assert (sim / "report" / "acceptance.pdf").read_bytes().startswith(b"%PDF")
    asyncio.run(main())

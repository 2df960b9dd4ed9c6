"""The TUI screens added so the whole job can be done in it: a bug in a core call
keeps the app up; camera from values; single-image detect with its overlay;
capture from a video file; ground-truth entry and editing; the marker-size
study; opening a finished PDF; and every form's button visible at 80 x 24."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.camera import load_camera, paper_camera, save_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.cli import main
from workbench.sessions.truth import load_ground_truth
from workbench.tui import adapters
from workbench.tui.app import TABS
from workbench.tui.widgets import open_in_viewer


from test_tui import notifications as notes
from test_tui import run_app


async def finish(app, pilot, group: str) -> None:
    workers = [w for w in app.workers if w.group == group]
    if workers:
        await app.workers.wait_for_complete(workers)
    await pilot.pause()


def test_a_bug_in_a_core_call_is_shown_and_the_app_stays_up(tmp_path, monkeypatch):
    """An adapter raising RuntimeError: a notification naming it, the traceback in the log."""
    def broken(*args, **kwargs):
        raise RuntimeError("fit exploded")
    monkeypatch.setattr(adapters, "fit_marker", broken)

    async def script(app, pilot):
        await pilot.press("ctrl+f")
        await pilot.pause()
        assert app.is_running
        assert any("RuntimeError: fit exploded" in m and "a bug" in m for m in notes(app))
        assert "Traceback" in "\n".join(str(line) for line in app.query_one("#log").lines)
        await pilot.press("f2")  # still answering keys
        assert app.query_one("#tabs").active == "calibration"
    run_app(tmp_path, script)


def test_camera_from_values_writes_the_cli_camera_file(tmp_path):
    async def script(app, pilot):
        await pilot.press("f2")
        values = {"fx": "3172.2", "fy": "3144.8", "cx": "591.0959", "cy": "486.6238", "k1": "0.0353",
                  "width": "1280", "height": "960"}
        for key, text in values.items():
            app.query_one(f"#cv-{key}").value = text
        app.query_one("#cv-one-based").value = True
        app.query_one("#cv-out").value = str(tmp_path / "cam.yaml")
        app.query_one("#calibration-pane").save_from_values()
        await pilot.pause()
        cam = load_camera(tmp_path / "cam.yaml")
        assert (cam.width, cam.height) == (1280, 960)
        assert cam.fx == pytest.approx(3172.2) and cam.cx == pytest.approx(590.0959)  # one-based: -1 px
        app.query_one("#cv-fx").value = "abc"
        app.query_one("#calibration-pane").save_from_values()
        await pilot.pause()
        assert "--fx must be a number in px (got 'abc')" in notes(app)
    run_app(tmp_path, script)


@pytest.fixture
def frame(tmp_path):
    """A rendered 2 m frame of a 4 x 4 marker (the paper's camera) and its files."""
    marker, camera, image = tmp_path / "m.json", tmp_path / "cam.yaml", tmp_path / "frame.png"
    save_layout(create_layout(4, 4, 45.6), marker)
    save_camera(paper_camera(), camera)
    assert main(["simulate", "frame", "--marker", str(marker), "--depth-mm", "2000", "--pitch-deg", "20",
                 "--out", str(image)]) == 0
    return marker, camera, image


def test_detect_one_image_shows_points_ids_pose_and_the_overlay(tmp_path, frame):
    marker, camera, image = frame
    truth = json.loads(image.with_suffix(".json").read_text()) if image.with_suffix(".json").exists() else None

    async def script(app, pilot):
        await pilot.press("f6")
        app.query_one("#det-image").value = str(image)
        app.query_one("#det-marker").value = str(marker)
        app.query_one("#det-camera").value = str(camera)
        await pilot.press("ctrl+r")
        await finish(app, pilot, "detect")
        text = str(app.query_one("#det-result").content)
        assert "25 saddle points of 25" in text and "IDs decoded" in text, text
        depth = float(text.split("depth ")[1].split(" ")[0])
        assert depth == pytest.approx(2000, abs=20)
        if truth is not None:
            assert "pitch" in text
        styles = {str(span.style) for span in app.query_one("#det-preview").content.spans}
        assert any("rgb(255,26,26)" in s for s in styles), list(styles)[:5]  # the points, in red
        app.query_one("#det-marker").value = str(tmp_path / "missing.json")
        await pilot.press("ctrl+r")
        await finish(app, pilot, "detect")
        assert any("missing.json" in m for m in notes(app))
    run_app(tmp_path, script, size=(100, 40))


def _smoke_session(tmp_path) -> Path:
    sim = tmp_path / "sim"
    assert main(["simulate", "session", "--preset", "smoke", "--frames-per-config", "1", "--out", str(sim)]) == 0
    return sim


def test_ground_truth_is_loaded_edited_checked_and_saved(tmp_path):
    sim = _smoke_session(tmp_path)
    before = (sim / "ground_truth.csv").read_text()

    async def script(app, pilot):
        await pilot.press("f5")
        pane = app.query_one("#capture-pane")
        pane.set_session(str(sim))
        await pilot.pause()
        table = app.query_one("#gt-table")
        assert table.row_count == 3
        first = pane.truth_rows[0]
        # a frame the session does not have: the core's message, nothing written
        for fid, text in (("gt-config", first["config"]), ("gt-frames", "0;99"), ("gt-depth", "2345"),
                          ("gt-pitch", first["true_pitch_deg"])):
            app.query_one(f"#{fid}").value = text
        pane.put_row()
        pane.action_save()
        await pilot.pause()
        await pilot.press("y")
        await pilot.pause()
        assert any("frame 99 does not exist" in m for m in notes(app)), notes(app)
        assert (sim / "ground_truth.csv").read_text() == before
        # the right frame: saved after the overwrite question, read back by the session's reader
        app.query_one("#gt-frames").value = first["frames"]
        pane.put_row()
        assert table.row_count == 3  # the same configuration, updated
        pane.action_save()
        await pilot.pause()
        assert type(app.screen).__name__ == "ConfirmScreen"
        await pilot.press("y")
        await pilot.pause()
        truth = load_ground_truth(sim / "ground_truth.csv", [f"{i:05d}.png" for i in range(3)])
        depths = {t.config: t.true_depth_mm for t in truth.values()}
        assert depths[first["config"]] == 2345.0 and len(depths) == 3
    run_app(tmp_path, script)


def test_capture_from_a_video_file_into_a_session(tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(6):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    out = tmp_path / "cap"

    async def script(app, pilot):
        await pilot.press("f5")
        app.query_one("#cap-session").value = str(out)
        app.query_one("#cap-source").value = str(video)
        app.query_one("#cap-every").value = "2"
        await pilot.press("ctrl+r")
        await finish(app, pilot, "capture")
        assert "3 frames" in str(app.query_one("#cap-status").content), notes(app)
        assert app.query_one("#report-session").value == str(out)  # the new session is picked
        app.query_one("#cap-session").value = str(tmp_path / "cap2")
        app.query_one("#cap-source").value = str(tmp_path / "none.avi")
        await pilot.press("ctrl+r")
        await finish(app, pilot, "capture")
        assert any("none.avi" in m for m in notes(app))
    run_app(tmp_path, script)
    assert sorted(p.name for p in (out / "frames").glob("*.png")) == ["00000.png", "00001.png", "00002.png"]


def test_marker_size_study_runs_and_recommends(tmp_path):
    async def script(app, pilot):
        await pilot.press("f7")
        app.query_one("#st-sizes").value = "228"
        app.query_one("#st-grids").value = "3x3"
        app.query_one("#st-refs").value = False
        app.query_one("#st-out").value = str(tmp_path / "study")
        await pilot.press("ctrl+r")
        await finish(app, pilot, "study")
        assert app.query_one("#st-table").row_count == 1, notes(app)
        assert "recommended" in str(app.query_one("#st-recommendation").content)
        assert (tmp_path / "study" / "marker-size.pdf").is_file()
        assert not app.query_one("#st-open").disabled
    run_app(tmp_path, script)


def test_open_in_viewer_opens_or_names_the_file(tmp_path):
    pdf = tmp_path / "r.pdf"
    assert "does not exist" in open_in_viewer(pdf)
    pdf.write_bytes(b"%PDF-1.4\n")
    assert open_in_viewer(pdf, command=[]) == f"no PDF viewer here (xdg-open/open not found); the file is {pdf}"
    assert open_in_viewer(pdf, command=["true"]) == f"opened {pdf} with true"


def test_max_depth_wording():
    from workbench.analysis.advice import max_depth_words
    assert max_depth_words(8000.0, True, "every configuration passed", float("nan")) == \
        "at least 8.0 m (the deepest configuration tested)"
    assert max_depth_words(6500.0, False, "detection rate 40% < 80%", 7000.0) == \
        "6.5 m; the next configuration (7.0 m) failed: detection rate 40% < 80%"
    assert max_depth_words(float("nan"), False, "no frame", 2000.0) == "none: no frame"


def test_at_80x24_every_button_and_message_can_be_scrolled_into_view(tmp_path):
    async def script(app, pilot):
        from textual.widgets import Button, Label
        for tab_id, _, _, key in TABS:
            await pilot.press(key)
            await pilot.pause()
            pane = app.query_one(f"#{tab_id}-pane")
            labels = [w for w in pane.query(Label) if str(w.content)]  # an empty message has no size
            for widget in [*pane.query(Button), *labels]:
                widget.scroll_visible(animate=False, immediate=True)
                await pilot.pause()
                region = widget.region
                assert region.width > 0 and region.height > 0, (tab_id, widget.id)
                assert region.right <= 80 and region.bottom <= 24, (tab_id, widget.id, region)
        # the overwrite question with long paths fits the screen
        app.confirm_overwrite([__file__, __file__, __file__], lambda force: None)
        await pilot.pause()
        dialog = app.screen.query_one("#confirm-dialog")
        assert dialog.region.right <= 80 and dialog.region.bottom <= 24
        assert app.screen.query_one("#confirm-yes").region.bottom <= 24
    run_app(tmp_path, script)


def test_the_folder_picker_goes_above_its_start_folder(tmp_path):
    start = tmp_path / "job"
    start.mkdir()

    async def script(app, pilot):
        await pilot.press("f2")
        tree = app.query_one("#calib-tree")
        assert Path(tree.path) == start
        app.query_one("#calibration-pane")._tree_up()
        await pilot.pause()
        assert Path(tree.path) == tmp_path
    run_app(start, script)


def test_idle_progress_bars_have_a_total_so_they_do_not_animate(tmp_path):
    async def script(app, pilot):
        from textual.widgets import ProgressBar
        bars = list(app.query(ProgressBar))
        assert len(bars) >= 6 and all(bar.total is not None for bar in bars)
    run_app(tmp_path, script)


def test_the_fit_table_fits_100_columns(tmp_path):
    async def script(app, pilot):
        await pilot.press("ctrl+f")
        await pilot.pause()
        table = app.query_one("#fit-table")
        assert table.row_count == 5
        assert table.virtual_size.width <= 100 and table.region.right <= 100
        assert app.query_one("#rows").value == "4"  # the recommended 4 x 4 (its cut plate fits) is in the form
    run_app(tmp_path, script, size=(100, 40))


def test_tab_from_the_tab_bar_goes_to_the_first_field_so_typing_q_does_not_quit(tmp_path):
    async def script(app, pilot):
        from textual.widgets import Input
        for tab_id, _, _, key in TABS:
            await pilot.press(key, "tab")
            await pilot.pause()
            assert isinstance(app.focused, Input), (tab_id, app.focused)
        await pilot.press("f4", "tab", *"/tmp/qq")
        await pilot.pause()
        assert app.is_running and app.query_one("#report-session").value == "/tmp/qq"
    run_app(tmp_path, script)

"""Calibration tab: a small rendered chessboard set, Run, RMS and per-view table, Save, Report."""

from __future__ import annotations

import asyncio

import cv2
import numpy as np
import pytest

from workbench.camera import load_camera
from workbench.tui.app import WorkbenchApp

W, H, F = 640, 480, 700.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]])
COLS, ROWS, SQUARE_MM, PX_PER_MM, MARGIN_MM = 9, 6, 20.0, 3.0, 20.0


def chessboard_image() -> np.ndarray:
    """(COLS+1) x (ROWS+1) squares with a white margin; pixel (u, v) <-> mm (u/ppm - margin, v/ppm - margin)."""
    side = int(SQUARE_MM * PX_PER_MM)
    m = int(MARGIN_MM * PX_PER_MM)
    board = np.full(((ROWS + 1) * side + 2 * m, (COLS + 1) * side + 2 * m), 255, np.uint8)
    for r in range(ROWS + 1):
        for c in range(COLS + 1):
            if (r + c) % 2 == 0:
                board[m + r * side:m + (r + 1) * side, m + c * side:m + (c + 1) * side] = 0
    return cv2.GaussianBlur(board, (0, 0), 0.7)


def render_views(folder, n=7) -> None:
    """Views of the board under known poses through K (no distortion), bilinear warps."""
    board = chessboard_image()
    to_mm = np.array([[1 / PX_PER_MM, 0, -MARGIN_MM], [0, 1 / PX_PER_MM, -MARGIN_MM], [0, 0, 1]])
    centre = np.array([(COLS + 1) * SQUARE_MM / 2, (ROWS + 1) * SQUARE_MM / 2, 0])
    for i in range(n):
        a = np.radians([(-1) ** i * (12 + 3 * i), 15 * np.sin(i * 1.3), 8 * i])
        R, _ = cv2.Rodrigues(a)
        t = np.array([10 * np.cos(i), 8 * np.sin(i), 520 + 25 * i]) - R @ centre
        Hm = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ to_mm
        img = cv2.warpPerspective(board, Hm, (W, H), flags=cv2.INTER_LINEAR, borderValue=200)
        cv2.imwrite(str(folder / f"view{i:02d}.png"), img)


def test_calibration_tab_runs_and_shows_rms_then_saves_camera_and_report(tmp_path):
    images = tmp_path / "imgs"
    images.mkdir()
    render_views(images)

    async def main():
        app = WorkbenchApp(start_dir=tmp_path)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause()
            await pilot.press("f2")
            pane = app.query_one("#calibration-pane")
            # pick the image folder in the tree, keyboard only
            tree = app.query_one("#calib-tree")
            tree.focus()
            await pilot.pause(0.3)
            await pilot.press("down", "enter")
            await pilot.pause()
            assert app.query_one("#calib-folder").value == str(images)
            app.query_one("#calib-target").value = "chessboard:9x5:20"  # wrong size: still parses
            app.query_one("#calib-target").value = "chessboard:9x6"
            await pilot.pause()
            assert "chessboard" in str(app.query_one("#calib-status").content).lower()
            assert app.query_one("#calib-status").has_class("error")
            app.query_one("#calib-target").value = f"chessboard:{COLS}x{ROWS}:{SQUARE_MM:g}"
            app.query_one("#opt-zero_tangent").value = True
            await pilot.pause()
            assert str(app.query_one("#calib-status").content) == "7 images"
            await pilot.press("ctrl+r")
            workers = [w for w in app.workers if w.group == "calibrate"]
            await app.workers.wait_for_complete(workers)
            await pilot.pause()
            result = pane.result
            assert result is not None, [n.message for n in app._notifications]
            assert result.camera.fx == pytest.approx(F, rel=0.005)
            assert result.camera.cx == pytest.approx((W - 1) / 2, abs=3)
            summary = str(app.query_one("#calib-summary").content)
            assert f"RMS {result.fit.rms_px:.4f} px from 7 views" in summary
            assert result.covariance_scale_text() in summary  # the sigmas' scale, as the CLI says it
            assert result.fit.rms_px < 0.2
            views = app.query_one("#calib-views")
            assert views.row_count == 7
            shown = sorted(float(views.get_row_at(i)[1]) for i in range(7))
            np.testing.assert_allclose(shown, sorted(result.fit.per_view_rms_px), rtol=1e-3)
            # sort by RMS (click the header twice: descending) and see the worst view first
            views.sort_by(1, reverse=True)
            assert float(views.get_row_at(0)[1]) == pytest.approx(max(result.fit.per_view_rms_px), rel=1e-3)
            params = app.query_one("#calib-params")
            fx_row = next(params.get_row_at(i) for i in range(params.row_count) if params.get_row_at(i)[0] == "fx")
            assert float(fx_row[1]) == pytest.approx(result.camera.fx, rel=1e-3) and float(fx_row[2]) > 0
            # Save camera file, then the report
            out = tmp_path / "cam.yaml"
            app.query_one("#calib-out").value = str(out)
            pane.action_save()
            await pilot.pause()
            assert load_camera(out).fx == pytest.approx(result.camera.fx, rel=1e-9)
            report = tmp_path / "calib.pdf"
            app.query_one("#calib-report").value = str(report)
            pane.action_report()
            await app.workers.wait_for_complete([w for w in app.workers if w.group == "calib-report"])
            await pilot.pause()
            assert report.read_bytes().startswith(b"%PDF")
            # saving again asks first; "n" keeps the file
            before = out.stat().st_mtime_ns
            pane.action_save()
            await pilot.pause()
            await pilot.press("n")
            await pilot.pause()
            assert out.stat().st_mtime_ns == before
    asyncio.run(main())

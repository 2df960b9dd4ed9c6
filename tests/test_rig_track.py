"""Rig video sessions tracked frame to frame, per marker (caltag.track.MarkerTracker): a real rendered
video of the excavator twin (consecutive frames of a 20-s working cycle at 30 frames/s) with the boom
marker covered by clutter in two frames mid-video, run tracked and with --no-track. Tracking gives the
same joint angles as detection, the rows say which markers were tracked, the covered marker is
reported missing (its joint a gap), not tracked onto the clutter, and found again after; the tracking
choice is part of the set-up fingerprint."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pandas as pd
import pytest

from workbench.sessions.rig_run import read_results, run_rig_session

N_FRAMES = 7
COVERED = (3, 4)  # frames where the boom marker is covered by clutter


def _cover_boom(folder):
    """Paint random grey blocks (clutter) over the boom marker, 1 square around it, in COVERED."""
    from workbench.caltag.multi import detect_markers
    from workbench.rig.frame import rig_detect_options
    from workbench.sessions.rig_run import load_rig_session
    from workbench.simulate.video import write_video

    session = load_rig_session(folder)
    boom = session.rig.marker("boom").layout
    rng = np.random.default_rng(7)
    frames = []
    for i, image in session.frames.iter_frames(range(len(session.frames))):
        image = image.copy()
        if i in COVERED:
            det = detect_markers(image, [boom], rig_detect_options(image.shape))[0]
            assert det.ok, "the boom marker must be in view to be covered"
            hull = cv2.convexHull(det.image_px.astype(np.float32))
            centre = hull.reshape(-1, 2).mean(axis=0)
            hull = (centre + 1.6 * (hull.reshape(-1, 2) - centre)).astype(np.int32)  # ~1 square beyond the grid
            mask = np.zeros(image.shape, np.uint8)
            cv2.fillConvexPoly(mask, hull, 255)
            clutter = np.empty_like(image)
            for _ in range(400):
                x, y = rng.integers(0, image.shape[1] - 40), rng.integers(0, image.shape[0] - 40)
                w, h = rng.integers(3, 30, 2)
                clutter[y:y + h, x:x + w] = rng.integers(20, 235)
            x0, y0, w, h = cv2.boundingRect(hull)
            blocks = rng.integers(20, 235, (h // 5 + 2, w // 5 + 2)).astype(np.uint8)
            clutter[y0:y0 + h, x0:x0 + w] = cv2.resize(blocks, None, fx=5, fy=5,
                                                      interpolation=cv2.INTER_NEAREST)[:h, :w]
            image[mask > 0] = clutter[mask > 0]
        frames.append(image)
    write_video(frames, folder / "frames.avi", 30.0, force=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The video session run tracked (2 workers) and untracked: (tracked folder, its rows, untracked rows)."""
    from dataclasses import replace

    from workbench.simulate.presets import BENCHMARK_OPTIONS
    from workbench.simulate.rig_session import rig_preset, simulate_rig_session

    root = tmp_path_factory.mktemp("rig-track")
    spec = replace(rig_preset(frames=N_FRAMES), options=BENCHMARK_OPTIONS.with_(supersample=2), video=True,
                   cycle_frames=600)
    tracked = simulate_rig_session(spec, root / "tracked", seed=3, workers=2)
    _cover_boom(tracked)
    untracked = root / "untracked"
    shutil.copytree(tracked, untracked)
    assert run_rig_session(tracked, workers=2).n_new == N_FRAMES
    assert run_rig_session(untracked, workers=1, track=False).n_new == N_FRAMES
    rig = __import__("workbench.sessions.rig_run", fromlist=["load_rig_session"]).load_rig_session(tracked).rig
    return tracked, read_results(tracked / "results.csv", rig), read_results(untracked / "results.csv", rig)


def test_a_video_session_is_a_video_of_consecutive_frames(runs):
    folder, t, _ = runs
    assert (folder / "frames.avi").is_file() and not (folder / "frames").exists()
    # 1/30 s apart on a 20-s cycle: the boom turns well under a degree per frame
    assert np.nanmax(np.abs(np.diff(t["true_boom_deg"]))) < 1.0


def test_tracked_joint_angles_equal_the_detected_ones(runs):
    _, t, u = runs
    for j in ("boom", "stick", "bucket"):
        a, b = t[f"{j}_deg"].to_numpy(float), u[f"{j}_deg"].to_numpy(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), j  # the same gaps
        both = ~np.isnan(a)
        assert both.sum() >= 2, j  # the stick: hidden in frames 0-2, its parent the boom covered in 3-4
        sigma = t[f"sigma_{j}_deg"].to_numpy(float)[both]
        # the same points to ~1e-4 px: angles equal to a thousandth of their sigma
        assert np.max(np.abs(a[both] - b[both]) / sigma) < 1e-3, j
        assert t[f"err_{j}_deg"].mean() <= u[f"err_{j}_deg"].mean() + 1e-4, j
    assert np.nanmax(np.abs(t["err_tip_mm"] - u["err_tip_mm"])) < 0.05


def test_rows_say_which_markers_were_tracked(runs):
    folder, t, u = runs
    boom = t["boom_tracked"].tolist()
    # detected in the first frames (the first prediction has no motion yet: the boom moves more than
    # the 1/4 square the saddle test allows), then followed
    assert boom[0] == 0 and boom[2] == 1
    for m in ("cab", "boom", "stick", "bucket"):
        assert u[f"{m}_tracked"].sum() == 0  # --no-track: every marker detected
        assert set(t.loc[t[f"{m}_tracked"] == 1, f"{m}_ok"]) <= {1}  # only a marker seen is tracked
    assert t["cab_tracked"].iloc[1:].all()  # the cab marker never hidden: tracked from frame 1 on
    import json
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["markers"]["boom"]["n_tracked"] == sum(boom)
    assert summary["fingerprints"]["setup"]["track"] is True


def test_a_covered_marker_is_missing_not_tracked_onto_clutter(runs):
    _, t, u = runs
    for f in COVERED:
        assert t["boom_ok"].iloc[f] == 0 and t["boom_tracked"].iloc[f] == 0 and t["boom_n_points"].iloc[f] == 0
        assert np.isnan(t["boom_deg"].iloc[f]) and "boom" in t["gap_boom"].iloc[f]  # a gap with its reason
        assert u["boom_ok"].iloc[f] == 0
    after = COVERED[-1] + 1
    assert t["boom_ok"].iloc[after] == 1 and t["boom_tracked"].iloc[after] == 0  # searched again and found


def test_the_tracking_choice_is_in_the_set_up_fingerprint(runs, tmp_path):
    import threading

    folder, t, _ = runs
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    stop = threading.Event()
    stop.set()  # the first frame is enough: whether the tracked rows were kept is decided before it
    res = run_rig_session(copy, workers=1, track=False, cancel=stop)
    assert res.resume.n_changed_setup == N_FRAMES  # tracked rows are not kept as if computed untracked
    assert res.resume.changed_setup == ["tracking (run --no-track)"]
    again = pd.read_csv(copy / "results.csv", skiprows=1)
    assert len(again) == res.n_done < N_FRAMES and again["boom_tracked"].sum() == 0
    assert (again["setup_sha256"] != t["setup_sha256"].iloc[0]).all()


def test_a_results_file_of_other_columns_is_run_again_not_refused(runs, tmp_path):
    """A results.csv written before the <marker>_tracked columns: every frame is run again, and the
    resume line says why (it was refused with 'rerun with --force')."""
    import threading

    from workbench.sessions.rig_run import OTHER_COLUMNS

    folder, _, _ = runs
    copy = tmp_path / "old"
    shutil.copytree(folder, copy)
    lines = (copy / "results.csv").read_text().splitlines(keepends=True)
    old = pd.read_csv(copy / "results.csv", skiprows=1)
    old = old[[c for c in old.columns if not c.endswith("_tracked")]]
    (copy / "results.csv").write_text(lines[0] + old.to_csv(index=False))
    stop = threading.Event()
    stop.set()
    res = run_rig_session(copy, workers=1, cancel=stop)
    assert res.resume.n_changed_setup == N_FRAMES and res.resume.changed_setup == [OTHER_COLUMNS]
    assert "boom_tracked" in pd.read_csv(copy / "results.csv", skiprows=1).columns


def test_a_results_csv_that_is_not_a_rig_results_file_is_kept(runs, tmp_path):
    """Rows of other columns are run again (above), but a results.csv that no rig run wrote - a
    user's own table - must not be replaced without --force."""
    from workbench.errors import UserError

    folder, _, _ = runs
    copy = tmp_path / "own"
    shutil.copytree(folder, copy)
    own = "frame,my_note\n0,boom looked loose\n"
    (copy / "results.csv").write_text(own)
    with pytest.raises(UserError, match="not a workbench rig results file.*--force"):
        run_rig_session(copy, workers=1)
    assert (copy / "results.csv").read_text() == own


def test_the_report_of_a_tracked_run_is_not_called_stale(runs, tmp_path):
    """`workbench report` compares the set-up with the one the run used, tracking included: a
    tracked video session's report was refused as stale right after its run (the set-up was
    fingerprinted untracked), and a rerun could not help (every row is kept)."""
    from workbench.errors import UserError
    from workbench.reports.rig import write_rig_report

    folder, _, _ = runs
    copy = tmp_path / "report"
    shutil.copytree(folder, copy)
    summary, files = write_rig_report(copy)
    assert summary["fingerprints"]["setup"]["track"] is True and files.pdf.is_file()
    (copy / "camera.yaml").write_text((copy / "camera.yaml").read_text() + "\n# edited\n")
    with pytest.raises(UserError, match="stale"):
        write_rig_report(copy, force=True)


def test_a_video_spec_of_two_stations_is_refused_before_anything_is_deleted(tmp_path):
    """A rig video has one camera position: the refusal comes before the forced overwrite of an
    existing session (it came after its frames had been deleted)."""
    from dataclasses import replace

    from workbench.errors import UserError
    from workbench.simulate.rig_session import rig_preset, simulate_rig_session

    old = tmp_path / "frames" / "00000_d08.png"
    old.parent.mkdir()
    old.write_bytes(b"an earlier session's frame")
    (tmp_path / "session.toml").write_text("# an earlier session\n")
    spec = replace(rig_preset(frames=2), stations={"d08": 8000.0, "d11": 11000.0}, video=True)
    with pytest.raises(UserError, match="one station"):
        simulate_rig_session(spec, tmp_path, force=True, workers=1)
    assert old.read_bytes() == b"an earlier session's frame"


def test_the_run_command_with_no_track_detects_every_frame(runs, tmp_path, capsys):
    """`workbench run --no-track` on a tracked rig video session (the CLI's pass-through, review6):
    every frame re-run with the reason, no marker tracked, the rows of the untracked run."""
    from workbench.cli import main

    folder, _, untracked = runs
    copy = tmp_path / "cli"
    shutil.copytree(folder, copy)
    assert main(["run", str(copy), "--no-track", "--workers", "1"]) == 0
    assert "tracking (run --no-track) changed" in capsys.readouterr().err
    rows = pd.read_csv(copy / "results.csv", skiprows=1)
    assert len(rows) == N_FRAMES and not rows.filter(like="_tracked").to_numpy().any()
    angles = [c for c in rows.columns if c.endswith("_deg") and not c.startswith(("sigma_", "true_", "err_"))]
    assert np.allclose(rows[angles].to_numpy(float), untracked[angles].to_numpy(float), atol=1e-9, equal_nan=True)

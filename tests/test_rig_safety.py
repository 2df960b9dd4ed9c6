"""Rig sessions run on the one-marker run's machinery (issues 10, 12, 13): one worker pool, appended
checkpoints, SIGTERM like Ctrl-C. A real `workbench run` process on a small simulated rig session is
stopped with SIGTERM mid-run: the frames done are in results.csv, no worker is left behind, and the
rerun resumes from those rows to files equal, row for row, to an uninterrupted run's."""

from __future__ import annotations

import json
import shutil
import signal
import time
from pathlib import Path

import pandas as pd
import pytest
from test_session_safety import _alive, _start_run, _wait_for_workers

from workbench.sessions.fingerprint import sha_file
from workbench.sessions.rig_run import run_rig_session

N_FRAMES = 8


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """8 frames of the excavator twin (as tests/test_rig_cli.py builds it), never run."""
    from dataclasses import replace

    from workbench.simulate.presets import SMOKE_OPTIONS
    from workbench.simulate.rig_session import rig_preset, simulate_rig_session

    folder = tmp_path_factory.mktemp("rig-safety") / "twin"
    return simulate_rig_session(replace(rig_preset(frames=N_FRAMES), options=SMOKE_OPTIONS), folder, seed=3,
                                workers=2)


@pytest.fixture(scope="module")
def reference(pristine, tmp_path_factory):
    """The uninterrupted run's results.csv and points.csv texts."""
    folder = tmp_path_factory.mktemp("rig-ref") / "twin"
    shutil.copytree(pristine, folder)
    assert run_rig_session(folder, workers=2).n_new == N_FRAMES
    return folder, (folder / "results.csv").read_text(), (folder / "points.csv").read_text()


def _rows(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "results.csv", skiprows=1)


def _sigterm_after(folder: Path, delay_s: float) -> tuple[int, str, list[int]]:
    """Start `workbench run`, SIGTERM it ``delay_s`` after its 2 workers appear; (exit code, stderr, workers)."""
    proc = _start_run(folder)
    kids = _wait_for_workers(proc)
    assert kids, proc.communicate()
    time.sleep(delay_s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, kids


def test_sigterm_keeps_the_frames_done_and_the_rerun_resumes_to_the_same_rows(pristine, reference, tmp_path):
    # The delay after the workers start adapts to the machine's speed: doubled when the signal came
    # before any frame was kept, halved when the run had finished (fixed delays of 0.3-1.2 s all
    # missed the run at load 11). Every attempt, mid-run or not, must end cleanly and resume.
    interrupted, delay_s = 0, 0.3
    for k in range(8):
        folder = tmp_path / f"run{k}"
        shutil.copytree(pristine, folder)
        code, err, kids = _sigterm_after(folder, delay_s)
        end = time.monotonic() + 10
        while time.monotonic() < end and any(_alive(p) for p in kids):
            time.sleep(0.05)
        assert not any(_alive(p) for p in kids), "orphaned workers"
        assert "Traceback" not in err, err
        # 130: interrupted inside the run; 0: it had finished; -15: the signal came before the handler
        assert code in (0, 130, -signal.SIGTERM), err
        n_kept = len(_rows(folder)) if (folder / "results.csv").is_file() else 0
        if code == 130 and 0 < n_kept < N_FRAMES:
            interrupted += 1
            assert "interrupted" in err
            summary = json.loads((folder / "summary.json").read_text())  # the record says it is partial
            assert summary["complete"] is False and summary["n_processed"] == n_kept
            assert summary["fingerprints"]["results_sha256"] == sha_file(folder / "results.csv")
            assert list(_rows(folder)["frame"]) == sorted(_rows(folder)["frame"])
        res = run_rig_session(folder, workers=2)
        assert res.n_new == N_FRAMES - n_kept and res.n_done == N_FRAMES  # resumed from the rows kept
        assert (folder / "results.csv").read_text() == reference[1], f"after SIGTERM at {delay_s} s"
        assert (folder / "points.csv").read_text() == reference[2]
        assert json.loads((folder / "summary.json").read_text())["complete"] is True
        if interrupted >= 2:
            break
        delay_s = delay_s * 2 if n_kept == 0 else delay_s / 2 if n_kept == N_FRAMES else delay_s
    assert interrupted, "no SIGTERM landed mid-run"


@pytest.fixture
def done(reference, tmp_path):
    dst = tmp_path / "done"
    shutil.copytree(reference[0], dst)
    return dst


def test_a_results_line_cut_short_by_a_kill_is_run_again(done, reference):
    path = done / "results.csv"
    text = path.read_text()
    path.write_text(text[: len(text) - 100])  # as a kill -9 mid-append leaves it
    res = run_rig_session(done, workers=1)
    assert res.n_new == 1 and path.read_text() == reference[1]


def test_points_csv_cut_short_reruns_the_frame_that_lost_points(done, reference):
    pts = done / "points.csv"
    text = pts.read_text()
    pts.write_text(text[: len(text) - 300])  # the last frame loses points, its last line cut short
    res = run_rig_session(done, workers=1)
    assert res.n_new == 1
    assert (done / "results.csv").read_text() == reference[1] and pts.read_text() == reference[2]


def test_checkpoints_append_instead_of_rewriting(pristine, tmp_path, monkeypatch):
    """Issue 12: both CSVs are written atomically twice per run (start and end), not after every chunk."""
    import workbench.fileio as fileio
    import workbench.sessions.rig_run as rig_run
    import workbench.sessions.run as run

    folder = tmp_path / "s"
    shutil.copytree(pristine, folder)
    written: list[str] = []
    real = fileio.write_text_atomic

    def counting(path, *args, **kw):
        written.append(Path(path).name)
        return real(path, *args, **kw)

    for module in (rig_run, run):
        monkeypatch.setattr(module, "write_text_atomic", counting)
    run_rig_session(folder, workers=1)
    assert sorted(written) == ["points.csv", "points.csv", "results.csv", "results.csv", "summary.json"]


def _rows_on_disk(folder: Path) -> int:
    """Data rows results.csv holds right now (header comment and column line left out)."""
    return max(len((folder / "results.csv").read_text().splitlines()) - 2, 0)


def test_checkpoint_every_n_frames_reaches_the_disk(pristine, tmp_path):
    """`checkpoint_every` as in the one-marker run: every finished frame is on disk by then, whatever
    the time interval; without it (and a long interval) the rows wait in the buffer."""
    for every, expected in ((2, [1, 2, 3]), (None, [0, 0, 0])):
        folder = tmp_path / f"every-{every}"
        shutil.copytree(pristine, folder)
        seen: list[int] = []
        cancel = __import__("threading").Event()

        def on_row(_row, folder=folder, seen=seen, cancel=cancel):
            seen.append(_rows_on_disk(folder))
            if len(seen) == 3:
                cancel.set()

        res = run_rig_session(folder, workers=1, on_row=on_row, cancel=cancel, checkpoint_every=every,
                              checkpoint_s=1e9)
        assert res.cancelled and res.n_done == 3 and seen == expected
        assert json.loads((folder / "summary.json").read_text())["complete"] is False


def test_a_resume_says_why_it_runs_frames_again(done, capsys):
    from workbench.cli import main

    with open(done / "rig.toml", "a") as fh:  # the rig file changed: every frame depends on it
        fh.write("# edited\n")
    res = run_rig_session(done, workers=1)
    assert res.n_new == N_FRAMES
    assert res.resume.lines() == [f"the rig file changed since the last run: re-running {N_FRAMES} frame(s)"]
    frame = sorted((done / "frames").glob("*.png"))[2]
    frame.write_bytes((done / "frames" / sorted(p.name for p in (done / "frames").glob("*.png"))[3]).read_bytes())
    path = done / "results.csv"
    text = path.read_text()
    path.write_text(text[: len(text) - 100])  # and the last row cut short by a kill
    assert main(["run", str(done), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "workbench: 1 frame(s) changed since the last run: re-running them" in err
    assert "workbench: 1 damaged checkpoint row(s) in results.csv/points.csv: re-running them" in err
    camera = done / "camera.yaml"
    camera.write_text(camera.read_text().replace("2400.", "2401.", 1))
    res = run_rig_session(done, workers=1)
    assert res.resume.changed_setup == ["the camera file"] and res.resume.n_changed_setup == N_FRAMES


def test_a_cancelled_run_is_reported_incomplete_never_pass(pristine, tmp_path, capsys):
    """A run stopped after 3 of 8 frames meets loose thresholds on those frames; its report (PDF
    banner, CLI line) says INCOMPLETE, not PASS - the rest of the session was never looked at."""
    import threading

    from workbench.cli import main
    from workbench.reports.rig import rig_verdict

    folder = tmp_path / "s"
    shutil.copytree(pristine, folder)
    toml = folder / "session.toml"
    text = toml.read_text()
    start = text.index("[acceptance]")
    end = text.find("\n[", start + 1)
    toml.write_text(text[:start] + "[acceptance]\njoint_deg = 90.0\ntip_mm = 100000.0\n"
                    + (text[end + 1:] if end >= 0 else ""))
    cancel = threading.Event()
    seen: list[int] = []

    def on_row(_row):
        seen.append(1)
        if len(seen) == 3:
            cancel.set()

    res = run_rig_session(folder, workers=1, on_row=on_row, cancel=cancel)
    summary = json.loads((folder / "summary.json").read_text())
    assert res.cancelled and summary["complete"] is False
    assert summary["acceptance"]["passed"] is True  # the frames run are within the loose limits ...
    assert rig_verdict(summary) == "INCOMPLETE"  # ... but the session is not judged on them
    assert main(["report", str(folder)]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith(": INCOMPLETE") and "PASS" not in out
    assert main(["run", str(folder), "--workers", "1"]) == 0  # the rest of the frames
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["complete"] is True and rig_verdict(summary) == "PASS"

"""Issue 10: never a stale or partial result presented as final, and no traceback on hostile
session input. Each test is the exact case of the issue; the fault-injection test interrupts
real `workbench run` processes (kill -9, SIGINT, SIGTERM, a second run, a full disk)."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.analysis import analyse_session, report_staleness, run_status
from workbench.cli import main
from workbench.errors import UserError
from workbench.sessions.config import load_session_config
from workbench.sessions.fingerprint import sha_file
from workbench.sessions.lock import LOCK_FILE, session_lock
from workbench.sessions.results import read_checkpoint_rows, read_results_csv
from workbench.sessions.run import run_session
from workbench.sessions.truth import load_ground_truth

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}


def set_refine_off(folder: Path) -> None:
    p = folder / "session.toml"
    p.write_text(p.read_text().replace('refine = "auto"', 'refine = "off"'))


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """The smoke preset with 4 frames per configuration (12 frames), refine off, never run."""
    out = tmp_path_factory.mktemp("safety") / "smoke"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--seed", "2",
                 "--frames-per-config", "4"]) == 0
    set_refine_off(out)
    return out


@pytest.fixture(scope="module")
def reference(pristine, tmp_path_factory):
    """The uninterrupted run's results.csv text (and the folder it was run in)."""
    folder = tmp_path_factory.mktemp("ref") / "smoke"
    shutil.copytree(pristine, folder)
    run_session(folder, workers=2)
    return folder, (folder / "results.csv").read_text()


@pytest.fixture
def fresh(pristine, tmp_path):
    dst = tmp_path / "s"
    shutil.copytree(pristine, dst)
    return dst


@pytest.fixture
def done(reference, tmp_path):
    """A copy of the finished reference session (results, points, summary)."""
    dst = tmp_path / "done"
    shutil.copytree(reference[0], dst)
    return dst


def one_error(stderr: str) -> bool:
    """Exactly one error line and no traceback (progress lines of a non-terminal may precede it)."""
    return (sum(line.startswith("workbench: error:") for line in stderr.splitlines()) == 1
            and "Traceback" not in stderr)


def cli(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *map(str, args)], capture_output=True, text=True,
                          env=ENV, timeout=300, **kw)


# ---- 1. fingerprints ----------------------------------------------------------------------
def test_changed_fx_reruns_every_frame_instead_of_keeping_old_numbers(done, reference):
    from workbench.camera import load_camera, save_camera

    cam = done / "camera.yaml"
    model = load_camera(cam)
    K = model.K.copy()
    K[0, 0] *= 1.03
    save_camera(model.with_(K=K), cam, force=True)  # the repro: fx changed
    with pytest.raises(UserError, match="INCOMPLETE.*camera file changed since the run"):
        analyse_session(done)  # the report refuses the old numbers
    res = run_session(done, workers=1)
    assert res.n_new == 12 and any("camera file changed" in line for line in res.resume.lines())
    df, ref = read_results_csv(done / "results.csv"), read_results_csv(reference[0] / "results.csv")
    assert (df["setup_sha256"] != ref["setup_sha256"]).all() and (df["depth_mm"] != ref["depth_mm"]).all()
    assert (df["err_depth_mm"] > ref["err_depth_mm"]).sum() >= 8  # the old numbers are not kept


def test_rows_of_an_older_results_model_are_rerun_not_kept(done, monkeypatch):
    """A workbench whose pose or sigma computation changed (fingerprint.RESULTS_MODEL) re-runs a
    finished session's rows instead of keeping the old version's numbers beside new ones."""
    from workbench.sessions import fingerprint

    assert run_session(done, workers=1).n_new == 0
    monkeypatch.setattr(fingerprint, "RESULTS_MODEL", "a later model")
    with pytest.raises(UserError, match="INCOMPLETE.*results model"):
        analyse_session(done)
    res = run_session(done, workers=1)
    assert res.n_new == 12 and any("results model" in line for line in res.resume.lines())


def test_a_changed_frame_is_rerun_alone(done, reference):
    frames = sorted((done / "frames").glob("*.png"))
    shutil.copy(frames[3], frames[2])  # same name, other content
    res = run_session(done, workers=1)
    assert res.n_new == 1 and res.resume.n_changed_frames == 1
    df = read_results_csv(done / "results.csv")
    assert df.loc[2, "frame_sha256"] == df.loc[3, "frame_sha256"] == sha_file(frames[3])


def test_capture_force_onto_new_frames_drops_the_old_results_and_marks_the_report_stale(done, tmp_path):
    import cv2

    assert main(["report", str(done)]) == 0
    report_json = done / "report" / "acceptance.json"
    assert report_staleness(report_json, done) == ""
    clip = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (1280, 960), isColor=False)
    for f in sorted((done / "frames").glob("*.png"))[::-1]:
        w.write(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    w.release()
    assert main(["capture", "--source", str(clip), "--out", str(done), "--force", "--count", "2"]) == 0
    assert not any((done / n).exists() for n in ("results.csv", "points.csv", "summary.json"))
    assert "no results.csv" in report_staleness(report_json, done)
    r = cli("report", done)
    assert r.returncode == 2 and "stale" in r.stderr or "results" in r.stderr


def test_simulate_force_with_another_seed_keeps_no_old_results(done, capsys):
    assert main(["report", str(done)]) == 0
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(done), "--seed", "5", "--force"]) == 0
    assert not (done / "results.csv").exists() and not (done / "summary.json").exists()
    assert report_staleness(done / "report" / "acceptance.json", done)
    capsys.readouterr()
    assert main(["report", str(done)]) == 2
    assert "run the session first" in capsys.readouterr().err


def test_summary_records_the_results_it_describes(done):
    summary = json.loads((done / "summary.json").read_text())
    assert summary["results_sha256"] == sha_file(done / "results.csv")
    assert summary["inputs"]["setup"]["camera_sha256"] == sha_file(done / "camera.yaml")
    assert summary["acceptance"]["overall"] == "PASS" and summary["acceptance"]["criteria"]
    (done / "results.csv").write_text((done / "results.csv").read_text() + "\n")  # edited afterwards
    status = run_status(done, read_results_csv(done / "results.csv"))
    assert not status.final and "does not describe this results.csv" in status.describe()


# ---- 2. INCOMPLETE ---------------------------------------------------------------------------
def _cancelled_after(folder: Path, n: int) -> None:
    import threading

    cancel = threading.Event()
    seen = []

    def on_row(row):
        seen.append(row)
        if len(seen) == n:
            cancel.set()

    assert run_session(folder, workers=1, cancel=cancel, on_row=on_row).cancelled


def test_report_on_an_incomplete_run_says_incomplete_and_lists_the_missing_configurations(fresh, capsys):
    import pypdfium2 as pdfium

    _cancelled_after(fresh, 3)
    assert main(["report", str(fresh)]) == 2
    err = capsys.readouterr().err.strip()
    assert one_error(err) and "INCOMPLETE" in err and "PASS" not in err
    assert "3 of 12 frames" in err and "near_p00, mid_p30, far_y10" in err and "--allow-incomplete" in err
    assert not (fresh / "report").exists()
    assert main(["report", str(fresh), "--allow-incomplete", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["overall"] == "INCOMPLETE" and out["run"]["missing_configs"] == ["near_p00", "mid_p30", "far_y10"]
    doc = pdfium.PdfDocument(str(fresh / "report" / "acceptance.pdf"))
    pages = [doc[i].get_textpage().get_text_range() for i in range(len(doc))]
    assert len(pages) >= 7 and all("INCOMPLETE" in p for p in pages)
    assert "Overall result:" in pages[0] and "PASS" not in pages[0].replace("\r\n", " ").split("Overall result:")[1][:40]
    run_session(fresh, workers=1)  # finish it: now a final verdict
    assert analyse_session(fresh).verdict == "PASS"


# ---- 3. the lock --------------------------------------------------------------------------------
def test_a_second_command_on_a_locked_session_exits_2_naming_the_holder(fresh, tmp_path):
    import cv2

    clip = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (64, 48), isColor=False)
    w.write(np.zeros((48, 64), np.uint8))
    w.release()
    # the holder keeps the lock until it is killed below (a 60 s sleep ran out in a loaded full run,
    # and `report` then found the lock free: "no results" instead of the holder's PID)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys; from workbench.sessions.lock import session_lock\n"
        f"with session_lock({str(fresh)!r}, 'run'):\n    print('locked', flush=True); sys.stdin.read()")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "locked"
        for cmd in (["run", fresh], ["report", fresh], ["capture", "--source", clip, "--out", fresh, "--force"]):
            r = cli(*cmd)
            assert r.returncode == 2 and f"PID {holder.pid}" in r.stderr and one_error(r.stderr)
    finally:
        holder.kill()
        holder.wait()
    # the holder died: its lock file stays, and is taken over
    assert (fresh / LOCK_FILE).is_file() and str(holder.pid) in (fresh / LOCK_FILE).read_text()
    assert run_session(fresh, workers=1).n_new == 12


def test_lock_in_process_and_unwritable_folder(tmp_path):
    with session_lock(tmp_path, "run"):
        with pytest.raises(UserError, match=f"PID {os.getpid()}"):
            with session_lock(tmp_path, "report"):
                pass
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / LOCK_FILE).mkdir()  # cannot be opened for writing
    with pytest.raises(UserError, match="cannot write in the session folder"):
        with session_lock(tmp_path / "x", "run"):
            pass


# ---- 4. SIGTERM and orphans ---------------------------------------------------------------------
def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _start_run(folder: Path) -> subprocess.Popen:
    # -X faulthandler: SIGABRT prints every thread's stack (see _no_workers)
    return subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "workbench", "run", str(folder),
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def _wait_for_workers(proc: subprocess.Popen, timeout_s: float = 120) -> list[int]:
    """The run's two worker processes: children of its fork server, a child of the run. Bounded
    generously: at load 9 on the 2 cores a bare `workbench run` error exit took 7-12 s, and the
    fork server's start 6 s more (a 60 s bound was once missed in a full run, stacks unknown)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        workers = [w for kid in _children(proc.pid) for w in _children(kid)]
        if len(workers) >= 2:
            return workers
        time.sleep(0.05)
    return []


def _no_workers(proc: subprocess.Popen) -> str:
    """Why a run showed no workers: its children and, if it is still running, its stacks."""
    tree = subprocess.run(["ps", "-o", "pid,ppid,stat,etime,args", "--ppid", str(proc.pid)],
                          capture_output=True, text=True).stdout
    if proc.poll() is None:
        proc.send_signal(signal.SIGABRT)  # faulthandler: every thread's stack on stderr
    out, err = proc.communicate(timeout=60)
    return f"exit {proc.returncode}; children:\n{tree}\nstdout: {out}\nstderr: {err}"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_workers_die_with_their_parent(fresh, sig):
    proc = _start_run(fresh)
    kids = _wait_for_workers(proc)
    assert kids, _no_workers(proc)
    family = kids + _children(proc.pid)  # the workers, the fork server, the resource tracker
    proc.send_signal(sig)
    proc.wait(timeout=60)
    end = time.monotonic() + 10
    while time.monotonic() < end and any(_alive(k) for k in family):
        time.sleep(0.05)
    assert not any(_alive(k) for k in family), "orphaned workers"
    rows, _ = read_checkpoint_rows(fresh / "results.csv")
    if sig == signal.SIGTERM and proc.returncode == 130 and rows:  # like Ctrl-C: checkpoint, partial record
        assert "interrupted" in proc.stderr.read()
        df = read_results_csv(fresh / "results.csv")
        summary = json.loads((fresh / "summary.json").read_text())
        assert summary["results_sha256"] == sha_file(fresh / "results.csv")
        assert summary["complete"] is (len(df) == 12) and summary["n_processed"] == len(df)


def test_a_killed_worker_is_one_line_and_the_rerun_completes(fresh, reference):
    proc = _start_run(fresh)
    kids = _wait_for_workers(proc)
    assert kids, _no_workers(proc)
    os.kill(kids[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    if proc.returncode == 2:  # the worker died with frames to do (else the run had finished)
        assert "a worker process died" in err and one_error(err), err
    assert "Traceback" not in err, err
    run_session(fresh, workers=2)
    assert (fresh / "results.csv").read_text() == reference[1]


# ---- 5. damaged checkpoints -------------------------------------------------------------------
DAMAGE = {"ok=2": ("ok", "2"), "ok=abc": ("ok", "abc"), "frame=nan": ("frame", "nan"),
          "depth_mm=deep": ("depth_mm", "deep"), "NaN rvec": ("rvec_y", "nan"),
          # finite but impossible (bench_fuzz cases 887/3247: SVD did not converge in the summary)
          "rvec 1e300": ("rvec_y", "1e300"), "t 1e300": ("t_z_mm", "1e300")}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_checkpoint_rows_are_rerun(done, reference, case):
    import csv

    col, value = DAMAGE[case]
    path = done / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    header = next(csv.reader([lines[1]]))
    fields = next(csv.reader([lines[4]]))  # frame 2
    fields[header.index(col)] = value
    lines[4] = ",".join(fields) + "\n"
    path.write_text("".join(lines))
    res = run_session(done, workers=1)
    assert res.n_new == 1 and res.resume.n_damaged == 1
    assert path.read_text() == reference[1]


def test_truncated_points_csv_reruns_the_frames_it_lost(done, reference):
    pts = done / "points.csv"
    text = pts.read_text()
    pts.write_text(text[: len(text) - 500])  # frame 5 loses its last points, one line cut short
    res = run_session(done, workers=1)
    assert res.n_new == 1 and res.resume.n_damaged == 1
    assert (done / "results.csv").read_text() == reference[1] and pts.read_text() == text


def test_truncated_results_csv_line_is_rerun(done, reference):
    path = done / "results.csv"
    text = path.read_text()
    path.write_text(text[: len(text) - 100])  # as a kill -9 mid-append leaves it
    res = run_session(done, workers=1)
    assert res.n_new == 1 and path.read_text() == reference[1]


# ---- fault injection: interrupted runs, two at once, a full disk ---------------------------------
def _never_pass_on_partial(folder: Path) -> None:
    """The report of whatever an interrupted run left is final only if the run completed."""
    try:
        df = read_results_csv(folder / "results.csv")
    except UserError:
        return
    status = run_status(folder, df)
    if status.final:
        assert len(df) == 12
        return
    with pytest.raises(UserError, match="^INCOMPLETE"):
        analyse_session(folder)
    assert analyse_session(folder, allow_incomplete=True).verdict == "INCOMPLETE"


def test_fault_injection_kill_sigint_sigterm_at_random_points(pristine, reference, tmp_path):
    rng = random.Random(10)
    for k, sig in enumerate([signal.SIGKILL, signal.SIGINT, signal.SIGTERM] * 2):
        folder = tmp_path / f"run{k}"
        shutil.copytree(pristine, folder)
        proc = _start_run(folder)
        _wait_for_workers(proc)
        time.sleep(rng.uniform(0.0, 1.0))
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        # 130: interrupted inside the run; -2/-15: the signal came before the handlers or as it exited
        assert proc.returncode in (0, 130, -signal.SIGINT, -signal.SIGTERM, -signal.SIGKILL), err
        assert "Traceback" not in err, err
        _never_pass_on_partial(folder)
        run_session(folder, workers=2)
        assert (folder / "results.csv").read_text() == reference[1], f"after {sig!r}"


def test_fault_injection_two_concurrent_runs(pristine, reference, tmp_path):
    folder = tmp_path / "both"
    shutil.copytree(pristine, folder)
    a, b = _start_run(folder), _start_run(folder)
    outs = [p.communicate(timeout=300) for p in (a, b)]
    codes = sorted([a.returncode, b.returncode])
    assert codes in ([0, 0], [0, 2]), outs
    if codes == [0, 2]:
        err = outs[[a.returncode, b.returncode].index(2)][1]
        assert "in use by `workbench run` (PID" in err
    assert run_session(folder, workers=1).n_new == 0
    assert (folder / "results.csv").read_text() == reference[1]


@pytest.fixture
def small_disk(tmpfs):
    """A 40 MB tmpfs: the session fits, a filler file then takes the rest."""
    return tmpfs("40m")


def _fill(disk: Path) -> Path:
    filler = disk / "filler"
    try:
        with open(filler, "wb") as fh:
            while True:
                fh.write(b"\0" * 4096)
                fh.flush()
    except OSError:
        pass
    return filler


def test_fault_injection_full_disk_during_run_and_report(pristine, reference, small_disk):
    folder = small_disk / "s"
    shutil.copytree(pristine, folder)
    filler = _fill(small_disk)
    r = cli("run", folder, "--workers", "2")
    assert r.returncode == 2 and one_error(r.stderr), r.stderr
    assert "Traceback" not in r.stderr
    _never_pass_on_partial(folder)
    filler.unlink()
    run_session(folder, workers=2)
    assert (folder / "results.csv").read_text() == reference[1]
    filler = _fill(small_disk)
    r = cli("report", folder)
    assert r.returncode == 2 and "Traceback" not in r.stderr and one_error(r.stderr)
    assert not (folder / "report").exists() or not list((folder / "report").iterdir())
    assert not list(folder.rglob("*.part*"))
    filler.unlink()
    assert cli("report", folder).returncode == 0  # no --force needed: nothing was left behind
    assert (folder / "report" / "acceptance.pdf").is_file()


def test_run_on_a_read_only_session_folder_is_one_line(done, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["mount", "--bind", str(done), str(ro)], capture_output=True).returncode:
        pytest.skip("cannot bind-mount here (needs root)")
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(ro)], check=True, capture_output=True)
        r = cli("run", ro)
        assert r.returncode == 2 and one_error(r.stderr) and "read-only" in r.stderr
    finally:
        subprocess.run(["umount", "-l", str(ro)], capture_output=True)


# ---- session-folder input: no traceback, no silent wrong value ---------------------------------
def test_ground_truth_huge_frame_range_is_refused_before_building_it(tmp_path):
    gt = tmp_path / "ground_truth.csv"
    gt.write_text("config,frames,true_depth_mm,true_pitch_deg\na,0-999999999,2000,0\n")
    start = time.process_time()
    with pytest.raises(UserError, match="frame 6 does not exist"):
        load_ground_truth(gt, [f"f{i}.png" for i in range(6)])
    assert time.process_time() - start < 1.0


@pytest.mark.parametrize("text, words", [
    ("a,0,1e308,0", "beyond"), ("a,0,-2000,0", "must be positive"), ("a,0,2000,1e308", "beyond"),
    ("a/../../../ESCAPED,0,2000,0", "may not contain '/'"), ("..,0,2000,0", "may not contain")])
def test_ground_truth_values_and_labels(tmp_path, text, words):
    gt = tmp_path / "ground_truth.csv"
    gt.write_text("config,frames,true_depth_mm,true_pitch_deg\n" + text + "\n")
    with pytest.raises(UserError, match=words):
        load_ground_truth(gt, ["f0.png"])


def test_latin1_files_are_one_line_errors(fresh):
    gt = fresh / "ground_truth.csv"
    gt.write_bytes(gt.read_bytes().replace(b"near_p00", "n\xe9ar_p00".encode("latin-1")))
    with pytest.raises(UserError, match="ground_truth.csv: not UTF-8"):
        run_session(fresh, workers=1)
    p = fresh / "session.toml"
    p.write_bytes(p.read_bytes().replace(b'site = "simulated"', 'site = "Z\xfcrich"'.encode("latin-1")))
    with pytest.raises(UserError, match="session.toml: not UTF-8"):
        load_session_config(fresh)


@pytest.mark.parametrize("edit, words", [
    (('images = "frames/*.png"', 'images = "/**/*.png"'), "relative to the session folder"),
    (('images = "frames/*.png"', 'images = "../*/frames/*.png"'), "may not leave the session folder"),
    (("format = 1", "format = 2"), "format = 2 is not a session format"),
    (("depth_mm = 22.0", "depth_mm = -22.0"), "positive"),
    (("[frames]", "[frames]\nframe_rate_hz = -5"), "positive number"),
    (("[frames]", "[frames]\nframe_rate_hz = nan"), "positive number")])
def test_session_toml_values(fresh, edit, words):
    p = fresh / "session.toml"
    p.write_text(p.read_text().replace(*edit))
    with pytest.raises(UserError, match=words):
        load_session_config(fresh)


def test_analysis_thresholds_must_be_positive(tmp_path):
    from workbench.analysis import load_thresholds

    (tmp_path / "t.toml").write_text("max_depth_error_mm = -3\n")
    with pytest.raises(UserError, match="must be positive"):
        load_thresholds(tmp_path / "t.toml")


def test_session_new_refuses_bad_images_rates_and_text(reference, tmp_path):
    src = reference[0]
    common = ["--camera", src / "camera.yaml", "--marker", src / "marker.json"]
    for extra, words in ((["--images", "/etc/*"], "relative to the session folder"),
                         (["--frame-rate-hz", "nan"], "positive number"),
                         (["--frame-rate-hz", "-2"], "positive number")):
        r = cli("session", "new", tmp_path / "n", *common, *extra)
        assert r.returncode == 2 and words in r.stderr and one_error(r.stderr)
        assert not (tmp_path / "n" / "session.toml").exists()
    r = subprocess.run([sys.executable, "-m", "workbench", "session", "new", str(tmp_path / "n"),
                        *map(str, common), b"--notes".decode(), os.fsdecode(b"caf\xe9")],
                       capture_output=True, text=True, env=ENV)
    assert r.returncode == 2 and "--notes: not valid UTF-8" in r.stderr and "Traceback" not in r.stderr


def test_simulate_setup_label_with_path_separators_is_refused(tmp_path):
    from workbench.simulate.presets import load_spec

    p = tmp_path / "setup.toml"
    p.write_text('[[config]]\nlabel = "a/../../../ESCAPED"\ndepth_mm = 2000\n')
    with pytest.raises(UserError, match="may not contain '/'"):
        load_spec(p)


def test_one_frame_per_configuration_reuses_the_refined_frame_pose(tmp_path):
    """Issue 12 item 2: no second refinement in the summary; one frame: its own pose, bit for bit."""
    out = tmp_path / "one"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--frames-per-config", "1"]) == 0
    res = run_session(out, workers=1)
    df = read_results_csv(out / "results.csv")
    for c in res.summary.configs:
        row = df[df["config"] == c.config].iloc[0]
        jm = c.joint_marker
        assert jm["n_frames"] == 1 and bool(jm["refined"]) == bool(row["refined"])
        assert jm["depth_mm"] == row["depth_mm"] and jm["pitch_deg"] == row["pitch_deg"]
        assert jm["sigma"]["depth_mm"] == row["sigma_depth_mm"]
    assert np.isfinite(df["depth_mm"]).all()


def _fork_server_of(pid: int, timeout_s: float = 120) -> bool:
    """Wait until the run ``pid`` has started its workers' fork server."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for kid in _children(pid):
            try:
                if b"forkserver" in Path(f"/proc/{kid}/cmdline").read_bytes():
                    return True
            except OSError:
                pass
        time.sleep(0.005)
    return False


@pytest.mark.parametrize("delay_s", [0.0, 0.3])
def test_ctrl_c_while_the_workers_start_is_one_line(fresh, delay_s):
    """Ctrl-C (SIGINT to the terminal's process group) while the fork server imports its preload or
    starts the workers printed the server's KeyboardInterrupt or a worker's FileNotFoundError
    traceback (the pool's semaphores gone) under 'workbench: interrupted'."""
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "run", str(fresh), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True)
    assert _fork_server_of(proc.pid), _no_workers(proc)
    time.sleep(delay_s)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert [line for line in err.splitlines() if line.startswith("workbench:")] == [
        "workbench: interrupted; nothing half-written was left behind"], err


def test_the_per_configuration_joint_fit_after_the_frames_reports_progress(tmp_path):
    """After the frames' bar reached 100 %, `workbench run` went silent while it fitted each
    configuration's frames jointly (15 s of a 47 s run of the paper-2021 demo session at load 8):
    the joint fit now reports its own progress, one step per configuration with several frames."""
    out = tmp_path / "two"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    seen: list[tuple[int, int]] = []
    res = run_session(out, workers=1, summary_progress=lambda done, total: seen.append((done, total)))
    joint = [c for c in res.summary.configs if c.joint_marker and c.joint_marker["n_frames"] > 1]
    assert len(joint) == 3 and seen == [(1, 3), (2, 3), (3, 3)]

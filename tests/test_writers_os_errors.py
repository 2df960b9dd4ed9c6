"""Issue 10: every writer under a read-only folder, a full disk, an output path under a file and an
output path naming a folder (a file, for writers of folders): one line, exit 2, nothing
half-written; an existing output is refused without --force and left untouched. Real file systems: a tmpfs remounted read-only, a small tmpfs filled to the last
block (conftest's ``tmpfs``; skipped where mounting needs rights we do not have)."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.cli import main
from workbench.demo import DEMO_FILE
from workbench.sessions.lock import LOCK_FILE


@dataclass(frozen=True)
class Writer:
    """A command that writes ``{OUT}``: ``name`` its output (a file, or a folder if ``folder``);
    ``inplace``: the command writes into an input folder (``{OUT}`` is a copy of it); ``prefix``:
    ``{OUT}`` is ``name`` without its suffix (a marker's PREFIX); ``earlier``: the file that marks
    a complete earlier output folder, written by hand instead of a slow earlier run."""

    argv: tuple
    name: str
    folder: bool = False
    inplace: str = ""
    prefix: bool = False
    earlier: str = ""


CAMERA = ("--fx", "1000", "--fy", "1000", "--cx", "319.5", "--cy", "239.5", "--width", "640", "--height", "480")
WRITERS = {
    "marker-create": Writer(("marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30", "--out", "{OUT}"),
                            "m.pdf", prefix=True),
    "marker-create-json": Writer(("marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30",
                                  "--out", "{OUT}"), "m.json", prefix=True),
    "marker-fit": Writer(("marker", "fit", "--manipulator-width-mm", "250", "--out", "{OUT}"), "m.pdf",
                         prefix=True),
    "marker-import-mat": Writer(("marker", "import-mat", "{IN}/m.mat", "--scale-unit", "in", "--out", "{OUT}"),
                                "m.json"),
    "marker-export-mat": Writer(("marker", "export-mat", "{IN}/m.json", "{OUT}"), "m.mat"),
    "camera-from-values": Writer(("camera", "from-values", *CAMERA, "--out", "{OUT}"), "c.yaml"),
    "camera-export-ros": Writer(("camera", "export-ros", "{IN}/cam.yaml", "--out", "{OUT}"), "ros.yaml"),
    "calibrate": Writer(("calibrate", "{IN}/views/view_000.png", "{IN}/views/view_001.png", "{IN}/views/view_002.png",
                         "{IN}/views/view_003.png", "--target", "caltag:{IN}/views/marker.json", "--allow-redo",
                         "--out", "{OUT}"), "c.yaml"),
    "calibrate-report": Writer(("calibrate", "{IN}/views/view_000.png", "{IN}/views/view_001.png",
                                "{IN}/views/view_002.png", "{IN}/views/view_003.png", "--target",
                                "caltag:{IN}/views/marker.json", "--allow-redo", "--out", "{SCRATCH}/c.yaml",
                                "--report", "{OUT}"), "c.pdf"),
    "detect-draw": Writer(("detect", "{IN}/f.png", "--marker", "{IN}/m.json", "--draw", "{OUT}"), "ov", True),
    "simulate-frame": Writer(("simulate", "frame", "--marker", "{IN}/m.json", "--depth-mm", "1500",
                              "--supersample", "2", "--out", "{OUT}"), "f.png"),
    "simulate-session": Writer(("simulate", "session", "--preset", "smoke", "--frames-per-config", "1",
                                "--workers", "1", "--out", "{OUT}"), "s", True),
    "simulate-calibration-set": Writer(("simulate", "calibration-set", "--camera", "{IN}/cam.yaml", "--marker",
                                        "{IN}/m.json", "--views", "3", "--supersample", "1", "--workers", "1",
                                        "--out", "{OUT}"), "cs", True),
    "session-new": Writer(("session", "new", "{OUT}", "--camera", "{IN}/cam.yaml", "--marker", "{IN}/m.json"),
                          "s", True),
    "capture": Writer(("capture", "--source", "{IN}/clip.avi", "--count", "3", "--out", "{OUT}"), "s", True),
    "run": Writer(("run", "{OUT}", "--workers", "1"), "s", True, inplace="session"),
    "report": Writer(("report", "{IN}/done", "--out", "{OUT}"), "r.pdf"),
    "report-in-session": Writer(("report", "{OUT}"), "s", True, inplace="done"),
    "study": Writer(("study", "marker-size", "--grids", "2x2", "--sizes-mm", "150", "--no-references",
                     "--workers", "1", "--out", "{OUT}"), "st", True),
    "demo": Writer(("demo", "--frames-per-config", "1", "--workers", "1", "--out", "{OUT}"), "demo", True,
                   earlier=DEMO_FILE),
}
CONDITIONS = ("read-only", "full-disk", "under-a-file", "names-a-folder-or-file", "exists-without-force")
#: slow to reach their writes on a full disk (they render and compute first): run only here
SLOW_ON_FULL_DISK = {"study", "demo"}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Inputs every writer reads: marker (.json and .mat), camera file, a frame, a clip, calibration
    views, a session ready to run and one that has run."""
    d = tmp_path_factory.mktemp("inputs")
    assert main(["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30", "--out", str(d / "m"),
                 "-q"]) == 0
    assert main(["marker", "export-mat", str(d / "m.json"), str(d / "m.mat")]) == 0
    assert main(["camera", "from-values", *CAMERA, "--out", str(d / "cam.yaml")]) == 0
    assert main(["simulate", "frame", "--marker", str(d / "m.json"), "--depth-mm", "1500", "--supersample", "2",
                 "--camera", str(d / "cam.yaml"), "--out", str(d / "f.png")]) == 0
    assert main(["simulate", "calibration-set", "--camera", str(d / "cam.yaml"), "--marker", str(d / "m.json"),
                 "--views", "4", "--supersample", "1", "--workers", "1", "--out", str(d / "views"), "-q"]) == 0
    writer = cv2.VideoWriter(str(d / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(5):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    assert main(["simulate", "session", "--preset", "smoke", "--frames-per-config", "1", "--workers", "1",
                 "--out", str(d / "session"), "-q"]) == 0
    shutil.copytree(d / "session", d / "done")
    assert main(["run", str(d / "done"), "--workers", "1", "-q"]) == 0
    return d


def _fill(disk: Path) -> None:
    """Fill ``disk`` to its last byte."""
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        for block in (1 << 16, 4096, 1):
            with contextlib.suppress(OSError):
                while os.write(fd, b"\0" * block):
                    pass
    finally:
        os.close(fd)


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file and folder under ``folder`` with its bytes; not the filler of a full disk, nor a
    session's lock file (it stays by design, holding the last holder's PID: sessions/lock.py)."""
    return {str(p.relative_to(folder)): (b"" if p.is_dir() else p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.name not in ("filler", LOCK_FILE)}


def _argv(w: Writer, inputs: Path, out: Path, scratch: Path) -> list[str]:
    return [a.replace("{IN}", str(inputs)).replace("{OUT}", str(out)).replace("{SCRATCH}", str(scratch))
            for a in w.argv] + ["--quiet"]


CASES = [(w, c) for w in WRITERS for c in CONDITIONS if not (c == "full-disk" and w in SLOW_ON_FULL_DISK)]


def _setup(w: Writer, condition: str, inputs: Path, tmp_path: Path, tmpfs, scratch: Path, capsys):
    """(the folder whose contents must not change, the output path) for ``condition``."""
    if condition in ("read-only", "full-disk"):
        base = tmpfs("24m")
        if w.inplace:
            shutil.copytree(inputs / w.inplace, base / w.name)
        if condition == "read-only":
            subprocess.run(["mount", "-o", "remount,ro", str(base)], check=True)
        else:
            _fill(base)
        return base, base / w.name
    if w.inplace:
        pytest.skip("writes into its own input folder (which cannot lie under a file; a rerun resumes it)")
    base = tmp_path / "area"
    base.mkdir()
    out = base / w.name
    if condition == "under-a-file":
        (base / "clip.avi").write_bytes(b"a file, not a folder")
        out = base / "clip.avi" / w.name
    elif condition == "exists-without-force":
        if w.earlier:
            out.mkdir()
            (out / w.earlier).write_bytes(b"the user's earlier file")
        elif w.folder:  # a complete earlier output
            assert main(_argv(w, inputs, out, scratch)) == 0
            capsys.readouterr()
        else:
            out.write_bytes(b"the user's earlier file")
    elif w.folder:
        out.write_bytes(b"a file where the output folder should be")
    else:
        out.mkdir()
    return base, out


@pytest.mark.parametrize("writer, condition", CASES)
def test_writer_is_one_line_exit_2_and_writes_nothing(writer, condition, inputs, tmp_path, tmpfs, capsys):
    w = WRITERS[writer]
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    base, out = _setup(w, condition, inputs, tmp_path, tmpfs, scratch, capsys)
    before = _tree(base)
    code = main(_argv(w, inputs, out.with_suffix("") if w.prefix else out, scratch))
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("workbench: error: ") and "Traceback" not in err, err
    after = _tree(base)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"written or changed: {changed}"

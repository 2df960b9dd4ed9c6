"""The command line as a long job and a script see it: progress lines in a log,
--quiet, output paths checked before any work, the terminal UI refused without a
terminal, and the top-level command list agreeing with each command's own help."""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import time

import pytest

from workbench.analysis.advice import AMBIGUITY_RATIO, ambiguous_text, working_range_text
from workbench.cli import COMMANDS, build_parser, main
from workbench.cli.common import Progress


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_in_a_log_is_a_line_every_few_seconds_and_one_at_the_end():
    stream, clock = io.StringIO(), Clock()
    bar = Progress(0, "run", stream=stream, interval_s=5.0, clock=clock)
    for done in range(1, 68):
        clock.now = done * 0.5  # 2 frames a second
        bar.callback(done, 67)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 7  # at 5, 10, ... 30 s, and the end at 33.5 s
    assert lines[0] == "workbench run: 10/67 (15%) after 5 s, about 29 s left"
    assert lines[-1] == "workbench run: 67/67 (100%) after 34 s"
    assert "\r" not in stream.getvalue()


def test_a_short_job_writes_no_progress_line_and_quiet_writes_none():
    stream, clock = io.StringIO(), Clock()
    bar = Progress(2, "pdf", stream=stream, clock=clock)
    bar.callback(2, 2)
    assert stream.getvalue() == ""
    Progress.quiet = True
    try:
        stream = io.StringIO()
        bar = Progress(10, "run", stream=stream, interval_s=0.0, clock=clock)
        clock.now = 100
        bar.callback(5, 10)
        bar.callback(10, 10)
        assert stream.getvalue() == ""
    finally:
        Progress.quiet = False


def test_quiet_is_accepted_by_every_command():
    parser = build_parser()
    args = parser.parse_args(["marker", "info", "x.json", "--quiet"])
    assert args.quiet is True
    assert not hasattr(parser.parse_args(["marker", "info", "x.json"]), "quiet")


@pytest.mark.parametrize("argv", [
    ["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30", "--out", "{f}/m"],
    ["calibrate", "{d}/nothing-*.png", "--target", "chessboard:9x6:25", "--out", "{f}/cam.yaml"],
    ["calibrate", "{d}/nothing-*.png", "--target", "chessboard:9x6:25", "--out", "{d}/c.yaml",
     "--report", "{f}/sub/c.pdf"],
    ["camera", "from-values", "--fx", "1", "--fy", "1", "--cx", "1", "--cy", "1", "--width", "2", "--height", "2",
     "--out", "{d}"],
    ["report", "{d}/session", "--out", "{f}/r.pdf"],
    ["demo", "--out", "{f}/demo"],
    ["simulate", "session", "--preset", "smoke", "--out", "{f}/sim"],
])
def test_an_output_path_that_cannot_be_written_is_one_line_and_exit_2_before_any_work(argv, tmp_path, capsys):
    afile = tmp_path / "clip.avi"
    afile.write_bytes(b"not a folder")
    args = [a.replace("{f}", str(afile)).replace("{d}", str(tmp_path)) for a in argv]
    start = time.process_time()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("workbench: error: "), err
    assert "is a file" in err[0] or "is a folder" in err[0]
    assert time.process_time() - start < 1.0  # refused at once, not after the work
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.avi"]


def test_an_output_in_a_missing_folder_gets_its_folders(tmp_path, capsys):
    assert main(["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30",
                 "--out", str(tmp_path / "new" / "sub" / "m")]) == 0
    assert (tmp_path / "new" / "sub" / "m.pdf").is_file()


def test_the_terminal_ui_without_a_terminal_is_refused_in_one_line():
    out = subprocess.run([sys.executable, "-m", "workbench"], stdin=subprocess.DEVNULL, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "workbench: error: the terminal UI needs a terminal, and standard input is not one; run it in a "
        "terminal, or use a command (workbench --help lists them)"]


def test_top_level_help_lists_each_command_with_its_own_help():
    """`workbench --help` names commands from a table (so it imports no command module);
    the table must say what each module says."""
    full = build_parser()
    sub = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    own = {a.dest: a.help for a in sub._choices_actions}
    assert {name: text for name, _, text in COMMANDS} == own
    lazy = build_parser("")
    lazy_sub = next(a for a in lazy._actions if isinstance(a, argparse._SubParsersAction))
    assert [a.dest for a in lazy_sub._choices_actions] == [name for name, _, _ in COMMANDS]


def test_help_and_marker_info_import_no_heavy_module(tmp_path):
    """The start-up budget (benchmarks/bench_cli_startup.py): no OpenCV, scipy, pandas,
    matplotlib, reportlab or textual for `--help`, and only numpy for `marker info`."""
    from workbench.caltag.layout import create_layout, save_layout
    save_layout(create_layout(2, 2, 30.0), tmp_path / "m.json")
    heavy = ("cv2", "scipy", "pandas", "matplotlib", "reportlab", "textual")
    for argv, allowed in ((["--help"], ()), (["marker", "info", str(tmp_path / "m.json")], ("numpy",))):
        code = ("import sys, runpy; sys.argv = ['workbench', *%r]\n"
                "try:\n    runpy.run_module('workbench', run_name='__main__')\nexcept SystemExit:\n    pass\n"
                "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))" % (argv,))
        loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                    timeout=60).stdout.split()[-200:])
        assert not loaded & set(heavy), (argv, loaded & set(heavy))
        if not allowed:
            assert "numpy" not in loaded


def test_advice_wording():
    from workbench.pose.estimate import AMBIGUITY_RATIO as POSE_RATIO
    assert AMBIGUITY_RATIO == POSE_RATIO
    line = ambiguous_text(7)
    assert line.startswith("7 ambiguous frames: a second, clearly different pose") and "\n" not in line
    assert ambiguous_text(0) == "no frame was ambiguous"
    assert working_range_text(7000.0) == "configurations with true depth up to 7.0 m (the required working depth)"
    assert "maximum detectable depth" in working_range_text(None)


def test_where_a_threshold_came_from(tmp_path):
    from workbench.analysis.advice import threshold_source
    th = tmp_path / "site.toml"
    th.write_text("[thresholds]\nworking_depth_mm = 9000\n")
    assert threshold_source("required_depth_mm", {}, None, None) == "the workbench default"
    assert threshold_source("required_depth_mm", {"required_depth_mm": 5000}, None, None) == \
        "the session's acceptance table (session.toml)"
    assert threshold_source("required_depth_mm", {}, th, None) == "the thresholds file site.toml"
    assert threshold_source("required_depth_mm", {}, th, {"required_depth_mm": 1.0}) == "entered for this report"


def test_calibration_verdict_from_the_camera_file():
    from workbench.analysis.advice import camera_quality
    from workbench.camera import paper_camera
    assert camera_quality(paper_camera()).verdict == "not recorded"
    good = paper_camera().with_(rms_px=0.2, extra={"coverage": 0.9, "views_used": 25, "cross_validation_max_px": 0.3,
                                                  "verdict": "GOOD", "verdict_reasons": ""})
    assert camera_quality(good).verdict == "GOOD" and not camera_quality(good).reasons
    # the verdict is the calibration's own, read from the file, never judged again here
    poor = good.with_(rms_px=0.9, extra={"coverage": 0.4, "views_used": 6, "verdict": "MARGINAL",
                                         "verdict_reasons": "RMS 0.90 px > 0.5 px; coverage 40 % < 70 %"})
    q = camera_quality(poor)
    assert q.verdict == "MARGINAL" and q.reasons == ("RMS 0.90 px > 0.5 px", "coverage 40 % < 70 %")
    old = good.with_(extra={"coverage": 0.9})
    assert camera_quality(old).verdict == "not recorded" and "recalibrate" in camera_quality(old).reasons[0]


@pytest.mark.parametrize("argv", [
    ["marker", "create", "--rows", "4", "--cols", "4", "--square-mm", "1e5", "--out", "{d}/huge"],
    ["marker", "fit", "--manipulator-width-mm", "1e6", "--out", "{d}/huge"],
])
def test_absurd_marker_sizes_fail_at_once_in_one_line(argv, tmp_path, capsys):
    start = time.process_time()
    assert main([a.replace("{d}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sheets" in err[0] and "(at most 64)" in err[0]
    assert time.process_time() - start < 2.0
    assert not list(tmp_path.iterdir())

"""Every CLI command documents itself and rejects bad input the same way.

Walks the real argparse tree of ``workbench.cli.build_parser()``: each command's
``--help`` exits 0 and shows an example naming that command; per command group
one bad input gives exit code 2, a single ``workbench: error:`` line on stderr
naming the file, no traceback and no output or temporary file left behind.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from workbench import __version__
from workbench.cli import build_parser, main


def _walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, path + (name,))


COMMANDS = [path for path, _ in _walk(build_parser()) if path]

# Groups whose --help has no example (found by this test; reported to the lead).
NO_EXAMPLE_YET: set = set()


def test_tree_holds_every_documented_command():
    names = {" ".join(p) for p in COMMANDS}
    for expected in ["marker create", "marker fit", "marker import-mat", "marker export-mat",
                     "marker info", "detect", "camera info", "camera from-values",
                     "camera export-ros", "calibrate", "pose", "run", "capture", "session new",
                     "simulate frame", "simulate session", "report", "study marker-size", "demo", "tui"]:
        assert expected in names


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason="group --help has no example"))
     if p in NO_EXAMPLE_YET else p for p in COMMANDS],
    ids=[" ".join(p) for p in COMMANDS],
)
def test_help_has_an_example_naming_the_command(path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(list(path) + ["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert f"usage: workbench {' '.join(path)}" in text
    lines = text.splitlines()
    start = [i for i, line in enumerate(lines) if line.strip().lower().startswith("example")]
    assert start, f"`workbench {' '.join(path)} --help` shows no example"
    examples = [line.strip() for line in lines[start[0] + 1:] if line.strip()]
    wanted = "workbench " + " ".join(path)
    assert any(line == wanted or line.startswith(wanted + " ") for line in examples), examples


def test_top_level_help_lists_examples(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "examples:" in capsys.readouterr().out


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"workbench {__version__}"


@pytest.fixture
def files(tmp_path):
    """Real bad and good input files in tmp_path."""
    (tmp_path / "bad.json").write_text("not json\n")
    (tmp_path / "bad.yaml").write_text("garbage\n")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    (tmp_path / "bad.toml").write_text("this is = = not toml\n")
    (tmp_path / "notasession").mkdir()
    (tmp_path / "existing.yaml").write_text("keep me\n")
    (tmp_path / "olddemo").mkdir()
    (tmp_path / "olddemo" / "demo.json").write_text("{}\n")
    assert main(["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30",
                 "--out", str(tmp_path / "m")]) == 0
    return tmp_path


# (argv with {d} for tmp_path, text the message must name). One per command group.
BAD_INPUT = {
    "marker": (["marker", "info", "{d}/bad.json"], "bad.json"),
    "detect": (["detect", "{d}/bad.png", "--marker", "{d}/bad.json"], "bad.json"),
    "camera": (["camera", "info", "{d}/missing.yaml"], "missing.yaml"),
    "camera-garbage": (["camera", "info", "{d}/bad.yaml"], "bad.yaml"),
    "camera-overwrite": (["camera", "from-values", "--fx", "900", "--fy", "900", "--cx", "320",
                          "--cy", "240", "--width", "640", "--height", "480",
                          "--out", "{d}/existing.yaml"], "existing.yaml"),
    "calibrate": (["calibrate", "{d}/bad.png", "--target", "caltag:{d}/bad.json",
                   "--out", "{d}/cam.yaml"], "bad.json"),
    "pose": (["pose", "{d}/bad.png", "--camera", "{d}/missing.yaml", "--marker", "{d}/m.json"],
             "missing.yaml"),
    "run": (["run", "{d}/notasession"], "session.toml"),
    "capture": (["capture", "--source", "{d}/missing.avi", "--out", "{d}/cap"], "missing.avi"),
    "session": (["session", "new", "{d}/s", "--camera", "{d}/missing.yaml", "--marker", "{d}/m.json"],
                "missing.yaml"),
    "simulate": (["simulate", "session", "--spec", "{d}/bad.toml", "--out", "{d}/sim"], "bad.toml"),
    "simulate-frame": (["simulate", "frame", "--marker", "{d}/bad.json", "--depth-mm", "2000",
                        "--out", "{d}/f.png"], "bad.json"),
    "report": (["report", "{d}/notasession"], "session.toml"),
    "study": (["study", "marker-size", "--camera", "{d}/missing.yaml", "--out", "{d}/st"],
              "missing.yaml"),
    "demo": (["demo", "--out", "{d}/olddemo"], "demo.json"),
    "demo-out-is-a-file": (["demo", "--out", "{d}/existing.yaml"], "existing.yaml"),
}
@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_is_one_line_and_exit_2(case, files, capsys):
    argv, named = BAD_INPUT[case]
    before = {p: p.stat().st_mtime_ns for p in files.rglob("*") if p.is_file()}
    capsys.readouterr()
    code = main([a.replace("{d}", str(files)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("workbench: error: ") and "Traceback" not in err
    assert named in lines[0]
    after = {p: p.stat().st_mtime_ns for p in files.rglob("*") if p.is_file()}
    assert after == before, "a failed command wrote or touched files"
    assert (files / "existing.yaml").read_text() == "keep me\n"


def test_group_without_subcommand_shows_its_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["marker"])
    assert exit_info.value.code == 0
    assert "usage: workbench marker" in capsys.readouterr().out


def test_json_output_is_one_parsable_line(files, capsys):
    capsys.readouterr()
    assert main(["marker", "info", str(files / "m.json"), "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    assert isinstance(json.loads(out[0]), dict)


def test_python_dash_m_workbench_prints_the_version():
    out = subprocess.run([sys.executable, "-m", "workbench", "--version"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"workbench {__version__}"


ROOT = Path(__file__).resolve().parents[1]
USER_DOCS = ["README.md", "docs/guide.md"]


def _doc_commands(path: Path) -> list[list[str]]:
    """`workbench ...` lines of the ```sh blocks of a doc, continuation lines joined."""
    commands, block, text = [], False, path.read_text(encoding="utf-8")
    for line in text.replace("\\\n", " ").splitlines():
        if line.startswith("```"):
            block = line.strip() == "```sh"
            continue
        words = shlex.split(line, comments=True) if block else []
        if words and words[0].endswith("workbench") and len(words) > 1:
            commands.append(words[1:])
    return commands


@pytest.mark.parametrize("doc", USER_DOCS)
def test_every_command_in_the_user_docs_parses(doc):
    commands = _doc_commands(ROOT / doc)
    assert len(commands) >= 8
    parser = build_parser()
    for argv in commands:
        try:
            args = parser.parse_args(argv[: argv.index("&&")] if "&&" in argv else argv)
        except SystemExit as exc:
            pytest.fail(f"{doc}: `workbench {' '.join(argv)}` does not parse (exit {exc.code})")
        assert getattr(args, "func", None), argv


def test_architecture_package_map_names_real_modules():
    text = (ROOT / "docs/architecture.md").read_text(encoding="utf-8")
    rows = [line.split("|")[1] for line in text.splitlines() if line.startswith("| `workbench/")]
    assert len(rows) >= 15
    for cell in rows:
        for path in re.findall(r"`(workbench/[^`]+)`", cell):
            assert (ROOT / path).exists(), f"docs/architecture.md names {path}, which does not exist"


def test_a_closed_pipe_is_not_a_traceback():
    """`workbench ... | head` closes the pipe early; the command must end quietly."""
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "marker", "fit", "--manipulator-width-mm", "300",
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader leaves before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0
    assert "Traceback" not in err and "BrokenPipe" not in err

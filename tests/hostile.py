"""Hostile inputs for the readers of user files, and the judge of how the CLI took them (issue 10).

One generator per reader: it takes a valid file of its kind (made once by :func:`make_bases`),
damages it with a few mutations drawn from a :class:`random.Random` (truncation, flipped or
inserted bytes, a number replaced by NaN, 1e308, -1, 4.5 or a word, a line deleted or doubled,
latin-1 or non-UTF-8 text, a path that escapes the folder...) and returns the command line that
reads it. :func:`run_case` runs that command in this process and classifies the result:

- ``ok``: exit 0 and, where the command prints JSON, every number in it sane (a result that
  accepted a damaged value silently is ``wrong``);
- ``error``: exit 2 with exactly one line ``workbench: error: ...`` naming the damaged file
  (argparse's own usage error, exit 2, counts too);
- ``traceback`` (an exception escaped ``main``), ``hang`` (over the time bound), ``wrong``.

The same generators drive the property-based tests (``tests/test_hostile_inputs.py``, a
hypothesis-controlled ``Random``, a few hundred cases) and the fuzz benchmark
(``benchmarks/bench_fuzz.py``, seeded ``Random``, >= 10 000 cases, crashes isolated in a child).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import re
import shutil
import signal
import struct
import traceback
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

#: values a hostile user (or a damaged file) puts where a number belongs
HOSTILE_NUMBERS = ("nan", "NaN", "inf", "-inf", "-1", "0", "-0", "4.5", "1e308", "-1e308", "1e-308", "1e-9",
                   "3000000000", "99999999999999999999999", "1e5", "abc", "", "true", "[]", "null", "0x10",
                   "9" * 400, "1,5", " ")
#: strings where a name or a path belongs
HOSTILE_TEXT = ("a/../../../ESCAPED", "/**/*.png", "../*", "/etc/*", "cam #1", "yard: cam", "\"", "'", "\\",
                "\x00", "é", "\udcff", "\t", "\n", "{", "[[", "*" * 300, "frames/*.png\nrows = 3")
#: every reader the fuzz covers, in round-robin order
KINDS = ("camera", "layout", "mat", "image", "pose", "session_toml", "ground_truth", "results", "camera_args",
         "marker_args")


@dataclass(frozen=True)
class Case:
    """One hostile case: the command line, and the file it damaged (the error must name it)."""

    kind: str
    argv: list[str]
    names: tuple[str, ...]  # a clean error line must contain one of these (empty: any line)
    check: Callable[[str], str] | None = None  # judge of stdout on exit 0: "" or why it is wrong
    exit_codes: tuple[int, ...] = (0, 2)  # the command's documented exit codes


@dataclass(frozen=True)
class Outcome:
    """How one case ended: ``status`` (ok, error, traceback, hang, wrong) and a one-line detail."""

    status: str
    detail: str = ""


# ---- valid files to damage ----------------------------------------------------------------
BASES_COMPLETE = ".complete"
BASE_FILES = ("m.json", "m.mat", "cam.yaml", "f.png", "session/session.toml", "session/results.csv")


def make_bases(folder: Path) -> Path:
    """Valid inputs of every kind in ``folder``: marker (.json and .mat), camera, an image of the
    marker, and a session that has been run (frames small for speed). Returns ``folder``."""
    from workbench.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    quiet = contextlib.redirect_stdout(io.StringIO())
    with quiet:
        assert main(["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30",
                     "--out", str(folder / "m"), "-q"]) == 0
        assert main(["marker", "export-mat", str(folder / "m.json"), str(folder / "m.mat")]) == 0
        assert main(["camera", "from-values", "--fx", "400", "--fy", "400", "--cx", "159.5", "--cy", "119.5",
                     "--width", "320", "--height", "240", "--out", str(folder / "cam.yaml")]) == 0
        assert main(["simulate", "frame", "--marker", str(folder / "m.json"), "--camera", str(folder / "cam.yaml"),
                     "--depth-mm", "400", "--supersample", "2", "--out", str(folder / "f.png")]) == 0
        session = folder / "session"
        assert main(["session", "new", str(session), "--camera", str(folder / "cam.yaml"), "--marker",
                     str(folder / "m.json"), "--images", "frames/*.png"]) == 0
        (session / "frames").mkdir()
        for i in range(2):
            shutil.copy(folder / "f.png", session / "frames" / f"{i:05d}.png")
        (session / "ground_truth.csv").write_text(
            "config,frames,true_depth_mm,true_pitch_deg,true_roll_deg,true_yaw_deg,true_x_mm,true_y_mm\n"
            "near,0-1,400,0,0,0,0,0\n", encoding="utf-8")
        text = (session / "session.toml").read_text(encoding="utf-8")
        if "ground_truth" not in text:
            text = text.replace('marker = "marker.json"', 'marker = "marker.json"\nground_truth = "ground_truth.csv"')
        (session / "session.toml").write_text(text, encoding="utf-8")
        assert main(["run", str(session), "--workers", "1", "-q"]) == 0
    (folder / BASES_COMPLETE).touch()  # last: the set is whole only with it
    return folder


def bases_complete(folder: Path) -> bool:
    """Whether :func:`make_bases` finished in ``folder`` and its files are all still there."""
    return (folder / BASES_COMPLETE).is_file() and all((folder / n).exists() for n in BASE_FILES)


# ---- mutations ----------------------------------------------------------------------------
_NUMBER = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")
_STRING = re.compile(rb'"[^"\n]*"')


def mutate_text(data: bytes, rng: random.Random) -> bytes:
    """One to three mutations of a text file (YAML, JSON, TOML, CSV)."""
    for _ in range(rng.randint(1, 3)):
        data = rng.choice(_TEXT_MUTATIONS)(data, rng)
    return data


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    """One to three mutations of a binary file (.mat, PNG)."""
    for _ in range(rng.randint(1, 3)):
        data = rng.choice(_BYTE_MUTATIONS)(data, rng)
    return data


def _replace_match(data: bytes, pattern: re.Pattern, new: bytes, rng: random.Random) -> bytes:
    found = list(pattern.finditer(data))
    if not found:
        return data
    m = rng.choice(found)
    return data[:m.start()] + new + data[m.end():]


def _number(data: bytes, rng: random.Random) -> bytes:
    return _replace_match(data, _NUMBER, rng.choice(HOSTILE_NUMBERS).encode(), rng)


def _string(data: bytes, rng: random.Random) -> bytes:
    text = rng.choice(HOSTILE_TEXT)
    quoted = json.dumps(text).encode("utf-8", "surrogateescape") if rng.random() < 0.7 else text.encode(
        "utf-8", "surrogateescape")
    return _replace_match(data, _STRING, quoted, rng)


def _truncate(data: bytes, rng: random.Random) -> bytes:
    return data[:rng.randint(0, max(0, len(data) - 1))]


def _lines(data: bytes, rng: random.Random) -> bytes:
    lines = data.split(b"\n")
    if len(lines) < 2:
        return data
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.randrange(4)
    if op == 0:
        del lines[i]
    elif op == 1:
        lines.insert(i, lines[j])
    elif op == 2:
        lines[i], lines[j] = lines[j], lines[i]
    else:
        lines[i] = lines[i] * rng.randint(2, 50)
    return b"\n".join(lines)


def _encoding(data: bytes, rng: random.Random) -> bytes:
    i = rng.randint(0, len(data))
    return data[:i] + rng.choice((b"\xe9", b"\xff\xfe", b"\x00", "é".encode("latin-1"), b"\xef\xbb\xbf")) + data[i:]


def _flip(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    buf = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        buf[rng.randrange(len(buf))] = rng.randrange(256)
    return bytes(buf)


def _insert(data: bytes, rng: random.Random) -> bytes:
    i = rng.randint(0, len(data))
    return data[:i] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 64))) + data[i:]


def _empty(data: bytes, rng: random.Random) -> bytes:
    return rng.choice((b"", b"\n", b"{}", b"[]", b"%YAML:1.0\n", b"\x00" * 64))


def _nest(data: bytes, rng: random.Random) -> bytes:
    depth = rng.choice((50, 1000, 100_000))
    return rng.choice((b"[" * depth, b"{\"a\":" * depth, b"a:\n" + b" " * depth + b"b: 1"))


_TEXT_MUTATIONS = (_number, _number, _number, _string, _string, _truncate, _lines, _lines, _encoding, _flip,
                   _empty, _nest)
_BYTE_MUTATIONS = (_truncate, _flip, _flip, _insert, _empty)


# ---- judges of a command's JSON output ----------------------------------------------------
def _finite_numbers(obj) -> bool:
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return True
    if isinstance(obj, (int, float)):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_finite_numbers(v) for v in obj)
    return True


def _camera_json(stdout: str) -> str:
    cam = json.loads(stdout.strip().splitlines()[-1])
    if not _finite_numbers(cam):
        return "accepted a non-finite number"
    width, height = cam.get("width", cam.get("image_width")), cam.get("height", cam.get("image_height"))
    if not (isinstance(width, int) and isinstance(height, int) and 0 < width < 10**6 and 0 < height < 10**6):
        return f"accepted image size {width!r} x {height!r}"
    k = np.asarray(cam.get("K", cam.get("camera_matrix")), float)
    if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
        return f"accepted a camera matrix {k.tolist()!r}"
    return ""


def _layout_json(stdout: str) -> str:
    lay = json.loads(stdout.strip().splitlines()[-1])
    if not _finite_numbers(lay):
        return "accepted a non-finite number"
    rows, cols, square = lay.get("rows"), lay.get("cols"), lay.get("square_mm")
    if not (isinstance(rows, int) and isinstance(cols, int) and rows >= 1 and cols >= 1):
        return f"accepted rows {rows!r}, cols {cols!r}"
    if not (isinstance(square, (int, float)) and math.isfinite(square) and square > 0):
        return f"accepted square_mm {square!r}"
    return ""


# ---- the cases ----------------------------------------------------------------------------
def make_case(kind: str, rng: random.Random, bases: Path, scratch: Path) -> Case:
    """A hostile case of ``kind`` (see :data:`KINDS`), its files written under ``scratch``
    (emptied first)."""
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir(parents=True)
    return _MAKERS[kind](rng, bases, scratch)


def _damaged(src: Path, dst: Path, rng: random.Random, binary: bool = False) -> Path:
    data = src.read_bytes()
    dst.write_bytes(mutate_bytes(data, rng) if binary else mutate_text(data, rng))
    return dst


def _camera(rng, bases, scratch) -> Case:
    cam = _damaged(bases / "cam.yaml", scratch / "cam.yaml", rng)
    if rng.random() < 0.3:  # a camera read by a command that uses it
        return Case("camera", ["marker", "fit", "--manipulator-width-mm", "250", "--camera", str(cam), "--max-depth-m", "3",
                             "--json"],
                    (cam.name,))
    return Case("camera", ["camera", "info", str(cam), "--json"], (cam.name,), _camera_json)


def _layout(rng, bases, scratch) -> Case:
    lay = _damaged(bases / "m.json", scratch / "m.json", rng)
    return Case("layout", ["marker", "info", str(lay), "--json"], (lay.name,), _layout_json)


def _mat(rng, bases, scratch) -> Case:
    mat = scratch / "m.mat"
    if rng.random() < 0.5:
        _damaged(bases / "m.mat", mat, rng, binary=True)
    else:
        _hostile_mat(bases / "m.mat", mat, rng)
    return Case("mat", ["marker", "info", str(mat), "--scale-unit", "in", "--json"], (mat.name,), _layout_json)


def _hostile_mat(src: Path, dst: Path, rng: random.Random) -> None:
    """A well-formed .mat whose fields hold hostile values (NaN, negative, wrong shapes, text)."""
    import scipy.io

    fields = {k: v for k, v in scipy.io.loadmat(src).items() if not k.startswith("__")}
    key = rng.choice(sorted(fields))
    fields[key] = rng.choice((np.nan, -1.0, 0.0, 1e308, np.inf, np.zeros((0, 0)), np.ones((3, 7, 2)),
                              "text", np.array([[1.5, 2.5]]), np.full((40, 40), 7, np.uint8)))
    if rng.random() < 0.3:
        del fields[rng.choice(sorted(fields))]
    scipy.io.savemat(dst, fields)


def _image(rng, bases, scratch) -> Case:
    path = _hostile_image(rng, bases, scratch)
    return Case("image", ["detect", str(path), "--marker", str(bases / "m.json"), "--workers", "1", "--json"],
                (os.fsencode(path.name).decode("utf-8", "backslashreplace"), path.name))


def _pose(rng, bases, scratch) -> Case:
    path = _hostile_image(rng, bases, scratch)
    return Case("pose", ["pose", str(path), "--camera", str(bases / "cam.yaml"), "--marker", str(bases / "m.json"),
                         "--workers", "1", "--json"],
                (os.fsencode(path.name).decode("utf-8", "backslashreplace"), path.name),
                exit_codes=(0, 1, 2))  # 1: the image was read but holds no pose


def _hostile_image(rng, bases, scratch) -> Path:
    """A damaged copy of the marker's image, a PNG header claiming billions of pixels, or a valid
    image of an odd shape, depth, channel count or content; some with a non-UTF-8 name."""
    path = scratch / rng.choice(("f.png", "f.png", "f.jpg", "f.tif", "f.bmp", "a\udcff.png"))  # \udcff: byte 0xff
    roll = rng.random()
    if roll < 0.4:
        data = mutate_bytes((bases / "f.png").read_bytes(), rng)
    elif roll < 0.5:
        data = _png_header(rng.choice((1, 100_000, 2**31 - 1)), rng.choice((1, 100_000, 2**31 - 1)))
    else:
        data = _odd_image(rng, path.suffix)
    with open(path, "wb") as f:
        f.write(data)
    return path


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width`` x ``height`` and whose data is a few bytes."""
    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def _odd_image(rng: random.Random, suffix: str) -> bytes:
    """A valid image file of an odd shape, depth or content."""
    h, w = rng.choice(((1, 1), (1, 200), (200, 1), (2, 2), (7, 3), (64, 48), (240, 320)))
    depth = np.uint16 if (suffix in (".png", ".tif") and rng.random() < 0.3) else np.uint8
    top = np.iinfo(depth).max
    channels = rng.choice((1, 3, 4)) if suffix != ".jpg" else rng.choice((1, 3))
    shape = (h, w) if channels == 1 else (h, w, channels)
    gen = np.random.default_rng(rng.randrange(2**32))
    content = rng.randrange(3)
    if content == 0:
        arr = gen.integers(0, top, shape, endpoint=True).astype(depth)
    elif content == 1:
        arr = np.full(shape, rng.choice((0, top)), depth)
    else:
        yy, xx = np.indices((h, w))
        arr = (((yy // max(1, h // 4)) + (xx // max(1, w // 4))) % 2 * top).astype(depth)
        if channels > 1:
            arr = np.repeat(arr[..., None], channels, axis=2)
    ok, buf = cv2.imencode(suffix if suffix in (".png", ".jpg", ".tif", ".bmp") else ".png", arr)
    return buf.tobytes() if ok else b""


def _session(rng, bases, scratch, name: str) -> tuple[Path, Path]:
    session = scratch / "session"
    shutil.copytree(bases / "session", session)
    target = session / name
    _damaged(target, target, rng)
    return session, target


def _session_names(session: Path, target: Path) -> tuple[str, ...]:
    """What a clean error about a damaged session may name: the damaged file, the session, or a
    path the damage wrote into it (``camera = "/etc/*"``: the error names that camera file)."""
    return (target.name, session.name, *(t for t in HOSTILE_TEXT if "/" in t or "*" in t))


def _session_toml(rng, bases, scratch) -> Case:
    session, target = _session(rng, bases, scratch, "session.toml")
    return Case("session_toml", ["run", str(session), "--workers", "1", "-q"], _session_names(session, target))


def _ground_truth(rng, bases, scratch) -> Case:
    session, target = _session(rng, bases, scratch, "ground_truth.csv")
    return Case("ground_truth", ["run", str(session), "--workers", "1", "-q"], _session_names(session, target))


def _results(rng, bases, scratch) -> Case:
    session, target = _session(rng, bases, scratch, rng.choice(("results.csv", "results.csv", "points.csv",
                                                                 "summary.json")))
    return Case("results", ["run", str(session), "--workers", "1", "-q"], _session_names(session, target))


_CAMERA_OPTIONS = ("--fx", "--fy", "--cx", "--cy", "--width", "--height", "--k1", "--target")


def _camera_args(rng, bases, scratch) -> Case:
    values = {"--fx": "400", "--fy": "400", "--cx": "159.5", "--cy": "119.5", "--width": "320", "--height": "240"}
    for option in rng.sample(_CAMERA_OPTIONS, rng.randint(1, 2)):
        values[option] = rng.choice(HOSTILE_TEXT if option == "--target" else HOSTILE_NUMBERS)
    argv = ["camera", "from-values", *[a for kv in values.items() for a in kv], "--out", str(scratch / "c.yaml"),
            "--json"]
    return Case("camera_args", [_arg(a) for a in argv], (), _camera_json)


_MARKER_OPTIONS = ("--rows", "--cols", "--square-mm", "--page", "--bits", "--offset")


def _marker_args(rng, bases, scratch) -> Case:
    values = {"--rows": "2", "--cols": "2", "--square-mm": "30"}
    for option in rng.sample(_MARKER_OPTIONS, rng.randint(1, 2)):
        values[option] = rng.choice(HOSTILE_NUMBERS + ("1e5", "1e6", "600x900mm", "0x0mm", "a5", "100000"))
    argv = ["marker", "create", *[a for kv in values.items() for a in kv], "--out", str(scratch / "m"), "-q"]
    return Case("marker_args", [_arg(a) for a in argv], ())


def _arg(text: str) -> str:
    return text.replace("\x00", "")  # the OS itself refuses NUL in an argument: not a case


_MAKERS = {"camera": _camera, "layout": _layout, "mat": _mat, "image": _image, "pose": _pose,
           "session_toml": _session_toml,
           "ground_truth": _ground_truth, "results": _results, "camera_args": _camera_args,
           "marker_args": _marker_args}


# ---- running and judging ------------------------------------------------------------------
class _Timeout(BaseException):
    """Raised by the alarm of :func:`run_case` (a BaseException: no ``except Exception`` eats it)."""


def _alarm(signum, frame):
    raise _Timeout()


def run_case(case: Case, timeout_s: float = 20.0) -> Outcome:
    """Run ``case`` through :func:`workbench.cli.main` in this process and judge it (module doc)."""
    from workbench.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(case.argv)
    except _Timeout:
        return Outcome("hang", f"over {timeout_s:g} s")
    except SystemExit as exc:  # argparse's own usage error
        code = exc.code if isinstance(exc.code, int) else 2
        if code == 2:
            return Outcome("error", "usage")
        return Outcome("wrong", f"SystemExit({exc.code!r})")
    except BaseException as exc:  # noqa: BLE001  (the judge must see every escape from main)
        if os.environ.get("WORKBENCH_FUZZ_TRACEBACK"):
            traceback.print_exc()
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return Outcome("traceback", f"{type(exc).__name__}: {str(exc)[:120]} at {Path(where.filename).name}:"
                                    f"{where.lineno}")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return judge(case, code, out.getvalue(), err.getvalue())


def judge(case: Case, code: int, stdout: str, stderr: str) -> Outcome:
    """Classify a finished command (module doc)."""
    if "Traceback (most recent call last)" in stderr:
        return Outcome("traceback", stderr.strip().splitlines()[-1][:200])
    errors = [line for line in stderr.splitlines() if line.startswith("workbench: error:")]
    if code == 0:
        why = ""
        if case.check is not None:
            try:
                why = case.check(stdout)
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                why = f"unreadable JSON output ({exc})"
        return Outcome("wrong", why) if why else Outcome("ok")
    if code not in case.exit_codes:
        return Outcome("wrong", f"exit {code}: {stderr.strip()[:160]}")
    if code != 2 and not errors:  # a documented "no result" exit (pose: 1, no image has a pose)
        return Outcome("error", f"exit {code}")
    if len(errors) != 1:
        return Outcome("wrong", f"{len(errors)} error lines: {stderr.strip()[:160]!r}")
    if case.names and not any(name in errors[0] for name in case.names):
        return Outcome("wrong", f"error names no file: {errors[0][:160]}")
    return Outcome("error", errors[0][:200])

"""The exact cases the fuzz (benchmarks/bench_fuzz.py) and the issue-10 walk-through found, one
test each: every one ends in one line naming the file (or option), exit 2, or in a damaged row
run again - never a traceback or a crash of the process."""

from __future__ import annotations

import json
import shutil
import struct

import numpy as np
import pytest

import hostile
from workbench.camera import load_camera
from workbench.cli import main
from workbench.errors import UserError


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    return hostile.make_bases(tmp_path_factory.mktemp("bases"))


def one_line(capsys, argv, *names) -> str:
    """Run ``argv``; assert exit 2 and one error line containing each of ``names``."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("workbench: error: ")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def test_a_matrix_whose_data_does_not_match_rows_x_cols_never_corrupts_the_heap(bases, tmp_path):
    """cv2.FileNode.mat() wrote past its buffer here (the process aborted a few files later)."""
    text = (bases / "cam.yaml").read_text().replace("   cols: 3\n", "", 1)
    (tmp_path / "c.yaml").write_text(text)
    for _ in range(50):  # enough reads that a corrupted heap shows
        with pytest.raises(UserError, match="c.yaml: camera_matrix: is not an !!opencv-matrix"):
            load_camera(tmp_path / "c.yaml")
    assert load_camera(bases / "cam.yaml").K[0, 0] == 400.0


def _mat_with_tag(bases, kind: int) -> bytes:
    """The marker's .mat with the data type of its ID array replaced by ``kind``."""
    data = bytearray((bases / "m.mat").read_bytes())
    name = data.find(b"ID\x00\x00")  # a small name element: its data word, then the array data tag
    assert name > 0 and struct.unpack_from("<I", data, name + 4)[0] == 9  # miDOUBLE
    struct.pack_into("<I", data, name + 4, kind)
    return bytes(data)


@pytest.mark.parametrize("damage", ["unknown data type", "dimensions larger than the data", "cut short"])
def test_a_damaged_mat_file_is_refused_before_scipy_reads_it(bases, tmp_path, capsys, damage):
    """scipy.io.loadmat segfaulted or corrupted the heap on these."""
    data = (bases / "m.mat").read_bytes()
    if damage == "unknown data type":
        data = _mat_with_tag(bases, 0x2D09)
    elif damage == "dimensions larger than the data":
        buf = bytearray(data)
        dims = buf.find(struct.pack("<IIii", 5, 8, 2, 2))  # the first 2 x 2 array's dimensions
        assert dims > 0
        struct.pack_into("<ii", buf, dims + 8, 206, 2)
        data = bytes(buf)
    else:
        data = data[:200]
    (tmp_path / "p.mat").write_bytes(data)
    one_line(capsys, ["marker", "info", tmp_path / "p.mat", "--scale-unit", "in"], "p.mat")


def test_the_original_pattern_files_pass_the_mat_check(caltag_ref, capsys):
    for path in sorted(caltag_ref.glob("*.mat")):
        assert main(["marker", "info", str(path), "--scale-unit", "in"]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("field, value, words", [
    ("ID", "text", "'ID' must be a matrix of numbers"), ("minHamming", -1.0, "min-hamming"),
    ("idBits", np.inf, "not a finite number"), ("scale", np.nan, "--square-mm")])
def test_mat_fields_of_the_wrong_kind_name_the_file(bases, tmp_path, capsys, field, value, words):
    import scipy.io

    fields = {k: v for k, v in scipy.io.loadmat(bases / "m.mat").items() if not k.startswith("__")}
    fields[field] = value
    scipy.io.savemat(tmp_path / "p.mat", fields)
    one_line(capsys, ["marker", "info", tmp_path / "p.mat", "--scale-unit", "in"], "p.mat", words)


@pytest.mark.parametrize("edit, words", [
    (lambda d: "[" * 100_000, "not valid JSON"),
    (lambda d: {**d, "rows": 10**23}, "ids and codes"),
    (lambda d: {**d, "code": {**d["code"], "offset": 4.5}}, "offset must be a whole number"),
    (lambda d: {**d, "code": {**d["code"], "offset": None}}, "offset must be a whole number"),
    (lambda d: {**d, "black_level": 2.0}, "grey levels")])
def test_layout_json_nesting_huge_numbers_and_coerced_fields(bases, tmp_path, capsys, edit, words):
    data = edit(json.loads((bases / "m.json").read_text()))
    (tmp_path / "l.json").write_text(data if isinstance(data, str) else json.dumps(data))
    one_line(capsys, ["marker", "info", tmp_path / "l.json"], "l.json", words)


def test_numbers_beyond_64_bits_on_the_command_line(tmp_path, capsys):
    one_line(capsys, ["marker", "create", "--rows", str(10**23), "--cols", "2", "--square-mm", "30",
                      "--out", tmp_path / "m"])
    one_line(capsys, ["camera", "from-values", "--fx", "400", "--fy", "400", "--cx", "1", "--cy", "1",
                      "--width", str(10**23), "--height", "240", "--out", tmp_path / "c.yaml"], "--width")
    assert not list(tmp_path.iterdir())


def _session(bases, tmp_path):
    session = tmp_path / "s"
    shutil.copytree(bases / "session", session)
    return session


def test_session_threshold_beyond_a_float(bases, tmp_path, capsys):
    session = _session(bases, tmp_path)
    toml = session / "session.toml"
    toml.write_text(toml.read_text().replace("depth_mm = 22.0", f"depth_mm = {10**400}"))
    one_line(capsys, ["run", session, "--workers", "1", "-q"], "session.toml", "depth_mm")


@pytest.mark.parametrize("key", ["marker", "camera"])
def test_session_file_name_with_a_nul_character(bases, tmp_path, capsys, key):
    """bench_fuzz --seed 11 case 1935: pathlib's ValueError 'embedded null byte' at open."""
    import re

    session = _session(bases, tmp_path)
    toml = session / "session.toml"
    text, n = re.subn(rf'^{key} = "', lambda m: m.group(0) + "\\u0000", toml.read_text(), flags=re.M)
    assert n == 1
    toml.write_text(text)
    one_line(capsys, ["run", session, "--workers", "1", "-q"], "session.toml", key, "NUL")


def test_a_csv_field_beyond_the_csv_limit(bases, tmp_path, capsys):
    session = _session(bases, tmp_path)
    truth = session / "ground_truth.csv"
    truth.write_text(truth.read_text().replace("near,", "n" + "x" * 200_000 + ",", 1))
    one_line(capsys, ["run", session, "--workers", "1", "-q"], "ground_truth.csv")


def test_a_results_row_beyond_the_csv_limit_is_run_again(bases, tmp_path, capsys):
    session = _session(bases, tmp_path)
    results = session / "results.csv"
    lines = results.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("0,"))
    lines[first] = lines[first].replace(",", ",\"" + "x" * 200_000 + "\",", 1)
    results.write_text("\n".join(lines) + "\n")
    assert main(["run", str(session), "--workers", "1", "-q"]) == 0
    assert "damaged checkpoint row" in capsys.readouterr().err
    rows = [line for line in results.read_text().splitlines() if line[:1].isdigit()]
    assert [r.split(",")[0] for r in rows] == ["0", "1"]


def test_a_png_claiming_billions_of_pixels(tmp_path, bases, capsys):
    (tmp_path / "huge.png").write_bytes(hostile._png_header(2**31 - 1, 2**31 - 1))
    one_line(capsys, ["detect", tmp_path / "huge.png", "--marker", bases / "m.json", "--workers", "1"], "huge.png")


def test_a_session_frame_whose_name_is_not_utf8(bases, tmp_path, capsys):
    """results.csv could not hold the name: a traceback (UnicodeEncodeError) after the frames ran."""
    session = _session(bases, tmp_path)
    shutil.copy(bases / "f.png", session / "frames" / "0000\udcff.png")
    one_line(capsys, ["run", session, "--workers", "1", "-q", "--force"], "0000\\xff.png", "not UTF-8")


@pytest.mark.parametrize("argv, words", [
    (["--required-depth-mm", "nan"], "--required-depth-mm"), (["--frames", "-1"], "--frames"),
    (["--manipulator-width-mm", "-3"], "--manipulator-width-mm")])
def test_study_options_are_refused_before_any_work(tmp_path, capsys, argv, words):
    one_line(capsys, ["study", "marker-size", *argv, "--grids", "2x2", "--sizes-mm", "150", "--no-references",
                      "--out", tmp_path / "st"], words)
    assert not (tmp_path / "st").exists()


def test_simulate_session_parts_naming_nothing(tmp_path, capsys):
    """`--parts ''` rendered the whole paper-2021 preset (335 frames, minutes of work)."""
    one_line(capsys, ["simulate", "session", "--preset", "paper-2021", "--parts", "", "--out", tmp_path / "s"],
             "--parts")
    assert not (tmp_path / "s").exists()


def test_a_points_row_with_a_400_digit_index_is_run_again(bases, tmp_path, capsys):
    """The row's int parsed, then overflowed the float array of the frame's points (a traceback)."""
    session = _session(bases, tmp_path)
    points = session / "points.csv"
    lines = points.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("0,"))
    fields = lines[first].split(",")
    fields[1] = "9" * 400
    lines[first] = ",".join(fields)
    points.write_text("\n".join(lines) + "\n")
    assert main(["run", str(session), "--workers", "1", "-q"]) == 0
    assert "damaged checkpoint row" in capsys.readouterr().err


def test_a_checkpoint_pose_of_1e300_is_rerun_not_fed_to_the_mean_rotation(tmp_path, capsys):
    """bench_fuzz cases 887/3247: a finite but impossible rvec in results.csv reached the summary's
    chordal mean rotation (cv2.Rodrigues -> NaN -> LinAlgError: SVD did not converge)."""
    import csv

    out = tmp_path / "s"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--seed", "2",
                 "--frames-per-config", "2", "-q"]) == 0
    assert main(["run", str(out), "--workers", "1", "-q"]) == 0
    path = out / "results.csv"
    reference = path.read_text()
    lines = reference.splitlines(keepends=True)
    header = next(csv.reader([lines[1]]))
    fields = next(csv.reader([lines[4]]))
    fields[header.index("rvec_y")] = "1e300"
    lines[4] = ",".join(fields) + "\n"
    path.write_text("".join(lines))
    capsys.readouterr()
    assert main(["run", str(out), "--workers", "1", "-q"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert path.read_text() == reference  # the frame was run again, exactly as before

"""`workbench detect`: JSON lines, overlays, unreadable images, bad layout files."""

from __future__ import annotations

import json

import cv2
import numpy as np

from workbench.cli import main


def _mat_args(caltag_ref):
    return ["--marker", str(caltag_ref / "output.mat"), "--scale-unit", "in"]


def test_json_lines_and_overlay(caltag_ref, tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    args = ["detect", str(caltag_ref / "test1.png"), str(bad), *_mat_args(caltag_ref), "--json",
            "--draw", str(tmp_path / "ov"), "--workers", "2"]
    assert main(args) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert [ln["ok"] for ln in lines] == [True, False]
    assert len(lines[0]["points"]) == 45 and lines[0]["error"] is None and len(lines[0]["ids"]) == 32
    assert "bad.png" in lines[1]["error"] and lines[1]["points"] == []
    overlay = cv2.imread(str(tmp_path / "ov" / "test1_detect.png"))
    assert overlay.shape == (800, 594, 3)
    # a second run refuses to overwrite the overlay without --force
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err


def test_exit_2_only_when_no_image_could_be_read(caltag_ref, tmp_path, capsys):
    assert main(["detect", str(tmp_path / "missing.png"), *_mat_args(caltag_ref), "--json"]) == 2
    line = json.loads(capsys.readouterr().out)
    assert line["ok"] is False and "missing.png" in line["error"]
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((60, 80), 200, np.uint8))
    assert main(["detect", str(blank), *_mat_args(caltag_ref), "--json"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["ok"] is False and line["error"] is None and line["points"] == []


def test_invalid_layout_fails_before_any_image(tmp_path, capsys):
    layout = tmp_path / "layout.json"
    layout.write_text("{}")
    assert main(["detect", str(tmp_path / "never-read.png"), "--marker", str(layout)]) == 2
    captured = capsys.readouterr()
    assert "layout.json" in captured.err and captured.out == ""


def test_unreadable_image_is_one_line_on_stderr(caltag_ref, tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    assert main(["detect", str(caltag_ref / "test1.png"), str(bad), *_mat_args(caltag_ref)]) == 0
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("workbench: error: ") and err[0].count("bad.png") == 1
    assert "bad.png" not in captured.out and "45 points" in captured.out


def test_overlays_of_images_with_the_same_name_do_not_collide(caltag_ref, tmp_path, capsys):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "x.png").write_bytes((caltag_ref / "test1.png").read_bytes())
    args = ["detect", str(tmp_path / "a" / "x.png"), str(tmp_path / "b" / "x.png"), *_mat_args(caltag_ref),
            "--draw", str(tmp_path / "ov"), "--workers", "1"]
    assert main(args) == 0
    assert sorted(p.name for p in (tmp_path / "ov").iterdir()) == ["x_0_detect.png", "x_1_detect.png"]


def test_mirrored_image_is_noted_and_unmirror_flips_it(caltag_ref, tmp_path, capsys):
    image = cv2.imread(str(caltag_ref / "test1.png"))
    path = tmp_path / "mirrored.png"
    cv2.imwrite(str(path), cv2.flip(image, 1))
    assert main(["detect", str(path), *_mat_args(caltag_ref), "--json"]) == 0
    out = capsys.readouterr()
    line = json.loads(out.out)
    assert line["mirrored"] is True and len(line["points"]) == 45
    assert "mirrored" in out.err and "--unmirror" in out.err and len(out.err.strip().splitlines()) == 1
    assert main(["detect", str(path), *_mat_args(caltag_ref), "--json", "--unmirror"]) == 0
    out = capsys.readouterr()
    line = json.loads(out.out)
    assert line["mirrored"] is False and line["unmirrored"] is True and len(line["points"]) == 45
    assert out.err == ""


def test_one_pixel_image_is_one_line_exit_2(caltag_ref, tmp_path, capsys):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1), np.uint8))
    assert main(["detect", str(tiny), *_mat_args(caltag_ref)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tiny.png" in err[0] and "too small" in err[0]

"""The rig from the command line: a twin session simulated, calibrated, run, reported; pose --rig;
rig new / info; bad input as one-line errors with exit 2 and nothing overwritten."""

from __future__ import annotations

import json
import math
import shutil

import pandas as pd
import pytest

from workbench.cli import main


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """8 frames of the twin at 8 m (8 x 8 samples per pixel, the CLI's 16 x 16 takes twice as long)."""
    from dataclasses import replace

    from workbench.simulate.presets import SMOKE_OPTIONS
    from workbench.simulate.rig_session import rig_preset, simulate_rig_session

    folder = tmp_path_factory.mktemp("rig") / "twin"
    return simulate_rig_session(replace(rig_preset(frames=8), options=SMOKE_OPTIONS), folder, seed=3, workers=2)


def test_simulate_session_preset_from_the_cli(tmp_path, capsys):
    code, out, _ = _run(capsys, "simulate", "session", "--preset", "excavator-rig", "--frames-per-config", "1",
                        "--out", tmp_path / "one", "--json")
    assert code == 0 and json.loads(out)["frames"] == 1
    code, _, err = _run(capsys, "simulate", "session", "--preset", "excavator-rig", "--frames-per-config", "1",
                        "--out", tmp_path / "one")
    assert code == 2 and "already exists" in err


def test_a_cab_camera_session_from_the_cli(tmp_path, capsys):
    out_dir = tmp_path / "cab"
    code, out, _ = _run(capsys, "simulate", "session", "--preset", "excavator-rig", "--camera", "cab",
                        "--frames-per-config", "2", "--seed", "2", "--out", out_dir, "--json", "--workers", "1")
    assert code == 0 and json.loads(out)["camera"] == "cab" and json.loads(out)["stations"] == ["cab"]
    code, out, _ = _run(capsys, "rig", "info", out_dir / "rig.toml", "--json")
    info = json.loads(out)
    assert info["camera"]["link"] == "cab" and [m["name"] for m in info["markers"]] == ["boom", "stick", "bucket"]
    code, out, _ = _run(capsys, "run", out_dir, "--json", "--workers", "1")
    s = json.loads(out)
    assert code == 0 and s["n_processed"] == 2 and s["joints"]["boom"]["n"] == 2  # no cab marker needed
    assert s["joints"]["boom"]["error_deg_max"] < 1.5 and s["joints"]["boom"]["within_3sigma"] == 1.0
    code, _, _ = _run(capsys, "report", out_dir)
    assert code == 0 and (out_dir / "report" / "rig.pdf").stat().st_size > 20000
    for argv, message in ((["--preset", "paper-2021", "--camera", "cab"], "--camera is an option of --preset "
                           "excavator-rig"),
                          (["--preset", "excavator-rig", "--camera", "cab", "--parts", "d11"], "a camera on the cab "
                           "has none")):
        code, _, err = _run(capsys, "simulate", "session", *argv, "--out", tmp_path / "bad")
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()


def test_simulated_rig_session_folder(session):
    assert (session / "rig.toml").is_file() and (session / "markers" / "stick.json").is_file()
    assert len(list((session / "frames").glob("*.png"))) == 8
    truth = (session / "ground_truth.csv").read_text()
    assert "true_boom_deg" in truth and "true_tip_z_mm" in truth
    assert 'rig = "rig.toml"' in (session / "session.toml").read_text()


def test_rig_info_json(session, capsys):
    code, out, _ = _run(capsys, "rig", "info", session / "rig.toml", "--json")
    info = json.loads(out)
    assert code == 0 and info["root"] == "cab" and info["links"] == ["cab", "boom", "stick", "bucket"]
    assert info["calibration"] is None and info["mounted"]
    ids = [tuple(m["ids"]) for m in info["markers"]]
    assert all(a[1] < b[0] for a, b in zip(ids, ids[1:]))  # the code-set offsets keep the IDs apart


def test_run_report_and_resume(session, capsys, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(session, work)
    code, out, _ = _run(capsys, "run", work, "--json", "--workers", "2")
    s = json.loads(out)
    assert code == 0 and s["type"] == "workbench-rig-session-summary" and s["n_processed"] == 8
    assert set(s["joints"]) == {"boom", "stick", "bucket"} and {"error_mm_mean", "error_mm_max"} <= set(s["tip"])
    for j in s["joints"].values():
        assert {"n", "error_deg_mean", "error_deg_max", "within_3sigma"} <= set(j)
    df = pd.read_csv(work / "results.csv", skiprows=1)
    for col in ("boom_deg", "sigma_stick_deg", "err_bucket_deg", "gap_stick", "cab_t_z_mm", "boom_roll_deg", "tip_x_mm"):
        assert col in df.columns
    assert s["joints"]["boom"]["n_truth"] >= 5
    assert s["joints"]["boom"]["error_deg_max"] < 1.5  # not calibrated yet: within the tape measure
    assert s["joints"]["boom"]["within_3sigma"] == 1.0  # ... and its sigmas say so
    code, out, _ = _run(capsys, "run", work, "--json")
    assert code == 0 and json.loads(out)["n_new"] == 0
    code, out, _ = _run(capsys, "report", work)
    assert code == 0 and (work / "report" / "rig.pdf").stat().st_size > 20000
    assert (work / "report" / "fig-joint-distance.png").is_file()
    code, _, err = _run(capsys, "report", work)
    assert code == 2 and "already exists; pass --force" in err and len(err.strip().splitlines()) == 1
    code, _, _ = _run(capsys, "report", work, "--out", work / "report" / "boom.pdf")  # a second report beside it
    assert code == 0 and (work / "report" / "boom-fig-joint-distance.png").is_file()


def test_changed_inputs_rerun_frames_and_stale_results_are_not_reported(session, capsys, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(session, work)
    (work / "ground_truth.csv").write_text("config,frames,true_boom_deg\na,0-1,10\n")
    code, out, _ = _run(capsys, "run", work, "--json", "--workers", "1")
    assert code == 0 and json.loads(out)["n_new"] == 8
    with open(work / "results.csv", "a") as fh:  # results edited after the run
        fh.write("\n")
    code, _, err = _run(capsys, "report", work)
    assert code == 2 and "stale (results.csv changed" in err and len(err.strip().splitlines()) == 1
    assert not (work / "report" / "rig.pdf").exists()
    with open(work / "rig.toml", "a") as fh:  # the rig file changed: every frame's result depends on it
        fh.write("# edited\n")
    code, out, _ = _run(capsys, "run", work, "--json", "--workers", "1")
    assert code == 0 and json.loads(out)["n_new"] == 8
    code, _, _ = _run(capsys, "report", work)
    assert code == 0 and (work / "report" / "rig.pdf").is_file()


def test_calibrate_writes_a_new_rig_file_and_never_overwrites(session, capsys, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(session, work)
    rig = work / "rig.toml"
    before = rig.read_text()
    code, _, err = _run(capsys, "rig", "calibrate", rig, "--session", work)
    assert code == 2 and "already exists; pass --force" in err and rig.read_text() == before
    code, out, _ = _run(capsys, "rig", "calibrate", rig, "--session", work, "--out", work / "cal.toml", "--json")
    res = json.loads(out)
    assert code == 0 and res["fixed"] == ["cab"] and res["rms_px"] < 0.2
    assert any(p["name"] == "boom.mount.rz" for p in res["parameters"])
    code, out, _ = _run(capsys, "rig", "info", work / "cal.toml", "--json")
    assert json.loads(out)["calibration"]["n_frames"] == 8


def test_a_joint_seen_in_too_few_frames_is_said_not_calibrated_everywhere(session, capsys, tmp_path):
    """8 frames: the bucket is seen in 4 (< 5), so its hinge is not calibrated; the rig file, rig info,
    the run's summary and the report say so instead of "calibrated"."""
    from pdfcheck import page_texts

    work = tmp_path / "s"
    shutil.copytree(session, work)
    code, out, _ = _run(capsys, "rig", "calibrate", work / "rig.toml", "--session", work, "--force", "--json")
    res = json.loads(out)
    assert code == 0 and res["joint_frames"]["bucket"] == 4 and res["joints_not_calibrated"] == ["bucket"]
    assert not any(p["name"].startswith("bucket.") for p in res["parameters"])
    assert any(p["name"] == "stick.axis.a" for p in res["parameters"])
    assert 'joints_not_calibrated = ["bucket"]' in (work / "rig.toml").read_text()
    code, out, _ = _run(capsys, "rig", "calibrate", work / "rig.toml", "--session", work, "--out", work / "again.toml")
    first, *rest = out.splitlines()  # the command's own first line says it too, and the bucket's mount is not new
    assert code == 0 and first.endswith("; joint(s) NOT calibrated (too few frames): bucket"), out
    assert [line.endswith("(as measured: not calibrated)") for line in rest if ": mount ±" in line] == \
        [False, False, True], out
    code, out, _ = _run(capsys, "rig", "info", work / "rig.toml")
    assert code == 0 and "joint(s) NOT calibrated (too few frames): bucket" in out
    code, out, _ = _run(capsys, "run", work, "--workers", "1")
    assert code == 0 and "joint(s) NOT calibrated: bucket" in out
    s = json.loads((work / "summary.json").read_text())
    assert s["calibrated"] and s["joints_not_calibrated"] == ["bucket"]
    code, _, _ = _run(capsys, "report", work)
    text = page_texts(work / "report" / "rig.pdf")[0].text
    assert code == 0 and "joint(s) NOT calibrated (too few frames in that session" in text and "bucket" in text


def test_calibrate_refuses_a_session_too_short_to_calibrate_any_joint(session, capsys, tmp_path):
    """4 of the 8 frames: no joint is seen in 5 frames over 10°, nothing would be estimated; the
    calibration refuses in one line naming the session and the frames needed, writes nothing."""
    work = tmp_path / "short"
    shutil.copytree(session, work)
    toml = work / "session.toml"
    toml.write_text(toml.read_text().replace('images = "frames/*.png"', 'images = "frames/0000[0-3]_*.png"'))
    truth = (work / "ground_truth.csv").read_text().splitlines()
    (work / "ground_truth.csv").write_text("\n".join(line for line in truth if line.startswith(("#", "config"))
                                                     or int(line.split(",")[1]) < 4) + "\n")
    before = (work / "rig.toml").read_text()
    code, out, err = _run(capsys, "rig", "calibrate", work / "rig.toml", "--session", work, "--force")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"{work}: too few frames to calibrate any joint (boom 3 frames over" in err
    assert "a joint needs at least 5 frames spanning 10°" in err and "no rig file written" in err
    assert (work / "rig.toml").read_text() == before
    code, _, err = _run(capsys, "rig", "calibrate", work / "rig.toml", "--session", work, "--out", work / "cal.toml")
    assert code == 2 and "too few frames" in err and not (work / "cal.toml").exists()


def test_pose_rig_json(session, capsys):
    frames = sorted((session / "frames").glob("*.png"))[:2]
    code, out, _ = _run(capsys, "pose", *frames, "--rig", session / "rig.toml", "--camera", session / "camera.yaml",
                        "--json", "--workers", "1")
    lines = [json.loads(x) for x in out.splitlines()]
    assert code == 0 and len(lines) == 2
    for line in lines:
        assert set(line["joints"]) == {"boom", "stick", "bucket"} and set(line["markers"]) == {"cab", "boom",
                                                                                                 "stick", "bucket"}
        for j in line["joints"].values():
            assert (j["angle_deg"] is None) == (j["gap"] is not None)
        for rel in line["relative"]:
            assert rel["distance_mm"] > 500 and math.isfinite(rel["sigma"]["rz_deg"])


def test_rig_new_and_its_errors(tmp_path, capsys):
    code, out, _ = _run(capsys, "rig", "new", tmp_path / "zx", "--geometry", "excavator-13t", "--json")
    files = json.loads(out)
    assert code == 0 and len(files["files"]) == 8
    code, out, _ = _run(capsys, "rig", "info", tmp_path / "zx" / "rig.toml", "--json")
    info = json.loads(out)
    assert code == 0 and not info["mounted"] and info["markers"][0]["mount"] is not None
    code, _, err = _run(capsys, "rig", "new", tmp_path / "zx")
    assert code == 2 and "already exists" in err
    code, _, err = _run(capsys, "rig", "new", tmp_path / "y", "--links", "cab")
    assert code == 2 and "--links" in err
    code, _, err = _run(capsys, "rig", "new", tmp_path / "y", "--links", "a,b,c", "--geometry", "excavator-13t")
    assert code == 2 and "--links cab,boom,stick,bucket" in err


def test_rig_new_for_a_camera_on_the_cab(tmp_path, capsys):
    from workbench.simulate.excavator import cab_camera_mount

    code, out, _ = _run(capsys, "rig", "new", tmp_path / "cab", "--geometry", "excavator-13t", "--camera-on-root",
                        "--json")
    assert code == 0 and len(json.loads(out)["files"]) == 6  # no cab marker
    code, out, _ = _run(capsys, "rig", "info", tmp_path / "cab" / "rig.toml", "--json")
    info = json.loads(out)
    assert [m["name"] for m in info["markers"]] == ["boom", "stick", "bucket"]
    assert info["camera"]["t_mm"] == pytest.approx(cab_camera_mount().mount.t_mm.tolist())
    code, out, _ = _run(capsys, "rig", "new", tmp_path / "plain", "--links", "base,arm", "--camera-on-root", "--json")
    code, out, _ = _run(capsys, "rig", "info", tmp_path / "plain" / "rig.toml", "--json")
    info = json.loads(out)
    assert code == 0 and info["camera"] == {"link": "base", "rotation_deg": [0.0, 0.0, 0.0], "t_mm": [0.0, 0.0, 0.0],
                                            "sigma_deg": 0.0, "sigma_mm": 0.0}
    # the template shows the optional mount sigmas (commented: default 0); uncommented they are read
    rig_file = tmp_path / "plain" / "rig.toml"
    text = rig_file.read_text()
    camera_table = text[text.index("[camera]"):].split("\n\n")[0]
    assert "\n# sigma_deg = 0.3 " in camera_table and "\n# sigma_mm = 8.0 " in camera_table
    rig_file.write_text(text.replace("# sigma_deg = 0.3 ", "sigma_deg = 0.3 ").replace("# sigma_mm = 8.0 ",
                                                                                      "sigma_mm = 8.0 "))
    code, out, _ = _run(capsys, "rig", "info", rig_file, "--json")
    assert code == 0 and (json.loads(out)["camera"]["sigma_deg"], json.loads(out)["camera"]["sigma_mm"]) == (0.3, 8.0)


def test_bad_input_is_one_line_exit_2(session, capsys, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(session, work)
    (work / "ground_truth.csv").write_text("config,frames,true_arm_deg\na,0-3,10\n")
    code, _, err = _run(capsys, "run", work)
    assert code == 2 and "ground_truth.csv line 1: unknown column(s) true_arm_deg" in err
    code, _, err = _run(capsys, "pose", work / "frames" / "00000_d08.png", "--camera", work / "camera.yaml")
    assert code == 2 and "--marker LAYOUT" in err
    code, _, err = _run(capsys, "rig", "info", work / "nope.toml")
    assert code == 2 and "no such rig file" in err
    code, _, err = _run(capsys, "simulate", "session", "--preset", "excavator-rig", "--parts", "d99", "--out", work / "x")
    assert code == 2 and "unknown station" in err


def test_unwritable_outputs_are_refused_before_any_work(session, capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    code, _, err = _run(capsys, "rig", "calibrate", session / "rig.toml", "--session", session,
                        "--out", tmp_path / "file" / "rig.toml")
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    code, _, err = _run(capsys, "rig", "report", session, "--out", tmp_path)
    assert code == 2 and "is a folder" in err
    code, _, err = _run(capsys, "rig", "new", tmp_path / "file")
    assert code == 2 and "FOLDER" in err and "is a file" in err

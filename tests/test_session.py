"""Session folders: formats, validation, the run loop (resume, cancel), video, capture, CLI."""

import json
import math
import os
import shutil
import subprocess
import sys
import threading
import tomllib

import cv2
import numpy as np
import pandas as pd
import pytest

from workbench.camera import from_values, save_camera
from workbench.cli import main
from workbench.errors import UserError
from workbench.sessions.capture import capture
from workbench.sessions.config import dumps_toml, load_session_config
from workbench.sessions.results import read_results_csv
from workbench.sessions.points import read_points_csv
from workbench.sessions.run import run_session
from workbench.sessions.session import load_session
from workbench.sessions.truth import load_ground_truth


def set_refine(folder, mode="off"):
    p = folder / "session.toml"
    p.write_text(p.read_text().replace('refine = "auto"', f'refine = "{mode}"'))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The smoke preset rendered once through the CLI (3 configurations x 2 frames)."""
    out = tmp_path_factory.mktemp("s") / "smoke"
    assert main(["simulate", "session", "--preset", "smoke", "--out", str(out), "--seed", "2"]) == 0
    set_refine(out)  # whole-marker refinement is benchmarked, not tested here (seconds per frame)
    return out


@pytest.fixture
def session_copy(smoke, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(smoke, dst, ignore=shutil.ignore_patterns("results.csv", "points.csv", "summary.json"))
    return dst


# ---- formats ------------------------------------------------------------------------
def test_toml_writer_round_trips():
    tables = {"name": 'yard "1" \\ east', "n": 3, "x": 0.1, "flag": True, "notes": "a\nb\tc",
              "frames": {"images": "frames/*.png", "frame_rate_hz": 12.5}, "acceptance": {"depth_mm": 22.0}}
    assert tomllib.loads(dumps_toml(tables)) == tables


def test_simulated_session_files(smoke):
    cfg = load_session_config(smoke)
    assert cfg.images == "frames/*.png" and cfg.acceptance == {"orientation_deg": 8.5, "depth_mm": 22.0}
    s = load_session(smoke)
    assert len(s.frames) == 6 and s.camera.size == (1280, 960) and s.layout.square_mm == 45.6
    assert s.truth[2].config == "mid_p30" and s.truth[2].true_pitch_deg == 30
    assert s.truth[5].true_yaw_deg == 10 and s.truth[0].true_depth_mm == 2000


def test_session_toml_errors_name_the_line(session_copy):
    p = session_copy / "session.toml"
    text = p.read_text()
    p.write_text(text.replace("depth_mm = 22.0", "depth_mm = -3"))
    line = next(i for i, ln in enumerate(p.read_text().splitlines(), 1) if ln.startswith("depth_mm"))
    with pytest.raises(UserError, match=f"session.toml line {line}: depth_mm must be a positive number"):
        load_session_config(session_copy)
    p.write_text(text.replace('video = ""', 'video = "clip.avi"'))
    with pytest.raises(UserError, match="exactly one of images"):
        load_session_config(session_copy)
    with pytest.raises(UserError, match="no session file"):
        load_session_config(session_copy / "nope")


def test_ground_truth_validation(tmp_path):
    names = [f"f{i:02d}.png" for i in range(8)]
    gt = tmp_path / "ground_truth.csv"
    gt.write_text("# comment\nconfig,frames,image,true_depth_mm,true_pitch_deg,true_yaw_deg\n"
                  "a,0-2;4,,2000,0,\nb,,f05.png,3000,45,1.5\nc,,f0[67].png,4000,10,0\n")
    t = load_ground_truth(gt, names)
    assert sorted(t) == [0, 1, 2, 4, 5, 6, 7] and t[4].config == "a" and t[6].true_depth_mm == 4000
    assert math.isnan(t[0].true_yaw_deg) and t[5].true_yaw_deg == 1.5
    cases = {
        "config,frames,true_depth_mm\na,0,1\n": "line 1: missing column.*true_pitch_deg",
        "config,frames,true_depth_mm,true_pitch_deg\na,0,abc,0\n": "line 2: true_depth_mm = 'abc' is not a number",
        "config,frames,true_depth_mm,true_pitch_deg\na,0,nan,0\n": "line 2: .*finite",
        "config,frames,true_depth_mm,true_pitch_deg\na,0,1,0\nb,,1,0\n": "line 3: configuration 'b' matches no frame",
        "config,image,true_depth_mm,true_pitch_deg\na,zz*.png,1,0\n": "matches no frame",
        "config,frames,true_depth_mm,true_pitch_deg\na,0-3,1,0\nb,3,1,0\n": "line 3: frame 3 .* already",
        "config,frames,true_depth_mm,true_pitch_deg\na,9,1,0\n": "frame 9 does not exist",
        "config,frames,true_depth_mm,true_pitch_deg,colour\na,1,1,0,red\n": "unknown column",
        # a spreadsheet set to a European locale saves with ';' (was: "missing column(s) config, ...")
        "config;frames;true_depth_mm;true_pitch_deg\na;0-1;2000;0\n":
            "line 1: columns are separated by ';'; save the table comma-separated",
    }
    for text, msg in cases.items():
        gt.write_text(text)
        with pytest.raises(UserError, match=msg):
            load_ground_truth(gt, names)


def test_camera_size_mismatch_refuses_to_start(session_copy):
    save_camera(from_values(1000, 1000, 319.5, 239.5, 640, 480), session_copy / "camera.yaml", force=True)
    with pytest.raises(UserError, match="image is 1280 x 960 px but .*camera.yaml is for 640 x 480"):
        run_session(session_copy, workers=1)
    assert not (session_copy / "results.csv").exists()


# ---- the run loop -------------------------------------------------------------------
def test_run_session_results_and_summary(smoke):
    rows = []
    res = run_session(smoke, workers=2, on_row=rows.append)
    assert res.n_frames == res.n_done == res.n_new == 6 and not res.cancelled and len(rows) == 6
    df = read_results_csv(smoke / "results.csv")
    assert list(df["frame"]) == list(range(6)) and df["ok"].all() and (df["n_points"] == 25).all()
    assert list(df["config"]) == ["near_p00"] * 2 + ["mid_p30"] * 2 + ["far_y10"] * 2
    assert (df["err_depth_mm"] < 5).all() and (df["err_rot_deg"] < 1.5).all()
    # Eq. 4/5 absolute errors are filled from the estimate and the truth
    assert np.allclose(df["err_pitch_deg"], (df["true_pitch_deg"] - df["pitch_deg"]).abs(), atol=1e-5)
    assert np.allclose(df["err_depth_mm"], (df["true_depth_mm"] - df["depth_mm"]).abs(), atol=1e-4)
    assert (df.loc[df["config"] == "mid_p30", "pitch_deg"] - 30).abs().max() < 1.5
    assert (df["sigma_depth_mm"] > 0).all() and (df["rms_px"] < 1).all()
    pts = read_points_csv(smoke / "points.csv")
    assert sorted(pts) == list(range(6)) and pts[0][3].shape == (25, 2)
    summary = json.loads((smoke / "summary.json").read_text())
    assert summary["complete"] and summary["n_ok"] == 6 and len(summary["configs"]) == 3
    joint = summary["configs"][1]["joint"]
    assert joint["ok"] and joint["n_frames"] == 2 and joint["n_points"] == 50
    assert abs(joint["pitch_deg"] - 30) < 1.5 and joint["err_depth_mm"] < 5
    assert summary["acceptance"]["pass"] is True
    assert summary["errors"]["depth_mm"]["max"] == pytest.approx(df["err_depth_mm"].max())


def test_rerun_resumes_and_force_redoes(smoke):
    run_session(smoke, workers=1)
    before = (smoke / "results.csv").read_text()
    again = run_session(smoke, workers=1)
    assert again.n_new == 0 and again.n_done == 6
    assert (smoke / "results.csv").read_text() == before
    forced = run_session(smoke, workers=1, force=True)
    assert forced.n_new == 6


def test_resume_without_new_frames_leaves_results_byte_identical(session_copy):
    """A resume recomputes each kept row's errors from the values read back from results.csv;
    too few digits would change the file on every resume."""
    run_session(session_copy, workers=2)
    fresh = (session_copy / "results.csv").read_bytes()
    for _ in range(2):
        assert run_session(session_copy, workers=1).n_new == 0
        assert (session_copy / "results.csv").read_bytes() == fresh


def test_cancel_keeps_complete_files_and_resume_finishes(session_copy):
    cancel = threading.Event()
    seen = []

    def on_row(row):
        seen.append(row["frame"])
        if len(seen) == 2:
            cancel.set()

    res = run_session(session_copy, workers=1, cancel=cancel, on_row=on_row, checkpoint_every=4)
    assert res.cancelled and res.n_done == 2
    df = read_results_csv(session_copy / "results.csv")
    assert list(df["frame"]) == [0, 1]
    assert json.loads((session_copy / "summary.json").read_text())["complete"] is False
    rest = run_session(session_copy, workers=2)
    assert rest.n_new == 4 and rest.n_done == 6 and rest.summary.complete


def test_frames_without_marker_are_rows_not_errors(session_copy):
    blank = np.full((960, 1280), 128, np.uint8)
    cv2.imwrite(str(session_copy / "frames" / "00006_blank.png"), blank)
    res = run_session(session_copy, workers=1)
    df = read_results_csv(session_copy / "results.csv")
    assert res.n_done == 7 and df.loc[6, "ok"] == 0 and df.loc[6, "error"] and df.loc[6, "config"] == ""
    assert np.isnan(df.loc[6, "depth_mm"])


def test_changed_frames_need_force(session_copy):
    run_session(session_copy, workers=1)
    (session_copy / "frames" / "00000_near_p00.png").rename(session_copy / "frames" / "00000_renamed.png")
    gt = session_copy / "ground_truth.csv"
    with pytest.raises(UserError, match="--force"):
        run_session(session_copy, workers=1)
    assert gt.exists()


# ---- video and capture ----------------------------------------------------------------
def write_avi(smoke, path, fps=5.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (1280, 960), isColor=False)
    assert writer.isOpened()
    for f in sorted((smoke / "frames").glob("*.png")):
        writer.write(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    writer.release()


def test_session_from_an_mjpg_video(smoke, tmp_path):
    folder = tmp_path / "video"
    assert main(["session", "new", str(folder), "--camera", str(smoke / "camera.yaml"), "--marker",
                 str(smoke / "marker.json"), "--video", "clip.avi", "--site", "Yard 2"]) == 0
    set_refine(folder)
    write_avi(smoke, folder / "clip.avi")
    shutil.copy(smoke / "ground_truth.csv", folder / "ground_truth.csv")
    res = run_session(folder, workers=2, checkpoint_every=4)  # two chunks, one pass through the video
    df = read_results_csv(folder / "results.csv")
    assert res.n_done == 6 and df["ok"].all()
    assert df.loc[3, "image"] == "clip.avi#3"
    assert df.loc[5, "timestamp_s"] == pytest.approx(1.0)
    assert (df["err_depth_mm"] < 10).all() and (df["err_rot_deg"] < 2).all()
    assert load_session_config(folder).site == "Yard 2"


def test_capture_from_a_video_file(smoke, tmp_path):
    clip = tmp_path / "clip.avi"
    write_avi(smoke, clip, fps=10.0)
    out = tmp_path / "cap"
    assert capture(str(clip), out, every=2, count=2) == 2
    stamps = pd.read_csv(out / "frames" / "timestamps.csv")
    assert list(stamps["image"]) == ["00000.png", "00001.png"]
    assert stamps["timestamp_s"].diff().iloc[1] == pytest.approx(0.2, abs=1e-3)
    assert cv2.imread(str(out / "frames" / "00001.png"), cv2.IMREAD_GRAYSCALE).shape == (960, 1280)
    cfg = load_session_config(out)
    assert cfg.images == "frames/*.png" and cfg.frame_rate_hz == pytest.approx(5.0)
    with pytest.raises(UserError, match="--force"):
        capture(str(clip), out)
    assert main(["capture", "--source", str(clip), "--out", str(tmp_path / "cli"), "--count", "1"]) == 0
    assert sorted(p.name for p in (tmp_path / "cli" / "frames").iterdir()) == ["00000.png", "timestamps.csv"]
    with pytest.raises(UserError, match="no such video"):
        capture(str(tmp_path / "missing.avi"), tmp_path / "x")
    # the captured folder runs once it has the camera and marker
    shutil.copy(smoke / "camera.yaml", out)
    shutil.copy(smoke / "marker.json", out)
    set_refine(out)
    res = run_session(out, workers=1)
    assert res.n_done == 2 and res.summary.n_ok == 2
    df = read_results_csv(out / "results.csv")
    assert df.loc[1, "timestamp_s"] == pytest.approx(stamps.loc[1, "timestamp_s"], abs=1e-6)


def test_missing_ground_truth_message_names_the_file_and_a_plain_rerun_fixes_it(session_copy):
    from workbench.analysis import analyse_session

    truth = session_copy / "ground_truth.csv"
    kept = truth.read_text()
    truth.unlink()
    run_session(session_copy, workers=1)
    with pytest.raises(UserError) as exc:
        analyse_session(session_copy)
    msg = str(exc.value)
    assert str(truth.resolve()) in msg and "frames or image" in msg and "frame/image" not in msg
    assert msg.endswith(f"rerun `workbench run {session_copy}`")
    truth.write_text(kept)
    assert run_session(session_copy, workers=1).n_new == 0  # the plain rerun the message asks for
    assert analyse_session(session_copy).frames["err_depth_mm"].notna().all()


# ---- commands ---------------------------------------------------------------------------
def test_pose_command_json_lines(smoke, capsys):
    img = smoke / "frames" / "00002_mid_p30.png"
    code = main(["pose", str(img), str(smoke / "missing.png"), "--camera", str(smoke / "camera.yaml"),
                 "--marker", str(smoke / "marker.json"), "--refine", "off", "--json"])
    assert code == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    good, bad = lines
    assert good["ok"] and good["error"] is None and good["n_points"] == 25
    assert abs(good["pitch_deg"] - 30) < 1.5 and abs(good["depth_mm"] - 3000) < 5
    R, t = np.array(good["R"]), np.array(good["t_mm"])
    centre = R @ np.array([91.2, 91.2, 0.0]) + t
    assert centre[2] == pytest.approx(good["depth_mm"], abs=1e-6)
    assert set(good["sigma"]) >= {"roll_deg", "pitch_deg", "yaw_deg", "depth_mm"}
    assert not bad["ok"] and "no such image file" in bad["error"]


def test_pose_command_unreadable_images(smoke, tmp_path, capsys):
    img = smoke / "frames" / "00000_near_p00.png"
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    common = ["--camera", str(smoke / "camera.yaml"), "--marker", str(smoke / "marker.json"), "--refine", "off"]
    assert main(["pose", str(junk), str(img), *common, "--workers", "2"]) == 0
    out, err = capsys.readouterr()
    bad, good = out.splitlines()
    assert bad.startswith(f"{junk}: no pose ({junk}: not a readable image") and good.startswith(f"{img}: depth 20")
    assert err.strip().startswith(f"workbench: error: {junk}: not a readable image")
    assert main(["pose", str(junk), str(tmp_path / "missing.png"), *common, "--json"]) == 2
    out, err = capsys.readouterr()
    lines = [json.loads(x) for x in out.splitlines()]
    assert [x["ok"] for x in lines] == [False, False] and "no such image file" in lines[1]["error"]
    assert len(err.strip().splitlines()) == 2 and "not a readable image" in err


def test_pose_with_the_camera_file_of_another_camera_is_bad_input(smoke, tmp_path, capsys):
    """`workbench pose frame.png --camera calibration.yml` with a 640 x 480 camera for a 1280 x 960
    frame is bad input (the wrong camera file), not "no pose found": it exited 1; now 2."""
    img = smoke / "frames" / "00000_near_p00.png"
    other = save_camera(from_values(530, 530, 319.5, 239.5, 640, 480), tmp_path / "calibration.yml")
    assert main(["pose", str(img), "--camera", str(other), "--marker", str(smoke / "marker.json"),
                 "--refine", "off"]) == 2
    err = capsys.readouterr().err
    assert "image is 1280 x 960 px but the camera is 640 x 480; pass the camera file calibrated for it" in err


def test_pose_files_in_parallel_equal_one_by_one(smoke):
    from workbench.caltag.matfile import load_marker
    from workbench.camera import load_camera
    from workbench.pose.image import pose_files

    paths = sorted((smoke / "frames").glob("*.png"))[:3]
    layout, camera = load_marker(smoke / "marker.json"), load_camera(smoke / "camera.yaml")
    calls = []
    two = list(pose_files(paths, layout, camera, refine="off", workers=2, progress=lambda d, t: calls.append(d)))
    one = list(pose_files(paths, layout, camera, refine="off", workers=1))
    assert [r.path for r in two] == [str(p) for p in paths] and calls == [0, 1, 2, 3]
    for a, b in zip(two, one):
        assert a.result.pose.ok and np.allclose(a.result.pose.t_mm, b.result.pose.t_mm, atol=1e-9)


def test_run_command_and_bad_session(smoke, tmp_path, capsys):
    assert main(["run", str(smoke), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_done"] == 6 and out["n_ok"] == 6
    assert main(["run", str(tmp_path / "none")]) == 2
    assert "no session file" in capsys.readouterr().err
    (tmp_path / "camera.yaml").write_text("%YAML:1.0\n")  # a file given for the folder (user6 walk-through)
    assert main(["run", str(tmp_path / "camera.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"camera.yaml: a file, not a session folder; give the folder that holds session.toml "
                        f"(e.g. {tmp_path})") and "\n" not in err


def test_simulate_session_frames_per_config_zero_is_refused(tmp_path, capsys):
    from workbench.simulate.presets import preset
    from workbench.simulate.session import simulate_session

    for bad in ("0", "-1"):
        assert main(["simulate", "session", "--preset", "smoke", "--out", str(tmp_path / "s"),
                     "--frames-per-config", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert "--frames-per-config" in err and len(err.splitlines()) == 1
    with pytest.raises(UserError, match="frames-per-config"):
        simulate_session(preset("smoke"), tmp_path / "s", frames_per_config=0)
    assert not (tmp_path / "s").exists()


# ---- presets and set-up files ----------------------------------------------------------
def test_paper_preset_configurations():
    from workbench.simulate.presets import PAPER_DEPTHS_MM, preset

    spec = preset("paper-2021")
    assert len(spec.configs) == 24 + 13 + 30 and spec.layout.rows == 4 and spec.layout.square_mm == 45.6
    assert PAPER_DEPTHS_MM[0] == 1963 and PAPER_DEPTHS_MM[-1] == 7558 and len(PAPER_DEPTHS_MM) == 12
    assert spec.camera.fx == pytest.approx(3172.2) and spec.camera.cx == pytest.approx(589.0959)
    depth = preset("paper-2021", ["depth"]).configs
    assert {c.pitch_deg for c in depth} == {0.0, 45.0} and len(depth) == 24
    pitch = preset("paper-2021", ["pitch"]).configs
    assert [c.pitch_deg for c in pitch] == list(range(0, 61, 5)) and {c.depth_mm for c in pitch} == {4000}
    rng = preset("paper-2021", ["range"]).configs
    assert min(c.depth_mm for c in rng) == 2000 and max(c.depth_mm for c in rng) == 16000
    with pytest.raises(UserError, match="unknown part"):
        preset("paper-2021", ["sideways"])
    with pytest.raises(UserError, match="unknown"):
        preset("nope")


def test_setup_file(tmp_path):
    from workbench.simulate.presets import load_spec

    p = tmp_path / "setup.toml"
    p.write_text('name = "wide"\nframes_per_config = 3\n[marker]\nrows = 3\ncols = 5\nsquare_mm = 30\n'
                 '[noise]\nblur_px = 0.8\njpeg_quality = 85\n'
                 '[[config]]\nlabel = "near"\ndepth_mm = 2500\npitch_deg = 10\nx_mm = 50\n'
                 '[[config]]\nlabel = "far"\ndepth_mm = 9000\n')
    spec = load_spec(p)
    assert spec.name == "wide" and spec.frames_per_config == 3 and spec.layout.cols == 5
    assert spec.options.blur_px == 0.8 and spec.options.jpeg_quality == 85 and spec.options.clutter
    assert spec.configs[0].pitch_deg == 10 and spec.configs[0].x_mm == 50 and spec.configs[1].depth_mm == 9000
    p.write_text('[noise]\nfog = 1\n[[config]]\nlabel = "a"\ndepth_mm = 1000\n')
    with pytest.raises(UserError, match="unknown key.*fog"):
        load_spec(p)
    p.write_text('[[config]]\nlabel = "a"\n')
    with pytest.raises(UserError, match="needs label and depth_mm"):
        load_spec(p)


def test_reference_frame_sets_the_zero_of_the_angles(session_copy):
    p = session_copy / "session.toml"
    p.write_text(p.read_text().replace('reference_frame = ""', 'reference_frame = "frames/00000_near_p00.png"'))
    run_session(session_copy, workers=1)
    df = read_results_csv(session_copy / "results.csv")
    assert abs(df.loc[0, "pitch_deg"]) < 1e-6 and abs(df.loc[0, "yaw_deg"]) < 1e-6
    # frame 0 is facing the camera within its error, so frame 2 is still ~30 deg relative to it
    assert abs(df.loc[2, "pitch_deg"] - 30) < 2.0
    assert json.loads((session_copy / "summary.json").read_text())["reference_frame"] == "frames/00000_near_p00.png"
    p.write_text(p.read_text().replace('"frames/00000_near_p00.png"', '"2"'))
    with pytest.raises(UserError, match="reference orientation changed"):
        run_session(session_copy, workers=1)
    assert abs(run_session(session_copy, workers=1, force=True).summary.configs[1].joint["pitch_deg"]) < 2
    p.write_text(p.read_text().replace('reference_frame = "2"', 'reference_frame = "99"'))
    with pytest.raises(UserError, match="reference_frame '99'"):
        run_session(session_copy, workers=1)


def test_whole_marker_refinement_hook(smoke):
    from workbench.pose.image import pose_from_image
    s = load_session(smoke)
    image = s.frames.read(2)  # 3000 mm, pitch 30
    corner = pose_from_image(image, s.layout, s.camera, refine="off")
    whole = pose_from_image(image, s.layout, s.camera, refine="on")
    assert whole.refined and not corner.refined and whole.pose.ok
    assert abs(whole.pose.depth_mm - 3000) < 2 and abs(whole.pose.pitch_deg - 30) < 0.5
    for k in ("pitch_deg", "depth_mm"):  # refined sigmas never claim more than the corners support
        assert whole.pose.sigma[k] >= corner.pose.sigma[k] * 0.999


def test_joint_whole_marker_pose_of_a_configuration(smoke):
    from workbench.pose.image import joint_pose_from_images, pose_from_image
    s = load_session(smoke)
    images = [s.frames.read(i) for i in (2, 3)]  # mid_p30: 3000 mm, pitch 30
    dets = [pose_from_image(im, s.layout, s.camera, refine="off") for im in images]
    views = [(s.layout.point_mm(d.rows, d.cols), d.image_px) for d in dets]
    pose, refined = joint_pose_from_images(images, views, s.layout, s.camera, refine="on")
    assert refined and pose.ok and pose.n_points == 50
    assert abs(pose.pitch_deg - 30) < 0.3 and abs(pose.depth_mm - 3000) < 2


def test_a_failing_frame_keeps_the_frames_before_it(session_copy):
    bad = session_copy / "frames" / "00003_mid_p30.png"
    good = bad.read_bytes()
    bad.write_bytes(b"not a png")
    with pytest.raises(UserError, match="00003_mid_p30.png: not a readable image"):
        run_session(session_copy, workers=1, checkpoint_every=6)
    df = read_results_csv(session_copy / "results.csv")  # complete file, frames before the failure
    assert list(df["frame"]) == [0, 1, 2] and df["ok"].all()
    bad.write_bytes(good)
    assert run_session(session_copy, workers=1).n_new == 3


def test_edited_ground_truth_applies_without_force(session_copy):
    run_session(session_copy, workers=1)
    gt = session_copy / "ground_truth.csv"
    gt.write_text(gt.read_text().replace("near_p00,0-1,2000", "near_p00,0-1,2100"))
    res = run_session(session_copy, workers=1)
    assert res.n_new == 0
    df = read_results_csv(session_copy / "results.csv")
    assert (df.loc[:1, "true_depth_mm"] == 2100).all() and (df.loc[:1, "err_depth_mm"] > 95).all()
    assert res.summary.configs[0].truth.true_depth_mm == 2100


def test_robust_refinement_from_session_toml(session_copy):
    p = session_copy / "session.toml"
    p.write_text(p.read_text().replace("robust = false", "robust = true"))
    assert load_session_config(session_copy).robust
    run_session(session_copy, workers=2)
    df = read_results_csv(session_copy / "results.csv")
    assert df["ok"].all() and (df["err_depth_mm"] < 5).all() and (df["err_rot_deg"] < 1.5).all()
    p.write_text(p.read_text().replace("robust = true", 'robust = "yes"'))
    with pytest.raises(UserError, match="robust must be true or false"):
        load_session_config(session_copy)


def test_truncated_results_csv_is_refused(tmp_path):
    from workbench.sessions.results import read_results_csv, results_frame, write_results_csv
    from workbench.errors import UserError
    path = write_results_csv(results_frame([{"frame": 0, "ok": 1}, {"frame": 1, "ok": 1}]), tmp_path / "results.csv")
    text = path.read_text()
    path.write_text(text[: len(text) - 40])  # cut mid-line, as a crash of a foreign writer would
    with pytest.raises(UserError, match="truncated"):
        read_results_csv(path)


@pytest.mark.skipif(os.path.exists("/dev/video7"), reason="this machine has a camera at index 7")
def test_capture_from_a_missing_camera_index_is_one_line(tmp_path):
    """`workbench capture --source 7` with no such camera printed OpenCV's own two `[ WARN:0...]`
    lines (V4L2, FFmpeg) on stderr before the one-line error; capture now opens its source with
    the live view's one opener (workbench.live.source.open_capture), which keeps OpenCV quiet."""
    proc = subprocess.run([sys.executable, "-m", "workbench", "capture", "--source", "7", "--out",
                           str(tmp_path / "s"), "--count", "1"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("workbench: error: 7: OpenCV cannot open this camera"), lines
    assert not (tmp_path / "s" / "frames").exists()


def test_a_session_whose_camera_or_marker_file_is_missing_names_the_session_toml_line(session_copy):
    """session.toml's `camera = "cam.yaml"` (a typo) was told "make one with `workbench calibrate`",
    though the fix is the line in session.toml (the same for the marker)."""
    toml = session_copy / "session.toml"
    text = toml.read_text()
    toml.write_text(text.replace('camera = "camera.yaml"', 'camera = "cam.yaml"'))
    with pytest.raises(UserError, match=r"cam\.yaml: no such camera file; fix camera = \.\.\. in .*session\.toml"):
        run_session(session_copy, workers=1)
    toml.write_text(text.replace('marker = "marker.json"', 'marker = "m.json"'))
    with pytest.raises(UserError, match=r"m\.json: no such marker file; fix marker = \.\.\. in .*session\.toml"):
        run_session(session_copy, workers=1)

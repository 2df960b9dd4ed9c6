"""Error analysis: Eq. 4/5 errors, per-configuration statistics, the
maximum-depth rule on planted limits, acceptance thresholds and bad input."""

import json

import numpy as np
import pytest

from workbench.analysis import (Thresholds, analyse_frames, analyse_session, config_table, frame_errors,
                                load_thresholds, max_detectable_depth)
from workbench.analysis.synthetic import synthetic_results, write_synthetic_session
from workbench.errors import UserError
from workbench.sessions.results import results_frame


def test_eq4_eq5_errors_recomputed_and_angles_wrapped():
    df = results_frame([
        {"frame": 0, "ok": 1, "pitch_deg": -179.0, "true_pitch_deg": 179.0, "depth_mm": 5012.5,
         "true_depth_mm": 5000.0, "x_mm": 3.0, "true_x_mm": -1.0},
        {"frame": 1, "ok": 0, "true_pitch_deg": 10.0, "true_depth_mm": 5000.0, "err_depth_mm": 99.0},
    ])
    out = frame_errors(df)
    assert out.at[0, "err_pitch_deg"] == pytest.approx(2.0)
    assert out.at[0, "err_depth_mm"] == pytest.approx(12.5)
    assert out.at[0, "err_x_mm"] == pytest.approx(4.0)
    assert np.isnan(out.at[1, "err_depth_mm"])  # no pose: counts against detection, not accuracy


def test_config_table_statistics_match_numpy():
    df = frame_errors(synthetic_results(frames_per_config=6, limits_mm={0.0: 4000}, seed=3))
    table = config_table(df)
    assert len(table) == 24
    row = table[table.config == "d2980_p45"].iloc[0]
    g = df[(df.config == "d2980_p45") & (df.ok == 1)]
    e = g["err_depth_mm"].to_numpy()
    assert row.err_depth_mm_mean == pytest.approx(e.mean())
    assert row.err_depth_mm_median == pytest.approx(np.median(e))
    assert row.err_depth_mm_max == pytest.approx(e.max())
    assert row.err_depth_mm_std == pytest.approx(e.std(ddof=1))
    assert row.sigma_depth_mm_mean == pytest.approx(g.sigma_depth_mm.mean())
    assert row.within_3sigma_depth == pytest.approx(np.mean(e <= 3 * g.sigma_depth_mm.to_numpy()))
    far = table[table.config == "d4506_p0"].iloc[0]
    assert far.detection_rate == pytest.approx(2 / 6) and far.frames == 6 and far.detected == 2
    assert list(table.pitch_group_deg.unique()) == [0.0, 45.0]


def test_max_depth_finds_planted_detection_limit_and_jump():
    df = synthetic_results(limits_mm={0.0: 6100, 45.0: 4600}, failure={0.0: "detection", 45.0: "jump"},
                           frames_per_config=10, seed=1)
    md = {m.pitch_group_deg: m for m in max_detectable_depth(config_table(frame_errors(df)))}
    assert md[0.0].depth_mm == 6032 and md[0.0].ended_by == "detection-rate"
    assert md[0.0].first_failing_config == "d6541_p0" and md[0.0].first_failing_depth_mm == 6541
    assert md[45.0].depth_mm == 4506 and md[45.0].ended_by == "jump"
    assert md[45.0].first_failing_config == "d5015_p45"
    assert not md[0.0].beyond_tested


def test_max_depth_with_no_failure_is_the_deepest_tested():
    for seed in range(5):  # the jump test must not fire on the natural depth^2 growth
        md = max_detectable_depth(config_table(frame_errors(synthetic_results(seed=seed))))
        assert [m.depth_mm for m in md] == [7558, 7558]
        assert all(m.beyond_tested and m.ended_by == "none" for m in md)


def test_tolerance_ends_range():
    df = synthetic_results(limits_mm={0.0: 3000}, failure={0.0: "jump"}, pitches_deg=(0.0,), seed=2)
    md = max_detectable_depth(config_table(frame_errors(df)),
                              Thresholds(depth_tolerance_mm=1.0, k_mad=1e9).rule())[0]
    assert md.ended_by == "tolerance" and md.depth_mm == 2980


def test_pass_fail_flips_when_threshold_tightened():
    df = synthetic_results(seed=4)
    loose = analyse_frames(df, Thresholds(max_pitch_error_deg=20, max_depth_error_mm=100, required_depth_mm=7000))
    assert loose.passed and all(c.passed for c in loose.criteria)
    measured = next(c for c in loose.criteria if c.name == "max |depth error|").measured
    tight = analyse_frames(df, Thresholds(max_pitch_error_deg=20, max_depth_error_mm=measured * 0.99,
                                          required_depth_mm=7000))
    row = next(c for c in tight.criteria if c.name == "max |depth error|")
    assert not tight.passed and not row.passed and row.margin == pytest.approx(-measured * 0.01)
    deep = analyse_frames(df, Thresholds(max_pitch_error_deg=20, max_depth_error_mm=100, required_depth_mm=8000))
    rows = [c for c in deep.criteria if c.name.startswith("max detectable depth")]
    assert len(rows) == 2 and not any(c.passed for c in rows) and rows[0].margin == pytest.approx(-442)


def test_criteria_measured_only_in_working_range():
    df = synthetic_results(limits_mm={0.0: 5000, 45.0: 5000}, failure={0.0: "jump", 45.0: "jump"}, seed=5)
    a = analyse_frames(df, Thresholds(required_depth_mm=None, max_depth_error_mm=1000))
    row = next(c for c in a.criteria if c.name == "max |depth error|")
    inside = a.frames[(a.frames.true_depth_mm <= 4506) & (a.frames.ok == 1)]
    assert row.measured == pytest.approx(inside.err_depth_mm.max())


def test_thresholds_files(tmp_path):
    (tmp_path / "t.toml").write_text("[thresholds]\nmax_depth_error_mm = 30\nrequired_depth_mm = 'none'\n")
    th = load_thresholds(tmp_path / "t.toml")
    assert th.max_depth_error_mm == 30 and th.required_depth_mm is None and th.max_pitch_error_deg == 8.5
    (tmp_path / "t.json").write_text(json.dumps({"max_pitch_error_deg": 5, "min_detection_rate": 90}))
    th = load_thresholds(tmp_path / "t.json")
    assert th.max_pitch_error_deg == 5 and th.min_detection_rate == pytest.approx(0.9)
    for name, text, words in (("bad.toml", "max_depth_error_mm = = 3", "not valid TOML"),
                              ("bad.json", "{max: 1", "not valid JSON"),
                              ("typo.toml", "max_depth_err_mm = 3", "unknown threshold"),
                              ("word.toml", "max_depth_error_mm = 'big'", "must be a number")):
        (tmp_path / name).write_text(text)
        with pytest.raises(UserError, match=words) as exc:
            load_thresholds(tmp_path / name)
        assert name in str(exc.value) and "\n" not in str(exc.value)


def test_session_thresholds_and_bad_sessions(tmp_path):
    df = synthetic_results(seed=6, frames_per_config=4)
    s = write_synthetic_session(tmp_path / "s1", df, thresholds="depth_mm = 12.5\norientation_deg = 6.0\n")
    a = analyse_session(s)
    assert a.thresholds.max_depth_error_mm == 12.5 and a.thresholds.max_pitch_error_deg == 6 and a.info["site"] == "Test yard"
    assert a.info["camera"].endswith("camera.yaml")
    (s / "results.csv").unlink()
    with pytest.raises(UserError, match="run the session first"):
        analyse_session(s)
    (s / "results.csv").write_text("")
    with pytest.raises(UserError, match="results.csv"):
        analyse_session(s)
    full = df.to_csv(index=False)
    (s / "results.csv").write_text(full[: len(full) // 3].rsplit("\n", 1)[0][:-7])
    with pytest.raises(UserError, match="results.csv"):
        analyse_session(s)
    blind = df.copy()
    blind[["true_depth_mm", "true_pitch_deg", "true_roll_deg", "true_yaw_deg"]] = np.nan
    s2 = write_synthetic_session(tmp_path / "s2", blind, with_ground_truth=False)
    with pytest.raises(UserError, match="ground_truth"):
        analyse_session(s2)
    with pytest.raises(UserError, match="session.toml"):
        analyse_session(tmp_path)


def test_groups_by_depth_and_pitch():
    df = frame_errors(synthetic_results(frames_per_config=3, seed=8))
    by_pitch = config_table(df, by="pitch")
    assert list(by_pitch.config) == ["p0", "p45"] and list(by_pitch.frames) == [36, 36]
    ok45 = df[(df.true_pitch_deg == 45) & (df.ok == 1)]
    assert by_pitch.iloc[1].err_depth_mm_max == pytest.approx(ok45.err_depth_mm.max())
    by_depth = config_table(df, by="depth")
    assert len(by_depth) == 12 and (by_depth.frames == 6).all()
    assert len(analyse_frames(synthetic_results(seed=8)).summary()["by_depth"]) == 12

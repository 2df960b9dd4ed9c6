"""Pose accuracy on the paper-2021 synthetic session (issue 5 targets).

Renders the preset (parts depth and pitch by default; 5 frames per configuration), runs the
session (detection + corner LM + whole-marker refinement when available) and prints, per
configuration: rotation error per frame mean/max for

* ``cv``: OpenCV ``solvePnP`` (iterative LM) on the detected points — the peer,
* ``lm``: workbench corner-only pose (EPnP/IPPE + LM) on the same points,
* ``wb``: the run's pose (corner LM + whole-marker refinement),

the joint estimates per configuration (corner Eq. 3 summed over frames; fused per-frame
``wb`` poses), depth error mean/max, and the honesty of the sigmas. Then the issue's targets
with PASS/FAIL.

    nice .venv/bin/python benchmarks/bench_pose.py [--out DIR] [--parts depth,pitch] [--frames 5]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from workbench.pose.angles import rotation_angle_deg, rotation_from_euler
from workbench.pose.estimate import estimate_pose
from workbench.sessions.results import read_results_csv
from workbench.sessions.points import read_points_csv
from workbench.sessions.run import run_session
from workbench.sessions.session import load_session
from workbench.simulate.presets import preset
from workbench.simulate.session import simulate_session


def corner_only(session, points, df):
    """Per-frame rotation and depth errors of OpenCV solvePnP and of workbench corner LM."""
    cam, lay = session.camera, session.layout
    c3 = np.array([*lay.centre_mm(), 0.0])
    out = []
    for rec in df[df["ok"] == 1].to_dict("records"):
        f = int(rec["frame"])
        if f not in points:
            continue
        _, _, board, img = points[f]
        R_true = rotation_from_euler(rec["true_roll_deg"], rec["true_pitch_deg"], rec["true_yaw_deg"])
        obj = np.column_stack([board, np.zeros(len(board))])
        ok, rv, tv = cv2.solvePnP(obj, img, cam.K, cam.dist, flags=cv2.SOLVEPNP_ITERATIVE)
        Rc = cv2.Rodrigues(rv)[0]
        p = estimate_pose(board, img, cam, centre_mm=lay.centre_mm())
        out.append({"frame": f, "cv_rot": rotation_angle_deg(R_true, Rc),
                    "cv_depth": abs((Rc @ c3 + tv.ravel())[2] - rec["true_depth_mm"]),
                    "lm_rot": rotation_angle_deg(R_true, p.R), "lm_depth": abs(p.depth_mm - rec["true_depth_mm"]),
                    "lm_sigma_pitch": p.sigma["pitch_deg"], "lm_err_pitch": p.pitch_deg - rec["true_pitch_deg"]})
    return pd.DataFrame(out)


def honesty(err, sigma):
    """(share within 3 sigma, RMS of err/sigma frame by frame)."""
    e, s = np.asarray(err, float), np.asarray(sigma, float)
    m = np.isfinite(e) & np.isfinite(s)
    e, s = e[m], s[m]
    return float(np.mean(np.abs(e) <= 3 * s)), float(np.sqrt(np.mean((e / s) ** 2)))


def detector_floor(session, points, df, seed0=0):
    """Per depth configuration at pitch 0: detected vs true saddle points of its first frame
    (re-rendered with the same seed) and the corner-only rotation error from each."""
    from workbench.pose.angles import pose_looking_at_centre
    from workbench.simulate.presets import SESSION_OPTIONS
    from workbench.simulate.scene import render_scene

    lay, cam = session.layout, session.camera
    d0 = df[df["config"].str.startswith("depth_") & (df["true_pitch_deg"] == 0)]
    labels = list(dict.fromkeys(d0["config"]))
    print("detector floor (first frame per config): point error RMS px, rotation error from detected / true points")
    for label in labels:
        rec = d0[d0["config"] == label].iloc[0]
        f = int(rec["frame"])
        if f not in points:
            continue
        R, t = pose_looking_at_centre(lay.centre_mm(), rec["true_depth_mm"])
        seed = seed0 + 1000 * list(dict.fromkeys(df["config"])).index(label)  # as simulate_session
        r = render_scene(lay, cam, R, t, SESSION_OPTIONS, seed)
        rows, cols, board, img = points[f]
        truth = r.points_px[rows * (lay.cols + 1) + cols]
        p_det = estimate_pose(board, img, cam, centre_mm=lay.centre_mm())
        p_true = estimate_pose(board, truth, cam, centre_mm=lay.centre_mm())
        err = np.sqrt(np.mean(np.sum((img - truth) ** 2, axis=1)))
        print(f"  {label:20s} {err:6.3f} px   {rotation_angle_deg(R, p_det.R):5.2f} / "
              f"{rotation_angle_deg(R, p_true.R):7.4f} deg")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/workbench-bench-pose-ss16", help="session folder (reused if present)")
    ap.add_argument("--parts", default="depth,pitch")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="rerun every frame of an existing session")
    args = ap.parse_args()
    out = Path(args.out)
    t0 = time.monotonic()
    if not (out / "session.toml").exists():
        simulate_session(preset("paper-2021", args.parts.split(",")), out, frames_per_config=args.frames,
                         seed=args.seed, workers=args.workers)
    t1 = time.monotonic()
    res = run_session(out, workers=args.workers, force=args.force)
    t2 = time.monotonic()
    session = load_session(out, check_size=False)
    df = read_results_csv(out / "results.csv")
    co = corner_only(session, read_points_csv(out / "points.csv"), df)
    df = df.merge(co, on="frame", how="left")
    summary = {c["config"]: c for c in res.summary.to_dict()["configs"]}
    print(f"# bench_pose {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC; {len(df)} frames, "
          f"{res.summary.n_refined} whole-marker refined; render {t1 - t0:.0f} s, run {t2 - t1:.0f} s")
    cols = ["config", "ok", "rot cv", "rot lm", "rot wb", "joint lm", "joint wb", "fused wb", "depth cv",
            "depth wb", "sig_p wb"]
    print("rotation error per frame mean/max (deg); joint estimates per configuration (deg); "
          "depth error per frame mean/max (mm); mean sigma of pitch (deg)")
    print(f"{cols[0]:20s} {cols[1]:>3s} " + " ".join(f"{c:>11s}" for c in cols[2:]))
    for label, g in df.groupby("config", sort=False):
        j, fz, jm = summary[label]["joint"], summary[label]["fused"], summary[label].get("joint_marker") or {}
        mm = lambda c: f"{g[c].mean():5.2f}/{g[c].max():5.2f}"  # noqa: E731
        print(f"{label:20s} {int(g['ok'].sum()):3d} {mm('cv_rot')} {mm('lm_rot')} {mm('err_rot_deg')} "
              f"{j.get('err_rot_deg', np.nan):11.2f} {jm.get('err_rot_deg', np.nan):11.2f} "
              f"{fz.get('err_rot_deg', np.nan):11.2f} "
              f"{mm('cv_depth')} {mm('err_depth_mm')} {g['sigma_pitch_deg'].mean():11.3f}")
    print()
    d0 = df[df["config"].str.startswith("depth_") & (df["true_pitch_deg"] == 0)]
    checks = []
    if len(d0):
        joints = [summary[c]["joint"].get("err_rot_deg", np.nan) for c in d0["config"].unique()]
        fused = [summary[c]["fused"].get("err_rot_deg", np.nan) for c in d0["config"].unique()]
        jwb = [(summary[c].get("joint_marker") or {}).get("err_rot_deg", np.nan) for c in d0["config"].unique()]
        jwb_depth = [(summary[c].get("joint_marker") or {}).get("err_depth_mm", np.nan) for c in d0["config"].unique()]
        for name, col in (("cv", "cv_rot"), ("lm", "lm_rot"), ("wb", "err_rot_deg")):
            print(f"depth configs pitch 0, {name}: rotation per frame mean {d0[col].mean():.2f} max {d0[col].max():.2f} deg")
        print(f"depth configs pitch 0: joint corner max {np.nanmax(joints):.2f} deg, fused wb max "
              f"{np.nanmax(fused):.2f} deg, joint whole-marker max {np.nanmax(jwb) if np.isfinite(jwb).any() else np.nan:.2f} deg "
              f"(mean {np.nanmean(jwb) if np.isfinite(jwb).any() else np.nan:.2f}; depth max "
              f"{np.nanmax(jwb_depth) if np.isfinite(jwb_depth).any() else np.nan:.2f} mm)")
        print(f"depth configs pitch 0: depth error cv mean {d0['cv_depth'].mean():.2f} max {d0['cv_depth'].max():.2f}; "
              f"wb mean {d0['err_depth_mm'].mean():.2f} max {d0['err_depth_mm'].max():.2f} mm")
        print(f"ratio wb/cv rotation mean {d0['err_rot_deg'].mean() / d0['cv_rot'].mean():.2f}, "
              f"depth mean {d0['err_depth_mm'].mean() / d0['cv_depth'].mean():.2f}")
        checks += [("rotation per frame mean <= 1.0 deg", d0["err_rot_deg"].mean(), 1.0),
                   ("rotation per frame max <= 3.0 deg", d0["err_rot_deg"].max(), 3.0),
                   ("joint per config max <= 1.5 deg (joint whole-marker, else fused)",
                    np.nanmax(jwb) if np.isfinite(jwb).any() else np.nanmax(fused), 1.5),
                   ("depth per frame mean <= 3 mm", d0["err_depth_mm"].mean(), 3.0),
                   ("depth per frame max <= 10 mm", d0["err_depth_mm"].max(), 10.0)]
    ps = df[df["config"].str.startswith("pitch_") & (df["true_pitch_deg"] >= 20)]
    if len(ps):
        print(f"pitch sweep >= 20 deg: rotation max cv {ps['cv_rot'].max():.2f} lm {ps['lm_rot'].max():.2f} "
              f"wb {ps['err_rot_deg'].max():.2f} deg")
        checks.append(("pitch sweep >= 20 deg rotation max <= 1.0 deg", ps["err_rot_deg"].max(), 1.0))
    detector_floor(session, read_points_csv(out / "points.csv"), df, args.seed)
    ok = df[df["ok"] == 1]
    for q, err, sig in (("pitch", ok["pitch_deg"] - ok["true_pitch_deg"], ok["sigma_pitch_deg"]),
                        ("depth", ok["depth_mm"] - ok["true_depth_mm"], ok["sigma_depth_mm"])):
        share, ratio = honesty(err, sig)
        print(f"honesty {q} (wb): {100 * share:.0f} % within 3 sigma, RMS of error/sigma {ratio:.2f}")
        checks += [(f"{q}: >= 90 % within 3 sigma", -share, -0.9), (f"{q}: RMS error/sigma <= 1.5", ratio, 1.5)]
        per_cfg = [np.sqrt(np.mean(np.square(err[g.index]))) / g.mean() for _, g in sig.groupby(ok["config"])]
        print(f"  per configuration RMS error / mean sigma: median {np.median(per_cfg):.2f}, max {np.max(per_cfg):.2f}")
    share, ratio = honesty(ok["lm_err_pitch"], ok["lm_sigma_pitch"])
    print(f"honesty pitch (corner lm, own sigma): {100 * share:.0f} % within 3 sigma, RMS of error/sigma {ratio:.2f}")
    print()
    for name, value, limit in checks:
        print(f"{'PASS' if value <= limit else 'FAIL'}  {name}: {abs(value):.3g}")
    (out / "bench_pose.json").write_text(json.dumps({"checks": [(n, float(abs(v)), bool(v <= lim))
                                                                for n, v, lim in checks]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

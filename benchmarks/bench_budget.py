"""Error budget validation on renders with known truth (issue 11).

A yard user calibrates from N views (6, 10, 20; ``workbench.study.yard.calibrate_yard``: the
paper's camera renders the 228 mm marker as the board, the CALTag detector finds it, Zhang
calibration with its covariance), then poses the paper's 12 depth configurations at pitch 0 and
a pitch sweep (10-60 deg at 4 m), rendered through the *true* camera, with the *estimated* one
(``pose_from_image``: detector, corner LM, whole-marker refinement, budget). Per view count,
pooled over ``--calibrations`` calibrations (fresh poses and noise each):

* coverage: share of frames with |error| <= 3 sigma and RMS(error / sigma) for depth, pitch and
  rotation (geodesic angle against sigma_rotation, the RMS of the angle), with the sigma of
  the corners term alone, corners + camera, and (on prints rendered at a random scale drawn
  from a 0.5 mm ruler's reading over the 100 mm bar, posed with that measurement) corners +
  camera + print; the last column also compares with a truth measured by the paper's
  instruments (laser rangefinder 1 mm, angle ruler 1/30 deg: truth + their noise, sigma
  with the truth term);
* Monte Carlo: ``--mc`` calibrations from 10 yard views, each a new session (poses and image
  noise); the spread of the pose bias (exact projections posed with each estimated camera, and
  the refined pose of one fixed rendered frame) against the camera term; the same with fresh
  Gaussian noise on the true points of one set of views (the propagation's own check); and, as
  a diagnostic, one set of views with fresh image noise only (the detector's systematic error
  then stays fixed).

Targets: >= 90 % within 3 sigma and 0.6 <= RMS(err/sigma) <= 1.5 per quantity; MC spread / camera
term within 25 %.

    nice .venv/bin/python benchmarks/bench_budget.py [--calibrations 8] [--mc 60] [--frames 2]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import datetime as dt  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402

import numpy as np  # noqa: E402

from workbench.calibration.core import calibrate_views  # noqa: E402
from workbench.calibration.fit import CalibrationOptions, View  # noqa: E402
from workbench.camera import CameraModel, paper_camera  # noqa: E402
from workbench.caltag.layout import Layout, PrintMeasurement, create_layout  # noqa: E402
from workbench.parallel import imap_ordered  # noqa: E402
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg  # noqa: E402
from workbench.pose.estimate import estimate_pose  # noqa: E402
from workbench.pose.image import pose_from_image  # noqa: E402
from workbench.pose.printed import reading_sigma_mm  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.stats import robust_sigma  # noqa: E402
from workbench.simulate.presets import PAPER_DEPTHS_MM, SESSION_OPTIONS  # noqa: E402
from workbench.simulate.scene import render_scene  # noqa: E402
from workbench.simulate.calibration_set import plan_views  # noqa: E402
from workbench.study.yard import calibrate_yard  # noqa: E402

QUANTITIES = ("depth_mm", "pitch_deg", "rotation_deg")
#: The paper's instruments: laser rangefinder 1 mm, angle ruler 1/30 deg per axis (rotation: RMS angle).
TRUTH_SIGMA = {"depth_mm": 1.0, "pitch_deg": 1.0 / 30, "rotation_deg": np.sqrt(3) / 30}
READ_MM, BAR_MM = 0.5, 100.0
LAYOUT = create_layout(4, 4, 45.6)


@dataclass(frozen=True)
class Frame:
    """A rendered frame: image, true pose (depth, pitch, R) and the print it shows."""

    image: np.ndarray
    depth_mm: float
    pitch_deg: float
    R: np.ndarray
    layout: Layout       # what pose is told (nominal, or with the print measurement)


def _render(job) -> Frame:
    depth, pitch, seed, scale = job
    printed = create_layout(4, 4, 45.6 * scale)   # the print the camera sees (same codes)
    R, t = pose_looking_at_centre(printed.centre_mm(), depth, 0.0, pitch, 0.0)
    image = render_scene(printed, paper_camera(), R, t, SESSION_OPTIONS, seed).image
    told = LAYOUT if scale == 1.0 else replace(LAYOUT, measured=PrintMeasurement(BAR_MM, None, BAR_MM, READ_MM))
    return Frame(image, depth, pitch, R, told)


def render_frames(frames: int, print_sigma: float, seed: int, workers) -> list[Frame]:
    """12 depth configurations at pitch 0 and pitch 10-60 at 4 m, ``frames`` each; with
    ``print_sigma`` > 0 each frame shows a print scaled by 1 + N(0, print_sigma)."""
    rng = np.random.default_rng(seed)
    configs = [(d, 0.0) for d in PAPER_DEPTHS_MM] + [(4000.0, float(p)) for p in range(10, 61, 10)]
    jobs = [(d, p, seed * 10000 + 100 * i + k, 1.0 + print_sigma * rng.normal() if print_sigma else 1.0)
            for i, (d, p) in enumerate(configs) for k in range(frames)]
    return list(imap_ordered(_render, jobs, workers=workers))


def _pose(job) -> dict | None:
    frame, camera = job
    p = pose_from_image(frame.image, frame.layout, camera).pose
    if not p.ok:
        return None
    err = {"depth_mm": p.depth_mm - frame.depth_mm, "pitch_deg": p.pitch_deg - frame.pitch_deg,
           "rotation_deg": rotation_angle_deg(frame.R, p.R)}
    return {"depth": frame.depth_mm, "pitch": frame.pitch_deg, "err": err,
            "terms": {t: {q: p.sigma_terms[t][q] for q in QUANTITIES} for t in p.sigma_terms}}


def _sigma(row: dict, terms, q: str, with_truth: bool = False) -> float:
    var = sum(row["terms"][t][q] ** 2 for t in terms) + (TRUTH_SIGMA[q] ** 2 if with_truth else 0.0)
    return float(np.sqrt(var))


def coverage(rows: list[dict], terms, with_truth: bool = False, rng=None) -> dict:
    """Per quantity: (share within 3 sigma, RMS error / sigma). With the truth term the truth is
    read by the instruments (their noise added to the error)."""
    out = {}
    for q in QUANTITIES:
        e = np.array([r["err"][q] for r in rows])
        if with_truth and q == "rotation_deg":   # the truth's own rotation error, a random 3-D vector
            u = rng.normal(size=(len(e), 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            e = np.linalg.norm(e[:, None] * u + rng.normal(0, TRUTH_SIGMA[q] / np.sqrt(3), (len(e), 3)), axis=1)
        elif with_truth:
            e = e + rng.normal(0, TRUTH_SIGMA[q], len(e))
        s = np.array([_sigma(r, terms, q, with_truth) for r in rows])
        z = np.abs(e) / s
        out[q] = (float(np.mean(z <= 3)), float(np.sqrt(np.mean(z ** 2))))
    return out


def validate(args) -> dict:
    nominal = render_frames(args.frames, 0.0, 1, args.workers)
    s_print = reading_sigma_mm(READ_MM) / BAR_MM
    scaled = render_frames(args.frames, s_print, 2, args.workers)
    print(f"rendered {len(nominal)} + {len(scaled)} frames (print scale sigma {100 * s_print:.2f} %)", flush=True)
    cam_true = paper_camera()
    results = {}
    rng = np.random.default_rng(7)
    header = (f"{'views':>5} {'term set':<28} " + " ".join(f"{q:>16}" for q in QUANTITIES))
    print("coverage: share within 3 sigma / RMS(error/sigma), pooled over calibrations and frames")
    print(header)
    for n_views in (6, 10, 20):
        rows_nom, rows_print, cal_rms, design = [], [], [], []
        for k in range(args.calibrations):
            cal = calibrate_yard(cam_true, LAYOUT, n_views, seed=100 * n_views + k, options=BENCHMARK_OPTIONS,
                                 workers=args.workers)
            cal_rms.append(cal.fit.rms_px)
            design.append(cal.design_effect)
            rows_nom += [r for r in imap_ordered(_pose, [(f, cal.camera) for f in nominal], workers=args.workers) if r]
            rows_print += [r for r in imap_ordered(_pose, [(f, cal.camera) for f in scaled], workers=args.workers) if r]
        table = {"corners": coverage(rows_nom, ("corners",)),
                 "corners + camera": coverage(rows_nom, ("corners", "camera")),
                 "corners + camera + print": coverage(rows_print, ("corners", "camera", "print")),
                 "all + truth (instrument)": coverage(rows_print, ("corners", "camera", "print"), True, rng)}
        for name, cov in table.items():
            print(f"{n_views:>5} {name:<28} " + " ".join(f"{100 * cov[q][0]:7.0f} % / {cov[q][1]:4.2f}"
                                                          for q in QUANTITIES), flush=True)
        results[n_views] = {"coverage": table, "frames": len(rows_nom), "calibration_rms_px": cal_rms,
                            "design_effect": design,
                            "dominant": _dominant(rows_nom + rows_print)}
        print(f"{'':>5} dominant term by depth band: {results[n_views]['dominant']}; calibration design effect "
              + " ".join(f"{c:.2f}" for c in design), flush=True)
    return results


def _dominant(rows) -> dict:
    """Which term dominates the depth, pitch and rotation sigma at near (< 3.5 m), mid, far (> 5.5 m)."""
    out = {}
    for band, (lo, hi) in {"near": (0, 3500), "mid": (3500, 5500), "far": (5500, 1e9)}.items():
        sel = [r for r in rows if lo <= r["depth"] < hi and "print" in r["terms"]
               and np.isfinite(r["terms"]["print"]["depth_mm"])]
        if not sel:
            continue
        out[band] = {q: max(("corners", "camera", "print"),
                            key=lambda t: float(np.mean([r["terms"][t][q] ** 2 for r in sel]))) for q in QUANTITIES}
    return out


MC_DEPTHS_MM = (2000.0, 4500.0, 7500.0)


def _exact_points_bias(camera: CameraModel, cam_true: CameraModel | None = None, layout: Layout = LAYOUT,
                       depths_mm=MC_DEPTHS_MM) -> list[dict]:
    """Pose error of exact projections (``cam_true``, default the paper camera, and ``layout``)
    posed with ``camera``, at 3 depths and 2 pitches (:data:`CASES` order)."""
    cam_true = cam_true or paper_camera()
    out = []
    for depth in depths_mm:
        for pitch in (0.0, 30.0):
            R, t = pose_looking_at_centre(layout.centre_mm(), depth, 0.0, pitch, 0.0)
            px = cam_true.project(layout.points_3d_mm(), R, t)
            p = estimate_pose(layout.points_mm(), px, camera, centre_mm=layout.centre_mm())
            out.append({"err": {"depth_mm": p.depth_mm - depth, "pitch_deg": p.pitch_deg - pitch,
                                "yaw_deg": p.yaw_deg},
                        "sigma": {q: p.sigma_terms["camera"][q] for q in ("depth_mm", "pitch_deg", "yaw_deg")}})
    return out


def _points_calibration(seed: int, noise_px: float) -> CameraModel:
    """The 10 yard views of the MC with exact points plus fresh Gaussian noise."""
    cam = paper_camera()
    views = []
    rng = np.random.default_rng(seed)
    for i, v in enumerate(plan_views(cam, LAYOUT, 10, seed=1)):
        px = cam.project(LAYOUT.points_3d_mm(), v.R, v.t)
        ok = (px[:, 0] > 3) & (px[:, 0] < cam.width - 4) & (px[:, 1] > 3) & (px[:, 1] < cam.height - 4)
        views.append(View(f"v{i}", px[ok] + rng.normal(0, noise_px, (int(ok.sum()), 2)), LAYOUT.points_3d_mm()[ok]))
    return calibrate_views(views, cam.size, CalibrationOptions()).camera


def case_names(depths_mm=MC_DEPTHS_MM) -> list[str]:
    """Names of :func:`_exact_points_bias`'s cases, e.g. ``2 m pitch 30``."""
    return [f"{d / 1000:g} m pitch {p:g}" for d in depths_mm for p in (0.0, 30.0)]


CASES = case_names()
#: The frontal board at 7.5 m is nearly planar-ambiguous: a perturbed camera flips some poses to the
#: other solution, a bimodal bias no linear term describes (the corners term's mixture widening does).
AMBIGUOUS_CASE = "7.5 m pitch 0"


def _spread(biases: list[list[dict]]) -> dict:
    """Per quantity and case: std of the bias over calibrations / RMS of the predicted camera sigma,
    the same with the robust std (1.4826 MAD), and the std of each calibration's own z-score
    (bias / that calibration's sigma: the check that does not mix calibrations of different
    quality)."""
    out: dict = {}
    if not biases:
        return out
    for q in ("depth_mm", "pitch_deg", "yaw_deg"):
        plain, robust, zstd = [], [], []
        for case in range(len(biases[0])):
            e = np.array([b[case]["err"][q] for b in biases])
            sig = np.array([b[case]["sigma"][q] for b in biases])
            s = float(np.sqrt(np.mean(sig ** 2)))
            plain.append(float(np.std(e) / s))
            robust.append(robust_sigma(e) / s)
            zstd.append(float(np.std(e / sig)))
        out[q] = {"std": plain, "robust": robust, "z": zstd}
    return out


def _print_spread(label: str, spread: dict, cases) -> None:
    print(f"  {label}  [std / RMS sigma (robust) z-std]")
    print(f"    {'':<10} " + " ".join(f"{c:>19}" for c in cases))
    for q, r in spread.items():
        print(f"    {q:<10} " + " ".join(f"{a:6.2f} ({b:4.2f}) {z:4.2f}" for a, b, z in
                                      zip(r["std"], r["robust"], r["z"])), flush=True)


def monte_carlo(args) -> dict:
    """Spread of the pose bias over calibrations against the camera term (module doc)."""
    cam_true = paper_camera()
    t0 = time.monotonic()
    depths = (PAPER_DEPTHS_MM[0], PAPER_DEPTHS_MM[5], PAPER_DEPTHS_MM[-1])
    fixed = list(imap_ordered(_render, [(d, 0.0, 30000 + i, 1.0) for i, d in enumerate(depths)], workers=args.workers))
    fresh, same, refined, rms, design = [], [], [], [], []
    for k in range(args.mc):
        # a new yard session (poses and noise), and the same 10 views with fresh image noise only
        cal = calibrate_yard(cam_true, LAYOUT, 10, seed=7000 + k, options=BENCHMARK_OPTIONS, workers=args.workers)
        rms.append(cal.fit.rms_px)
        design.append(cal.design_effect)
        fresh.append(_exact_points_bias(cal.camera))
        rows = [r for r in imap_ordered(_pose, [(f, cal.camera) for f in fixed], workers=args.workers) if r]
        refined.append([{"err": {"depth_mm": r["err"]["depth_mm"], "pitch_deg": r["err"]["pitch_deg"], "yaw_deg": 0.0},
                         "sigma": {"depth_mm": r["terms"]["camera"]["depth_mm"],
                                   "pitch_deg": r["terms"]["camera"]["pitch_deg"], "yaw_deg": 1.0}} for r in rows])
        if k < args.same_views:
            same.append(_exact_points_bias(calibrate_yard(cam_true, LAYOUT, 10, seed=1, noise_seed=5000 + k,
                                                          options=BENCHMARK_OPTIONS, workers=args.workers).camera))
    noise = float(np.median(rms))
    pts = [_exact_points_bias(_points_calibration(9000 + k, noise)) for k in range(args.mc_points)]
    out = {"cases": CASES, "fresh_sessions": _spread(fresh), "points": _spread(pts),
           "same_views_fresh_noise": _spread(same) if same else {},
           "refined_frames": {q: v for q, v in _spread(refined).items() if q != "yaw_deg"},
           "calibration_rms_px": noise, "design_effect": design, "calibrations": {"fresh": args.mc, "points": args.mc_points, "same": len(same)},
           "seconds": time.monotonic() - t0}
    print(f"Monte Carlo: std of the pose bias over calibrations / RMS camera-term sigma (robust std in brackets); "
          f"10 yard views, calibration RMS median {noise:.3f} px, design effect median {np.median(design):.2f} "
          f"({min(design):.2f}-{max(design):.2f})")
    _print_spread(f"{args.mc_points} calibrations of one set of views, exact points + {noise:.3f} px Gaussian noise",
                  out["points"], CASES)
    _print_spread(f"{args.mc} calibrations, a new rendered yard session each (poses + noise)", out["fresh_sessions"], CASES)
    if same:
        _print_spread(f"{len(same)} calibrations of one set of rendered views, fresh image noise only",
                      out["same_views_fresh_noise"], CASES)
    _print_spread("refined pose of one rendered frame per depth (pitch 0), a new yard session each",
                  out["refined_frames"], [c for c in CASES if c.endswith("pitch 0")])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrations", type=int, default=8, help="calibrations per view count")
    ap.add_argument("--mc", type=int, default=60, help="rendered yard sessions of the Monte Carlo")
    ap.add_argument("--mc-points", type=int, default=300, help="point-noise calibrations of the Monte Carlo")
    ap.add_argument("--same-views", type=int, default=20, help="calibrations of one rendered set, fresh noise only")
    ap.add_argument("--frames", type=int, default=2, help="frames per configuration")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--skip", choices=("coverage", "mc"), help="skip one part")
    ap.add_argument("--out", default="/tmp/workbench-bench-budget.json")
    args = ap.parse_args()
    print(f"# bench_budget {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    t0 = time.monotonic()
    result = {}
    if args.skip != "coverage":
        result["coverage"] = validate(args)
    if args.skip != "mc":
        result["mc"] = monte_carlo(args)
    checks = []
    for n, r in result.get("coverage", {}).items():
        for q, (share, rms) in r["coverage"]["corners + camera + print"].items():
            checks += [(f"{n} views {q}: >= 90 % within 3 sigma", share >= 0.9, share),
                       (f"{n} views {q}: 0.6 <= RMS(err/sigma) <= 1.5", 0.6 <= rms <= 1.5, rms)]
    mc = result.get("mc", {})
    for name in ("points", "fresh_sessions"):
        for q, r in mc.get(name, {}).items():
            ratios = [v for c, v in zip(CASES, r["std"]) if c != AMBIGUOUS_CASE]
            checks.append((f"MC {name} {q} (all but {AMBIGUOUS_CASE}): spread / camera term within 25 %",
                           all(0.75 <= v <= 1.25 for v in ratios), max(ratios, key=lambda v: abs(v - 1))))
            zs = [v for c, v in zip(CASES, r["z"]) if c != AMBIGUOUS_CASE]
            checks.append((f"MC {name} {q} (all but {AMBIGUOUS_CASE}): std of bias / own sigma within 25 % of 1",
                           all(0.75 <= v <= 1.25 for v in zs), max(zs, key=lambda v: abs(v - 1))))
    print()
    for name, ok, value in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {value:.3g}")
    print(f"total {time.monotonic() - t0:.0f} s")
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())

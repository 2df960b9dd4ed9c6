"""Calibration speed and honesty: `workbench calibrate` end to end against a minimal
detection + cv2.calibrateCamera script (fresh processes, interleaved), the PDF's cost,
detection on 1 vs 2 processes, calibrate_views on 25 vs 100 views (and agreement with
OpenCV), and a Monte Carlo check of the reported sigmas and projection uncertainty.

    nice .venv/bin/python benchmarks/bench_calibrate.py [--repeat 5] [--trials 100]

Data: the 25 real photos of $WORKBENCH_SHARED (else ../shared)/reference/circles-ximea (acircles:4x11:20,
44 points each) and 25 synthetic views of a 9 x 7 chessboard grid (48 points).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the reference data helper shared with the tests

from reference_data import reference_dir  # noqa: E402

from workbench.calibration import CalibrationOptions, View, calibrate_views, detect_views, fit_views  # noqa: E402
from workbench.targets import parse_target  # noqa: E402


def best_of(n, func):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t0)
    return min(times), out


def caltag_detection(repeat: int) -> None:
    """Detection where it costs: 12 rendered 1280 x 960 CALTag photos, 1 vs 2 processes."""
    from workbench.caltag.layout import create_layout, save_layout
    from workbench.pose.angles import pose_looking_at_centre
    from workbench.simulate.options import SceneOptions
    from workbench.simulate.scene import render_scene
    layout = create_layout(4, 4, 45.6)
    with tempfile.TemporaryDirectory() as tmp:
        spec = f"caltag:{save_layout(layout, Path(tmp) / 'm.json')}"
        paths = []
        for i in range(12):
            R, t = pose_looking_at_centre(layout.centre_mm(), 900 + 150 * i, 0, 30 * np.sin(i), 30 * np.cos(i),
                                          (40 * np.sin(2 * i), 30 * np.cos(3 * i)))
            paths.append(str(Path(tmp) / f"v{i:02d}.png"))
            cv2.imwrite(paths[-1], render_scene(layout, None, R, t, SceneOptions(), seed=i).image)
        target = parse_target(spec)
        t1, (views, _, _) = best_of(repeat, lambda: detect_views(paths, target, workers=1))
        t2, _ = best_of(repeat, lambda: detect_views(paths, target, workers=2))
    print(f"CALTag detection, {len(paths)} rendered 1280x960 photos ({len(views)} found): 1 process {t1:.2f} s, "
          f"2 processes {t2:.2f} s (speed-up x{t1 / t2:.2f}; {1000 * t2 / len(paths):.0f} ms/image)")


def median_time(n, func) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def end_to_end(photos: list[str], repeat: int) -> None:
    """`workbench calibrate` (no report, then with --report) against a minimal script doing
    detection + cv2.calibrateCamera, each a fresh process, interleaved; medians (issue 12)."""
    exe = str(Path(sys.executable).with_name("workbench"))
    with tempfile.TemporaryDirectory() as tmp:
        ours = [exe, "calibrate", *photos, "--target", "acircles:4x11:20", "--out", f"{tmp}/c.yaml", "--force",
                "--json"]
        peer = [sys.executable, str(ROOT / "benchmarks" / "calibrate_minimal.py"), *photos]
        report = ours + ["--report", f"{tmp}/c.pdf"]
        times: dict[str, list[float]] = {"peer": [], "ours": [], "report": []}
        cpu: dict[str, list[float]] = {"peer": [], "ours": [], "report": []}
        # as an installed package runs: byte code cached (this machine sets PYTHONDONTWRITEBYTECODE,
        # which would make every fresh process recompile the package's ~90 modules); one warm-up each
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        for cmd in (peer, ours, report):
            subprocess.run(cmd, check=True, capture_output=True, env=env)
        for _ in range(repeat):
            for key, cmd in (("peer", peer), ("ours", ours), ("report", report)):
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True, env=env)
                times[key].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[key].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    med = {k: float(np.median(v)) for k, v in times.items()}
    mc = {k: float(np.median(v)) for k, v in cpu.items()}
    print(f"end to end, {len(photos)} photos, medians of {repeat} interleaved runs (fresh processes), wall / CPU:")
    print(f"  minimal script (detection + cv2.calibrateCamera) {med['peer']:.2f} s / {mc['peer']:.2f} s")
    print(f"  workbench calibrate --json (no report)            {med['ours']:.2f} s / {mc['ours']:.2f} s  "
          f"(x{med['ours'] / med['peer']:.2f} wall, x{mc['ours'] / mc['peer']:.2f} CPU)")
    print(f"  workbench calibrate --report                      {med['report']:.2f} s / {mc['report']:.2f} s  "
          f"(the PDF adds {med['report'] - med['ours']:.2f} s wall, {mc['report'] - mc['ours']:.2f} s CPU)")


def synthetic_views(n: int, seed: int = 0) -> tuple[list[View], np.ndarray, np.ndarray]:
    """``n`` views of a 9 x 7 chessboard grid (48 points, 0.05 px noise) by a known camera."""
    rng = np.random.default_rng(seed)
    K = np.array([[820.0, 0, 322.3], [0, 815.0, 238.7], [0, 0, 1]])
    dist = np.array([-0.2, 0.08, 0.001, -0.0005, 0.0])
    board = parse_target("chessboard:8x6:30").object_points()
    out: list[View] = []
    while len(out) < n:
        rvec = rng.uniform(-0.6, 0.6, 3)
        tvec = np.array([*rng.uniform(-120, 20, 2), rng.uniform(500, 900)])
        px, _ = cv2.projectPoints(board, rvec, tvec, K, dist)
        px = px.reshape(-1, 2) + rng.normal(0, 0.05, (len(board), 2))
        if px.min() > 0 and px[:, 0].max() < 639 and px[:, 1].max() < 479:
            out.append(View(f"s{len(out)}", px, board))
    return out, K, dist


def scaling(repeat: int) -> None:
    """calibrate_views on 25 and 100 views (CPU time, medians), and agreement with OpenCV at 100."""
    views, _, _ = synthetic_views(100)
    opts = CalibrationOptions()
    cpu = {}
    for n in (25, 100):
        cpu[n] = []
        for _ in range(repeat):
            t0 = time.process_time()
            res = calibrate_views(views[:n], (640, 480), opts)
            cpu[n].append(time.process_time() - t0)
    t25, t100 = float(np.median(cpu[25])), float(np.median(cpu[100]))
    obj = [v.object_mm.astype(np.float32) for v in views]
    img = [v.image_px.astype(np.float32) for v in views]
    rms, K, dist, *_ = cv2.calibrateCamera(obj, img, (640, 480), None, None)
    dK = float(np.abs(res.camera.K - K).max())
    dd = float(np.abs(res.camera.dist - dist.ravel()[:5]).max())
    print(f"calibrate_views (all diagnostics), CPU medians of {repeat}: 25 views {t25:.3f} s, 100 views {t100:.3f} s "
          f"(x{t100 / t25:.2f}); at 100 views vs cv2.calibrateCamera: |dK| {dK:.1e} px, |d dist| {dd:.1e}, "
          f"|d RMS| {abs(res.fit.rms_px - rms):.1e} px")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--trials", type=int, default=100, help="Monte Carlo trials of the honesty check")
    args = ap.parse_args()
    photos = sorted(str(p) for p in reference_dir("circles-ximea").glob("*.jpg"))
    if not photos:
        print("circles-ximea photos not found", file=sys.stderr)
        return 1
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(the 2-process speed-up needs an idle machine)")
    end_to_end(photos, args.repeat)
    target = parse_target("acircles:4x11:20")
    t1, (views, _, size) = best_of(args.repeat, lambda: detect_views(photos, target, workers=1))
    t2, _ = best_of(args.repeat, lambda: detect_views(photos, target, workers=2))
    print(f"detection, {len(photos)} photos: 1 process {t1:.3f} s, 2 processes {t2:.3f} s "
          f"(speed-up x{t1 / t2:.2f}; {1000 * t2 / len(photos):.1f} ms/image)")
    caltag_detection(args.repeat)
    opts = CalibrationOptions(fix_aspect_ratio=True, fix_principal_point=True, zero_tangent=True)
    obj = [v.object_mm.astype(np.float32) for v in views]
    img = [v.image_px.astype(np.float32) for v in views]
    tc = median_time(args.repeat, lambda: cv2.calibrateCamera(obj, img, size, None, None, flags=opts.flags()))
    tw = median_time(args.repeat, lambda: calibrate_views(views, size, opts))
    print(f"real photos, {len(views)} views: cv2.calibrateCamera {tc:.3f} s, calibrate_views (all diagnostics) "
          f"{tw:.3f} s (x{tw / tc:.2f})")
    scaling(args.repeat)
    syn, K, dist = synthetic_views(25)
    res = calibrate_views(syn, (640, 480), CalibrationOptions(working_distance_mm=700.0))
    truth = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    errs = ", ".join(f"{n} {res.camera.params()[n] - v:+.3f} px ({(res.camera.params()[n] - v) / res.std[n]:+.1f} "
                     "sigma)" for n, v in truth.items())
    print(f"synthetic, 25 views x 48 points (0.05 px noise): recovered - truth: {errs}")
    if args.trials > 1:
        honesty(syn, K, dist, res, args.trials)
    return 0


def honesty(views, K, dist, res, trials: int) -> None:
    """Monte Carlo: the same poses with fresh 0.05 px noise, calibrated ``trials`` times.
    The spread of the estimates against the reported sigmas, and, mrcal's way, the scatter
    of the pixel at which each trial's solution (its intrinsics and its board poses)
    sees a fixed world point at the working distance, against the reported map."""
    from workbench.calibration.diagnostics import _grid_pixels
    from workbench.camera import CameraModel

    rng = np.random.default_rng(1)
    true_cam = CameraModel(640, 480, K, dist)
    Rs = [cv2.Rodrigues(r)[0] for r in res.fit.rvecs]
    clean = [View(v.name, true_cam.project(v.object_mm, R, t), v.object_mm)
             for v, R, t in zip(res.views, Rs, res.fit.tvecs)]
    _, _, px = _grid_pixels((640, 480))
    world = true_cam.rays(px) * res.uncertainty["working_distance_mm"]  # true camera frame = the world
    in_boards = [(world - t) @ R for R, t in zip(Rs, res.fit.tvecs)]
    names = ["fx", "fy", "cx", "cy", "k1"]
    est, sq = [], []
    for _ in range(trials):
        noisy = [View(v.name, v.image_px + rng.normal(0, 0.05, v.image_px.shape), v.object_mm) for v in clean]
        fit = fit_views(noisy, (640, 480), CalibrationOptions())
        p = {"fx": fit.K[0, 0], "fy": fit.K[1, 1], "cx": fit.K[0, 2], "cy": fit.K[1, 2], "k1": fit.dist[0]}
        est.append([p[n] for n in names])
        seen = np.mean([pb @ cv2.Rodrigues(r)[0].T + t for pb, r, t in zip(in_boards, fit.rvecs, fit.tvecs)], axis=0)
        sq.append(np.sum((fit.camera.project(seen) - px) ** 2, axis=1))
    spread = np.std(est, axis=0, ddof=1)
    ratios = ", ".join(f"{n} {s / res.std[n]:.2f}" for n, s in zip(names, spread))
    empirical = np.sqrt(np.mean(sq, axis=0))
    predicted = res.uncertainty["map_px"].ravel()
    print(f"honesty, {trials} noise trials: empirical spread / reported sigma: {ratios}")
    print(f"  projection scatter of a fixed point at {res.uncertainty['working_distance_mm']:.0f} mm: empirical "
          f"mean {empirical.mean():.3f} px, max {empirical.max():.3f} px; reported map mean {predicted.mean():.3f} "
          f"px, max {predicted.max():.3f} px (ratio of means {empirical.mean() / predicted.mean():.2f})")


if __name__ == "__main__":
    sys.exit(main())

"""Detector speed as whole processes: CPU per frame of `workbench detect` against OpenCV's ChArUco.

Frames (1280 x 960, the renderer's clutter, blur, noise, uneven light and JPEG, saved as PNG):

* ``near``: our 228 mm 4 x 4 CALTag marker at 2-6 m, pitch 0/20/40 deg;
* ``far``: the same at 9-13 m;
* ``free``: marker-free scenes (the same clutter with the marker out of view);
* the peer's frames: a ChArUco board with the same 5 x 5 squares and the same pixel size pasted
  into the same background, blurred, noised and JPEG'd alike (``free``: the same marker-free
  frames).

Each side runs as a separate process over a group's PNG files: ``workbench detect --json
--workers 1`` for us, a minimal ``cv2.imread`` + ``cv2.aruco.CharucoDetector.detectBoard`` loop
(this file with ``--charuco``) for the peer. CPU time (user + system of the child, every thread)
per frame = (CPU over all N frames - CPU over the first frame alone) / (N - 1), which cancels the
interpreter start-up and imports; PNG decoding is included on both sides. Repeated, medians
taken. Target: ours <= 0.5 x ChArUco in each group, and ``free`` no slower than ``near``/``far``.

High resolution: the same scenes rendered for a 4000 x 3000 camera with the same field of view
(focal length x 3.125) at 4-16 m: points found at each resolution and the CPU per frame of the
4000 x 3000 run over the 1280 x 960 one (target <= 3), whole processes as above, as PNG (the
target's case) and as JPEG (quality 95, to show the decode's share), with the decode alone
measured apart; and the detection alone in this process (decode excluded).

    nice .venv/bin/python benchmarks/bench_detect_speed.py [--frames 12] [--repeats 3] [--no-highres | --highres-only]
        [--baseline SRC]

``--baseline SRC`` times a second revision's detector (the ``workbench`` package under ``SRC``)
on the same frames in the same run, its repeats alternating with ours and the peer's, and says
whether its detections differ: a before/after that the machine's load hits alike.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from workbench.caltag.detect import detect
from workbench.camera import from_values, paper_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.imageio import read_image
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_at

LAYOUT = create_layout(4, 4, 45.6)
GROUPS = {"near": (2.0, 3.0, 4.0, 5.0, 6.0), "far": (9.0, 10.0, 11.0, 12.0, 13.0), "free": (5.0,)}
HIGHRES_DEPTHS_M = (4.0, 8.0, 12.0, 16.0)
HIGHRES_SCALE = 4000 / 1280
HIGHRES_PASSES = 3


def _charuco_board():
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    return cv2.aruco.CharucoBoard((5, 5), 45.6, 34.2, dictionary)


def charuco_frame(background: np.ndarray, side_px: int, seed: int) -> np.ndarray:
    """The background with a ChArUco 5 x 5 board of ``side_px`` squares side in its centre."""
    margin = max(4, side_px // 10)
    img = _charuco_board().generateImage((side_px + 2 * margin, side_px + 2 * margin), marginSize=margin)
    out = background.copy()
    h, w = out.shape
    y0, x0 = (h - img.shape[0]) // 2, (w - img.shape[1]) // 2
    scaled = (img.astype(np.float32) / 255 * (0.85 - 0.08) + 0.08) * 255
    out[y0:y0 + img.shape[0], x0:x0 + img.shape[1]] = scaled.astype(np.uint8)
    rng = np.random.default_rng(seed)
    out = cv2.GaussianBlur(out, (0, 0), 0.6).astype(np.float32) + rng.normal(0, 0.012 * 255, out.shape)
    _, buf = cv2.imencode(".jpg", np.clip(out, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    return _checked(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), "the peer frame's JPEG")


def _checked(image: np.ndarray | None, what: str) -> np.ndarray:
    """``image``, or an error naming ``what`` could not be decoded."""
    if image is None:
        raise SystemExit(f"{what}: cannot be decoded")
    return image


def imread(path: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """``cv2.imread`` of a frame this benchmark wrote (both sides decode with OpenCV)."""
    return _checked(cv2.imread(path, flags), path)


def write_frames(out: Path, n: int) -> dict[str, tuple[list[str], list[str]]]:
    """``{group: (caltag PNGs, charuco PNGs)}``."""
    groups: dict[str, tuple[list[str], list[str]]] = {}
    for name, depths in GROUPS.items():
        ours, theirs = [], []
        for k in range(n):
            depth = depths[k % len(depths)]
            seed = 1000 * len(groups) + k
            bg = render_at(LAYOUT, depth * 1000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=seed).image
            if name == "free":
                img, peer = bg, bg
            else:
                r = render_at(LAYOUT, depth * 1000, pitch_deg=20 * (k % 3), options=BENCHMARK_OPTIONS, seed=seed)
                img = r.image
                peer = charuco_frame(bg, int(round(5 * 45.6 * r.camera.fx / (depth * 1000))), seed)
            ours.append(str(out / f"{name}_{k:03d}_caltag.png"))
            theirs.append(str(out / f"{name}_{k:03d}_charuco.png"))
            cv2.imwrite(ours[-1], img)
            cv2.imwrite(theirs[-1], peer)
        groups[name] = (ours, theirs)
    return groups


def child_cpu_s(cmd: list[str], source: Path | None = None) -> tuple[float, str]:
    """CPU seconds (user + system, all threads) of one child process, and its stdout; with
    ``source``, ``python -m workbench`` imports the package under that folder (see --baseline)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = None
    if source is not None:  # -m puts the working folder first on the path, PYTHONPATH next
        env = dict(os.environ, PYTHONPATH=str(source.resolve()))
    done = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env,
                          cwd=None if source is None else source.resolve())
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), done.stdout


def ours_cmd(marker: Path, files: list[str]) -> list[str]:
    return [sys.executable, "-m", "workbench", "detect", *files, "--marker", str(marker), "--json", "--workers", "1"]


def charuco_cmd(files: list[str]) -> list[str]:
    return [sys.executable, __file__, "--charuco", *files]


def per_frame_ms(make_cmd, files: list[str], repeats: int) -> tuple[float, str]:
    """Median CPU ms per frame with start-up cancelled, and the stdout of the full run."""
    values, out = [], ""
    for _ in range(repeats):
        value, out = one_repeat_ms(make_cmd, files)
        values.append(value)
    return statistics.median(values), out


def one_repeat_ms(make_cmd, files: list[str], source: Path | None = None) -> tuple[float, str]:
    """CPU ms per frame of one repeat (all files, less the first file alone), and its stdout."""
    full, out = child_cpu_s(make_cmd(files), source)
    one, _ = child_cpu_s(make_cmd(files[:1]), source)
    return 1000 * (full - one) / (len(files) - 1), out


def charuco_main(files: list[str]) -> None:
    """The peer process: read each PNG and detect the ChArUco board; one JSON line per file."""
    detector = cv2.aruco.CharucoDetector(_charuco_board())
    for path in files:
        corners = detector.detectBoard(imread(path, cv2.IMREAD_GRAYSCALE))[0]
        print(json.dumps({"image": path, "points": 0 if corners is None else len(corners)}))


def points_per_frame(stdout: str, key: str = "points") -> float:
    lines = [json.loads(s) for s in stdout.splitlines() if s.strip()]
    return float(np.mean([len(o[key]) if isinstance(o[key], list) else o[key] for o in lines]))


def speed_table(tmp: Path, marker: Path, frames: int, repeats: int, baseline: Path | None = None) -> None:
    """The table per group. The repeats of the sides (ours, the peer, and ``baseline``'s
    detector if given) alternate, so a change of the machine's load hits them alike."""
    groups = write_frames(tmp, frames)
    print(f"CPU ms per 1280x960 frame (whole processes, start-up cancelled, PNG decode included; "
          f"{frames} frames per group, median of {repeats}, sides alternating)")
    extra = f" {'baseline ms':>11} {'base ratio':>10} {'ours/base':>9}" if baseline else ""
    print(f"{'group':>6} {'caltag ms':>10} {'charuco ms':>11} {'ratio':>6} {'caltag pts':>10} {'charuco pts':>11}{extra}")
    ms = {}
    for name, (ours, theirs) in groups.items():
        sides = {"ours": (lambda f: ours_cmd(marker, f), ours, None), "peer": (charuco_cmd, theirs, None)}
        if baseline:
            sides["base"] = (lambda f: ours_cmd(marker, f), ours, baseline)
        values: dict[str, list[float]] = {k: [] for k in sides}
        outs: dict[str, str] = {}
        for _ in range(repeats):
            for side, (make_cmd, files, source) in sides.items():
                value, outs[side] = one_repeat_ms(make_cmd, files, source)
                values[side].append(value)
        mo, mt = statistics.median(values["ours"]), statistics.median(values["peer"])
        ms[name] = mo
        line = (f"{name:>6} {mo:10.1f} {mt:11.1f} {mo / mt:6.2f} {points_per_frame(outs['ours']):10.1f} "
                f"{points_per_frame(outs['peer']):11.1f}")
        if baseline:
            mb = statistics.median(values["base"])
            same = "" if outs["base"] == outs["ours"] else "  (detections differ)"
            line += f" {mb:11.1f} {mb / mt:10.2f} {mo / mb:9.2f}{same}"
        print(line)
    print(f"marker-free / with marker: {ms['free'] / max(ms['near'], ms['far']):.2f} "
          f"(target <= 1.0); ratio target <= 0.5 in each group")


def decode_ms(files: list[str], repeats: int) -> float:
    """Median CPU ms of reading one file as ``workbench detect`` does (read_image, grey)."""
    runs = []
    for _ in range(repeats):
        t0 = time.process_time()
        for f in files:
            read_image(f)
        runs.append(1000 * (time.process_time() - t0) / len(files))
    return statistics.median(runs)


def highres_table(tmp: Path, marker: Path, repeats: int) -> None:
    low = paper_camera()
    K = low.K
    high = from_values(K[0, 0] * HIGHRES_SCALE, K[1, 1] * HIGHRES_SCALE, (K[0, 2] + 0.5) * HIGHRES_SCALE - 0.5,
                       (K[1, 2] + 0.5) * HIGHRES_SCALE - 0.5, 4000, 3000, k1=0.0353, k2=-0.7045, k3=-0.7541,
                       p1=-0.0015, p2=-0.0043, target="paper camera scaled to 4000 x 3000")
    files: dict[tuple[str, str], list[str]] = {}
    for k, depth in enumerate(HIGHRES_DEPTHS_M):
        for name, cam in (("1280x960", low), ("4000x3000", high)):
            r = render_at(LAYOUT, depth * 1000, pitch_deg=20.0, camera=cam, options=BENCHMARK_OPTIONS, seed=k)
            for fmt in ("png", "jpg"):
                files.setdefault((name, fmt), []).append(str(tmp / f"hires_{name}_{k}.{fmt}"))
                cv2.imwrite(files[(name, fmt)][-1], r.image, [cv2.IMWRITE_JPEG_QUALITY, 95] if fmt == "jpg" else [])
    print(f"\nhigh resolution, same scenes (pitch 20 deg) at {', '.join(f'{d:g}' for d in HIGHRES_DEPTHS_M)} m "
          f"(whole processes; decode = read_image alone in this process)")
    ms, dec = {}, {}
    for (name, fmt), fl in files.items():
        # each file three times (12 frames a run): four frames gave ratios that moved by 2x
        ms[(name, fmt)], out = per_frame_ms(lambda f: ours_cmd(marker, f), fl * HIGHRES_PASSES + fl[:1], repeats)
        dec[(name, fmt)] = decode_ms(fl, repeats)
        pts = [len(json.loads(s)["points"]) for s in out.splitlines()][:len(fl)]
        print(f"{name:>10} {fmt.upper():>4}: {ms[(name, fmt)]:7.1f} ms per frame, decode {dec[(name, fmt)]:6.1f} ms; "
              f"points per depth {pts}")
    for fmt in ("png", "jpg"):
        hi, lo = ("4000x3000", fmt), ("1280x960", fmt)
        print(f"{fmt.upper()}: 4000x3000 / 1280x960 CPU {ms[hi] / ms[lo]:.2f} (target <= 3); decode alone "
              f"{dec[hi] / dec[lo]:.1f}x, {100 * dec[hi] / ms[hi]:.0f} % of the 4000x3000 frame; without decode "
              f"{(ms[hi] - dec[hi]) / (ms[lo] - dec[lo]):.2f}")
    ratios = []
    cv2.setNumThreads(1)
    for lo_f, hi_f in zip(files[("1280x960", "png")], files[("4000x3000", "png")]):
        images = [imread(lo_f), imread(hi_f)]
        for _ in range(repeats):
            cpu = []
            for img in images:
                t0 = time.process_time()
                detect(img, LAYOUT)
                cpu.append(time.process_time() - t0)
            ratios.append(cpu[1] / cpu[0])
    print(f"detection alone (in this process, one thread, decode excluded), 4000x3000 / 1280x960: "
          f"{statistics.median(ratios):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12, help="frames per group (>= 2)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-highres", action="store_true", help="skip the 4000 x 3000 case")
    ap.add_argument("--highres-only", action="store_true", help="only the 4000 x 3000 case")
    ap.add_argument("--baseline", type=Path, metavar="SRC",
                    help="also time the detector of another revision in the same run: a folder holding its "
                    "workbench/ package (e.g. from `git archive main workbench | tar -x -C SRC`)")
    ap.add_argument("--charuco", nargs="+", metavar="PNG", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.charuco:
        charuco_main(args.charuco)
        return
    with tempfile.TemporaryDirectory(prefix="bench-detect-speed-") as name:
        tmp = Path(name)
        marker = save_layout(LAYOUT, tmp / "marker.json")
        if not args.highres_only:
            speed_table(tmp, marker, max(2, args.frames), args.repeats, args.baseline)
        if not args.no_highres:
            highres_table(tmp, marker, args.repeats)


if __name__ == "__main__":
    main()

"""Boards turned in the image plane: the 228 mm 4 x 4 marker at 9.5-12 m (squares ~12-15 px on
the paper camera), roll 0-90 deg, with and without the round-erosion retry.

With squares under ~16 px a board turned ~35-55 deg in the image plane has its dark squares
touching along an image axis, where the square erosion that separates corner-touching squares
reaches 2 px instead of 2.8 px along the diagonals: they stay joined and few quads come out
(docs/benchmarks.md, Rig, Availability). ``DetectOptions(round_retry=True)`` searches the finest
scale once more with a round erosion when no board was placed. Renders with the benchmark noise;
a frame counts as detected as in bench_detect_range.py (>= 13/25 points, none at a wrong grid
position). Also the CPU per detection of marker-free clutter frames with and without the retry
(its cost: every frame without a board gets two more full-resolution passes).

    nice .venv/bin/python benchmarks/bench_detect_turned.py [--seeds 4] [--workers 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect_range import LAYOUT, score  # noqa: E402

from workbench.caltag.detect import DetectOptions, detect  # noqa: E402
from workbench.camera import paper_camera  # noqa: E402
from workbench.parallel import imap_ordered  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.simulate.scene import render_at  # noqa: E402

DEPTHS_M = (9.5, 10.0, 10.5, 11.0, 12.0)
ROLLS_DEG = (0, 15, 30, 35, 40, 45, 50, 55, 60, 75, 90)
VARIANTS = {"default": DetectOptions(), "round retry": DetectOptions(round_retry=True)}


def run_frame(job):
    depth_m, roll, seed = job
    render = render_at(LAYOUT, depth_m * 1000, roll_deg=roll, options=BENCHMARK_OPTIONS, seed=seed)
    return {name: score(render, detect(render.image, LAYOUT, opts)) for name, opts in VARIANTS.items()}


def free_cpu_ms(frames: int, repeats: int = 3) -> dict[str, float]:
    """CPU ms per detection on marker-free clutter frames, each variant (alternating runs)."""
    cv2.setNumThreads(1)
    images = [render_at(LAYOUT, 5000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=2000 + k).image
              for k in range(frames)]
    runs: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(repeats):
        for name, opts in VARIANTS.items():
            t0 = time.process_time()
            for img in images:
                detect(img, LAYOUT, opts)
            runs[name].append(1000 * (time.process_time() - t0) / frames)
    return {name: statistics.median(v) for name, v in runs.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--free-frames", type=int, default=12)
    args = ap.parse_args()
    jobs = [(d, r, s) for d in DEPTHS_M for r in ROLLS_DEG for s in range(args.seeds)]
    results = list(imap_ordered(run_frame, jobs, workers=args.workers))
    half = (LAYOUT.n_points + 1) // 2
    print(f"frames detected of {args.seeds} (>= {half}/{LAYOUT.n_points} points, none wrong); roll deg: "
          + " ".join(f"{r:>3}" for r in ROLLS_DEG))
    totals = {name: [0, 0] for name in VARIANTS}
    for name in VARIANTS:
        for d in DEPTHS_M:
            row = []
            for r in ROLLS_DEG:
                res = [out[name] for (dj, rj, _s), out in zip(jobs, results) if dj == d and rj == r]
                ok = sum(n >= half and w == 0 for n, w in res)
                totals[name][0] += ok
                totals[name][1] += sum(w for _n, w in res)
                row.append(ok)
            sq = paper_camera().fx * LAYOUT.square_mm / (d * 1000)
            print(f"{name:>12} {d:5.1f} m ({sq:4.1f} px squares): " + " ".join(f"{v:>3}" for v in row))
    for name, (ok, wrong) in totals.items():
        print(f"{name}: {ok}/{len(jobs)} frames detected, {wrong} wrong points")
    ms = free_cpu_ms(args.free_frames)
    print("marker-free CPU per detection (one thread): " + ", ".join(f"{k} {v:.1f} ms" for k, v in ms.items())
          + f"; ratio {ms['round retry'] / ms['default']:.2f}")


if __name__ == "__main__":
    main()

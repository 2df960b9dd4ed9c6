"""Quiet zone: how much white paper around the printed pattern detection needs.

The 228 mm 4 x 4 checker marker (45.6 mm squares) rendered with the paper camera at 2-12 m,
pitch 0-40 deg, the benchmark noise, on two backgrounds that touch the sheet's edge: the
renderer's clutter, and a plain dark grey (0.1, the worst case: the pattern's outer black
strips merge with it when there is no white margin). The quiet zone (``sheet_margin_mm``, white
paper beyond the pattern's outer edge) is swept from 0 to half a square. A frame counts when
all 25 points are found with none wrong (> 1/4 square from its truth). Also the rotated 6 x 4
layout (30 mm cells). Prints frames detected per margin; the smallest margin with every frame
detected is what the printed sheet must keep.

    nice .venv/bin/python benchmarks/bench_detect_quiet_zone.py [--seeds 2] [--workers 2]
"""

from __future__ import annotations

import argparse

import numpy as np

from workbench.caltag.detect import detect
from workbench.caltag.layout import create_layout
from workbench.parallel import imap_ordered
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_at

LAYOUTS = {"checker 4x4 45.6 mm": create_layout(4, 4, 45.6),
           "rotated 6x4 30 mm": create_layout(6, 4, 30.0, kind="rotated")}
MARGIN_SQUARES = (0.0, 0.02, 0.05, 0.1, 0.25, 0.5)
DEPTHS_M = (2.0, 4.0, 7.0, 10.0, 12.0)
BACKGROUNDS = ("clutter", "dark")


def run_frame(job):
    name, background, margin, depth, seed = job
    layout = LAYOUTS[name]
    opts = BENCHMARK_OPTIONS.with_(sheet_margin_mm=margin * layout.square_mm)
    if background == "dark":
        opts = opts.with_(clutter=False, background=0.1)
    depth = depth * (30 / 45.6 if layout.kind == "rotated" else 1.0)  # same cell size in px
    render = render_at(layout, depth * 1000, pitch_deg=20.0 * (seed % 3), yaw_deg=10.0 * seed,
                       options=opts, seed=seed)
    det = detect(render.image, layout)
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    square = np.nanmedian(np.hypot(*np.diff(render.points_px.reshape(layout.rows + 1, -1, 2), axis=1)
                                   .reshape(-1, 2).T))
    wrong = sum(np.hypot(*(p - truth[(int(r), int(c))])) > 0.25 * square
                for r, c, p in zip(det.rows, det.cols, det.image_px))
    return len(det) == layout.n_points and wrong == 0, len(det), int(wrong)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    jobs = [(n, b, m, d, s) for n in LAYOUTS for b in BACKGROUNDS for m in MARGIN_SQUARES for d in DEPTHS_M
            for s in range(args.seeds)]
    results = list(imap_ordered(run_frame, jobs, workers=args.workers))
    per = len(DEPTHS_M) * args.seeds
    print(f"frames with every point found and none wrong, of {per} (depths {DEPTHS_M} m, {args.seeds} seeds)")
    print(f"{'layout':>22} {'background':>10} " + " ".join(f"{m:>6.2f}sq" for m in MARGIN_SQUARES))
    for n in LAYOUTS:
        for b in BACKGROUNDS:
            row = [sum(r[0] for j, r in zip(jobs, results) if j[:3] == (n, b, m)) for m in MARGIN_SQUARES]
            wrong = sum(r[2] for j, r in zip(jobs, results) if j[:2] == (n, b))
            print(f"{n:>22} {b:>10} " + " ".join(f"{v:>8d}" for v in row) + f"   wrong points: {wrong}")


if __name__ == "__main__":
    main()

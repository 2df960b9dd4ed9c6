"""Rotated layout (the original's layout 2): points found, wrong grid positions, sub-pixel RMS.

Renders of a rotated 6 x 4 board (cells 20, 30 and 40 mm) with the paper camera at depths that
make a cell 15-60 px, random tilt (pitch 0-50 deg, yaw and roll +-20 deg), the detector
benchmark's noise (blur 0.6 px, 1.2 % noise, JPEG 90, clutter, uneven light) at 16 x 16 samples
per pixel. A point is wrong when it lies more than 1/4 cell from its own true position. Frames
are binned by their measured cell size (median over the cells of sqrt(cell area) in the image,
so a tilted board counts with its foreshortened size); frames under 15 px are shown apart.
Peer in the same run: the checker 6 x 4 board of the same cell size in the same poses.
Targets: >= 95 % of the visible points, 0 wrong, RMS <= 0.05 px for cells >= 15 px.

    nice .venv/bin/python benchmarks/bench_detect_rotated.py [--seeds 2] [--workers 2]
"""

from __future__ import annotations

import argparse

import numpy as np

from workbench.caltag.detect import detect
from workbench.caltag.layout import create_layout
from workbench.camera import paper_camera
from workbench.parallel import imap_ordered
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_at

CELLS_MM = (20.0, 30.0, 40.0)
CELL_PX = (15, 20, 25, 30, 45, 60)
OPTIONS = BENCHMARK_OPTIONS.with_(supersample=16)
BINS = ((10, 15), (15, 25), (25, 40), (40, 80))


def run_frame(job):
    kind, cell_mm, cell_px, seed = job
    layout = create_layout(6, 4, cell_mm, kind=kind)
    rng = np.random.default_rng(seed * 1000 + cell_px + int(cell_mm))
    depth = paper_camera().K[0, 0] * cell_mm / cell_px
    render = render_at(layout, depth, pitch_deg=rng.uniform(0, 50), yaw_deg=rng.uniform(-20, 20),
                       roll_deg=rng.uniform(-20, 20), options=OPTIONS, seed=seed * 100 + int(cell_mm))
    det = detect(render.image, layout)
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    err = np.array([np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(det.rows, det.cols, det.image_px)])
    visible = {(int(r), int(c)) for r, c, v in zip(render.rows, render.cols, render.visible) if v}
    found = set(zip(det.rows.tolist(), det.cols.tolist()))
    grid = render.points_px.reshape(layout.rows + 1, layout.cols + 1, 2)
    e1, e2 = grid[:-1, 1:] - grid[:-1, :-1], grid[1:, :-1] - grid[:-1, :-1]
    measured = float(np.nanmedian(np.sqrt(np.abs(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]))))
    wrong = int((err > 0.25 * measured).sum())
    return len(visible), len(found & visible), wrong, err[err <= 0.25 * measured], measured


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    jobs = [(kind, c, px, s) for kind in ("rotated", "checker") for c in CELLS_MM for px in CELL_PX
            for s in range(args.seeds)]
    results = list(imap_ordered(run_frame, jobs, workers=args.workers))
    print(f"{len(jobs) // 2} frames per layout; cells {CELLS_MM} mm at {CELL_PX} px; tilt up to 50 deg")
    print(f"{'layout':>8} {'cell px':>8} {'frames':>7} {'visible':>6} {'found %':>8} {'wrong':>6} {'rms px':>7} {'max px':>7}")
    for kind in ("rotated", "checker"):
        rows = [(j, r) for j, r in zip(jobs, results) if j[0] == kind]
        for lo, hi in BINS + ((15, 80),):
            sel = [r for j, r in rows if lo <= r[4] < hi]
            vis = sum(r[0] for r in sel)
            found = sum(r[1] for r in sel)
            wrong = sum(r[2] for r in sel)
            err = np.concatenate([r[3] for r in sel]) if sel else np.zeros(1)
            label = f"{lo}-{hi}" if (lo, hi) != (15, 80) else ">= 15"
            print(f"{kind:>8} {label:>8} {len(sel):4d} fr {vis:6d} {100 * found / max(vis, 1):8.1f} {wrong:6d} "
                  f"{np.sqrt(np.mean(err ** 2)):7.4f} {err.max():7.3f}")
    print("targets (rotated, cells >= 15 px): found >= 95 %, wrong 0, rms <= 0.05 px")


if __name__ == "__main__":
    main()

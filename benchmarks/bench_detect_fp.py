"""Detector false positives: images without the marker must give 0 detections.

200 rendered 1280 x 960 scenes with the benchmark noise: 100 of the renderer's
clutter (shapes, lines, discs, text) with the marker out of view, 60 with a
*different* CALTag board in view (other code IDs, 4 x 4 and 6 x 8), 40 with
plain checkerboards pasted into the clutter; plus the real photos in
$WORKBENCH_SHARED (else ../shared)/reference/circles-ximea/*.jpg. Prints the frames with any detection
(target 0) for the detector and, on the same frames, for the codes-only
variant (exact code reads only); as a control, the other CALTag boards must
be found when their own layout is given.

    nice .venv/bin/python benchmarks/bench_detect_fp.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the reference data helper of the tests
from reference_data import reference_dir  # noqa: E402

from workbench.caltag.detect import DetectOptions, detect  # noqa: E402
from workbench.imageio import read_image  # noqa: E402
from workbench.caltag.layout import create_layout  # noqa: E402
from workbench.parallel import imap_ordered  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.simulate.scene import render_at  # noqa: E402

LAYOUT = create_layout(4, 4, 45.6)
OTHERS = (create_layout(4, 4, 45.6, offset=100), create_layout(6, 8, 30.0, offset=300))
VARIANTS = {"detector": DetectOptions(), "codes only": DetectOptions(joint=False),
            "round retry": DetectOptions(round_retry=True)}


def checkerboard_scene(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = render_at(LAYOUT, 5000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=seed).image.copy()
    for _ in range(int(rng.integers(1, 4))):
        sq = int(rng.integers(8, 60))
        n_r, n_c = int(rng.integers(3, 9)), int(rng.integers(3, 9))
        yy, xx = np.mgrid[0:n_r * sq, 0:n_c * sq]
        board = np.where(((yy // sq) + (xx // sq)) % 2 == 1, 30, 220).astype(np.uint8)
        h, w = board.shape
        src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
        c = rng.uniform([100, 100], [1180, 860])
        dst = np.float32(c + (src - [w / 2, h / 2]) @ cv2.getRotationMatrix2D((0, 0), rng.uniform(0, 360), 1)[:, :2].T
                         + rng.uniform(-0.1, 0.1, (4, 2)) * max(w, h))
        M = cv2.getPerspectiveTransform(src, dst)
        warped = cv2.warpPerspective(board, M, (1280, 960), flags=cv2.INTER_AREA, borderValue=0)
        mask = cv2.warpPerspective(np.full_like(board, 255), M, (1280, 960), borderValue=0)
        img = np.where(mask > 128, warped, img)
    return cv2.GaussianBlur(img, (0, 0), 0.6)


def scene(job) -> np.ndarray:
    kind, seed = job
    if kind == "clutter":
        return render_at(LAYOUT, 5000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=seed).image
    if kind == "other CALTag":
        rng = np.random.default_rng(seed)
        other = OTHERS[seed % 2]
        return render_at(other, float(rng.uniform(2000, 9000)), pitch_deg=float(rng.uniform(-40, 40)),
                         roll_deg=float(rng.uniform(-180, 180)), options=BENCHMARK_OPTIONS, seed=seed).image
    if kind == "checkerboards":
        return checkerboard_scene(seed)
    return read_image(seed, "stored")


def run(job):
    img = scene(job)
    out = {name: len(detect(img, LAYOUT, opts)) for name, opts in VARIANTS.items()}
    if job[0] == "other CALTag":  # control: the board in view is found with its own layout
        out["control"] = len(detect(img, OTHERS[job[1] % 2]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    photos = sorted(reference_dir("circles-ximea").glob("*.jpg"))
    jobs = [("clutter", s) for s in range(100)] + [("other CALTag", s) for s in range(60)] + \
        [("checkerboards", s) for s in range(40)] + [("circles-ximea", str(p)) for p in photos]
    results = list(imap_ordered(run, jobs, workers=args.workers))
    print(f"{'scenes':>14} {'frames':>6} " + " ".join(f"{n + ' false':>18} {'points':>6}" for n in VARIANTS))
    for kind in ("clutter", "other CALTag", "checkerboards", "circles-ximea"):
        sel = [r for (k, _), r in zip(jobs, results) if k == kind]
        line = f"{kind:>14} {len(sel):6d} "
        for name in VARIANTS:
            line += f"{sum(r[name] > 0 for r in sel):18d} {sum(r[name] for r in sel):6d} "
        print(line)
    control = [r["control"] for r in results if "control" in r]
    print(f"control: the other CALTag boards are found with their own layouts in "
          f"{sum(c > 0 for c in control)} of {len(control)} frames")
    total = sum(r["detector"] > 0 for r in results)
    print(f"frames with a detection: {total} of {len(results)} (target 0)")


if __name__ == "__main__":
    main()

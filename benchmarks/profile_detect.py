"""cProfile of the CALTag detector on the speed benchmark's frames: the top entries per group.

The frames are those of ``bench_detect_speed.py`` (1280 x 960, clutter, blur, noise, uneven
light, JPEG; ``near`` 2-6 m, ``far`` 9-13 m, ``free`` marker-free), decoded before profiling, so
only :func:`workbench.caltag.detect.detect` is measured, with OpenCV on one thread as
``workbench detect`` runs it. For each group: CPU ms per detection without the profiler
(median of ``--repeats``) and the entries with the largest own time under it.

    nice .venv/bin/python benchmarks/profile_detect.py [--frames 12] [--top 12] [--repeats 3]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect_speed import LAYOUT, imread, write_frames  # noqa: E402

from workbench.caltag.detect import detect  # noqa: E402


def cpu_ms(images, repeats: int) -> float:
    """Median CPU ms per detection over ``images``."""
    runs = []
    for _ in range(repeats):
        t0 = time.process_time()
        for img in images:
            detect(img, LAYOUT)
        runs.append(1000 * (time.process_time() - t0) / len(images))
    return statistics.median(runs)


def top_entries(images, top: int) -> list[tuple[str, int, float, float]]:
    """``(entry, calls, own s, share of the total)`` of the ``top`` largest own times."""
    prof = cProfile.Profile()
    prof.enable()
    for img in images:
        detect(img, LAYOUT)
    prof.disable()
    stats = pstats.Stats(prof)
    total = stats.total_tt  # type: ignore[attr-defined]
    rows = []
    for (path, _line, name), (_cc, calls, tt, _ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        where = name if path == "~" else f"{Path(path).stem}.{name}"
        rows.append((where, calls, tt, tt / total))
    return sorted(rows, key=lambda r: -r[2])[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12, help="frames per group")
    ap.add_argument("--top", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix="profile-detect-") as name:
        groups = write_frames(Path(name), args.frames)
        images = {g: [imread(p) for p in ours] for g, (ours, _) in groups.items()}
    for group, imgs in images.items():
        detect(imgs[0], LAYOUT)  # warm caches (design matrices, imports)
        print(f"\n{group}: {cpu_ms(imgs, args.repeats):.1f} ms CPU per detection ({len(imgs)} frames)")
        for where, calls, tt, share in top_entries(imgs, args.top):
            print(f"  {where:<45} {calls:>6} calls {1000 * tt / len(imgs):7.2f} ms/frame {100 * share:5.1f} %")


if __name__ == "__main__":
    main()

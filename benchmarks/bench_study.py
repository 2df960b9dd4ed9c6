"""Marker-size study benchmark: runs the default study (or --full) and PRINTS
range, occlusion survival and accuracy per candidate, with ratios of each
CALTag candidate against the AprilTag 36h11 and ChArUco references of the
same outer size measured in the same run, the measured pixels-per-dot
decoding limit and the wall time.

    nice .venv/bin/python benchmarks/bench_study.py [--full] [--out DIR]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import sys
import tempfile
import time

from workbench.parallel import default_workers
from workbench.study import StudyOptions, run_marker_size_study


def _ratio(a, b) -> str:
    return "–" if not (math.isfinite(a) and math.isfinite(b) and b) else f"{a / b:.2f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--full", action="store_true", help="1 m steps and 3 frames per point")
    p.add_argument("--out", default=None, help="keep the study files here (default: a temporary folder)")
    args = p.parse_args(argv)
    out = args.out or tempfile.mkdtemp(prefix="bench-study-")
    start = time.monotonic()
    result = run_marker_size_study(StudyOptions(full=args.full), out_dir=out, force=True)
    seconds = time.monotonic() - start
    t = result.table
    print(f"# marker-size study, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, "
          f"{default_workers()} workers, {len(result.frames)} frames, {seconds:.0f} s "
          f"({'full' if args.full else 'default'} sweep: {result.options['depths_mm'][0] / 1000:g}-"
          f"{result.options['depths_mm'][-1] / 1000:g} m, {result.options['frames_per_point']} frame(s) per point)")
    print(result.table_text())
    print("\n# CALTag against the references of the same size (ratios CALTag / reference, same run)")
    print(f"{'candidate':<22} {'range0/AprilTag':>15} {'range0/ChArUco':>14} {'meanDepthErr/AprilTag':>22} "
          f"{'meanDepthErr/ChArUco':>21} {'occl CALTag':>11} {'occl AprilTag':>13} {'occl ChArUco':>12}")
    for _, r in t[t.kind == "caltag"].iterrows():
        ref = {k: t[(t.kind == k) & (t.size_mm == r.size_mm)] for k in ("apriltag", "charuco")}
        if any(v.empty for v in ref.values()):
            continue
        a, c = ref["apriltag"].iloc[0], ref["charuco"].iloc[0]
        print(f"{r.candidate:<22} {_ratio(r.max_depth_p0_mm, a.max_depth_p0_mm):>15} "
              f"{_ratio(r.max_depth_p0_mm, c.max_depth_p0_mm):>14} "
              f"{_ratio(r.mean_depth_err_mm, a.mean_depth_err_mm):>22} "
              f"{_ratio(r.mean_depth_err_mm, c.mean_depth_err_mm):>21} {r.occlusion_rate:>11.0%} "
              f"{a.occlusion_rate:>13.0%} {c.occlusion_rate:>12.0%}")
    print()
    print(result.recommendation_text())
    print(f"files: {out}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())

"""The run summary's joint whole-marker pose (issue 12 item 2): no second full refinement.

Per configuration of a session with several frames each, compares the joint pose refined with the
full schedule from the corner joint pose (what the summary did before) with the one started from
the mean of the frames' refined poses running only the unblurred stages (what it does now): errors
against the truth, their difference, and the CPU of each.

    nice .venv/bin/python benchmarks/bench_run_joint.py [SESSION]

Default SESSION: /tmp/workbench-bench-run/depth3, rendered on first use with
``workbench simulate session --preset paper-2021 --parts depth --frames-per-config 3``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.pose.image import joint_pose_from_images, pose_from_image
from workbench.sessions.session import load_session
from workbench.sessions.summary import mean_pose

DEFAULT = Path("/tmp/workbench-bench-run/depth3")


def main() -> int:
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    if not (folder / "session.toml").is_file():
        subprocess.run([sys.executable, "-m", "workbench", "simulate", "session", "--preset", "paper-2021",
                        "--parts", "depth", "--frames-per-config", "3", "--out", str(folder), "--force"], check=True)
    s = load_session(folder)
    groups: dict[str, list[int]] = {}
    for f, t in s.truth.items():
        groups.setdefault(t.config, []).append(f)
    rows = []
    for label, frames in groups.items():
        images = [s.frames.read(f) for f in frames]
        dets = [pose_from_image(im, s.layout, s.camera, refine="on") for im in images]
        keep = [i for i, d in enumerate(dets) if d.pose.ok]
        if len(keep) < 2:
            continue
        images, dets = [images[i] for i in keep], [dets[i] for i in keep]
        views = [(s.layout.point_mm(d.rows, d.cols), d.image_px) for d in dets]
        g = pd.DataFrame([dict(zip(("rvec_x", "rvec_y", "rvec_z", "t_x_mm", "t_y_mm", "t_z_mm"),
                                   [*d.pose.rvec, *d.pose.t_mm])) for d in dets])
        t0 = time.process_time()
        full, _ = joint_pose_from_images(images, views, s.layout, s.camera, refine="on")
        t1 = time.process_time()
        fine, _ = joint_pose_from_images(images, views, s.layout, s.camera, refine="on", start=mean_pose(g),
                                         fine_only=True)
        t2 = time.process_time()
        t = s.truth[frames[0]]
        rows.append([abs(full.depth_mm - t.true_depth_mm), abs(fine.depth_mm - t.true_depth_mm),
                     abs(full.pitch_deg - t.true_pitch_deg), abs(fine.pitch_deg - t.true_pitch_deg),
                     t1 - t0, t2 - t1, abs(full.depth_mm - fine.depth_mm), abs(full.pitch_deg - fine.pitch_deg)])
        print(f"{label:18s} n={len(images)} depth err {rows[-1][0]:.3f} / {rows[-1][1]:.3f} mm, pitch err "
              f"{rows[-1][2]:.3f} / {rows[-1][3]:.3f} deg, CPU {rows[-1][4]:.2f} / {rows[-1][5]:.2f} s")
    a = np.array(rows)
    print(f"{len(a)} configurations: mean |depth error| full {a[:, 0].mean():.3f} / fine {a[:, 1].mean():.3f} mm; "
          f"mean |pitch error| {a[:, 2].mean():.3f} / {a[:, 3].mean():.3f} deg; largest difference "
          f"{a[:, 6].max():.3f} mm / {a[:, 7].max():.4f} deg; CPU {a[:, 4].sum():.1f} / {a[:, 5].sum():.1f} s "
          f"({a[:, 4].sum() / a[:, 5].sum():.2f} x less)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`workbench run` scaling (issue 12 items 3 and 5): CPU of 67 vs 670 frames, 1 vs 2 workers, peak RSS.

Renders the paper-2021 preset once with one frame per configuration (67 frames) into a cache
folder, and makes a 670-frame session of ten copies of each frame (hard links; ground truth for
every copy). Each measurement is one `workbench run --force` in a fresh process; CPU is the user
+ system time of that process and its workers (``RUSAGE_CHILDREN`` around it), wall is the elapsed
time; peak RSS is the largest resident set of the main process and of any worker.

Targets: 670 frames <= 10.5 x the CPU of 67 (linear), >= 1.8 x wall speed-up on 2 workers over 1,
peak RSS <= 250 MB in every process at 67 and 670 frames.

    nice .venv/bin/python benchmarks/bench_run.py [--repeats 3] [--refine off|auto] [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# run in a child: the main process's own peak RSS, and the workers' (reaped children) peak RSS
CHILD = """
import resource, sys
from workbench.parallel import stop_fork_server
from workbench.sessions.run import run_session
r = run_session(sys.argv[1], workers=int(sys.argv[2]), force=True)
assert r.n_new == r.n_frames, (r.n_new, r.n_frames)
stop_fork_server()  # the workers are the fork server's children: reaped with it, they count below
me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
print(me.ru_maxrss, kids.ru_maxrss, me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime)
"""


def make_sessions(cache: Path, refine: str) -> tuple[Path, Path]:
    """The 67-frame session (rendered once) and the 670-frame one (10 hard-linked copies)."""
    s67, s670 = cache / "run67", cache / "run670"
    if not (s67 / "session.toml").is_file():
        subprocess.run([sys.executable, "-m", "workbench", "simulate", "session", "--preset", "paper-2021",
                        "--frames-per-config", "1", "--out", str(s67), "--force"], check=True, cwd=ROOT)
    for s in (s67,):
        toml = s / "session.toml"
        text = toml.read_text()
        for mode in ("auto", "on", "off"):
            text = text.replace(f'refine = "{mode}"', f'refine = "{refine}"')
        toml.write_text(text)
    if s670.exists():
        shutil.rmtree(s670)
    (s670 / "frames").mkdir(parents=True)
    for name in ("camera.yaml", "marker.json", "session.toml"):
        shutil.copy(s67 / name, s670 / name)
    frames = sorted((s67 / "frames").glob("*.png"))
    for k in range(10):
        for f in frames:
            os.link(f, s670 / "frames" / f"{f.stem}_c{k}.png")
    # frames sort by name: 00000_<label>_c0..c9, 00001_..., so configuration j holds frames 10j..10j+9
    lines = (s67 / "ground_truth.csv").read_text().splitlines()
    out = []
    for line in lines:
        if line.startswith("#") or line.startswith("config"):
            out.append(line)
            continue
        cells = line.split(",")
        j = int(cells[1].split("-")[0])
        cells[1] = f"{10 * j}-{10 * j + 9}"
        out.append(",".join(cells))
    (s670 / "ground_truth.csv").write_text("\n".join(out) + "\n")
    return s67, s670


def measure(session: Path, workers: int) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    out = subprocess.run([sys.executable, "-c", CHILD, str(session), str(workers)], check=True,
                         capture_output=True, text=True, cwd=ROOT).stdout.split()
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu_s": cpu, "wall_s": wall, "main_cpu_s": float(out[-2]), "workers_cpu_s": float(out[-1]),
            "main_rss_mb": int(out[-4]) / 1024, "worker_rss_mb": int(out[-3]) / 1024}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--refine", choices=("off", "auto"), default="off",
                    help="whole-marker refinement (off: the run machinery's own cost is most visible)")
    ap.add_argument("--cache", default="/tmp/workbench-bench-run", help="folder for the rendered sessions")
    ap.add_argument("--sizes", default="67,670", help="which sessions to measure")
    args = ap.parse_args()
    s67, s670 = make_sessions(Path(args.cache), args.refine)
    sessions = {"67": s67, "670": s670}
    sizes = args.sizes.split(",")
    runs: dict[tuple[str, int], list[dict]] = {(n, w): [] for n in sizes for w in (1, 2)}
    for _ in range(args.repeats):  # interleaved, so load changes hit every configuration alike
        for key in runs:
            runs[key].append(measure(sessions[key[0]], key[1]))
    med = {k: {m: statistics.median(r[m] for r in v) for m in v[0]} for k, v in runs.items()}
    for (n, w), m in med.items():
        print(f"{n:>4} frames, {w} worker(s): CPU {m['cpu_s']:7.1f} s (main {m['main_cpu_s']:6.1f}, workers "
              f"{m['workers_cpu_s']:6.1f}), wall {m['wall_s']:7.1f} s, peak RSS main {m['main_rss_mb']:5.0f} MB, "
              f"worker {m['worker_rss_mb']:5.0f} MB")
    result = {"refine": args.refine, "repeats": args.repeats, "median": {f"{n}x{w}": m for (n, w), m in med.items()}}
    if set(sizes) >= {"67", "670"}:
        for w in (1, 2):
            ratio = med[("670", w)]["cpu_s"] / med[("67", w)]["cpu_s"]
            result[f"cpu_ratio_670_67_w{w}"] = ratio
            print(f"CPU 670 / 67 frames, {w} worker(s): {ratio:.2f} x (target <= 10.5)")
    for n in sizes:
        one, two = med[(n, 1)], med[(n, 2)]
        speedup = one["wall_s"] / two["wall_s"]
        # what two idle cores allow, conservatively: the main process's CPU as if it never overlapped
        # the workers, the workers' CPU split over the two cores
        bound = one["cpu_s"] / (two["main_cpu_s"] + two["workers_cpu_s"] / 2)
        result[f"speedup_{n}"], result[f"cpu_bound_speedup_{n}"] = speedup, bound
        print(f"{n} frames: wall 1 worker / 2 workers = {speedup:.2f} x (target >= 1.8; needs two free cores: "
              f"load {os.getloadavg()[0]:.1f}); CPU-bound speed-up on 2 idle cores {bound:.2f} x")
    peak = max(max(m["main_rss_mb"], m["worker_rss_mb"]) for m in med.values())
    print(f"peak RSS of any process: {peak:.0f} MB (target <= 250)")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

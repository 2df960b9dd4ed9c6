"""Worker start-up of `workbench.parallel.WorkerPool` (2 workers): the fork server it uses against
the fork start method as the peer, each in fresh processes, interleaved.

Each process imports `workbench.sessions.run` (what a session run has loaded before its pool), then
times four pools in a row, each running two 0.2 s sleeps (one per worker): wall time minus 0.2 s is
the pool's start-up. The first pool of a process pays for starting the fork server.

    nice .venv/bin/python benchmarks/bench_pool_start.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = """
import sys, time
import workbench.sessions.run
from workbench import parallel
parallel.START_METHOD = sys.argv[1]
if __name__ == "__main__":
    out = []
    for _ in range(4):
        t0 = time.perf_counter()
        with parallel.WorkerPool(2) as pool:
            list(pool.imap(time.sleep, [0.2, 0.2]))
        out.append(time.perf_counter() - t0 - 0.2)
    print(*out)
"""


def measure(method: str) -> list[float]:
    out = subprocess.run([sys.executable, "-c", CHILD, method], check=True, capture_output=True, text=True)
    return [float(x) for x in out.stdout.split()]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    from workbench.parallel import START_METHOD

    runs: dict[str, list[list[float]]] = {START_METHOD: [], "fork": []}
    for _ in range(args.repeats):
        for method in runs:
            runs[method].append(measure(method))
    result = {}
    for method, rows in runs.items():
        first = statistics.median(r[0] for r in rows)
        later = statistics.median(t for r in rows for t in r[1:])
        result[method] = {"first_pool_s": first, "later_pool_s": later}
        print(f"{method:>10}: first pool of a process {first:.2f} s, later pools {later:.2f} s "
              f"(median of {args.repeats} processes)")
    ours, peer = result[START_METHOD], result["fork"]
    print(f"first pool: {ours['first_pool_s'] - peer['first_pool_s']:+.2f} s against fork; later pools "
          f"x{ours['later_pool_s'] / peer['later_pool_s']:.2f} (load {os.getloadavg()[0]:.1f})")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

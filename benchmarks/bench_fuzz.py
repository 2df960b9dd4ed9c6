"""Fuzz the readers of user input through the command line, in-process (issue 10).

Runs ``--cases`` generated hostile cases (default 10 000), round-robin over the readers of
``tests/hostile.py`` (camera YAML, layout JSON, .mat pattern, images, session.toml,
ground_truth.csv, results/points/summary of a run session, camera and marker option values),
each through ``workbench.cli.main`` in a forked child process with a time bound per case, and
prints how many ended in a traceback, a hang (over the bound), a crash (the child killed by a
signal: segfault, abort) or a wrong result (exit code other than 0/2, an error that is not one
line naming the file, or exit 0 with a non-finite or impossible value). Target: 0 / 0 / 0 / 0.
A crashed or hung child is replaced and the run goes on with the next case.

Case ``i`` is reproducible alone: ``--only i`` runs it in this process and shows its outcome
(and its traceback, if any).

    nice .venv/bin/python benchmarks/bench_fuzz.py [--cases 10000] [--timeout-s 20] [--seed 0] [--max-minutes M]
    nice .venv/bin/python benchmarks/bench_fuzz.py --only 713
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import random
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the generators and the judge are shared with the tests

import hostile  # noqa: E402

BAD = ("traceback", "hang", "crash", "wrong")


def case_of(index: int, seed: int, bases: Path, scratch: Path) -> hostile.Case:
    """Case ``index`` of the run with ``seed`` (its kind round-robin, its mutations seeded)."""
    kind = hostile.KINDS[index % len(hostile.KINDS)]
    return hostile.make_case(kind, random.Random(seed * 1_000_003 + index), bases, scratch)


def _child(indices: list[int], seed: int, bases: Path, scratch: Path, timeout_s: float, fd: int) -> None:
    """Run the cases ``indices``, reporting ``S i`` before and ``D i status detail`` after each."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # OpenCV's and libpng's own messages on the C streams
    os.dup2(devnull, 2)
    for i in indices:
        if not hostile.bases_complete(bases):  # gone under a loaded run once (cause unknown): re-make, say so
            shutil.rmtree(bases, ignore_errors=True)
            hostile.make_bases(bases)
            os.write(fd, f"R {i}\n".encode())
        os.write(fd, f"S {i}\n".encode())
        case = case_of(i, seed, bases, scratch)
        outcome = hostile.run_case(case, timeout_s)
        detail = json.dumps([case.kind, outcome.detail, case.argv[:3]])
        os.write(fd, f"D {i} {outcome.status} {detail}\n".encode())
    os._exit(0)


def _kind(index: int) -> str:
    return hostile.KINDS[index % len(hostile.KINDS)]


def fuzz(indices: list[int], seed: int, timeout_s: float, bases: Path, scratch: Path,
         budget_s: float = math.inf) -> list[tuple[int, str, list]]:
    """Every case's (index, status, [kind, detail, argv head]); crashes and hangs included. After
    ``budget_s`` of wall time no new case starts (the case in flight is dropped, not counted)."""
    results: list[tuple[int, str, list]] = []
    pos, t0 = 0, time.monotonic()
    while pos < len(indices) and time.monotonic() - t0 < budget_s:
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(read_fd)
            _child(indices[pos:], seed, bases, scratch, timeout_s, write_fd)
        os.close(write_fd)
        started, finished, buf = indices[pos], False, b""
        while True:
            if time.monotonic() - t0 > budget_s:
                os.kill(pid, signal.SIGKILL)
                os.close(read_fd)
                os.waitpid(pid, 0)
                return sorted(results)
            ready, _, _ = select.select([read_fd], [], [], 2 * timeout_s + 10)
            if not ready:  # stuck where the alarm cannot reach (inside C code)
                os.kill(pid, signal.SIGKILL)
                results.append((started, "hang", [_kind(started), "killed", []]))
                finished = True
                break
            chunk = os.read(read_fd, 65536)
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                tag, index, *rest = line.decode().split(" ", 3)
                if tag == "R":
                    print(f"  the valid input files had vanished before case {index}: re-made them", file=sys.stderr)
                    continue
                started, finished = int(index), tag == "D"
                if finished:
                    results.append((started, rest[0], json.loads(rest[1])))
                    if len(results) % 500 == 0:
                        print(f"  {len(results)}/{len(indices)} cases, {time.monotonic() - t0:.0f} s",
                              file=sys.stderr, flush=True)
        os.close(read_fd)
        _, status = os.waitpid(pid, 0)
        if not finished:  # the child died inside this case
            why = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.WEXITSTATUS(status)}"
            results.append((started, "crash", [_kind(started), why, []]))
        pos = indices.index(started) + 1
    return sorted(results)


def _lanes(args) -> list[tuple[int, str, list]]:
    """Run ``args.workers`` copies of this script, each on every ``workers``-th round of the readers; merge."""
    with tempfile.TemporaryDirectory(prefix="workbench-fuzz-lanes-") as tmp:
        outs = [Path(tmp) / f"lane{k}.json" for k in range(args.workers)]
        procs = [subprocess.Popen([sys.executable, __file__, "--cases", str(args.cases), "--seed", str(args.seed),
                                   "--timeout-s", str(args.timeout_s), "--max-minutes", str(args.max_minutes),
                                   "--lane", f"{k}/{args.workers}", "--lane-out", str(out)])
                 for k, out in enumerate(outs)]
        for proc in procs:
            proc.wait()
        return sorted(tuple(r) for out in outs if out.is_file() for r in json.loads(out.read_text()))


def report(results: list[tuple[int, str, list]], seconds: float) -> int:
    """Print the table and the bad cases; returns the number of bad cases."""
    by_kind: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for _, status, (kind, _, _) in results:
        by_kind[kind][status] += 1
    statuses = ("ok", "error", *BAD)
    print(f"{'reader':14s}" + "".join(f"{s:>10s}" for s in statuses))
    for kind in hostile.KINDS:
        print(f"{kind:14s}" + "".join(f"{by_kind[kind][s]:10d}" for s in statuses))
    total = collections.Counter(status for _, status, _ in results)
    print(f"{'all':14s}" + "".join(f"{total[s]:10d}" for s in statuses))
    bad = [(i, status, info) for i, status, info in results if status in BAD]
    distinct = collections.OrderedDict()
    for i, status, (kind, detail, _) in bad:
        distinct.setdefault((status, kind, detail), []).append(i)
    for (status, kind, detail), cases in distinct.items():
        print(f"  {status} {kind}: {detail}  (cases {', '.join(map(str, cases[:5]))}{' ...' if len(cases) > 5 else ''})")
    print(f"{len(results)} cases in {seconds:.0f} s: tracebacks {total['traceback']}, hangs {total['hang']}, "
          f"crashes {total['crash']}, wrong results {total['wrong']} (target 0 / 0 / 0 / 0)")
    return len(bad)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout-s", type=float, default=20.0, help="time bound per case (default 20 s)")
    parser.add_argument("--only", type=int, help="run case ONLY in this process and show its outcome")
    parser.add_argument("--workers", type=int, default=1, help="parallel lanes of cases (default 1)")
    parser.add_argument("--lane", help=argparse.SUPPRESS)
    parser.add_argument("--lane-out", help=argparse.SUPPRESS)
    parser.add_argument("--max-minutes", type=float, default=math.inf,
                        help="start no case after this much wall time (a loaded machine); the count run is printed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="workbench-fuzz-") as tmp:
        bases = hostile.make_bases(Path(tmp) / "bases")
        scratch = Path(tmp) / "case"
        if args.only is not None:
            case = case_of(args.only, args.seed, bases, scratch)
            print(case.kind, case.argv)
            os.environ["WORKBENCH_FUZZ_TRACEBACK"] = "1"
            print(hostile.run_case(case, args.timeout_s))
            return 0
        t0 = time.monotonic()
        cpu0 = os.times()
        if args.lane:
            k, n = map(int, args.lane.split("/"))
            mine = [i for i in range(args.cases) if (i // len(hostile.KINDS)) % n == k]  # whole rounds of readers
            lane = fuzz(mine, args.seed, args.timeout_s, bases, scratch, 60 * args.max_minutes)
            Path(args.lane_out).write_text(json.dumps(lane))
            return 0
        if args.workers > 1:
            results = _lanes(args)
        else:
            results = fuzz(list(range(args.cases)), args.seed, args.timeout_s, bases, scratch, 60 * args.max_minutes)
        if len(results) < args.cases:
            print(f"stopped by --max-minutes {args.max_minutes:g} after {len(results)} of {args.cases} cases")
        cpu1 = os.times()
        seconds = time.monotonic() - t0
        n_bad = report(results, seconds)
        cpu = (cpu1.children_user + cpu1.children_system) - (cpu0.children_user + cpu0.children_system)
        print(f"CPU {cpu:.0f} s in the children ({1000 * cpu / max(1, len(results)):.0f} ms per case); "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 1 if n_bad else 0


if __name__ == "__main__":
    sys.exit(main())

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

    nice .venv/bin/python benchmarks/bench_fuzz.py [--cases 10000] [--timeout-s 20] [--seed 0]
    nice .venv/bin/python benchmarks/bench_fuzz.py --only 713
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import select
import signal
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


def _child(first: int, last: int, seed: int, bases: Path, scratch: Path, timeout_s: float, fd: int) -> None:
    """Run cases ``first..last-1``, reporting ``S i`` before and ``D i status detail`` after each."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # OpenCV's and libpng's own messages on the C streams
    os.dup2(devnull, 2)
    for i in range(first, last):
        os.write(fd, f"S {i}\n".encode())
        case = case_of(i, seed, bases, scratch)
        outcome = hostile.run_case(case, timeout_s)
        detail = json.dumps([case.kind, outcome.detail, case.argv[:3]])
        os.write(fd, f"D {i} {outcome.status} {detail}\n".encode())
    os._exit(0)


def fuzz(n_cases: int, seed: int, timeout_s: float, bases: Path, scratch: Path) -> list[tuple[int, str, list]]:
    """Every case's (index, status, [kind, detail, argv head]); crashes and hangs included."""
    results: list[tuple[int, str, list]] = []
    nxt, t0 = 0, time.monotonic()
    while nxt < n_cases:
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(read_fd)
            _child(nxt, n_cases, seed, bases, scratch, timeout_s, write_fd)
        os.close(write_fd)
        started, buf = nxt, b""
        while True:
            ready, _, _ = select.select([read_fd], [], [], 2 * timeout_s + 10)
            if not ready:  # stuck where the alarm cannot reach (inside C code)
                os.kill(pid, signal.SIGKILL)
                results.append((started, "hang", [hostile.KINDS[started % len(hostile.KINDS)], "killed", []]))
                break
            chunk = os.read(read_fd, 65536)
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                tag, index, *rest = line.decode().split(" ", 3)
                started = int(index)
                if tag == "D":
                    results.append((started, rest[0], json.loads(rest[1])))
                    if len(results) % 500 == 0:
                        print(f"  {len(results)}/{n_cases} cases, {time.monotonic() - t0:.0f} s", file=sys.stderr,
                              flush=True)
        os.close(read_fd)
        _, status = os.waitpid(pid, 0)
        done = {i for i, _, _ in results}
        if started not in done:  # the child died inside this case
            why = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.WEXITSTATUS(status)}"
            results.append((started, "crash", [hostile.KINDS[started % len(hostile.KINDS)], why, []]))
        nxt = max(done | {started}) + 1
    return sorted(results)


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
        results = fuzz(args.cases, args.seed, args.timeout_s, bases, scratch)
        cpu1 = os.times()
        seconds = time.monotonic() - t0
        n_bad = report(results, seconds)
        cpu = (cpu1.children_user + cpu1.children_system) - (cpu0.children_user + cpu0.children_system)
        print(f"CPU {cpu:.0f} s in the children ({1000 * cpu / max(1, len(results)):.0f} ms per case); "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 1 if n_bad else 0


if __name__ == "__main__":
    sys.exit(main())

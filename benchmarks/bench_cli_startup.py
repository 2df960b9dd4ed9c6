"""CPU time of the command line's start-up, against an empty Python in the same run.

`workbench --help` and `workbench marker info LAYOUT` must cost at most 0.15 s of
CPU (issue 12): the first imports no command module, the second only the layout
module (numpy). Each command runs as a whole process; its CPU time (user + system,
from the OS's rusage of the child) is taken over interleaved repeats, median. The package's
byte code is compiled first (``compileall``), as ``pip install`` of a wheel does: a machine
that sets PYTHONDONTWRITEBYTECODE would otherwise recompile every module in every process.

    nice .venv/bin/python benchmarks/bench_cli_startup.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

TARGET_S = 0.15


def cpu_seconds(argv: list[str]) -> float:
    """User + system CPU of one child process running ``argv``."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, _, usage = os.wait4(proc.pid, 0)
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    py = sys.executable
    import compileall

    import workbench
    compileall.compile_dir(str(Path(workbench.__file__).parent), quiet=1)
    with tempfile.TemporaryDirectory() as tmp:
        from workbench.caltag.layout import create_layout, save_layout
        layout = save_layout(create_layout(4, 4, 45.6), Path(tmp) / "m228.json")
        cases = {"python -c pass": [py, "-c", "pass"],
                 "workbench --help": [py, "-m", "workbench", "--help"],
                 "workbench marker info": [py, "-m", "workbench", "marker", "info", str(layout)]}
        times: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(args.repeat):  # interleaved, so load changes hit every case alike
            for name, argv in cases.items():
                times[name].append(cpu_seconds(argv))
    base = statistics.median(times["python -c pass"])
    print(f"CLI start-up, CPU per process (median of {args.repeat}, load average {os.getloadavg()[0]:.1f}):")
    ok = True
    for name, values in times.items():
        med = statistics.median(values)
        line = f"  {name:<24} {med:.3f} s  ({med - base:+.3f} s over python -c pass)"
        if name != "python -c pass":
            ok &= med <= TARGET_S
            line += f"  target <= {TARGET_S:g} s: {'met' if med <= TARGET_S else 'MISSED'}"
        print(line)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

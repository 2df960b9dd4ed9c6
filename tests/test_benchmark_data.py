"""The benchmarks that read reference data find it as the tests do ($WORKBENCH_SHARED, else
../shared: tests/reference_data.py), and stop naming where they looked when it is absent."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from reference_data import shared_dir

ROOT = Path(__file__).resolve().parents[1]


def _bench(name: str, shared: Path, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "WORKBENCH_SHARED": str(shared), "COLUMNS": "500"}  # argparse: no wrapped paths
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *argv], env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("name", ["bench_calibrate.py", "bench_detect_fp.py", "bench_uncertainty.py"])
def test_benchmarks_read_the_reference_data_from_workbench_shared(tmp_path, name):
    run = _bench(name, tmp_path)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.strip().splitlines()[-1].startswith(f"reference data not found at {tmp_path}/reference/")
    assert "set WORKBENCH_SHARED" in run.stderr


def test_printing_benchmark_defaults_to_workbench_shared(tmp_path, monkeypatch):
    run = _bench("bench_printing.py", tmp_path, "--help")
    assert run.returncode == 0 and f"(default {tmp_path}: $WORKBENCH_SHARED" in run.stdout
    monkeypatch.setenv("WORKBENCH_SHARED", str(tmp_path))
    assert shared_dir() == tmp_path
    monkeypatch.delenv("WORKBENCH_SHARED")
    assert shared_dir() == ROOT.parent / "shared"

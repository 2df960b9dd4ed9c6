"""Where the read-only reference data lives: ``$WORKBENCH_SHARED``, else ``../shared`` beside the
checkout. One helper for the tests' ``shared`` fixture (conftest.py) and the benchmarks, which
put this folder on ``sys.path`` as they do for the other test helpers they reuse."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The reference data folder (it holds ``reference/<set>``)."""
    return Path(os.environ.get("WORKBENCH_SHARED", ROOT.parent / "shared"))


def reference_dir(name: str) -> Path:
    """``shared_dir() / "reference" / name`` for a benchmark that needs it: when it is absent the
    benchmark stops (exit 2) saying where it looked, instead of measuring on no data."""
    path = shared_dir() / "reference" / name
    if not path.is_dir():
        print(f"reference data not found at {path} (set WORKBENCH_SHARED to the folder holding reference/)",
              file=sys.stderr)
        sys.exit(2)
    return path

"""Shared fixtures: where the read-only reference data lives."""

import os
import subprocess
from pathlib import Path

import pytest

from reference_data import shared_dir

ROOT = Path(__file__).resolve().parents[1]


def in_ci() -> bool:
    """True under CI (``.ci/run`` sets ``WORKBENCH_CI=1``; most CI services set ``CI``)."""
    return bool(os.environ.get("WORKBENCH_CI") or os.environ.get("CI"))


@pytest.fixture(scope="session")
def shared() -> Path:
    """``../shared`` (or ``$WORKBENCH_SHARED``). Outside CI, tests skip when it is absent;
    under CI they fail, so a CI run without the reference data cannot pass silently."""
    path = shared_dir()
    if not (path / "reference").is_dir():
        message = f"reference data not found at {path} (set WORKBENCH_SHARED)"
        if in_ci():
            pytest.fail(message + "; CI must run with the reference data")
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def caltag_ref(shared) -> Path:
    return shared / "reference" / "caltag-original"


@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(size)``: a real tmpfs of ``size`` (e.g. "64k") under tmp_path, unmounted after the
    test; skips where mounting is not allowed (it needs root, as in the sandbox and CI)."""
    mounted = []

    def mount(size: str) -> Path:
        mnt = tmp_path / f"disk{len(mounted)}"
        mnt.mkdir()
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                          capture_output=True).returncode:
            pytest.skip("cannot mount a tmpfs here (needs root)")
        mounted.append(mnt)
        return mnt

    yield mount
    for mnt in mounted:
        subprocess.run(["umount", "-l", str(mnt)], check=True)

"""Atomic outputs: one-line errors for every operating-system failure, nothing half-written."""

import subprocess

import pytest

from workbench.errors import UserError
from workbench.fileio import check_output_path, write_text_atomic


@pytest.fixture
def small_disk(tmpfs):
    """A real 64 KiB tmpfs (conftest's ``tmpfs``; needs mount rights, as root in the sandbox and CI)."""
    return tmpfs("64k")


def test_full_disk_is_one_line_and_keeps_the_old_file(small_disk):
    target = small_disk / "report.txt"
    write_text_atomic(target, "old")
    with pytest.raises(UserError, match="report.txt: the disk is full; free some space"):
        write_text_atomic(target, "x" * 200_000, force=True)
    assert target.read_text() == "old"
    assert [p.name for p in small_disk.iterdir()] == ["report.txt"]  # no .part left behind


def test_read_only_file_system(small_disk):
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    with pytest.raises(UserError, match="read-only; choose another output folder"):
        write_text_atomic(small_disk / "a.txt", "x")


def test_paths_under_a_file_or_naming_a_folder(tmp_path):
    clip = tmp_path / "clip.avi"
    clip.write_bytes(b"video")
    for check in (check_output_path, lambda p: write_text_atomic(p, "x")):
        with pytest.raises(UserError, match="is a file, not a folder|a part of this path is a file"):
            check(clip / "m" / "marker.json")
        with pytest.raises(UserError, match="is a folder; give a file name"):
            check(tmp_path)
    assert clip.read_bytes() == b"video"
    with pytest.raises(UserError, match="already exists; pass --force"):
        check_output_path(clip)
    assert check_output_path(tmp_path / "new" / "deeper" / "x.json") == tmp_path / "new" / "deeper" / "x.json"

"""File-system fixtures for the fault tests: a small tmpfs that fills up (root only)."""

import os
import subprocess
import sys

import pytest


def _can_mount() -> str | None:
    """Why a tmpfs cannot be mounted here, or None."""
    if not sys.platform.startswith("linux"):
        return "tmpfs mounts need Linux"
    if os.geteuid() != 0:
        return "mounting a small tmpfs (to fill a disk for real) needs root"
    return None


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs mounted under tmp_path (unmounted afterwards): a disk that fills up."""
    why = _can_mount()
    if why:
        pytest.skip(why)
    mnt = tmp_path / "disk"
    mnt.mkdir()
    run = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if run.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {run.stderr.strip() or run.returncode}")
    try:
        yield mnt
    finally:
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def free_bytes(folder) -> int:
    st = os.statvfs(folder)
    return st.f_bfree * st.f_frsize


def fill(folder, leave: int = 0, name: str = "filler") -> None:
    """Fill the file system of ``folder`` up to ``leave`` free bytes with one file."""
    size = max(0, free_bytes(folder) - leave)
    with open(os.path.join(folder, name), "wb") as fh:
        fh.write(b"\0" * size)

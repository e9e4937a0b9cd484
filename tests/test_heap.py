"""Big freed blocks go back to the system (tinbuild.heap), in a process of its own."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# Frees a 30 MB array (glibc then raises its mmap threshold to 30 MB), then makes 40 arrays of
# 4 MB with a small one kept after each (so the heap cannot shrink from its top), frees the big
# ones and prints how much of their 160 MB is still resident, and what return_big_blocks said.
SCRIPT = """
import sys
import numpy as np
from tinbuild import heap

applied = heap.return_big_blocks() if sys.argv[1] == "fix" else None
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096
big = np.ones(30 << 17)
del big
before = rss()
kept, blocks = [], []
for _ in range(40):
    blocks.append(np.ones(4 << 17))
    kept.append(np.ones(1000))
del blocks
print(applied, (rss() - before) >> 20)
"""


def _retained(mode):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = str(SRC)
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True,
                         env=env, check=True).stdout.split()  # fmt: skip
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc only")
def test_freed_arrays_left_the_peak_resident_set_high():
    """1M points -> GeoPackage peaked at 1.07 GB, 0.85 with big blocks given back: glibc kept
    the freed blocks of up to 32 MB in its heap once its threshold had grown."""
    _, default = _retained("default")
    if default < 100:
        pytest.skip(f"this C library gives freed blocks back already ({default} MB kept)")
    applied, fixed = _retained("fix")
    assert applied == "True"
    assert fixed < 20, (default, fixed)


def test_the_users_malloc_setting_is_kept(monkeypatch):
    from tinbuild import heap

    monkeypatch.setattr(heap, "_applied", False)
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "65536")
    assert heap.return_big_blocks() is False

"""The C heap of a long run: give big freed blocks back to the system.

glibc's malloc maps a block of at least its *mmap threshold* on its own and unmaps it when
it is freed; but each time such a block is freed it raises the threshold to that block's size
(up to 32 MB), so that later blocks of up to 32 MB come from the heap, where freed ones stay
part of the resident set, scattered and reused only in part. The run's arrays (numpy's and the
numba kernels' buffers, a few MB to a few hundred MB each, in the writers' threads too) then
leave the process's peak resident set far above the memory in use: 1M points -> TIN
GeoPackage peaked at about 1.07 GB with the default, 0.85 GB with a fixed 1 MB threshold
(measured on a loaded machine, see docs/benchmarks.md).

:func:`return_big_blocks` fixes the threshold (which also stops its growth), as
``MALLOC_MMAP_THRESHOLD_`` in the environment would. Only glibc has it; elsewhere it does
nothing.
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["MMAP_THRESHOLD", "return_big_blocks"]

M_MMAP_THRESHOLD = -3  # glibc's malloc.h
MMAP_THRESHOLD = 1 << 20
"""Blocks of this many bytes or more are mapped on their own, and unmapped when freed."""

_applied = False


def return_big_blocks() -> bool:
    """Fix glibc's mmap threshold at :data:`MMAP_THRESHOLD` for this process (once).

    Returns whether it is in force: False off glibc, or when the environment already sets
    ``MALLOC_MMAP_THRESHOLD_`` (the user's choice is kept; glibc then applies that one)."""
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux") or "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _applied = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    return _applied

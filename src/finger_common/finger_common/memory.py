"""Keep a long-running node's memory flat: a fixed glibc mmap threshold.

glibc serves large blocks with mmap, but each time such a block is freed it raises its threshold
to that block's size, so later large temporaries (the numpy arrays of a simulator step, DDS
buffers) come from the heap instead. The heap then fragments and grows in steps of megabytes.
Measured in 20-minute fault-free soaks of one finger: the simulator grew by 12.5 MB with the
dynamic threshold and by 0.0 MB (+0.4 kB/min fitted) with MALLOC_MMAP_THRESHOLD_=65536, at the
same step time. A fixed threshold also turns the adjustment off, which is what this sets.
"""
from __future__ import annotations

import ctypes
import os
import sys

M_MMAP_THRESHOLD = -3  # glibc's <malloc.h>
THRESHOLD = 64 * 1024


def fix_mmap_threshold(threshold: int = THRESHOLD) -> bool:
    """Set glibc's mmap threshold to `threshold` bytes; True if set. A no-op where the user set
    MALLOC_MMAP_THRESHOLD_ themselves, or the C library is not glibc."""
    if not sys.platform.startswith("linux") or "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt(M_MMAP_THRESHOLD, threshold) == 1

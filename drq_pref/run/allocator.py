"""glibc malloc settings for big per-update tensors.

An update allocates and frees tens of MB-sized activations; by default glibc hands them back to the kernel
and page-faults them in again next update, which costs about a third of a CPU update. Keeping freed memory
in the heap removes that (measured in docs/results/README.md). A no-op off glibc.
"""
from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's ceiling on 64-bit


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds; True when applied."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    return all((
        libc.mallopt(M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX),
        libc.mallopt(M_TRIM_THRESHOLD, 1 << 36),
        libc.mallopt(M_TOP_PAD, 1 << 28),
    ))

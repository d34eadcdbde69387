"""The C allocator set to keep the memory that tensor work frees, for the next step to reuse.

A PointConv step's largest tensors ([16, 32, 512, 32] and the like, float32) are 33.5 MB each, and a
planning or MISE decode's layers 65,536 x 512 floats: above glibc's largest mmap threshold (32 MB), each is
mapped fresh and unmapped again when freed, so every step page-faults its whole working set in anew, zeroing
it page by page. Allocating every block from the heap (`M_MMAP_MAX` 0) and not trimming it back to the
system below 1 GiB free (`M_TRIM_THRESHOLD`) lets the next step reuse the pages. No computation changes
(docs/experiments.md, "Training steps: freed memory kept, then reverted" and "Freed memory kept, alone").
"""

from __future__ import annotations

import ctypes
import platform

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 1 << 30
"""Bytes free at the heap's top before glibc gives them back to the system."""

_applied = False


def retain_freed_memory() -> bool:
    """Set glibc's allocator so that freed tensors' pages are kept for reuse (once per process); False
    where the C library is not glibc, or refuses, and nothing changed. The process keeps its peak memory
    until it exits."""
    global _applied
    if _applied:
        return True
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    # mallopt returns 1 on success
    _applied = libc.mallopt(M_MMAP_MAX, 0) == 1 and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    return _applied

"""Keep freed tensor memory in the process heap instead of handing it back to the kernel after every update.

glibc serves blocks above its mmap threshold (128 kB, rising to at most 32 MB as such blocks are freed) with fresh
mmap'd pages and trims the heap top once 2x that is free, so every update's batch-sized tensors (a 256-snapshot RGB-D
float batch is 16 MB) arrive as new pages the kernel must fault in and zero: a visual run spent ~28 % of its CPU time
in the kernel at ~140k page faults per second (read from /proc beside a second run). With both thresholds pinned
the snapshot SAC update faults in 0-16 pages after warm-up, against 24k-47k per update on the defaults
(`adaptgrasp bench sac`, benchmarks/results/sac_update_xeon_2026-12-17_heap.json). Training on the visual variant
does this; the MLP variants' updates fault in ~30 pages each on the defaults, and pinned thresholds did not make
them faster."""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, from glibc's malloc.h
MMAP_THRESHOLD = 32 * 2**20  # glibc's largest: blocks up to a visual batch's size come from the heap
TRIM_THRESHOLD = 2**31 - 1  # never shrink the heap: a training run's peak is what it needs again next update


def keep_freed_memory() -> bool:
    """Pin glibc's mmap and trim thresholds for this process; False (and nothing done) off glibc."""
    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    return bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(libc.mallopt(M_TRIM_THRESHOLD,
                                                                                       TRIM_THRESHOLD))

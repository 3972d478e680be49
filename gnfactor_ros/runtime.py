"""Process-wide settings for the CPU hot paths, applied by executables (never on import).

glibc returns freed heap memory to the kernel eagerly (trim threshold 128 KiB), so every
voxel grid and every 100^3 activation is page-faulted and zeroed afresh: on this 2-core machine
that kernel time was half the voxelizer's 640x480 budget and a quarter of the paper forward.
Keeping freed memory in the process (a high trim threshold and top pad) removes most of it.

And no mmap: glibc serves a request above its mmap threshold with a fresh mapping that munmap
returns on free, so it is faulted in again on the next forward (about 1.6 us per 4 KiB page on
this VM: 235 ms for a 512 MB paper-config tensor, against 29 ms to refill it). Setting the trim
threshold also freezes that threshold at 128 KiB, so without this every tensor above 128 KiB
took a fresh mapping whenever the heap's top had no room: an 8 MB broadcast copy ran 4.3 ms
instead of 0.1. With mmap off every block comes from the heap and is reused (measured in
bench/RESULTS.md, 2026-12-24). The cost: the process keeps its peak heap for its lifetime.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

LOG = logging.getLogger(__name__)
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_MAX = -4
_TRIM_THRESHOLD_BYTES = 2 ** 31 - 1          # never give freed heap back while running
_TOP_PAD_BYTES = 1 << 30                     # grow the heap in 1 GiB steps


def keep_freed_memory() -> bool:
    """Tune glibc malloc for large, repeated tensor allocations; False where unavailable."""
    name = ctypes.util.find_library('c')
    try:
        libc = ctypes.CDLL(name or 'libc.so.6')
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        LOG.debug('mallopt is not available (not glibc): malloc left as it is')
        return False
    ok = bool(mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(_TRIM_THRESHOLD_BYTES))) and \
        bool(mallopt(_M_TOP_PAD, ctypes.c_int(_TOP_PAD_BYTES))) and \
        bool(mallopt(_M_MMAP_MAX, ctypes.c_int(0)))          # every block from the heap
    LOG.debug('malloc keeps freed memory: %s', ok)
    return ok

"""Process-wide settings for the CPU hot paths, applied by executables (never on import).

glibc returns freed heap memory to the kernel eagerly (trim threshold 128 KiB), so every
voxel grid and every 100^3 activation is page-faulted and zeroed afresh: on this 2-core machine
that kernel time was half the voxelizer's 640x480 budget and a quarter of the paper forward.
Keeping freed memory in the process (a high trim threshold and top pad) removes most of it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

LOG = logging.getLogger(__name__)
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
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
        bool(mallopt(_M_TOP_PAD, ctypes.c_int(_TOP_PAD_BYTES)))
    LOG.debug('malloc keeps freed memory: %s', ok)
    return ok

"""The malloc tuning applies on glibc and changes what it says it changes."""

import ctypes
import platform

import pytest

from gnfactor_ros.runtime import keep_freed_memory


@pytest.mark.skipif(platform.libc_ver()[0] != 'glibc', reason='mallopt is glibc-only')
def test_keep_freed_memory_sets_the_trim_threshold():
    assert keep_freed_memory() is True

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in (
            'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks',
            'fordblks', 'keepcost')]

    libc = ctypes.CDLL('libc.so.6')
    libc.mallinfo2.restype = MallInfo2
    block = ctypes.create_string_buffer(64 << 20)      # 64 MiB: mmapped, not on the heap
    del block
    small = [ctypes.create_string_buffer(16 << 10) for _ in range(2000)]  # 32 MiB of heap
    before = libc.mallinfo2().arena
    del small
    # With the default 128 KiB trim threshold glibc would shrink the heap here.
    assert libc.mallinfo2().arena >= before

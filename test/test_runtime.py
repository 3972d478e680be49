"""The malloc tuning applies on glibc and changes what it says it changes.

Each check runs in a fresh interpreter: the tuning is process-wide and permanent, and the
test workers should keep glibc's defaults.
"""

import platform
import subprocess
import sys
import textwrap

import pytest

glibc_only = pytest.mark.skipif(platform.libc_ver()[0] != 'glibc', reason='mallopt is glibc-only')

MALLINFO = '''
import ctypes, resource
from gnfactor_ros.runtime import keep_freed_memory

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks',
        'fordblks', 'keepcost')]

libc = ctypes.CDLL('libc.so.6')
libc.mallinfo2.restype = MallInfo2

def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
'''


def _run(body: str, *, tuned: bool) -> str:
    code = MALLINFO + ('assert keep_freed_memory() is True\n' if tuned else '') + \
        textwrap.dedent(body)
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout


@glibc_only
def test_keep_freed_memory_keeps_the_heap_after_a_free():
    out = _run('''
        small = [ctypes.create_string_buffer(16 << 10) for _ in range(2000)]  # 32 MiB of heap
        before = libc.mallinfo2().arena
        del small
        # With the default 128 KiB trim threshold glibc would shrink the heap here.
        print(libc.mallinfo2().arena >= before)
    ''', tuned=True)
    assert out.split() == ['True']


REALLOCATE = '''
    block = ctypes.create_string_buffer(64 << 20)       # 64 MiB, written (faulted in) once
    del block
    start, mapped = faults(), libc.mallinfo2().hblks
    block = ctypes.create_string_buffer(64 << 20)       # the same size again
    print(faults() - start, libc.mallinfo2().hblks - mapped)
'''


@glibc_only
def test_a_freed_large_block_is_reused_without_page_faults():
    """A 64 MiB block (16384 pages) freed and requested again: glibc's default maps it afresh
    and faults every page in again; tuned, it comes back from the heap already resident."""
    default_faults, default_mapped = map(int, _run(REALLOCATE, tuned=False).split())
    tuned_faults, tuned_mapped = map(int, _run(REALLOCATE, tuned=True).split())
    assert default_mapped == 1 and default_faults > 8000      # the reference: mmap, refaulted
    assert tuned_mapped == 0, 'tuned malloc still maps large blocks'
    assert tuned_faults < 1000, f'{tuned_faults} page faults to reuse a freed 64 MiB block'

"""app/memory.py: the server caps glibc's malloc arenas before its threads start."""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.memory import cap_malloc_arenas


def test_the_cap_is_taken_on_glibc():
    """This machine's Python runs on glibc: mallopt takes the cap (False would leave a shift's memory climbing)."""
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert cap_malloc_arenas(2) is True


@pytest.mark.subprocess
def test_threads_share_the_capped_arenas():
    """After the cap, eight threads that each allocate get no arenas of their own: glibc's malloc_info
    lists the arenas (one <heap> each), at most the two allowed."""
    code = """
import ctypes, os, tempfile, threading
from app.memory import cap_malloc_arenas
assert cap_malloc_arenas(2)
def work():
    blocks = [bytearray(200_000) for _ in range(50)]
    del blocks
threads = [threading.Thread(target=work) for _ in range(8)]
[t.start() for t in threads]; [t.join() for t in threads]
libc = ctypes.CDLL(None)
libc.fopen.restype = ctypes.c_void_p
libc.fopen.argtypes = (ctypes.c_char_p, ctypes.c_char_p)
libc.malloc_info.argtypes = (ctypes.c_int, ctypes.c_void_p)
libc.fclose.argtypes = (ctypes.c_void_p,)
fd, path = tempfile.mkstemp(); os.close(fd)
f = libc.fopen(path.encode(), b"w"); libc.malloc_info(0, f); libc.fclose(f)
print(open(path).read().count("<heap nr="))
os.remove(path)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert 1 <= int(out.stdout.strip()) <= 2, out.stdout


@pytest.mark.subprocess
def test_freed_memory_below_a_live_block_goes_back_to_the_system():
    """80 MB of small blocks freed under one that stays: glibc keeps the pages (it trims only the heap's
    top by itself) until ``release_free_memory`` hands them back; resident size from /proc/self/statm."""
    code = """
import ctypes
from app.memory import release_free_memory
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
def rss_mb():
    return int(open("/proc/self/statm").read().split()[1]) * 4096 / 1e6
blocks = [libc.malloc(1000) for _ in range(80_000)]
for b in blocks:
    ctypes.memset(b, 1, 1000)  # touched: resident
pin = libc.malloc(1000)
for b in blocks:
    libc.free(b)
kept = rss_mb()
released = release_free_memory()
print(kept, rss_mb(), released)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    kept, after, released = out.stdout.split()
    assert released == "True" and float(kept) - float(after) > 60, out.stdout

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

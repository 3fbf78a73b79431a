"""The server process's memory allocator: how much freed memory a long session keeps.

glibc's malloc gives each thread that allocates an arena of its own (up to eight per core) and keeps
each arena's freed memory for reuse. The dashboard runs a dozen threads (the station's worker, the
poller, the live view, viser's server, the cameras), each handling frames of a few MB at times, so
the resident size climbs for hundreds of steps until every arena holds its own peak, although
nothing is leaked. Two arenas bound that to two peaks; the threads contend for them, which costs
nothing here: the threads spend their time in NumPy, Open3D and the network, not in malloc.
"""

from __future__ import annotations

import ctypes

M_ARENA_MAX = -8  # glibc's malloc.h


def cap_malloc_arenas(arenas: int = 2) -> bool:
    """Let glibc's malloc create at most ``arenas`` arenas from now on; False where it is not glibc.

    Call before the process starts its threads: an arena a thread already has stays.
    """
    try:  # the process's own symbols: libc's, without ctypes.util's ldconfig subprocess
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt(M_ARENA_MAX, arenas) == 1

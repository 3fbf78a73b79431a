"""The server process's memory allocator: how much freed memory a long session keeps.

glibc's malloc gives each thread that allocates an arena of its own (up to eight per core) and keeps
each arena's freed memory for reuse. The dashboard runs a dozen threads (the station's worker, the
poller, the live view, viser's server, the cameras), each handling frames of a few MB at times, so
the resident size climbs for hundreds of steps until every arena holds its own peak, although
nothing is leaked. Two arenas bound that to two peaks; the threads contend for them, which costs
nothing here: the threads spend their time in NumPy, Open3D and the network, not in malloc.

Even two arenas keep the pages of what a step freed: the resident size still rose about 2 MB per
100 steps of the soak run. ``release_free_memory`` hands an arena's free pages back to the system
(glibc's ``malloc_trim``, about 3 ms on the station's heap); the dashboard calls it after each
operator command (docs/reliability.md, "Free memory handed back").
"""

from __future__ import annotations

import ctypes

M_ARENA_MAX = -8  # glibc's malloc.h


def _libc_function(name: str):
    """``name`` from the process's own symbols (libc's, without ctypes.util's ldconfig subprocess); None where
    it is not glibc (musl has neither mallopt nor malloc_trim)."""
    try:
        return getattr(ctypes.CDLL(None), name)
    except (OSError, AttributeError):
        return None


def cap_malloc_arenas(arenas: int = 2) -> bool:
    """Let glibc's malloc create at most ``arenas`` arenas from now on; False where it is not glibc.

    Call before the process starts its threads: an arena a thread already has stays.
    """
    mallopt = _libc_function("mallopt")
    if mallopt is None:
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt(M_ARENA_MAX, arenas) == 1


_malloc_trim = _libc_function("malloc_trim")
if _malloc_trim is not None:
    _malloc_trim.argtypes, _malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int


def release_free_memory() -> bool:
    """Give the free pages of every malloc arena back to the system; True when any was released.

    The memory stays the process's to allocate again; only pages nothing uses are returned."""
    return bool(_malloc_trim(0)) if _malloc_trim is not None else False

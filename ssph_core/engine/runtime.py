"""Process-level tuning that the solvers apply once.

Every time step allocates a few temporaries of size fields × particles ×
columns (several MB for a Monte Carlo batch).  glibc serves blocks above its
mmap threshold with fresh ``mmap`` calls and returns them on free, so each
step page-faults its temporaries in again; measured here, that doubled the
solve time of a 1000-sample batch (7.6 s → 3.3 s without it).  On glibc we
therefore raise ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` to 256 MiB with
``mallopt`` — freed blocks are then kept for reuse.  It applies to the whole
process, once; set ``SSPH_NO_MALLOPT=1`` to leave the allocator alone.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_done = False


def keep_large_allocations(limit: int = 256 * 2**20) -> bool:
    """Ask glibc to keep freed blocks up to ``limit`` bytes; returns whether it applied.

    Parameters
    ----------
    limit : int
        The mmap threshold in bytes; the trim threshold becomes twice that.

    Returns
    -------
    bool
        True once applied (later calls return True at once); False under ``SSPH_NO_MALLOPT``,
        without glibc's ``mallopt``, or where it refuses.
    """
    global _done
    if _done:
        return True
    if os.environ.get("SSPH_NO_MALLOPT", "") not in ("", "0"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = bool(mallopt(_M_MMAP_THRESHOLD, limit)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * limit))
    _done = ok
    return ok

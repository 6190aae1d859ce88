"""Memory guards every layer may use: the memory available to the process, and a refusal that names the
estimate, the limit and the knob to turn (:func:`check_memory`); and arrays that start on a cache line
(:func:`aligned_empty`).

The estimates themselves live with what they estimate (:mod:`ssph_core.engine.resources` for runs,
:mod:`ssph_core.output.chaos` for surrogate samples).
"""
from __future__ import annotations

import math
import operator
import os

import numpy as np

from .errors import SSPHError

GiB = 2**30

#: Bytes of a cache line (x86-64, and the 512-bit vector registers' width).
CACHE_LINE = 64


def aligned_empty(shape) -> np.ndarray:
    """An uninitialised C-contiguous float64 array of ``shape`` whose data starts on a cache line.

    numpy's arrays are only 16-byte aligned (a freshly mapped block starts 16 bytes past a page,
    glibc's header; a reused heap block anywhere on 16 bytes), so a row of a state (P = 56 columns,
    448 bytes: seven cache lines) usually spans eight lines and every 512-bit load of it straddles
    two.  The kernels that gather whole rows (the sparse operators, the fused derivatives)
    and the state updates run on these arrays; started on a line, a state's rows fill whole lines
    whenever P is a multiple of 8 (measured on the 128² Laplacian, P = 56: see docs/results.md,
    "Session 21").  Only where the data starts differs from ``numpy.empty(shape)``: the array is
    a view (its ``base`` the buffer).

    Parameters
    ----------
    shape : int or sequence of int
        The array's shape.

    Returns
    -------
    numpy.ndarray
        A view into a slightly larger buffer (its ``base``), writeable, C-contiguous.

    Raises
    ------
    TypeError
        If a dimension is not an integer (as ``numpy.empty``).
    ValueError
        If a dimension is negative (as ``numpy.empty``).
    """
    shape = (operator.index(shape),) if np.ndim(shape) == 0 else tuple(operator.index(s) for s in shape)
    if any(s < 0 for s in shape):
        raise ValueError(f"aligned_empty: negative dimensions are not allowed (shape {shape})")
    size = math.prod(shape)
    raw = np.empty(size + CACHE_LINE // 8)
    start = (-raw.ctypes.data % CACHE_LINE) // 8
    return raw[start:start + size].reshape(shape)


def available_memory() -> int:
    """Bytes of memory available to this process (``MemAvailable``, else physical memory).

    Returns
    -------
    int
        The byte count; ``2**62`` where neither can be read.
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def gib(n: float) -> str:
    """Bytes as GiB for a message: two decimals, or three significant digits when huge.

    Parameters
    ----------
    n : float
        Bytes.

    Returns
    -------
    str
    """
    value = float(n) / GiB
    return f"{value:.2f}" if value < 1e6 else f"{value:.3g}"


def check_memory(needed: int, what: str, knobs: str, fraction: float = 0.8) -> None:
    """Raise SSPHError when ``needed`` bytes exceed ``fraction`` of the available memory.

    Parameters
    ----------
    needed : int
        Estimated bytes.
    what : str
        What needs them, for the message.
    knobs : str
        The settings that lower the need, for the message.
    fraction : float
        Share of :func:`available_memory` that may be used.

    Raises
    ------
    SSPHError
        When the estimate does not fit: the estimate, the limit and the knobs in one line.
    """
    have = available_memory()
    if needed > fraction * have:
        raise SSPHError(f"{what} needs about {gib(needed)} GiB, more than the limit of {gib(fraction * have)} GiB "
                        f"({fraction:.0%} of the {gib(have)} GiB available); lower {knobs}")

"""Memory guards every layer may use: the memory available to the process, and a refusal that names the
estimate, the limit and the knob to turn (:func:`check_memory`).

The estimates themselves live with what they estimate (:mod:`ssph_core.engine.resources` for runs,
:mod:`ssph_core.output.chaos` for surrogate samples).
"""
from __future__ import annotations

import os

from .errors import SSPHError

GiB = 2**30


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

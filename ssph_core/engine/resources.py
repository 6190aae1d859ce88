"""Resource guards: estimate memory before allocating and refuse with the knob to turn."""
from __future__ import annotations

import os

from ..errors import SSPHError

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
        When the estimate does not fit.
    """
    have = available_memory()
    if needed > fraction * have:
        raise SSPHError(f"{what} needs about {needed / GiB:.2f} GiB but {have / GiB:.2f} GiB are available; "
                        f"lower {knobs}")


def state_bytes(fields: int, particles: int, columns: int, snapshots: int, temporaries: int = 10) -> int:
    """The state, its integrator temporaries and the stored snapshots, in bytes.

    Parameters
    ----------
    fields, particles, columns : int
        The state's shape.
    snapshots : int
        Snapshots stored.
    temporaries : int
        State-sized temporaries of the integrator.

    Returns
    -------
    int
        ``8 · fields · particles · columns · (snapshots + temporaries)``.
    """
    return 8 * fields * particles * columns * (snapshots + temporaries)

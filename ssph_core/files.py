"""Files written whole or not at all: results, plots, exports, reports, checkpoints and generated kernels."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path: Path, write: Callable, binary: bool = False, mode: int = 0o644) -> Path:
    """Write ``path`` through a temporary file beside it, fsync'd and renamed over ``path``.

    A reader sees the old file or the complete new one, never a part; an
    error while writing leaves no temporary file behind.

    Parameters
    ----------
    path : Path
        The file to write.
    write : callable
        ``write(f)`` writes the contents to the open temporary file ``f``.
    binary : bool
        Open the temporary file in binary mode.
    mode : int
        The file's permissions (``mkstemp`` creates 0600; results are readable like ordinary files).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path

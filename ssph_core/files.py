"""Files written whole or not at all: results, plots, exports, reports, checkpoints and generated kernels.

:func:`atomic_write` writes through a temporary file and a rename;
:func:`prepare_dir` creates an output directory and proves it writable
before any work is done for it.  Files get the permissions an ordinary
``open()`` would give them: ``0o666`` less the process's umask
(:func:`default_mode`).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import SSPHError


def umask() -> int:
    """The process's file-creation mask.

    Read from the ``Umask:`` line of ``/proc/self/status`` (Linux ≥ 4.7),
    which leaves the mask untouched.  Elsewhere it is read by setting and
    restoring it (``os.umask``), which is racy only against another thread
    creating a file in the same instant.

    Returns
    -------
    int
        The mask, e.g. ``0o022``.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def default_mode() -> int:
    """The permissions of a new file under the current umask: ``0o666 & ~umask``.

    Returns
    -------
    int
        E.g. ``0o644`` under the usual umask ``022``, ``0o600`` under ``077``.
    """
    return 0o666 & ~umask()


def atomic_write(path: Path, write: Callable, binary: bool = False, mode: int | None = None) -> Path:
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
    mode : int, optional
        The file's permissions.  Default :func:`default_mode` (``0o666`` less the umask, as
        ``open()`` gives; ``mkstemp`` alone would create 0600).

    Returns
    -------
    Path
        ``path``.
    """
    def fill(name: str) -> None:
        with open(name, "wb" if binary else "w") as f:
            write(f)
    return atomic_write_by_path(path, fill, mode)


def atomic_write_by_path(path: Path, write: Callable[[str], None], mode: int | None = None) -> Path:
    """As :func:`atomic_write`, for writers that open the file themselves: ``write(temporary_path)``.

    Parameters
    ----------
    path : Path
        The file to write.
    write : callable
        ``write(name)`` writes the complete contents to the file named ``name`` (it exists, empty).
    mode : int, optional
        The file's permissions (default :func:`default_mode`).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    mode = default_mode() if mode is None else mode
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def prepare_dir(path, label: str = "directory") -> list[Path]:
    """Create the output directory ``path`` if missing and prove it writable.

    Writability is proved by creating and removing a temporary file in it,
    so a read-only directory, a read-only file system or a path through a
    file is found before any work is done for it.

    Parameters
    ----------
    path : str or Path
        The directory.
    label : str
        How the user named it, for the message (e.g. ``"--out"``).

    Returns
    -------
    list of Path
        The directories this call created, the deepest first (empty if ``path`` existed).

    Raises
    ------
    SSPHError
        If ``path`` is empty, exists and is not a directory, cannot be created or is not writable;
        the message names ``label`` and the path.
    """
    if str(path) == "":
        raise SSPHError(f"{label} '': an empty path; give a directory, e.g. {label} results")
    p = Path(path)
    try:
        exists = p.exists()
    except OSError as exc:                   # a name too long, an unreadable parent
        raise SSPHError(f"{label} {path}: cannot be used ({exc.strerror or exc}); choose another directory") from None
    if exists and not p.is_dir():
        raise SSPHError(f"{label} {path}: exists and is not a directory; give a directory (created if missing)")
    created = []
    try:
        for d in (p, *p.parents):
            if d.exists():
                break
            created.append(d)
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SSPHError(f"{label} {path}: cannot create the directory ({exc.strerror or exc}); "
                        f"choose a writable location") from None
    try:
        fd, tmp = tempfile.mkstemp(dir=p, prefix=".ssph-write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        remove_empty_dirs(created)
        raise SSPHError(f"{label} {path}: not writable ({exc.strerror or exc}); "
                        f"choose another directory or make it writable") from None
    return created


def remove_empty_dirs(dirs) -> None:
    """Remove those of ``dirs`` (deepest first) that are empty; the others are left.

    Parameters
    ----------
    dirs : list of Path
        As returned by :func:`prepare_dir`.
    """
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            return


def jsonable(obj):
    """``obj`` with numpy arrays and scalars turned into lists and Python numbers, recursively (for JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

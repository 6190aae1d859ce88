"""Solution: positions, snapshot times, mean and std fields, coefficients, metadata.

``save(dir)`` writes ``dir/solution.npz`` (keys ``x``, ``t``, ``mean``, ``std``,
plus ``coeffs`` / ``mean_se`` / ``std_se`` where they exist) and
``dir/meta.json``; both are written to a temporary name first and renamed, so
a reader never sees a half-written file.  A partial solution (an interrupted
run, ``meta["partial"]``) never replaces a complete one: saved to a directory
that holds a complete run, it goes beside it, to ``dir.partial``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic_write, prepare_dir

ARRAYS = ("x", "t", "mean", "std", "coeffs", "mean_se", "std_se")


@dataclass
class Solution:
    """Statistics of a run.

    Parameters
    ----------
    x : numpy.ndarray
        (N, d) particle positions.
    t : numpy.ndarray
        (n_t,) snapshot times, first 0, last t_end.
    mean, std : numpy.ndarray
        (n_t, N, n_fields).
    fields : tuple of str
        Field names.
    coeffs : numpy.ndarray, optional
        (n_t, N, n_fields, P) PC coefficients (S-SPH and collocation).
    mean_se, std_se : numpy.ndarray, optional
        (n_t, N, n_fields) standard errors (Monte Carlo).
    timings : dict
        setup_s, compile_s, solve_s, total_s.
    meta : dict
        Resolved scene, method, basis, KL energy, what was built, versions.

    Each is kept as the attribute of the same name.
    """

    x: np.ndarray
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    fields: tuple = ("u",)
    coeffs: np.ndarray | None = None
    mean_se: np.ndarray | None = None
    std_se: np.ndarray | None = None
    timings: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def field_index(self, name: str) -> int:
        """Position of a field in the last axis of ``mean``, ``std`` and ``coeffs``.

        Parameters
        ----------
        name : str
            One of ``fields``.

        Returns
        -------
        int
            Its index.
        """
        return list(self.fields).index(name)

    @property
    def partial(self) -> bool:
        """Whether this is the completed part of an interrupted run (``meta["partial"]`` is set).

        Returns
        -------
        bool
        """
        return bool(self.meta.get("partial"))

    def save(self, path: str | Path) -> Path:
        """Write ``path/solution.npz`` and ``path/meta.json`` atomically.

        A partial solution is written to ``path.partial`` instead when ``path``
        holds a complete run (see :func:`holds_complete_run`), so an interrupted
        run never replaces a finished one.

        Parameters
        ----------
        path : str or Path
            The run directory; created if missing.

        Returns
        -------
        Path
            The directory written: ``path``, or ``path.partial`` (see above).

        Raises
        ------
        SSPHError
            If the directory is not one, cannot be created or is not writable.
        """
        out = Path(path)
        if self.partial and holds_complete_run(out):
            out = partial_dir(out)
        prepare_dir(out, "run directory")
        arrays = {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}
        arrays["fields"] = np.array(self.fields)
        atomic_write(out / "solution.npz", lambda f: np.savez_compressed(f, **arrays), binary=True)
        self.save_meta(out)
        return out

    def save_meta(self, path: str | Path) -> Path:
        """Rewrite only ``path/meta.json`` (metadata and timings), atomically.

        For what is learnt after :meth:`save` (e.g. the error against a
        reference computed later) without writing the arrays again.

        Parameters
        ----------
        path : str or Path
            The run directory, as returned by :meth:`save`.

        Returns
        -------
        Path
            The file written.
        """
        meta = dict(self.meta, timings=self.timings, fields=list(self.fields))
        return atomic_write(Path(path) / "meta.json",
                            lambda f: json.dump(_jsonable(meta), f, indent=2, sort_keys=True))

    @classmethod
    def load(cls, path: str | Path) -> "Solution":
        """Read a solution written by :meth:`save` (a directory or its solution.npz).

        Parameters
        ----------
        path : str or Path
            The run directory, or the ``solution.npz`` inside it; ``meta.json`` beside it is optional.

        Returns
        -------
        Solution
            Arrays, fields, timings and metadata as saved.
        """
        path = Path(path)
        folder = path if path.is_dir() else path.parent
        with np.load(folder / "solution.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in ARRAYS if k in data}
            fields = tuple(str(f) for f in data["fields"])
        meta = {}
        if (folder / "meta.json").exists():
            meta = json.loads((folder / "meta.json").read_text())
        timings = meta.pop("timings", {})
        meta.pop("fields", None)
        return cls(fields=fields, timings=timings, meta=meta, **arrays)


def partial_dir(path: str | Path) -> Path:
    """Where a partial run goes when ``path`` holds a complete one: ``path.partial`` beside it.

    Parameters
    ----------
    path : str or Path
        The run directory asked for.

    Returns
    -------
    Path
        The sibling directory ``<path>.partial``.
    """
    p = Path(path).resolve()                 # "." and ".." have no name of their own
    return p.parent / f"{p.name or 'root'}.partial"


def holds_complete_run(path: str | Path) -> bool:
    """Whether ``path`` holds a saved run that is not marked partial.

    A ``solution.npz`` whose ``meta.json`` is missing or unreadable counts
    as complete (it is never replaced by a partial run).

    Parameters
    ----------
    path : str or Path
        A directory.

    Returns
    -------
    bool
    """
    folder = Path(path)
    if not (folder / "solution.npz").is_file():
        return False
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError):
        return True
    return not (isinstance(meta, dict) and meta.get("partial"))


def _jsonable(obj):
    """``obj`` with numpy arrays and scalars turned into lists and Python numbers, recursively."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

"""Solution: positions, snapshot times, mean and std fields, coefficients, metadata.

``save(dir)`` writes ``dir/solution.npz`` (keys ``x``, ``t``, ``mean``, ``std``,
plus ``coeffs`` / ``mean_se`` / ``std_se`` where they exist) and
``dir/meta.json``; both are written to a temporary name first and renamed, so
a reader never sees a half-written file.
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ARRAYS = ("x", "t", "mean", "std", "coeffs", "mean_se", "std_se")


@dataclass
class Solution:
    """Statistics of a run.

    Attributes
    ----------
    x : (N, d) particle positions.
    t : (n_t,) snapshot times, first 0, last t_end.
    mean, std : (n_t, N, n_fields).
    coeffs : (n_t, N, n_fields, P) PC coefficients (S-SPH and collocation).
    mean_se, std_se : (n_t, N, n_fields) standard errors (Monte Carlo).
    fields : field names.
    timings : setup_s, compile_s, solve_s, total_s.
    meta : resolved scene, method, basis, KL energy, what was built, versions.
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
        return list(self.fields).index(name)

    def save(self, path: str | Path) -> Path:
        """Write ``path/solution.npz`` and ``path/meta.json`` atomically."""
        out = Path(path)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}
        arrays["fields"] = np.array(self.fields)
        _atomic(out / "solution.npz", lambda f: np.savez_compressed(f, **arrays), binary=True)
        meta = dict(self.meta, timings=self.timings, fields=list(self.fields))
        _atomic(out / "meta.json", lambda f: json.dump(_jsonable(meta), f, indent=2, sort_keys=True))
        return out

    @classmethod
    def load(cls, path: str | Path) -> "Solution":
        """Read a solution written by :meth:`save` (a directory or its solution.npz)."""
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


def _atomic(target: Path, write, binary: bool = False) -> None:
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

"""Export a solution for ParaView: ``ssph export RUN_DIR``.

One legacy VTK file per snapshot, ``solution_{k:04d}.vtk`` (ASCII), and
``solution.vtk.series``, ParaView's file-series description (JSON: each
file's name and time), so ParaView opens the run as one time-dependent
dataset.  Every field gives two point-data scalars, ``{field}_mean`` and
``{field}_std``.

Particles on a uniform tensor lattice (in any order) are written as
``STRUCTURED_POINTS`` (dimensions, origin, spacing; values in VTK's order,
x fastest, then y, then z); any other particle set (moving particles, at
their positions of each snapshot) as an ``UNSTRUCTURED_GRID`` of one vertex
cell per particle, which ParaView and meshio both read.  Files are written to a temporary name and renamed.
"""
from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import atomic_write, prepare_dir
from .plotting import lattice_of
from .solution import Solution

SERIES = "solution.vtk.series"


def export_vtk(sol: Solution, out_dir) -> list[Path]:
    """Write the VTK files and the series file into ``out_dir``; returns the paths written.

    Parameters
    ----------
    sol : Solution
        A 1-, 2- or 3-D solution.
    out_dir : str or Path
        The folder; created if missing (an SSPHError if it cannot be, or is not writable).

    Returns
    -------
    list of Path
        One ``solution_{k:04d}.vtk`` per snapshot, then ``solution.vtk.series``.

    Raises
    ------
    SSPHError
        If the positions are not (N, d) with d ≤ 3, or two field names become one once made safe for VTK.
    """
    x = np.asarray(sol.x, float)
    if x.ndim != 2 or not 1 <= x.shape[1] <= 3:
        raise SSPHError(f"VTK export needs 1-, 2- or 3-D particle positions, got shape {x.shape}")
    out = Path(out_dir)
    prepare_dir(out, "out_dir")                  # created, and proved writable, before any file
    grid = _uniform_lattice(x) if sol.positions is None else None     # moving particles: points per snapshot
    names = [_safe(f) for f in sol.fields]
    if len(set(names)) != len(names):
        raise SSPHError(f"field names {', '.join(sol.fields)} clash once made safe for VTK")
    scene = str(sol.meta.get("scene", {}).get("name", "solution"))
    written, series = [], []
    for k, t in enumerate(np.asarray(sol.t, float)):
        buf = io.StringIO()
        buf.write("# vtk DataFile Version 3.0\n")
        buf.write(f"ssph {_safe(scene)} t={t:.9g}\n")
        buf.write("ASCII\n")
        if grid is not None:
            dims, origin, spacing, order = grid
            buf.write("DATASET STRUCTURED_POINTS\n")
            buf.write("DIMENSIONS {} {} {}\n".format(*dims))
            buf.write("ORIGIN {} {} {}\n".format(*(repr(float(v)) for v in origin)))
            buf.write("SPACING {} {} {}\n".format(*(repr(float(v)) for v in spacing)))
        else:
            order = np.arange(x.shape[0])
            pts = np.zeros((x.shape[0], 3))
            pts[:, :x.shape[1]] = sol.x_at(k)
            buf.write("DATASET UNSTRUCTURED_GRID\n")
            buf.write(f"POINTS {x.shape[0]} double\n")
            np.savetxt(buf, pts, fmt="%.17g")
            buf.write(f"CELLS {x.shape[0]} {2 * x.shape[0]}\n")
            np.savetxt(buf, np.stack([np.ones(x.shape[0], int), np.arange(x.shape[0])], axis=1), fmt="%d")
            buf.write(f"CELL_TYPES {x.shape[0]}\n")        # 1 = VTK_VERTEX
            np.savetxt(buf, np.ones(x.shape[0], int), fmt="%d")
        buf.write(f"POINT_DATA {x.shape[0]}\n")
        for f, name in enumerate(names):
            for stat, arr in (("mean", sol.mean), ("std", sol.std)):
                buf.write(f"SCALARS {name}_{stat} double 1\nLOOKUP_TABLE default\n")
                np.savetxt(buf, np.asarray(arr[k, :, f], float)[order], fmt="%.17g")
        path = out / f"solution_{k:04d}.vtk"
        text = buf.getvalue()
        atomic_write(path, lambda fh: fh.write(text))
        written.append(path)
        series.append({"name": path.name, "time": float(t)})
    doc = {"file-series-version": "1.0", "files": series}
    atomic_write(out / SERIES, lambda fh: json.dump(doc, fh, indent=2))
    written.append(out / SERIES)
    return written


def _uniform_lattice(x: np.ndarray):
    """(dims, origin, spacing, order) for a uniform tensor lattice, else None.

    ``order[p]`` is the particle at VTK point ``p`` (x fastest).  Missing axes
    (1-D and 2-D scenes) get one point, origin 0 and spacing 1.
    """
    found = lattice_of(x)
    if found is None:
        return None
    axes, index = found
    dims, origin, spacing = [1, 1, 1], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
    for a, u in enumerate(axes):
        dims[a], origin[a] = len(u), float(u[0])
        if len(u) > 1:
            step = np.diff(u)
            h = (u[-1] - u[0]) / (len(u) - 1)
            if not np.allclose(step, h, rtol=1e-6, atol=1e-12 * max(1.0, abs(u[-1]))):
                return None
            spacing[a] = float(h)
    idx = np.zeros((x.shape[0], 3), int)
    idx[:, :x.shape[1]] = index
    point = idx[:, 0] + dims[0] * (idx[:, 1] + dims[1] * idx[:, 2])
    order = np.empty(x.shape[0], int)
    order[point] = np.arange(x.shape[0])
    return dims, origin, spacing, order


def _safe(name: str) -> str:
    """``name`` with every non-word character replaced by ``_`` (VTK names and titles)."""
    return re.sub(r"\W", "_", str(name))

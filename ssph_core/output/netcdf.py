"""Labelled arrays and netCDF: ``Solution.to_xarray()`` and ``ssph export RUN_DIR --format netcdf``.

The Dataset has the dimensions ``time``, ``particle`` and ``field`` (and
``term`` and ``germ`` for the chaos coefficients, ``sample`` for kept Monte
Carlo samples), the coordinates ``time`` (the snapshot times), ``field``
(names), ``x``, ``y``, ``z`` on ``particle`` (as many as the solution has
axes), ``germ`` (names) and ``multi_index`` (term × germ), and the variables
``mean``, ``std`` (time, particle, field), ``coeffs`` (time, particle, field,
term), ``mean_se``, ``std_se`` and ``samples`` where the solution has them.
Attributes: ``method``, ``scene``, ``ssph_version`` and the whole metadata
and timings as JSON strings (``ssph_meta``, ``ssph_timings``), from which
:meth:`Solution.from_xarray <ssph_core.output.solution.Solution.from_xarray>` rebuilds the Solution.

Files are written through xarray (an optional extra: ``pip install
"ssph[netcdf]"``) with the first engine installed of netCDF4, h5netcdf and
scipy (netCDF-3, always present with ssph's scipy), to a temporary name and
renamed.
"""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import atomic_write_by_path, jsonable, prepare_dir

#: netCDF engines of xarray, in the order tried.
ENGINES = ("netcdf4", "h5netcdf", "scipy")
_ENGINE_MODULES = {"netcdf4": "netCDF4", "h5netcdf": "h5netcdf", "scipy": "scipy"}
#: Name of the file ``ssph export --format netcdf`` writes.
NETCDF_NAME = "solution.nc"


def xarray_module():
    """``xarray``, or an SSPHError saying how to install it."""
    try:
        import xarray
    except ImportError:
        raise SSPHError('xarray is not installed; pip install "ssph[netcdf]" (or pip install xarray) for '
                        'labelled arrays and netCDF files') from None
    return xarray


def netcdf_engine() -> str:
    """The first installed xarray netCDF engine of :data:`ENGINES`."""
    for engine in ENGINES:
        if importlib.util.find_spec(_ENGINE_MODULES[engine]) is not None:
            return engine
    raise SSPHError("no netCDF engine for xarray is installed (netCDF4, h5netcdf or scipy)")


def to_xarray(sol):
    """The solution as an ``xarray.Dataset`` (see the module docstring for its layout).

    Parameters
    ----------
    sol : Solution
        Any solution (S-SPH, collocation or Monte Carlo).

    Returns
    -------
    xarray.Dataset
    """
    xr = xarray_module()
    x = np.asarray(sol.x, float).reshape(len(sol.x), -1)
    coords = {"time": ("time", np.asarray(sol.t, float)), "field": ("field", list(sol.fields)),
              "particle": ("particle", np.arange(x.shape[0], dtype=np.int32))}
    coords.update({axis: ("particle", x[:, d]) for d, axis in enumerate("xyz"[: x.shape[1]])})
    data = {"mean": (("time", "particle", "field"), sol.mean), "std": (("time", "particle", "field"), sol.std)}
    for name in ("mean_se", "std_se"):
        if getattr(sol, name) is not None:
            data[name] = (("time", "particle", "field"), getattr(sol, name))
    if sol.positions is not None:          # moving particles: where each particle is at each snapshot
        data["positions"] = (("time", "particle", "axis"), sol.positions)
    if sol.coeffs is not None:
        data["coeffs"] = (("time", "particle", "field", "term"), sol.coeffs)
        germs = [str(g["name"]) for g in sol.meta.get("problem", {}).get("germs", [])]
        if sol.meta.get("multi_indices") is not None and germs:    # no germs: no zero-length dimension
            idx = np.asarray(sol.meta["multi_indices"], dtype=np.int32).reshape(sol.coeffs.shape[-1], len(germs))
            coords["germ"] = ("germ", germs)
            coords["multi_index"] = (("term", "germ"), idx)
    if sol.samples is not None:
        data["samples"] = (("sample", "particle", "field"), sol.samples)
    attrs = {"title": f"ssph {sol.meta.get('method', 'solution')} of {sol.meta.get('scene', {}).get('name', '?')}",
             "method": str(sol.meta.get("method", "")),
             "scene": str(sol.meta.get("scene", {}).get("name", "")),
             "ssph_version": str(sol.meta.get("versions", {}).get("ssph", "")),
             "partial": int(sol.partial),
             "ssph_meta": json.dumps(jsonable(sol.meta), sort_keys=True),
             "ssph_timings": json.dumps(jsonable(sol.timings), sort_keys=True)}
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    ds["time"].attrs.update(long_name="snapshot time")
    for axis in "xyz"[: x.shape[1]]:
        ds[axis].attrs.update(long_name=f"particle position, {axis}")
    ds["mean"].attrs.update(long_name="mean")
    ds["std"].attrs.update(long_name="standard deviation")
    if "coeffs" in ds:
        ds["coeffs"].attrs.update(long_name="polynomial chaos coefficients (orthonormal basis, Eq. 11)")
    return ds


def solution_arguments(ds) -> dict:
    """The keyword arguments of the Solution a Dataset made by :func:`to_xarray` holds.

    ``Solution.from_xarray(ds)`` is ``Solution(**solution_arguments(ds))``.

    Parameters
    ----------
    ds : xarray.Dataset
        With the variables, coordinates and ``ssph_meta`` attribute :func:`to_xarray` writes.

    Returns
    -------
    dict
        ``x``, ``t``, ``mean``, ``std``, ``fields``, ``timings``, ``meta`` and the optional arrays.

    Raises
    ------
    SSPHError
        If the Dataset lacks ``mean``, ``std`` or its coordinates.
    """
    missing = [k for k in ("mean", "std", "time", "field", "x") if k not in ds.variables]
    if missing:
        raise SSPHError(f"the dataset is not an ssph solution: it has no {', '.join(missing)}")
    axes = [a for a in "xyz" if a in ds.coords]
    x = np.stack([np.asarray(ds[a].values, float) for a in axes], axis=1)
    arrays = {k: np.asarray(ds[k].values, float) for k in ("mean", "std", "coeffs", "mean_se", "std_se", "samples",
                                                           "positions") if k in ds.variables}
    meta = json.loads(ds.attrs.get("ssph_meta", "{}"))
    timings = json.loads(ds.attrs.get("ssph_timings", "{}"))
    fields = tuple(str(f) for f in np.asarray(ds["field"].values).tolist())
    return dict(x=x, t=np.asarray(ds["time"].values, float), fields=fields, timings=timings, meta=meta, **arrays)


def save_netcdf(sol, out_dir, name: str = NETCDF_NAME) -> Path:
    """Write ``out_dir/name`` (netCDF through xarray), atomically.

    Parameters
    ----------
    sol : Solution
        The run.
    out_dir : str or Path
        The folder; created if missing.
    name : str
        The file's name (default ``solution.nc``).

    Returns
    -------
    Path
        The file written.
    """
    ds = to_xarray(sol)
    engine = netcdf_engine()
    out = Path(out_dir)
    prepare_dir(out, "out_dir")
    return atomic_write_by_path(out / name, lambda tmp: ds.to_netcdf(tmp, mode="w", engine=engine))

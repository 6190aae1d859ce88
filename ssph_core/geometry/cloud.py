"""Particles read from a file: positions and volumes, and wall points with outward normals.

``particles.file`` names a point cloud (a scan, a CAD export, another code's
particles).  Two layouts are read:

* ``.npz`` (numpy): arrays ``x`` (N, d) and ``volume`` (N,), and optionally
  ``wall_x`` (B, d) and ``wall_normal`` (B, d);
* anything meshio reads (VTK, VTU, XDMF, …): its points, with point data
  ``volume``; points whose point data ``normal`` is non-zero are wall points
  (with that outward normal), the others particles.  meshio stores 3
  coordinates; the first d are used.

Wall points make a :class:`~.shapes.WallCloud`: ghosts are mirrored across the
tangent plane of the nearest wall point (:class:`~.shapes.PointCloudPiece`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError


@dataclass(frozen=True)
class Cloud:
    """A file's particles and its wall points (B = 0 without a wall)."""

    x: np.ndarray               # (N, d)
    volume: np.ndarray          # (N,)
    wall_x: np.ndarray          # (B, d)
    wall_normal: np.ndarray     # (B, d)


def read_cloud(path, dim: int, key: str = "particles.file") -> Cloud:
    """The particles (and wall points) of a point-cloud file.

    Parameters
    ----------
    path : str or Path
    dim : int
        The scene's dimension.
    key : str
        The scene key, for messages.

    Returns
    -------
    Cloud

    Raises
    ------
    SceneError
        For a missing or unreadable file, missing arrays, wrong shapes, non-finite or non-positive volumes.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{key} = {str(path)!r}: no such file")
    if path.suffix == ".npz":
        names = ("x", "volume", "wall_x", "wall_normal")
        try:
            with np.load(path) as data:
                raw = {k: data[k] for k in data.files if k in names}
        except Exception as exc:                         # a corrupt archive: numpy's own error types vary
            raise SceneError(f"{key} = {str(path)!r}: not a readable .npz file ({exc})") from None
        arrays = {}
        for k, v in raw.items():
            try:
                arrays[k] = np.asarray(v, float)
            except (TypeError, ValueError):
                raise SceneError(f"{key} = {str(path)!r}: the array {k!r} is not numeric ({v.dtype})") from None
        for name in ("x", "volume"):
            if name not in arrays:
                raise SceneError(f"{key} = {str(path)!r}: the array {name!r} is missing (it needs x (N, d) and "
                                 f"volume (N,); wall_x and wall_normal (B, d) are optional)")
        x, volume = arrays["x"], arrays["volume"]
        wall_x = arrays.get("wall_x", np.zeros((0, dim)))
        wall_n = arrays.get("wall_normal", np.zeros((0, dim)))
    else:
        try:
            import meshio
        except ImportError:
            raise SceneError(f"{key} = {str(path)!r}: reading this format needs meshio (pip install meshio), or "
                             f"give a .npz file") from None
        try:
            mesh = meshio.read(path)
        except Exception as exc:                         # meshio raises many types for a bad file
            raise SceneError(f"{key} = {str(path)!r}: meshio cannot read it ({exc})") from None
        if "volume" not in mesh.point_data:
            raise SceneError(f"{key} = {str(path)!r}: the point data 'volume' is missing")
        pts = np.asarray(mesh.points, float)[:, :dim]
        vol = np.asarray(mesh.point_data["volume"], float)
        if vol.shape not in ((pts.shape[0],), (pts.shape[0], 1)):
            raise SceneError(f"{key} = {str(path)!r}: the point data 'volume' has shape {vol.shape}, expected one "
                             f"number per point ({pts.shape[0]},)")
        vol = vol.reshape(-1)
        normal = np.asarray(mesh.point_data.get("normal", np.zeros((pts.shape[0], dim))), float)
        if normal.ndim != 2 or normal.shape[0] != pts.shape[0] or normal.shape[1] < dim:
            raise SceneError(f"{key} = {str(path)!r}: the point data 'normal' has shape {normal.shape}, expected a "
                             f"vector per point ({pts.shape[0]}, {dim} or 3)")
        normal = normal[:, :dim]
        wall = np.linalg.norm(normal, axis=1) > 0
        x, volume, wall_x, wall_n = pts[~wall], vol[~wall], pts[wall], normal[wall]
    if x.ndim != 2 or x.shape[1] != dim or x.shape[0] < 2:
        raise SceneError(f"{key} = {str(path)!r}: positions of shape {x.shape}, expected (N ≥ 2, {dim})")
    if volume.shape != (x.shape[0],) or not np.all(np.isfinite(volume)) or not np.all(volume > 0):
        raise SceneError(f"{key} = {str(path)!r}: volumes must be {x.shape[0]} finite numbers > 0")
    if not np.all(np.isfinite(x)):
        raise SceneError(f"{key} = {str(path)!r}: the positions are not all finite")
    if wall_x.shape != wall_n.shape or (wall_x.size and wall_x.shape[1] != dim):
        raise SceneError(f"{key} = {str(path)!r}: wall_x {wall_x.shape} and wall_normal {wall_n.shape} must both "
                         f"be (B, {dim})")
    if wall_x.size and not np.all(np.linalg.norm(wall_n, axis=1) > 0):
        raise SceneError(f"{key} = {str(path)!r}: every wall point needs a non-zero outward normal")
    return Cloud(x, volume, wall_x.reshape(-1, dim), wall_n.reshape(-1, dim))


def check_cloud(x: np.ndarray, lower, upper, periodic, geometry, path: str) -> None:
    """Refuse a point cloud's particles that coincide, lie outside the box on an axis with no wrap-around,
    or outside the domain's geometry (wall normals that point into the domain put most particles outside).

    Parameters
    ----------
    x : ndarray, shape (N, d)
        The particles (periodic axes wrapped).
    lower, upper : array_like, shape (d,)
        The box.
    periodic : array_like of bool, shape (d,)
    geometry : Geometry or None
        The domain's walls (shapes, or the file's wall points).
    path : str
        ``particles.file``, for messages.

    Raises
    ------
    SceneError
        Naming ``particles.file`` and the first offending particle.
    """
    from scipy.spatial import cKDTree
    lower, upper, periodic = np.asarray(lower, float), np.asarray(upper, float), np.asarray(periodic, bool)
    key = f"particles.file = {path!r}"
    scale = float(np.max(upper - lower))
    pairs = cKDTree(x).query_pairs(1e-12 * scale, output_type="ndarray")
    if len(pairs):
        i, j = pairs[0]
        raise SceneError(f"{key}: particles {i} and {j} are at the same place {x[i].round(9).tolist()} "
                         f"({len(pairs)} such pairs); remove the duplicates")
    outside = np.flatnonzero(np.any(~periodic & ((x < lower) | (x > upper)), axis=1))
    if outside.size:
        raise SceneError(f"{key}: particle {outside[0]} at {x[outside[0]].round(9).tolist()} lies outside the box "
                         f"domain.lower = {lower.tolist()} … domain.upper = {upper.tolist()} "
                         f"({outside.size} particles); widen the box")
    if geometry is not None:
        out = np.flatnonzero(geometry.distance(x) > 1e-9 * scale)        # outside, beyond round-off
        if out.size > x.shape[0] // 2:
            raise SceneError(f"{key}: {out.size} of {x.shape[0]} particles lie outside the domain's walls; if the "
                             f"walls are the file's, wall_normal must point out of the domain, not into it")
        if out.size:
            raise SceneError(f"{key}: particle {out[0]} at {x[out[0]].round(9).tolist()} lies outside the domain "
                             f"({out.size} particles): outside domain.shapes or the file's walls; remove them")

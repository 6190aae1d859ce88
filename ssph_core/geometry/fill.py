"""Particles that fill a domain: the lattice of the bounding box, clipped to the geometry.

A clipped lattice keeps every cell centre inside the domain (and one on the
boundary, to round-off: leaving it out would open a gap of two spacings
between the particles and their ghosts; it coincides with its own ghost, which
the kernels allow), each with its cell's volume: inside the domain the particles are the box's lattice (so
interior operators are the lattice's, to round-off), and the ghosts mirrored
across the true, curved boundary (:func:`ssph_core.particles.walls.piece_ghosts`)
complete the kernel support of the particles near it.
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from .shapes import Geometry


#: Cell centres within this fraction of the box's size of the boundary are on it, and kept.
ON_WALL = 1e-9


def _centres(n_per_axis, lower, upper) -> list[np.ndarray]:
    """The cell centres of each axis of the box's lattice."""
    return [lower[a] + (np.arange(int(n)) + 0.5) * (upper[a] - lower[a]) / int(n) for a, n in enumerate(n_per_axis)]


def _grid(axes) -> np.ndarray:
    """The tensor grid of per-axis coordinates, (M, d) in C order."""
    return np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)


def _face(axes, a: int, value: float) -> np.ndarray:
    """The points of a box face x[a] = value at the cell centres of the other axes."""
    return _grid([axes[b] if b != a else np.array([value]) for b in range(len(axes))])


def check_periodic(geometry: Geometry, n_per_axis, lower, upper, periodic) -> None:
    """Refuse shapes that do not wrap around a periodic axis: the domain must look the same on both faces.

    On each periodic axis a, the geometry's inside is compared on the box's two faces at the cell-centre
    lines of the other axes; it must agree (a shape crossing the seam is not wrapped), and no wall may lie
    on a face (a box shape's faces there would be walls across the wrap-around).

    Raises
    ------
    SceneError
        Naming ``domain.shapes`` and ``domain.periodic[a]``.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    tol = ON_WALL * float(np.max(upper - lower))
    axes = _centres(n_per_axis, lower, upper)
    for a, per in enumerate(periodic):
        if not per:
            continue
        face = _face(axes, a, lower[a])
        d_lo, d_hi = geometry.distance(face), geometry.distance(_face(axes, a, upper[a]))
        on_face = (np.abs(d_lo) <= tol) | (np.abs(d_hi) <= tol)
        if on_face.any():
            k = int(np.argmax(on_face))
            raise SceneError(f"domain.shapes: a wall lies on the periodic face x[{a}] = {lower[a]:g} or "
                             f"{upper[a]:g} (at {face[k].round(6).tolist()}), where neighbours wrap around "
                             f"(domain.periodic[{a}] = true); bound a periodic channel with half-spaces normal to "
                             f"the other axes (not a box), or make axis {a} non-periodic")
        differ = (d_lo < 0) != (d_hi < 0)
        if differ.any():
            k = int(np.argmax(differ))
            raise SceneError(f"domain.shapes: the shapes cross the periodic face x[{a}] = {lower[a]:g} ≡ "
                             f"{upper[a]:g} (inside on one side and not the other near {face[k].round(6).tolist()}); "
                             f"shapes are not wrapped around a periodic axis (domain.periodic[{a}] = true): keep "
                             f"them clear of its faces")


def clipped_lattice(geometry: Geometry, n_per_axis, lower, upper, periodic=None) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of the box lattice that lie inside ``geometry``, and their volumes.

    Parameters
    ----------
    geometry : Geometry
    n_per_axis : sequence of int
        Cells per axis of the bounding box.
    lower, upper : array_like, shape (d,)
        The bounding box.
    periodic : array_like of bool, optional
        Periodic axes (a shape may cross the box's faces only there).

    Returns
    -------
    x : ndarray, shape (N, d)
        In the lattice's C order.
    volume : ndarray, shape (N,)

    Raises
    ------
    SceneError
        When no cell centre lies inside (the shapes miss the box, or the lattice is too coarse), or the
        shapes reach past a face of the box on an axis that is not periodic (no particle, and no wall, would
        be there).
    """
    n_per_axis = [int(n) for n in n_per_axis]
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    spacing = (upper - lower) / np.asarray(n_per_axis, float)
    axes = _centres(n_per_axis, lower, upper)
    x = _grid(axes)
    periodic = np.zeros(len(n_per_axis), bool) if periodic is None else np.asarray(periodic, bool)
    for a in range(len(n_per_axis)):           # the box's faces, at the cell centres of the other axes
        if periodic[a]:
            continue
        face = np.concatenate([_face(axes, a, lower[a]), _face(axes, a, upper[a])])
        out = geometry.distance(face) < -ON_WALL * float(np.max(upper - lower))     # inside, beyond round-off
        if out.any():
            raise SceneError(f"domain.shapes: the shapes reach past the box's face at x[{a}] = "
                             f"{face[np.argmax(out), a]:g} (e.g. at {face[np.argmax(out)].round(6).tolist()}); make "
                             f"domain.lower … domain.upper hold them")
    # inside, or on the wall to round-off: leaving out a centre that lies on the wall would open a gap of two
    # spacings between the particles and their ghosts there (on the wall, a particle and its ghost coincide)
    inside = geometry.distance(x) < ON_WALL * float(np.max(upper - lower))
    if not inside.any():
        raise SceneError(f"domain.shapes: no particle of the {' × '.join(map(str, n_per_axis))} lattice of the box "
                         f"domain.lower = {lower.tolist()} … domain.upper = {upper.tolist()} lies inside the shapes; "
                         f"put the shapes in the box, or use more particles")
    return x[inside], np.full(int(inside.sum()), float(np.prod(spacing)))


def conforming_layer(geometry: Geometry, x: np.ndarray, volume: np.ndarray, spacing: float,
                     thin: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """A clipped lattice whose particles within one spacing of the wall are moved onto a layer half a spacing
    inside it (``particles.fill = "conforming"``).

    Each such particle moves along the boundary's normal (the distance's gradient, by central differences)
    to ``φ = −dx/2``; where two land closer than ``thin · dx`` (a convex wall crowds them) the later one is
    dropped.  The wall then lies midway between the layer and its mirror ghosts, as a box's walls lie
    between the lattice and its ghosts.  Every particle keeps its cell's volume.

    Parameters
    ----------
    geometry : Geometry
    x : ndarray, shape (N, d)
        The clipped lattice (:func:`clipped_lattice`).
    volume : ndarray, shape (N,)
    spacing : float
        dx.
    thin : float
        The closest two layer particles may be, in spacings.

    Returns
    -------
    x, volume : ndarrays
        The interior particles (in lattice order), then the layer.
    """
    from scipy.spatial import cKDTree
    phi = geometry.distance(x)
    near = phi > -spacing
    pts = x[near]
    eps = 1e-6 * spacing
    grad = np.stack([(geometry.distance(pts + eps * e) - geometry.distance(pts - eps * e)) / (2 * eps)
                     for e in np.eye(x.shape[1])], axis=1)
    norm = np.linalg.norm(grad, axis=1)
    grad = grad / np.where(norm > 0, norm, 1.0)[:, None]
    moved = pts - (phi[near] + 0.5 * spacing)[:, None] * grad
    moved = moved[geometry.distance(moved) < 0]
    # greedy thinning in lattice order: a point is dropped when an earlier kept one is closer than thin · dx
    close = cKDTree(moved).query_ball_point(moved, thin * spacing) if moved.size else []
    kept = np.zeros(moved.shape[0], bool)
    for k, near_k in enumerate(close):
        kept[k] = not any(kept[j] for j in near_k if j < k)
    layer = moved[kept]
    interior = x[~near]
    if interior.size and layer.size:               # a layer particle too close to an interior one: dropped
        gap = cKDTree(interior).query(layer)[0]
        layer = layer[gap >= thin * spacing]
    cell = float(volume[0]) if volume.size else spacing ** x.shape[1]
    return np.concatenate([interior, layer]), np.full(interior.shape[0] + layer.shape[0], cell)

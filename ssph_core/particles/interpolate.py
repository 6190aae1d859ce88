"""Values at scattered particles carried to other points: linear interpolation, periodic axes wrapped.

Moving particles (``particles.motion = "mean"``) end up at different places in
different runs: every Monte Carlo sample's particles move with that sample's own
velocity.  Statistics over samples need common points, so each sample is
interpolated onto the scene's lattice (:func:`onto`): in 1-D by
``numpy.interp`` (with its ``period`` on a periodic axis), in 2-D and 3-D by
scipy's ``LinearNDInterpolator`` on the Delaunay triangulation of the
particles, their periodic images added near the box faces; points outside the
particles' hull take the nearest particle's value.  Linear interpolation is
second order, like the SPH operators on smooth data.
"""
from __future__ import annotations

import numpy as np


def onto(x_from: np.ndarray, values: np.ndarray, x_to: np.ndarray, lower, upper, periodic) -> np.ndarray:
    """``values`` at particles ``x_from`` interpolated linearly to points ``x_to``.

    Parameters
    ----------
    x_from : ndarray, shape (N, d)
        Where the values are (inside the box; periodic axes wrapped).
    values : ndarray, shape (N,) or (N, K)
        The values (K columns interpolated together).
    x_to : ndarray, shape (M, d)
        Where they are wanted.
    lower, upper : array_like, shape (d,)
        The box.
    periodic : array_like of bool, shape (d,)
        Which axes wrap around.

    Returns
    -------
    ndarray, shape (M,) or (M, K)
    """
    x_from, x_to = np.asarray(x_from, float), np.asarray(x_to, float)
    values = np.asarray(values, float)
    lower, upper, periodic = np.asarray(lower, float), np.asarray(upper, float), np.asarray(periodic, bool)
    flat = values.ndim == 1
    vals = values[:, None] if flat else values.reshape(values.shape[0], -1)
    d = x_from.shape[1]
    if d == 1:
        order = np.argsort(x_from[:, 0], kind="stable")
        xs = x_from[order, 0]
        period = float(upper[0] - lower[0]) if periodic[0] else None
        out = np.stack([np.interp(x_to[:, 0], xs, vals[order, k], period=period) for k in range(vals.shape[1])],
                       axis=1)
    else:
        from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
        pts, rep = [x_from], [np.arange(x_from.shape[0])]
        length = upper - lower
        for a in range(d):                   # periodic images within 10 % of the box of each face
            if not periodic[a]:
                continue
            near_lo = np.flatnonzero(pts[0][:, a] - lower[a] < 0.1 * length[a])
            near_hi = np.flatnonzero(upper[a] - pts[0][:, a] < 0.1 * length[a])
            for idx, shift in ((near_lo, length[a]), (near_hi, -length[a])):
                image = x_from[idx].copy()
                image[:, a] += shift
                pts.append(image)
                rep.append(idx)
        pts, rep = np.concatenate(pts), np.concatenate(rep)
        linear = LinearNDInterpolator(pts, vals[rep])(x_to)
        missing = ~np.isfinite(linear).all(axis=1)
        if missing.any():
            linear[missing] = NearestNDInterpolator(pts, vals[rep])(x_to[missing])
        out = linear
    if flat:
        return out[:, 0]
    return out.reshape((x_to.shape[0],) + values.shape[1:])


def least_squares_at(x_from: np.ndarray, values: np.ndarray, x_to: np.ndarray, radius: float,
                     degree: int = 2) -> np.ndarray:
    """Values at points ``x_to`` from a weighted least-squares polynomial fit of the particles near each.

    A moving-least-squares reconstruction: around each point, the particles
    within ``radius`` (scipy's cKDTree) fit a polynomial of total degree
    ``degree`` in ``x − x_to`` with weights ``(1 − r/radius)^4 (1 + 4r/radius)``
    (Wendland C2); its constant term is the value.  Exact for polynomials of that
    degree, also one-sided, which is what a wall trace needs: the value of the
    discrete solution on a boundary from the real particles alone.

    Parameters
    ----------
    x_from : ndarray, shape (N, d)
    values : ndarray, shape (N,) or (N, K)
    x_to : ndarray, shape (M, d)
    radius : float
        Neighbourhood of each point.
    degree : int
        Total degree of the fitted polynomial (1 linear, 2 quadratic, 3 cubic, …).

    Returns
    -------
    ndarray, shape (M,) or (M, K)

    Raises
    ------
    ValueError
        When a point has fewer neighbours than the polynomial has coefficients.
    """
    import itertools
    from scipy.spatial import cKDTree
    x_from, x_to = np.asarray(x_from, float), np.asarray(x_to, float)
    values = np.asarray(values, float)
    flat = values.ndim == 1
    vals = values[:, None] if flat else values.reshape(values.shape[0], -1)
    d = x_from.shape[1]
    powers = [p for p in itertools.product(range(degree + 1), repeat=d) if sum(p) <= degree]
    out = np.empty((x_to.shape[0], vals.shape[1]))
    for m, near in enumerate(cKDTree(x_from).query_ball_point(x_to, radius)):
        near = np.asarray(near, int)
        if near.size < len(powers):
            raise ValueError(f"point {x_to[m].tolist()}: {near.size} particles within {radius:g}, a degree-{degree} "
                             f"fit needs {len(powers)}")
        rel = (x_from[near] - x_to[m]) / radius
        q = np.linalg.norm(rel, axis=1)
        w = np.sqrt((1 - q) ** 4 * (1 + 4 * q))
        basis = np.stack([np.prod(rel ** np.asarray(p), axis=1) for p in powers], axis=1)
        coef = np.linalg.lstsq(w[:, None] * basis, w[:, None] * vals[near], rcond=None)[0]
        out[m] = coef[powers.index((0,) * d)]
    return out[:, 0] if flat else out.reshape((x_to.shape[0],) + values.shape[1:])

"""Neighbour pairs within a cut-off radius (paper Alg. 1) with scipy's cKDTree.

Periodic axes use the tree's toroidal topology (``boxsize``), which is the
paper's wrap-around neighbour search (§4.2): no ghost copies are made.
Displacements are returned in the minimum-image convention.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Pairs:
    """All ordered neighbour pairs (i, j), i != j, with ``|x_i - x_j| < radius``.

    ``dx[k] = x_i - x_j`` (minimum image on periodic axes) and ``r[k] = |dx[k]|``.

    Parameters
    ----------
    i, j : ndarray of int, shape (n_pairs,)
        First and second particle of each pair; every unordered pair appears twice.
    dx : ndarray, shape (n_pairs, d)
        Displacements ``x_i - x_j``.
    r : ndarray, shape (n_pairs,)
        Distances ``|dx|``.
    """

    i: np.ndarray
    j: np.ndarray
    dx: np.ndarray
    r: np.ndarray


def neighbor_pairs(x: np.ndarray, radius: float, lower: np.ndarray, upper: np.ndarray,
                   periodic: np.ndarray) -> Pairs:
    """Find every ordered pair of particles closer than ``radius``.

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Particle positions inside the box ``[lower, upper)``.
    radius : float
        Cut-off (the kernel support, e.g. 2h for the cubic spline).
    lower, upper : ndarray, shape (d,)
        Box corners.
    periodic : ndarray of bool, shape (d,)
        Which axes wrap around.

    Returns
    -------
    Pairs
        Both orderings of every pair with ``r < radius``.
    """
    x = np.asarray(x, float)
    lower = np.asarray(lower, float)
    length = np.asarray(upper, float) - lower
    periodic = np.asarray(periodic, bool)
    shifted = x - lower
    if periodic.any():
        shifted = np.where(periodic, np.mod(shifted, length), shifted)
        box = np.where(periodic, length, 0.0)  # 0 = not periodic on that axis
        tree = cKDTree(shifted, boxsize=box)
    else:
        tree = cKDTree(shifted)
    ij = tree.query_pairs(radius, output_type="ndarray")
    i = np.concatenate([ij[:, 0], ij[:, 1]])
    j = np.concatenate([ij[:, 1], ij[:, 0]])
    dx = shifted[i] - shifted[j]
    if periodic.any():
        dx = np.where(periodic, dx - length * np.round(dx / np.where(length > 0, length, 1.0)), dx)
    r = np.sqrt(np.sum(dx * dx, axis=1))
    return Pairs(i, j, dx, r)

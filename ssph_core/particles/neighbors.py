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
    tree, shifted = box_tree(x, lower, upper, periodic)
    length = np.asarray(upper, float) - np.asarray(lower, float)
    periodic = np.asarray(periodic, bool)
    ij = tree.query_pairs(radius, output_type="ndarray")
    i = np.concatenate([ij[:, 0], ij[:, 1]])
    j = np.concatenate([ij[:, 1], ij[:, 0]])
    dx = shifted[i] - shifted[j]
    if periodic.any():
        dx = np.where(periodic, dx - length * np.round(dx / np.where(length > 0, length, 1.0)), dx)
    r = np.sqrt(np.sum(dx * dx, axis=1))
    return Pairs(i, j, dx, r)


def _offsets(x: np.ndarray, lower, upper, periodic) -> np.ndarray:
    """``x − lower``, the periodic axes wrapped into ``[0, upper − lower)``."""
    lower = np.asarray(lower, float)
    periodic = np.asarray(periodic, bool)
    shifted = np.asarray(x, float) - lower
    if periodic.any():
        shifted = np.where(periodic, np.mod(shifted, np.asarray(upper, float) - lower), shifted)
    return shifted


def wrap_into_box(x: np.ndarray, lower, upper, periodic) -> np.ndarray:
    """Positions (N, d) with their periodic coordinates wrapped into ``[lower, upper)`` (a new array).

    Parameters
    ----------
    x : ndarray, shape (N, d)
    lower, upper : array_like, shape (d,)
    periodic : array_like of bool, shape (d,)

    Returns
    -------
    ndarray, shape (N, d)
    """
    periodic = np.asarray(periodic, bool)
    x = np.array(x, float)
    if periodic.any():
        x = np.where(periodic, np.asarray(lower, float) + _offsets(x, lower, upper, periodic), x)
    return x


def box_tree(x: np.ndarray, lower, upper, periodic):
    """A cKDTree of positions relative to ``lower``, toroidal on the periodic axes, and those positions.

    Parameters
    ----------
    x : ndarray, shape (N, d)
    lower, upper : array_like, shape (d,)
    periodic : array_like of bool, shape (d,)

    Returns
    -------
    tree : scipy.spatial.cKDTree
    shifted : ndarray, shape (N, d)
        ``x − lower``, periodic axes wrapped into ``[0, upper − lower)``.
    """
    periodic = np.asarray(periodic, bool)
    shifted = _offsets(x, lower, upper, periodic)
    if periodic.any():
        length = np.asarray(upper, float) - np.asarray(lower, float)
        return cKDTree(shifted, boxsize=np.where(periodic, length, 0.0)), shifted   # 0 = not periodic there
    return cKDTree(shifted), shifted

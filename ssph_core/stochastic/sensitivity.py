"""Variance-based sensitivity from polynomial chaos coefficients (Sobol indices, Sudret 2008).

With an orthonormal basis the variance of ``u = Σ_α û_α Φ_α`` is
``Σ_{α≠0} û_α²`` (Eq. 20), and each term belongs to the germs its
multi-index ``α`` is non-zero in.  For a group ``G`` of germs (one input, or
a random field's KL germs together):

* first-order index ``S_G = Σ_{α≠0, supp α ⊆ G} û_α² / Var u`` — the share of
  the variance explained by ``G`` alone;
* total index ``T_G = Σ_{supp α ∩ G ≠ ∅} û_α² / Var u`` — every term ``G``
  takes part in, interactions included.

``S_G ≤ T_G``; the first-order indices of disjoint groups sum to at most 1
and the total ones to at least 1.  Where ``Var u = 0`` (a deterministic
point) the indices are undefined and returned as NaN.  The spatial summary
weighs each point by its variance: ``Σ_j V_G(j) / Σ_j V(j)``.
"""
from __future__ import annotations

import re
from typing import Sequence

import numpy as np

from .basis import PolynomialBasis

#: The two kinds of Sobol index.
KINDS = ("first", "total")
#: A KL germ's name: the field's name and the mode number, ``nu[3]``.
FIELD_GERM = re.compile(r"^(?P<field>.+)\[(?P<mode>\d+)\]$")


def germ_groups(germ_names: Sequence[str], fields: Sequence[str] = (), group_fields: bool = True) \
        -> dict[str, tuple[int, ...]]:
    """Which germ columns make up each input whose indices are reported.

    Parameters
    ----------
    germ_names : sequence of str
        The germs of the basis in column order (``c``, ``alpha``, ``nu[1]``, ...).
    fields : sequence of str
        The scene's random fields; a germ ``f[k]`` of a field ``f`` belongs to it.
    group_fields : bool
        One group per field (its KL germs together), else one per germ.

    Returns
    -------
    dict of str to tuple of int
        Group name (input, field or germ name) → its germ columns, in order of first appearance.
    """
    groups: dict[str, list[int]] = {}
    for col, name in enumerate(germ_names):
        match = FIELD_GERM.match(name)
        key = match.group("field") if group_fields and match and match.group("field") in fields else name
        groups.setdefault(key, []).append(col)
    return {k: tuple(v) for k, v in groups.items()}


def term_masks(indices: np.ndarray, columns: Sequence[int], kind: str) -> np.ndarray:
    """The basis terms counted in a group's index: (P,) booleans.

    Parameters
    ----------
    indices : ndarray of int, shape (P, p)
        Multi-indices of the basis (row 0 the zero index).
    columns : sequence of int
        The group's germ columns.
    kind : {"first", "total"}
        First-order: non-zero only in the group; total: non-zero in the group.

    Returns
    -------
    ndarray of bool, shape (P,)
    """
    indices = np.asarray(indices)
    inside = indices[:, list(columns)].any(axis=1)
    if kind == "total":
        return inside
    others = [d for d in range(indices.shape[1]) if d not in set(columns)]
    return inside & ~indices[:, others].any(axis=1) if others else inside


def partial_variances(coeffs: np.ndarray, indices: np.ndarray, groups: dict[str, tuple[int, ...]],
                      kind: str = "first") -> dict[str, np.ndarray]:
    """``V_G = Σ_{α in G's terms} û_α²`` for each group: shape ``coeffs.shape[:-1]``.

    Parameters
    ----------
    coeffs : ndarray, shape (..., P)
        PC coefficients, basis on the last axis.
    indices : ndarray of int, shape (P, p)
        Their multi-indices.
    groups : dict of str to tuple of int
        From :func:`germ_groups`.
    kind : {"first", "total"}
        Which terms a group owns (see :func:`term_masks`).

    Returns
    -------
    dict of str to ndarray
        The partial variance of each group.
    """
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: expected one of {', '.join(KINDS)}")
    squares = np.asarray(coeffs, float) ** 2
    return {name: squares @ term_masks(indices, cols, kind).astype(float) for name, cols in groups.items()}


def sobol_indices(coeffs: np.ndarray, indices: np.ndarray, groups: dict[str, tuple[int, ...]],
                  kind: str = "first") -> dict[str, np.ndarray]:
    """Sobol indices of each group at every point: ``V_G / Var u`` (NaN where ``Var u = 0``).

    Parameters
    ----------
    coeffs : ndarray, shape (..., P)
        PC coefficients.
    indices : ndarray of int, shape (P, p)
        Their multi-indices.
    groups : dict of str to tuple of int
        From :func:`germ_groups`.
    kind : {"first", "total"}
        The kind of index.

    Returns
    -------
    dict of str to ndarray, shape coeffs.shape[:-1]
    """
    total = PolynomialBasis.variance(np.asarray(coeffs, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return {name: np.where(total > 0, v / total, np.nan)
                for name, v in partial_variances(coeffs, indices, groups, kind).items()}


def spatial_summary(coeffs: np.ndarray, indices: np.ndarray, groups: dict[str, tuple[int, ...]],
                    kind: str = "first", axis: int = -2) -> dict[str, np.ndarray]:
    """Variance-weighted Sobol indices over the points: ``Σ_j V_G(j) / Σ_j V(j)``.

    Parameters
    ----------
    coeffs : ndarray, shape (..., N, F, P)
        PC coefficients with the points on ``axis`` (of the array without its basis axis).
    indices : ndarray of int, shape (P, p)
        Their multi-indices.
    groups : dict of str to tuple of int
        From :func:`germ_groups`.
    kind : {"first", "total"}
        The kind of index.
    axis : int
        The points' axis of ``coeffs.shape[:-1]`` (default −2: (..., N, F)).

    Returns
    -------
    dict of str to ndarray
        ``coeffs.shape[:-1]`` without ``axis`` (NaN where the total variance is 0 at every point).
    """
    total = np.sum(PolynomialBasis.variance(np.asarray(coeffs, float)), axis=axis)
    out = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        for name, v in partial_variances(coeffs, indices, groups, kind).items():
            out[name] = np.where(total > 0, np.sum(v, axis=axis) / total, np.nan)
    return out

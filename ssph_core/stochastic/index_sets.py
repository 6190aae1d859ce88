"""Multi-index sets beyond total degree: anisotropic, hyperbolic cross, adaptive enrichment.

A polynomial chaos basis is the product basis over a *downward-closed* set
Λ of multi-indices (α ∈ Λ and β ≤ α componentwise imply β ∈ Λ); every
Galerkin tensor of :class:`~.basis.PolynomialBasis` factorises over the
germs, so any such set works.  The sets here (each also capped per germ by
``stochastic.max_degree``):

* total degree ``Σ_d α_d ≤ q`` (Eq. 11; :func:`~.basis.multi_indices`);
* anisotropic total degree ``Σ_d w_d α_d ≤ q`` with weights ``w_d ≥ 1``
  (normalised so the smallest is 1: the most important germ keeps degree
  q, a germ of weight w gets at most ``q / w``);
* hyperbolic cross ``(Σ_d α_d^s)^(1/s) ≤ q`` with ``0 < s ≤ 1``
  (Blatman & Sudret 2011): full degree along each axis, few interactions;
* adaptive: starting from a small total-degree set, the solver adds the
  forward neighbours ``α + e_d`` of every index whose share of the variance
  (``Σ_j û_α(x_j)² / Σ_j Var u(x_j)``, the partial variances the Sobol
  indices are made of) is at least a tolerance, keeping the set downward
  closed (:func:`enrich`), and runs again until nothing is added; or, with
  ``stochastic.adaptive.method = "prune"``, one run of total degree q on a
  coarse pilot lattice and the terms holding at least the tolerance kept
  with their backward neighbours (:func:`prune`).

Rows are ordered as :func:`~.basis.multi_indices` orders them: by total
degree, then with earlier germs first; the first row is the zero index.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

#: Most rows an index set may have (a backstop; the solvers estimate memory first).
MAX_INDICES = 2_000_000


def canonical_order(indices: np.ndarray) -> np.ndarray:
    """Rows sorted by total degree, then with earlier germs' degrees first (zero index first)."""
    indices = np.asarray(indices, dtype=np.int64).reshape(len(indices), -1)
    if indices.shape[0] == 0:
        return indices
    keys = [-indices[:, d] for d in range(indices.shape[1] - 1, -1, -1)] + [indices.sum(axis=1)]
    return indices[np.lexsort(keys)]


def separable_set(n_germs: int, cost: Sequence[Callable[[int], float]], budget: float,
                  caps: Sequence[int] | None = None) -> np.ndarray:
    """All α with ``Σ_d cost_d(α_d) ≤ budget`` and ``α_d ≤ caps[d]``; each ``cost_d`` increasing, cost_d(0) = 0.

    The enumeration visits only admissible prefixes, so its work is about
    the set's size times the number of germs.

    Parameters
    ----------
    n_germs : int
        p.
    cost : sequence of callable
        ``cost[d](n)`` for n ≥ 0.
    budget : float
        The bound.
    caps : sequence of int, optional
        Degree caps.

    Returns
    -------
    ndarray of int64, shape (P, p)
        In :func:`canonical_order`.

    Raises
    ------
    ValueError
        If the set would exceed :data:`MAX_INDICES` rows.
    """
    caps = [10**9] * n_germs if caps is None else [int(c) for c in caps]
    tol = 1e-12 * max(1.0, abs(budget))
    rows: list[tuple] = []
    prefix = [0] * n_germs

    def rec(d: int, left: float) -> None:
        if d == n_germs:
            rows.append(tuple(prefix))
            if len(rows) > MAX_INDICES:
                raise ValueError(f"the index set has more than {MAX_INDICES:,} multi-indices")
            return
        n = 0
        while n <= caps[d]:
            c = cost[d](n)
            if c > left + tol:
                break
            prefix[d] = n
            rec(d + 1, left - c)
            n += 1
        prefix[d] = 0

    rec(0, float(budget))
    return canonical_order(np.array(rows, dtype=np.int64).reshape(len(rows), n_germs))


def anisotropic(n_germs: int, order: int, weights: Sequence[float], caps: Sequence[int] | None = None) -> np.ndarray:
    """Anisotropic total degree ``Σ_d w_d α_d ≤ order`` (weights normalised to a smallest of 1).

    Parameters
    ----------
    n_germs : int
        p.
    order : int
        q.
    weights : sequence of float
        Positive weight per germ.
    caps : sequence of int, optional
        Degree caps.

    Returns
    -------
    ndarray of int64, shape (P, p)
    """
    w = normalised_weights(weights)
    return separable_set(n_germs, [lambda n, wd=wd: wd * n for wd in w], float(order), caps)


def normalised_weights(weights: Sequence[float]) -> np.ndarray:
    """Weights divided by their smallest, so the most important germ has weight 1 (and degree q)."""
    w = np.asarray(weights, dtype=float)
    if w.size and not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError(f"weights must be positive and finite, got {w.tolist()}")
    return w / w.min() if w.size else w


def hyperbolic(n_germs: int, order: int, q_norm: float, caps: Sequence[int] | None = None) -> np.ndarray:
    """Hyperbolic cross ``(Σ_d α_d^s)^(1/s) ≤ order`` for ``0 < s = q_norm ≤ 1`` (s = 1: total degree).

    Parameters
    ----------
    n_germs : int
        p.
    order : int
        q.
    q_norm : float
        s in (0, 1].
    caps : sequence of int, optional
        Degree caps.

    Returns
    -------
    ndarray of int64, shape (P, p)
    """
    s = float(q_norm)
    if not 0 < s <= 1:
        raise ValueError(f"q_norm = {q_norm}: must be in (0, 1]")
    return separable_set(n_germs, [lambda n: float(n) ** s] * n_germs, float(order) ** s, caps)


def is_downward_closed(indices: np.ndarray) -> bool:
    """Whether every backward neighbour ``α − e_d`` (α_d ≥ 1) of every row is a row too."""
    indices = np.asarray(indices, dtype=np.int64)
    present = {tuple(r) for r in indices.tolist()}
    for row in indices.tolist():
        for d, n in enumerate(row):
            if n > 0:
                back = list(row)
                back[d] -= 1
                if tuple(back) not in present:
                    return False
    return (0,) * indices.shape[1] in present if indices.size else False


def variance_shares(coeffs: np.ndarray) -> np.ndarray:
    """Each term's share of the variance, variance-weighted over the points: (P,) (0 for the mean term).

    ``coeffs`` has the basis on its last axis and the points on the one
    before (``(..., N, P)``); the share of term α is the largest over the
    other axes (fields, snapshots) of ``Σ_j û_α(x_j)² / Σ_j Var u(x_j)``.
    """
    c2 = np.asarray(coeffs, float) ** 2
    total = c2[..., 1:].sum(axis=-1).sum(axis=-1)                    # (...,)
    per_term = c2.sum(axis=-2)                                       # (..., P)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(total[..., None] > 0, per_term / total[..., None], 0.0)
    out = share.reshape(-1, share.shape[-1]).max(axis=0)
    out[0] = 0.0
    return out


def prune(indices: np.ndarray, shares: np.ndarray, tolerance: float) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Keep the indices whose variance share is ≥ ``tolerance``, with the zero index and every backward
    neighbour of a kept index (so the set stays downward closed); drop the rest.

    The pruning form of the adaptive set (``stochastic.adaptive.method = "prune"``): ``shares`` come from a
    run of the whole set ``indices`` (total degree q on a coarse pilot lattice), and the kept set is what the
    scene's particles then run.  Unlike :func:`enrich` it can keep a degree-(q) term while dropping
    lower-degree ones that hold less.

    Parameters
    ----------
    indices : ndarray, shape (P, p)
        A downward-closed set.
    shares : ndarray, shape (P,)
        :func:`variance_shares` of a run on that set.
    tolerance : float
        The share a term needs to be kept.

    Returns
    -------
    kept : ndarray, shape (P', p)
        In :func:`canonical_order`.
    dropped : list of tuple
        The indices left out.
    """
    indices = np.asarray(indices, dtype=np.int64)
    p = indices.shape[1]
    present = {(0,) * p}
    stack = [tuple(r) for r, s in zip(indices.tolist(), shares) if s >= tolerance]
    while stack:                       # each kept index with all its backward neighbours
        row = stack.pop()
        if row in present:
            continue
        present.add(row)
        stack.extend(tuple(n - (k == d) for k, n in enumerate(row)) for d in range(p) if row[d] > 0)
    dropped = [tuple(r) for r in indices.tolist() if tuple(r) not in present]
    out = np.array(sorted(present), dtype=np.int64).reshape(len(present), p)
    return canonical_order(out), dropped


def enrich(indices: np.ndarray, shares: np.ndarray, tolerance: float, order: int,
           caps: Sequence[int] | None = None) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Add the forward neighbours of every index whose variance share is ≥ ``tolerance``.

    A neighbour ``α + e_d`` is added when its total degree is at most
    ``order``, its degrees within ``caps``, and all its
    backward neighbours are in the set (so the set stays downward closed).

    Parameters
    ----------
    indices : ndarray, shape (P, p)
        A downward-closed set.
    shares : ndarray, shape (P,)
        :func:`variance_shares` of a run on that set.
    tolerance : float
        The share that makes an index worth refining.
    order : int
        Largest total degree.
    caps : sequence of int, optional
        Degree caps.

    Returns
    -------
    new_indices : ndarray, shape (P', p)
        In :func:`canonical_order`.
    added : list of tuple
        The indices added.
    """
    indices = np.asarray(indices, dtype=np.int64)
    p = indices.shape[1]
    caps = [10**9] * p if caps is None else list(caps)
    present = {tuple(r) for r in indices.tolist()}
    important = [tuple(r) for r, s in zip(indices.tolist(), shares) if s >= tolerance]
    added: list[tuple[int, ...]] = []
    grown = True
    while grown:                 # a neighbour may wait for another important index's neighbour
        grown = False
        for row in important:
            for d in range(p):
                cand = tuple(n + (k == d) for k, n in enumerate(row))
                if cand in present or sum(cand) > order or any(n > c for n, c in zip(cand, caps)):
                    continue
                backs = [tuple(n - (k == e) for k, n in enumerate(cand)) for e in range(p) if cand[e] > 0]
                if all(b in present for b in backs):
                    present.add(cand)
                    added.append(cand)
                    grown = True
    out = np.array(sorted(present), dtype=np.int64).reshape(len(present), p)
    return canonical_order(out), added

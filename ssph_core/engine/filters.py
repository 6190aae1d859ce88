"""Filters on the chaos coefficients after each step: ``stochastic.filter`` (filtered stochastic Galerkin).

Through shocks the solution is discontinuous in the random inputs and the
Galerkin coefficients of high degree oscillate (Gibbs in random space); a
filter damps them after every integrator step, ``û_α ← σ_α û_α``
(Kusch, McClarren & Frank 2020, "Filtered stochastic Galerkin methods for
hyperbolic equations").  With ``|α|`` the total degree, q the basis' largest
total degree and Δt the step, per step:

* ``"exponential"``: ``σ_α = exp(−λ Δt (|α| / q)^(2s))`` (``strength`` λ,
  ``order`` s): a spectral filter that acts on the highest degrees and,
  for a fixed λ, less and less on any fixed degree as q grows;
* ``"l2"``: ``σ_α = 1 / (1 + λ Δt (|α| (|α| + 1))²)``, the L2 filter of
  Kusch et al. (a penalised projection, here per unit time so a result does
  not depend on how the time is cut into steps).

The mean (α = 0) is never filtered: each filter keeps ``E[u]``'s
conservation.  Monte Carlo and collocation have no coefficients to filter:
the filter is an S-SPH option, and they run the unfiltered discretisation
(what an S-SPH run with a filter approaches as λ → 0).
"""
from __future__ import annotations

import numpy as np

#: ``stochastic.filter.kind`` values.
KINDS = ("none", "exponential", "l2")


def factors(kind: str, strength: float, order: int, indices: np.ndarray, dt: float) -> np.ndarray | None:
    """σ_α per basis function for one step of ``dt`` (None for ``"none"`` or zero strength).

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    strength : float
        λ ≥ 0, per unit time.
    order : int
        s of the exponential filter.
    indices : ndarray, shape (P, p)
        The basis' multi-indices.
    dt : float
        The step the filter follows.

    Returns
    -------
    ndarray, shape (P,) or None
    """
    if kind == "none" or strength == 0:
        return None
    degree = np.asarray(indices).sum(axis=1).astype(float)
    q = max(float(degree.max()), 1.0)
    if kind == "exponential":
        out = np.exp(-strength * dt * (degree / q) ** (2 * order))
    elif kind == "l2":
        out = 1.0 / (1.0 + strength * dt * (degree * (degree + 1.0)) ** 2)
    else:
        raise ValueError(f"unknown filter kind {kind!r}")
    out[degree == 0] = 1.0
    return out


def filtered(step, sigma: np.ndarray, coefficients=None):
    """The integrator ``step`` followed by ``û ← σ û`` (the last axis of the state, or of its
    ``coefficients`` view, is the basis).

    Parameters
    ----------
    step : callable
        ``step(rhs, t, u, dt) -> u_new``.
    sigma : ndarray, shape (P,)
        From :func:`factors`.
    coefficients : callable, optional
        ``coefficients(state)``: the view of the state that holds PC coefficients (the fields of a
        moving state, whose positions and volumes follow them, :func:`~.motion.fields_of`); default all.

    Returns
    -------
    callable
        The filtered step, same signature.
    """
    def filtered_step(rhs, t, u, dt):
        out = step(rhs, t, u, dt)
        view = out if coefficients is None else coefficients(out)
        view *= sigma
        return out
    return filtered_step

"""Karhunen–Loève expansion of Gaussian random fields (paper Eq. 29–30).

The integral eigenproblem ``∫ C(x, x') ψ(x') dx' = λ ψ(x)`` (Eq. 30) is solved
by the Nyström method on the particles, with the particle volumes as
quadrature weights: ``W^½ K W^½ v = λ v``, ``ψ = W^-½ v``.  The field is then
``κ(x, ξ) = κ̄(x) + Σ_k √λ_k ψ_k(x) ξ_k`` with ξ_k independent standard normals
(Eq. 29).  The captured fraction ``Σ_{k≤M} λ_k / Σ_k λ_k`` is reported; the
total is the exact trace ``Σ_i C(x_i, x_i) V_i``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse.linalg

from .errors import SceneError

COVARIANCES = {
    "squared_exponential": lambda d, ell: np.exp(-(d / ell) ** 2),
    "exponential": lambda d, ell: np.exp(-d / ell),
}
"""Correlation functions of the distance d and length ℓ; the covariance is σ² times one.

``squared_exponential`` is the paper's Eq. 34, ``σ² exp(−|x−x'|²/ℓ²)``."""

DENSE_LIMIT = 4000  # particles up to which the full dense eigenproblem is solved


@dataclass
class KLExpansion:
    """A truncated KL expansion on the particles.

    ``modes[:, k] = √λ_k ψ_k(x_i)`` so that ``κ(x_i, ξ) = mean[i] + modes[i] @ ξ``.
    """

    eigenvalues: np.ndarray   # (M,)
    modes: np.ndarray         # (N, M), already scaled by sqrt(eigenvalue)
    captured: float           # fraction of the total variance kept
    total_variance: float     # ∫ Var κ dx
    x: np.ndarray = None      # (N, d) Nyström nodes
    weights: np.ndarray = None
    variance: float = 0.0
    length: float = 1.0
    covariance: str = "squared_exponential"

    def modes_at(self, points: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """``√λ_k ψ_k`` at arbitrary points by Nyström interpolation, shape (n_points, M).

        ``ψ_k(x) = λ_k⁻¹ Σ_j C(x, x_j) V_j ψ_k(x_j)``, which reproduces the
        modes exactly at the particles.
        """
        points = np.asarray(points, float).reshape(-1, self.x.shape[1])
        coef = self.weights[:, None] * self.modes / self.eigenvalues[None, :]
        out = np.empty((points.shape[0], self.modes.shape[1]))
        corr = COVARIANCES[self.covariance]
        for start in range(0, points.shape[0], chunk):
            p = points[start:start + chunk]
            d = np.sqrt(((p[:, None, :] - self.x[None, :, :]) ** 2).sum(-1))
            out[start:start + chunk] = (self.variance * corr(d, self.length)) @ coef
        return out


def karhunen_loeve(x: np.ndarray, volume: np.ndarray, variance: float, length: float,
                   covariance: str = "squared_exponential", modes: int | None = None,
                   energy: float | None = None, key: str = "field") -> KLExpansion:
    """Nyström KL expansion of a stationary Gaussian field on the particles.

    Parameters
    ----------
    x : (N, d) positions;  volume : (N,) quadrature weights.
    variance, length : σ² and ℓ of the covariance.
    covariance : name in :data:`COVARIANCES`.
    modes : keep this many modes; or
    energy : keep the fewest modes whose eigenvalues sum to this fraction.
    """
    if covariance not in COVARIANCES:
        raise SceneError(f"{key}.covariance = {covariance!r}; allowed: {', '.join(COVARIANCES)}")
    if (modes is None) == (energy is None):
        raise SceneError(f"{key}: give exactly one of 'modes' (a count) or 'energy' (a fraction in (0, 1])")
    n = x.shape[0]
    if modes is not None and not 1 <= modes <= n:
        raise SceneError(f"{key}.modes = {modes}: must be between 1 and the particle count {n}")
    if energy is not None and not 0 < energy <= 1:
        raise SceneError(f"{key}.energy = {energy}: must be in (0, 1]")
    sw = np.sqrt(volume)
    total = float(variance * volume.sum())
    dist = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)) if n <= DENSE_LIMIT else None
    if dist is not None:
        kmat = variance * COVARIANCES[covariance](dist, length) * sw[:, None] * sw[None, :]
        lam, vec = scipy.linalg.eigh(kmat)
        lam, vec = lam[::-1], vec[:, ::-1]
    else:
        raise SceneError(f"{key}: KL on {n} particles needs the sparse eigensolver, "
                         f"which is not available yet; use at most {DENSE_LIMIT} particles")
    lam = np.clip(lam, 0.0, None)
    if energy is not None:
        frac = np.cumsum(lam) / total
        modes = int(min(np.searchsorted(frac, energy - 1e-12) + 1, n))
    lam, vec = lam[:modes], vec[:, :modes]
    psi = vec / sw[:, None]
    if np.any(lam <= 0):
        raise SceneError(f"{key}: only {int(np.sum(lam > 0))} modes have a positive eigenvalue; "
                         f"ask for fewer modes")
    return KLExpansion(lam, psi * np.sqrt(lam)[None, :], float(lam.sum() / total), total,
                       x=np.asarray(x, float), weights=np.asarray(volume, float), variance=float(variance),
                       length=float(length), covariance=covariance)

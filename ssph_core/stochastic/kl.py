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

from ..errors import SceneError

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

    Parameters
    ----------
    eigenvalues : ndarray, shape (M,)
        λ_k, decreasing.
    modes : ndarray, shape (N, M)
        The modes, already scaled by ``sqrt(eigenvalue)``.
    captured : float
        Fraction of the total variance kept.
    total_variance : float
        ``∫ Var κ dx``.
    x : ndarray, shape (N, d), optional
        Nyström nodes (the particles).
    weights : ndarray, shape (N,), optional
        Their quadrature weights.
    variance, length : float, optional
        σ² and ℓ of the covariance.
    covariance : str, optional
        A name in :data:`COVARIANCES`, or ``"fourier"``.
    series : list, optional
        The Fourier terms ``(k, "sin" | "cos", weight)`` of a ``covariance = "fourier"`` field.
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
    series: list | None = None    # the Fourier terms (k, "sin"|"cos", weight) of a covariance = "fourier" field

    def modes_at(self, points: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """``√λ_k ψ_k`` at arbitrary points by Nyström interpolation, shape (n_points, M).

        ``ψ_k(x) = λ_k⁻¹ Σ_j C(x, x_j) V_j ψ_k(x_j)``, which reproduces the
        modes exactly at the particles.

        Parameters
        ----------
        points : array_like, shape (n_points, d)
            Where to evaluate.
        chunk : int, optional
            Points per block (bounds the memory of the distance matrix).

        Returns
        -------
        ndarray, shape (n_points, M)
            The scaled modes (exact Fourier terms for a ``"fourier"`` field).
        """
        points = np.asarray(points, float).reshape(-1, self.x.shape[1])
        if self.series is not None:
            weight = np.array([w for _, _, w in self.series])
            return _fourier_functions(points, self.series) * np.sqrt(weight * self.variance)[None, :]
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
                   energy: float | None = None, key: str = "field", lattice: tuple | None = None) -> KLExpansion:
    """Nyström KL expansion of a stationary Gaussian field on the particles.

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Particle positions, the Nyström nodes.
    volume : ndarray, shape (N,)
        Particle volumes, used as quadrature weights.
    variance, length : float
        σ² and ℓ of the covariance.
    covariance : str, optional
        A name in :data:`COVARIANCES`.
    modes : int, optional
        Keep this many modes (or give ``energy``).
    energy : float, optional
        Keep the fewest modes whose eigenvalues sum to this fraction.
    key : str, optional
        Scene key of the field, for messages.
    lattice : tuple of int, optional
        Particles per axis when ``x`` is a full tensor lattice (``sph.lattice``
        order) with equal volumes.  The squared-exponential kernel is then a
        Kronecker product of 1-D kernels, so the eigenpairs are products of 1-D
        Nyström eigenpairs: exact, and the only way above DENSE_LIMIT particles.

    Returns
    -------
    KLExpansion
        The truncated expansion.

    Raises
    ------
    SceneError
        If the covariance is unknown, not exactly one of ``modes`` / ``energy`` is given or it is out
        of range, no solver fits the particle count, or a kept eigenvalue is not positive.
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
    separable = (lattice is not None and covariance == "squared_exponential" and x.shape[1] > 1
                 and np.allclose(volume, volume[0]))
    if n <= DENSE_LIMIT and not (separable and n > 400):
        dist = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
        kmat = variance * COVARIANCES[covariance](dist, length) * sw[:, None] * sw[None, :]
        lam, vec = scipy.linalg.eigh(kmat)
        lam, vec = lam[::-1], vec[:, ::-1]
    elif separable:
        lam, vec = _kronecker_eigenpairs(x, volume, variance, length, lattice, modes, energy, total)
    else:
        raise SceneError(f"{key}: KL on {n} particles with the {covariance!r} covariance needs a sparse "
                         f"eigensolver, which is not available yet; use at most {DENSE_LIMIT} particles or "
                         f"the squared_exponential covariance (separable on the particle lattice)")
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


def _kronecker_eigenpairs(x, volume, variance, length, lattice, modes, energy, total, max_candidates=200_000):
    """Leading eigenpairs of a separable kernel on a tensor lattice, as products of 1-D ones."""
    import itertools
    axes = []
    for a, n_a in enumerate(lattice):
        stride = int(np.prod(lattice[a + 1:]))
        coords = x[::stride, a][:n_a]                      # the axis' coordinates in lattice order
        w = np.full(n_a, float(np.ptp(coords)) / (n_a - 1) if n_a > 1 else 1.0)
        k = np.exp(-((coords[:, None] - coords[None, :]) / length) ** 2) * np.sqrt(w[:, None] * w[None, :])
        lam_a, vec_a = scipy.linalg.eigh(k)
        axes.append((lam_a[::-1].clip(0), vec_a[:, ::-1] / np.sqrt(w)[:, None]))
    keep = [len(l) for l, _ in axes]
    while int(np.prod(keep, dtype=float)) > max_candidates:
        keep = [max(1, k // 2) if k == max(keep) else k for k in keep]
    cands = []
    for idx in itertools.product(*[range(k) for k in keep]):
        cands.append((variance * float(np.prod([axes[a][0][i] for a, i in enumerate(idx)])), idx))
    cands.sort(key=lambda c: -c[0])
    if energy is not None:
        frac = np.cumsum([c[0] for c in cands]) / total
        modes = int(min(np.searchsorted(frac, energy - 1e-12) + 1, len(cands)))
    lam = np.array([c[0] for c in cands[:modes]])
    vecs = []
    for _, idx in cands[:modes]:
        v = axes[0][1][:, idx[0]]
        for a in range(1, len(axes)):
            v = np.kron(v, axes[a][1][:, idx[a]])
        vecs.append(v * np.sqrt(volume))                    # back to the symmetric (W^½) form
    return lam, np.stack(vecs, axis=1)


def fourier_terms(dim: int, wavenumbers: int) -> list[tuple]:
    """The independent terms ``(k, "sin" | "cos", weight)`` of a random Fourier series (paper Eq. 44).

    Eq. 44 sums ``a_k sin(2π k·x) + b_k cos(2π k·x)`` over every integer wave
    vector with ``|k_a| ≤ wavenumbers``, k and −k both; since
    ``sin(−θ) = −sin θ`` and ``cos(−θ) = cos θ``, the pair contributes
    ``(a_k − a_−k) sin + (b_k + b_−k) cos`` with coefficients ~ N(0, 2σ²).
    So one term per ±k pair (k in the half-space whose first non-zero
    component is positive) with variance weight 2, and the constant
    ``b_0`` with weight 1, give the same field in law with half the germs
    (81 instead of 162 in 2-D at wavenumbers = 4; ``a_0`` multiplies
    ``sin 0``).  Order: by |k|², then k, sine before cosine — a truncation
    keeps the longest waves.

    Parameters
    ----------
    dim : int
        Spatial dimension.
    wavenumbers : int
        Largest ``|k_a|``.

    Returns
    -------
    list of (tuple of int, str, float)
        ``(k, "sin" | "cos", weight)``, ``(2·wavenumbers + 1)^dim`` terms.
    """
    import itertools
    ks = [k for k in itertools.product(range(-wavenumbers, wavenumbers + 1), repeat=dim)
          if next((c for c in k if c != 0), 1) > 0]
    ks.sort(key=lambda k: (sum(c * c for c in k), k))
    out = []
    for k in ks:
        if any(k):
            out += [(k, "sin", 2.0), (k, "cos", 2.0)]
        else:
            out.append((k, "cos", 1.0))
    return out


def fourier_field(x: np.ndarray, volume: np.ndarray, variance: float, wavenumbers: int,
                  modes: int | None = None, energy: float | None = None, key: str = "field") -> KLExpansion:
    """A random Fourier series ``Σ_k a_k sin(2π k·x) + b_k cos(2π k·x)``, a_k, b_k ~ N(0, σ²) (Eq. 44).

    Returned in the KL form ``mean + modes @ ξ`` with ξ standard normal (one
    germ per independent term of :func:`fourier_terms`), so the engine treats
    it like any other random field.  Every wave carries the same variance (the
    covariance spectrum is flat, DESIGN.md §5): a truncation to M terms keeps
    the first M, and ``captured`` is the fraction of ``∫ Var w dx`` they hold.

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Positions of the particles.
    volume : ndarray, shape (N,)
        Particle volumes (for ``captured``).
    variance : float
        σ², the variance of each coefficient.
    wavenumbers : int
        Largest ``|k_a|`` of the series.
    modes : int, optional
        Keep the first ``modes`` terms (or give ``energy``).
    energy : float, optional
        Keep the fewest first terms holding this fraction of the variance.
    key : str, optional
        Scene key, for messages.

    Returns
    -------
    KLExpansion
        With ``covariance = "fourier"`` and the kept terms in ``series``.

    Raises
    ------
    SceneError
        If not exactly one of ``modes`` / ``energy`` is given, or ``modes`` exceeds the terms.
    """
    terms = fourier_terms(x.shape[1], int(wavenumbers))
    if (modes is None) == (energy is None):
        raise SceneError(f"{key}: give exactly one of 'modes' (a count) or 'energy' (a fraction in (0, 1])")
    weight = np.array([w for _, _, w in terms])
    funcs = _fourier_functions(x, terms) * np.sqrt(weight * variance)[None, :]
    power = (funcs ** 2).T @ volume                          # ∫ variance of each term
    total = float(power.sum())
    if energy is not None:
        modes = int(min(np.searchsorted(np.cumsum(power) / total, energy - 1e-12) + 1, len(terms)))
    if not 1 <= modes <= len(terms):
        raise SceneError(f"{key}.modes = {modes}: a Fourier series with wavenumbers = {wavenumbers} in "
                         f"{x.shape[1]}-D has {len(terms)} independent terms")
    return KLExpansion(power[:modes].copy(), funcs[:, :modes], float(power[:modes].sum() / total), total,
                       x=np.asarray(x, float), weights=np.asarray(volume, float), variance=float(variance),
                       length=0.0, covariance="fourier", series=terms[:modes])


def _fourier_functions(x: np.ndarray, terms) -> np.ndarray:
    """``sin`` / ``cos(2π k·x)`` of each term at the points x, shape (N, len(terms))."""
    out = np.empty((x.shape[0], len(terms)))
    for m, (k, kind, _) in enumerate(terms):
        phase = 2 * np.pi * (x @ np.asarray(k, float))
        out[:, m] = np.sin(phase) if kind == "sin" else np.cos(phase)
    return out

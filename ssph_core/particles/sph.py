"""Discrete SPH derivative operators for fixed particles, as sparse matrices.

For Eulerian (fixed) particles every SPH derivative is a linear map that is
the same at every step, so it is built once as a CSR matrix and applied to all
expansion coefficients (or all Monte Carlo samples) in one sparse-times-dense
product.

* :func:`laplacian_brookshaw` — the direct SPH Laplacian (Brookshaw 1985)
  ``Δu_i ≈ 2 Σ_j V_j (u_i − u_j) (x_ij · ∇_i W_ij) / |x_ij|²``; a compact
  stencil that damps the grid-scale (odd–even) mode.
* :func:`laplacian_gradient_twice` — the paper's second derivative, the
  (corrected) gradient applied twice (App. B): wider stencil, blind to the
  odd–even mode.
* :func:`gradient` — the symmetric SPH gradient (paper Eq. 14, 47, Alg. 2)
  ``∇u_i ≈ Σ_j (u_j − u_i) ∇_i W_ij V_j``, which maps constants to zero, and
  with ``correction=True`` the corrected gradient of Eq. 27–28,
  ``∇u_i ≈ B_i Σ_j (u_j − u_i) ∇_i W_ij V_j``,
  ``B_i = (Σ_j V_j ∇_i W_ij ⊗ (x_j − x_i))⁻¹``, which also differentiates
  linear fields exactly.

(The paper writes Eq. 47 as ``(u_i − u_j) ∇W_ij`` with ``∇W_ij`` the derivative
with respect to ``x_j`` as in Alg. 2; both read the same.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import SceneError
from .kernels import Kernel
from .neighbors import Pairs, neighbor_pairs


@dataclass
class ParticleSet:
    """Fixed particles: positions, volumes V_j = m_j / rho_j, smoothing length.

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Positions.
    volume : ndarray, shape (N,)
        Volumes V_j.
    h : float
        Smoothing length.
    lower, upper : ndarray, shape (d,)
        Corners of the domain box.
    periodic : ndarray of bool, shape (d,)
        Which axes wrap around.
    h_local : ndarray, shape (N,), optional
        Per-particle smoothing lengths (``particles.h = "adaptive"`` with moving
        particles); a pair then uses ``h_ij = (h_i + h_j)/2`` (:func:`pair_h`) and ``h``
        is their largest.  None: every particle has ``h``.
    """

    x: np.ndarray           # (N, d)
    volume: np.ndarray      # (N,)
    h: float
    lower: np.ndarray
    upper: np.ndarray
    periodic: np.ndarray
    h_local: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of particles N."""
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.x.shape[1]


def lattice(n_per_axis, lower, upper, periodic, h_factor: float) -> ParticleSet:
    """Regular particles at cell centres, ``h = h_factor * dx`` (dx of axis 0).

    Parameters
    ----------
    n_per_axis : sequence of int, length d
        Cells per axis.
    lower, upper : array_like, shape (d,)
        Box corners.
    periodic : array_like of bool, shape (d,)
        Which axes wrap around.
    h_factor : float
        Smoothing length in units of the spacing of axis 0.

    Returns
    -------
    ParticleSet
        ``prod(n_per_axis)`` particles in C (``indexing="ij"``) order, all of volume ``prod(dx)``.

    Raises
    ------
    SceneError
        When a spacing is not a positive, normal, finite number.
    """
    n_per_axis = [int(n) for n in n_per_axis]
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    spacing = (upper - lower) / np.asarray(n_per_axis, float)
    for a, dx in enumerate(spacing):
        if not np.finfo(float).tiny <= dx <= np.finfo(float).max:
            raise SceneError(f"domain: the particle spacing along axis {a} is {dx:.3g} ((upper − lower) / n with "
                             f"lower = {lower[a]:g}, upper = {upper[a]:g}, n = {n_per_axis[a]}); it must be a positive "
                             f"normal number: rescale the domain or change particles.n")
    axes = [lower[a] + (np.arange(n) + 0.5) * spacing[a] for a, n in enumerate(n_per_axis)]
    mesh = np.meshgrid(*axes, indexing="ij")
    x = np.stack([m.ravel() for m in mesh], axis=1)
    volume = np.full(x.shape[0], float(np.prod(spacing)))
    return ParticleSet(x, volume, float(h_factor * spacing[0]), lower, upper,
                       np.asarray(periodic, bool))


def pairs_for(particles: ParticleSet, kernel: Kernel) -> Pairs:
    """Neighbour pairs inside the kernel support.

    Parameters
    ----------
    particles : ParticleSet
        The particles.
    kernel : Kernel
        Its support sets the cut-off ``kernel.support * particles.h``.

    Returns
    -------
    Pairs
        From :func:`ssph_core.particles.neighbors.neighbor_pairs`.
    """
    pairs = neighbor_pairs(particles.x, kernel.support * particles.h,
                           particles.lower, particles.upper, particles.periodic)
    if particles.h_local is None:
        return pairs
    return _subset(pairs, pairs.r < kernel.support * pair_h(particles, pairs))


def _subset(pairs: Pairs, keep: np.ndarray) -> Pairs:
    """The pairs where ``keep`` is true."""
    return Pairs(pairs.i[keep], pairs.j[keep], pairs.dx[keep], pairs.r[keep])


def pair_h(particles: ParticleSet, pairs: Pairs):
    """The smoothing length of each pair: ``h``, or ``(h_i + h_j)/2`` with per-particle lengths.

    Parameters
    ----------
    particles : ParticleSet
    pairs : Pairs

    Returns
    -------
    float or ndarray, shape (n_pairs,)
    """
    if particles.h_local is None:
        return particles.h
    return 0.5 * (particles.h_local[pairs.i] + particles.h_local[pairs.j])


def kernel_gradients(particles: ParticleSet, kernel: Kernel, pairs: Pairs) -> np.ndarray:
    """``∇_i W(x_i − x_j)`` for every pair, shape (n_pairs, d).

    Parameters
    ----------
    particles : ParticleSet
        Supplies h and d.
    kernel : Kernel
        The kernel W.
    pairs : Pairs
        The pairs, e.g. from :func:`pairs_for`.

    Returns
    -------
    ndarray, shape (n_pairs, d)
        The kernel gradient with respect to ``x_i``.
    """
    dwdr = kernel.dW(pairs.r, pair_h(particles, pairs), particles.dim)
    return (dwdr / np.where(pairs.r > 0, pairs.r, 1.0))[:, None] * pairs.dx


def correction_matrices(particles: ParticleSet, pairs: Pairs, gradw: np.ndarray,
                        n_rows: int | None = None) -> np.ndarray:
    """The gradient-correction matrices B_i of Eq. 28, shape (n_rows, d, d).

    ``M_i[a, b] = Σ_j V_j ∂_a W_ij (x_j − x_i)_b`` and ``B_i = M_i⁻¹``; a
    particle whose neighbours do not span the space (singular M_i) is refused.
    ``n_rows``: only the first n_rows particles (the real ones, when ghost
    particles follow them) get a matrix.

    Parameters
    ----------
    particles : ParticleSet
        Positions and volumes.
    pairs : Pairs
        Neighbour pairs (rows ``pairs.i < n_rows``).
    gradw : ndarray, shape (n_pairs, d)
        ``∇_i W_ij`` from :func:`kernel_gradients`.
    n_rows : int, optional
        How many particles get a matrix (default all N).

    Returns
    -------
    ndarray, shape (n_rows, d, d)
        The matrices ``B_i``.

    Raises
    ------
    SceneError
        If some ``M_i`` is singular (too few neighbours).
    """
    d = particles.dim
    n = particles.n if n_rows is None else n_rows
    vj = particles.volume[pairs.j]
    xji = -pairs.dx  # x_j - x_i
    m = np.zeros((n, d, d))
    for a in range(d):
        for b in range(d):
            m[:, a, b] = np.bincount(pairs.i, vj * gradw[:, a] * xji[:, b], minlength=n)
    det = np.linalg.det(m)
    scale = np.abs(np.einsum("nii->n", m)) ** d + 1e-300
    bad = np.abs(det) < 1e-10 * scale
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise too_few_neighbours(k, particles.x[k])
    return np.linalg.inv(m)


def too_few_neighbours(k: int, x: np.ndarray) -> SceneError:
    """The error for particle ``k`` at ``x`` whose correction matrix (Eq. 28) is singular."""
    return SceneError(f"gradient correction: particle {k} at {np.asarray(x).tolist()} has too few neighbours for "
                      f"the correction matrix (Eq. 28) to be invertible; increase particles.h_factor or set "
                      f"particles.correction = false")


def rows_of(pairs: Pairs, n_rows: int | None) -> Pairs:
    """The pairs whose first particle is among the first ``n_rows`` (all if None).

    Parameters
    ----------
    pairs : Pairs
        Neighbour pairs.
    n_rows : int or None
        Keep pairs with ``i < n_rows``; None keeps all.

    Returns
    -------
    Pairs
        The kept pairs (``pairs`` itself when ``n_rows`` is None).
    """
    if n_rows is None:
        return pairs
    keep = pairs.i < n_rows
    if keep.all():               # already the rows' pairs (e.g. OperatorCache.pairs): no copies
        return pairs
    return _subset(pairs, keep)


def gradient(particles: ParticleSet, kernel: Kernel, correction: bool = True,
             pairs: Pairs | None = None, n_rows: int | None = None) -> list[sp.csr_matrix]:
    """The SPH gradient as one CSR matrix per axis (Eq. 47, or Eq. 27–28 corrected).

    Parameters
    ----------
    particles : ParticleSet
        All particles (real ones first, then any ghosts).
    kernel : Kernel
        The smoothing kernel.
    correction : bool, optional
        Apply the correction ``B_i`` of Eq. 27–28 (default True).
    pairs : Pairs, optional
        Precomputed neighbour pairs (default: :func:`pairs_for`).
    n_rows : int, optional
        Rows to build (default N): the first particles — the real ones, when ghost
        particles are appended after them (:mod:`ssph_core.particles.walls`).

    Returns
    -------
    list of scipy.sparse.csr_matrix, shape (n_rows, N) each
        ``G_a`` per axis a, with ``(∂u/∂x_a)_i ≈ (G_a u)_i``.

    Raises
    ------
    SceneError
        With ``correction``, if a correction matrix is singular (:func:`correction_matrices`).
    """
    if pairs is None:
        pairs = pairs_for(particles, kernel)
    pairs = rows_of(pairs, n_rows)
    n, d = particles.n, particles.dim
    rows = n if n_rows is None else n_rows
    gradw = kernel_gradients(particles, kernel, pairs)
    weights = particles.volume[pairs.j][:, None] * gradw          # V_j ∇_i W_ij
    if correction:
        binv = correction_matrices(particles, pairs, gradw, rows)
        weights = np.einsum("kab,kb->ka", binv[pairs.i], weights)
    mats = []
    for a in range(d):
        off = sp.coo_matrix((weights[:, a], (pairs.i, pairs.j)), shape=(rows, n)).tocsr()
        diag = -np.asarray(off.sum(axis=1)).ravel()
        # on symmetric stencils the diagonal cancels to round-off: store no such entries
        scale = np.asarray(abs(off).max(axis=1).todense()).ravel()
        diag[np.abs(diag) <= 1e-13 * scale] = 0.0
        mat = (off + sp.diags(diag, 0, shape=(rows, n))).tocsr()
        mat.eliminate_zeros()
        mats.append(mat)
    return mats


def laplacian_brookshaw(particles: ParticleSet, kernel: Kernel, pairs: Pairs | None = None,
                        normalise: bool = True, n_rows: int | None = None,
                        gradient: list | None = None) -> sp.csr_matrix:
    """The Brookshaw SPH Laplacian as a CSR matrix.

    With ``normalise`` (the default) each row is rescaled so that the operator
    is exact on ``|x − x_i|²`` (Laplacian 2d) — the analogue of the gradient
    correction.  Unnormalised, the lattice sum of the cubic spline at
    h = 1.2 dx is 2.2 % off and the error does not fall with resolution
    (measured on sin 2πx: 2.2e-2 at every J); normalised it converges at second
    order (2.9e-4 at J = 128, 1.8e-5 at J = 512; the gradient applied twice
    gives 1.2e-3 and 7.3e-5).

    Parameters
    ----------
    particles : ParticleSet
        All particles, as for :func:`gradient`.
    kernel : Kernel
        The kernel W.
    pairs : Pairs, optional
        Neighbour pairs (computed when not given).
    normalise : bool, optional
        Rescale each row to be exact on ``|x − x_i|²`` (default True).
    n_rows : int, optional
        Build rows for the first ``n_rows`` particles only (default N).
    gradient : list of scipy.sparse.csr_matrix, optional
        The (corrected) gradient on the same particles and rows.  Given, the operator's
        first moment is removed, ``L − Σ_a diag(m_a) G_a`` with ``m_i = Σ_j L_ij (x_j − x_i)``
        (exact on linear fields on any particle distribution), and the scalar normalisation
        becomes a per-particle tensor one (:func:`_quadratic_normalisation`: exact on every
        quadratic).  On a lattice both reduce to the plain operator; on irregular (moved)
        particles the plain one's error stops falling with resolution (on sin 2πx over smoothly
        displaced particles 2.8e-3 … 2.0e-3 at J = 64 … 512), the corrected one's falls.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_rows, N)
        ``L`` with ``(Δu)_i ≈ (L u)_i``.
    """
    if pairs is None:
        pairs = pairs_for(particles, kernel)
    pairs = rows_of(pairs, n_rows)
    n = particles.n
    rows = n if n_rows is None else n_rows
    hij = pair_h(particles, pairs)
    # x_ij · ∇_i W_ij / r² = W'(r) / r; at r = 0 (a particle on a wall and its own ghost) its limit
    ratio = kernel.dW(pairs.r, hij, particles.dim) / np.where(pairs.r > 0, pairs.r, 1.0)
    coincident = np.flatnonzero(pairs.r == 0)
    if coincident.size:
        h0 = np.broadcast_to(hij, pairs.r.shape)[coincident]
        ratio[coincident] = kernel.dW(1e-8 * h0, h0, particles.dim) / (1e-8 * h0)
    w = 2.0 * particles.volume[pairs.j] * ratio
    if normalise and gradient is not None:
        w = w * _quadratic_normalisation(particles.dim, pairs, -w, rows)
    elif normalise:
        w = w * _scalar_normalisation(particles.dim, pairs, -w, rows)[pairs.i]
    off = sp.coo_matrix((-w, (pairs.i, pairs.j)), shape=(rows, n)).tocsr()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    lap = (off + sp.diags(diag, 0, shape=(rows, n))).tocsr()
    if gradient is None:
        return lap
    for a, g in enumerate(gradient):            # m_a,i = Σ_j L_ij (x_j − x_i)_a, with x_i − x_j = pairs.dx
        m = np.bincount(pairs.i, w * pairs.dx[:, a], minlength=rows)
        lap = lap - sp.diags(m, 0, shape=(rows, rows)) @ g
    return lap.tocsr()


def _scalar_normalisation(dim: int, pairs: Pairs, base: np.ndarray, rows: int) -> np.ndarray:
    """Per row, ``2d / Σ_j b_ij r_ij²``: the factor that makes the Brookshaw weights ``b`` exact on ``|x − x_i|²``."""
    return 2.0 * dim / np.bincount(pairs.i, base * pairs.r ** 2, minlength=rows)


def _quadratic_normalisation(dim: int, pairs: Pairs, base: np.ndarray, rows: int) -> np.ndarray:
    """Per-pair factors ``ê_ij·A_i ê_ij`` that make the first-moment-free Brookshaw operator exact on quadratics.

    With ``L_i u = Σ_j b_ij s_ij (u_j − u_i − x_ji·∇u_i)`` (``b`` the Brookshaw weights, ``s_ij =
    ê^T A_i ê``), exactness on ``½ x^T H x`` for every symmetric H is the d(d+1)/2 linear equations
    ``½ Σ_j b_ij r_ij² (ê^T A_i ê)(ê^T E ê) = tr E`` for each symmetric basis matrix E, solved per
    particle.  On a lattice (and always in 1-D) it is the scalar normalisation ``2d / Σ_j b_ij r_ij²``.
    A particle whose A is not positive definite (some of its pairs would get negative weights, an
    anti-diffusion) keeps the scalar normalisation.
    """
    r = np.where(pairs.r > 0, pairs.r, 1.0)
    e = pairs.dx / r[:, None]
    slots = [(k, m) for k in range(dim) for m in range(k, dim)]
    feat = np.stack([e[:, k] * e[:, m] * (1.0 if k == m else 2.0) for k, m in slots], axis=1)   # ê^T E ê
    weight = 0.5 * base * pairs.r ** 2
    size = len(slots)
    system = np.zeros((rows, size, size))
    for p in range(size):
        for q in range(p, size):
            system[:, p, q] = system[:, q, p] = np.bincount(pairs.i, weight * feat[:, p] * feat[:, q], minlength=rows)
    target = np.array([1.0 if k == m else 0.0 for k, m in slots])
    try:
        coef = np.linalg.solve(system, np.broadcast_to(target, (rows, size))[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise SceneError("Brookshaw Laplacian of moved particles: some particle's neighbours do not span the "
                         "second moments (too few of them, or all in a line); increase particles.h_factor or "
                         "use particles.h = 'adaptive'") from None
    if dim > 1:      # an indefinite A gives some pairs negative weights (anti-diffusion): the scalar rule there
        mats = np.zeros((rows, dim, dim))
        for n, (k, m) in enumerate(slots):
            mats[:, k, m] = mats[:, m, k] = coef[:, n]
        bad = np.linalg.eigvalsh(mats)[:, 0] <= 0.0
        if bad.any():
            coef[bad] = _scalar_normalisation(dim, pairs, base, rows)[bad, None] * target
    out = np.einsum("pk,pk->p", coef[pairs.i], feat)
    coincident = pairs.r == 0           # no direction (a particle on a wall and its ghost): ê^T A ê averaged, tr A / d
    if coincident.any():
        diagonal = [n for n, (k, m) in enumerate(slots) if k == m]
        out[coincident] = coef[pairs.i[coincident]][:, diagonal].sum(axis=1) / dim
    return out


def laplacian_gradient_twice(grads: list[sp.csr_matrix]) -> sp.csr_matrix:
    """``Σ_a G_a G_a`` from the per-axis gradient matrices (paper App. B).

    Parameters
    ----------
    grads : list of scipy.sparse.csr_matrix, shape (N, N) each
        The gradient matrices from :func:`gradient` (square: all rows).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (N, N)
        The Laplacian as the gradient applied twice.
    """
    return sum((g @ g for g in grads[1:]), grads[0] @ grads[0]).tocsr()


"""Dirichlet walls through ghost particles (paper §3.3–3.4).

A wall axis (non-periodic, ``domain.walls = "dirichlet"``) gets layers of
ghost particles outside the domain, as deep as the kernel's support.  Each
ghost g is the mirror image of a real particle m(g) through the nearest wall
point w(g) (through the corner for the corner ghosts), and carries the odd
extension of the field,

    u_g = 2 ĝ(w_g, t) − u_m(g),

so that the field interpolated halfway between ghost and mirror — on the
wall — equals the Dirichlet data ĝ, whose PC coefficients come from Eq. 26
(``ĝ_l = E[g Φ_l]``).  Real particles near a wall then see a full kernel
support; the gradient-correction matrix of Eq. 27–28 is computed over it.

A derivative operator D over real + ghost particles splits into
``D = [D_rr  D_rg]``.  With ``S`` the (ghost × real) mirror selection,

    D [u; 2ĝ − S u] = (D_rr − D_rg S) u + D_rg (2ĝ),

so for a derivative of a plain field the walls fold into one (N × N) sparse
matrix (:attr:`WallOperator.interior`) plus an affine part that exists only
where the data are non-zero.  A derivative of a product of fields (``∂x(u²)``)
takes the product of the ghost values instead (:meth:`WallOperator.apply_product`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SceneError
from .sph import ParticleSet


@dataclass(frozen=True)
class GhostLayer:
    """Ghost particles: positions, the real particle each mirrors, and its wall point."""

    x: np.ndarray          # (G, d)
    mirror: np.ndarray     # (G,) indices of real particles
    wall: np.ndarray       # (G, d) midpoint of ghost and mirror: where the Dirichlet data are taken

    @property
    def n(self) -> int:
        return self.x.shape[0]


def ghost_layer(particles: ParticleSet, n_per_axis, wall_axes, radius: float) -> GhostLayer:
    """Mirror ghosts for a cell-centred lattice (:func:`ssph_core.sph.lattice`).

    ``wall_axes`` flags the axes with walls at both ends; every ghost lies
    within ``radius`` (the kernel support) of the domain along each wall axis.
    """
    n_per_axis = [int(n) for n in n_per_axis]
    spacing = (particles.upper - particles.lower) / np.asarray(n_per_axis, float)
    ranges = []
    for a, n in enumerate(n_per_axis):
        if wall_axes[a]:
            layers = int(math.ceil(radius / spacing[a] - 0.5 + 1e-12))
            if layers > n:
                raise SceneError(f"particles.n[{a}] = {n}: a wall needs at least {layers} particles across "
                                 f"(the kernel support is {layers} particle spacings); use more particles")
            ranges.append(np.arange(-layers, n + layers))
        else:
            ranges.append(np.arange(n))
    mesh = np.meshgrid(*ranges, indexing="ij")
    idx = np.stack([m.ravel() for m in mesh], axis=1)                       # lattice indices
    outside = np.any((idx < 0) | (idx >= np.asarray(n_per_axis)), axis=1)
    idx = idx[outside]
    if idx.size == 0:
        return GhostLayer(np.zeros((0, particles.dim)), np.zeros(0, int), np.zeros((0, particles.dim)))
    n_arr = np.asarray(n_per_axis)
    mirror_idx = np.where(idx < 0, -1 - idx, np.where(idx >= n_arr, 2 * n_arr - 1 - idx, idx))
    x = particles.lower + (idx + 0.5) * spacing
    mirror = np.ravel_multi_index(tuple(mirror_idx.T), tuple(n_per_axis))
    # keep only the ghosts some real particle can see
    lo, hi = particles.lower, particles.upper
    gap = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    near = np.sqrt(np.sum(gap * gap, axis=1)) < radius
    x, mirror = x[near], mirror[near]
    return GhostLayer(x, mirror, 0.5 * (x + particles.x[mirror]))


def with_ghosts(particles: ParticleSet, ghosts: GhostLayer) -> ParticleSet:
    """Real particles followed by the ghosts (same volumes, same h)."""
    vol = np.full(ghosts.n, particles.volume[0]) if particles.n else np.zeros(ghosts.n)
    return ParticleSet(np.concatenate([particles.x, ghosts.x]), np.concatenate([particles.volume, vol]),
                       particles.h, particles.lower, particles.upper, particles.periodic)


@dataclass
class WallOperator:
    """A derivative operator with ghost particles, applied to real-particle arrays.

    ``interior`` = D_rr − D_rg S (walls with zero data folded in), ``raw`` =
    D_rr, ``ghost`` = D_rg restricted to ``rows`` (the real particles that see
    a ghost), ``mirror`` the ghosts' real particles.
    """

    interior: sp.csr_matrix
    raw: sp.csr_matrix
    ghost: sp.csr_matrix
    rows: np.ndarray
    mirror: np.ndarray

    @classmethod
    def split(cls, full: sp.csr_matrix, n_real: int, mirror: np.ndarray) -> "WallOperator":
        """From a (N, N + G) operator over real and ghost particles."""
        full = sp.csr_matrix(full)
        raw = full[:, :n_real].tocsr()
        dg = full[:, n_real:].tocsr()
        select = sp.csr_matrix((np.ones(mirror.size), (np.arange(mirror.size), mirror)),
                               shape=(mirror.size, n_real))
        interior = (raw - dg @ select).tocsr()
        interior.eliminate_zeros()
        rows = np.flatnonzero(np.diff(dg.indptr))
        return cls(interior, raw, dg[rows].tocsr(), rows, np.asarray(mirror))

    def scaled(self, scale: float) -> "WallOperator":
        return WallOperator((scale * self.interior).tocsr(), (scale * self.raw).tocsr(), (scale * self.ghost).tocsr(),
                            self.rows, self.mirror)

    @property
    def shape(self):
        return self.interior.shape

    def __matmul__(self, u: np.ndarray) -> np.ndarray:
        """Zero wall data: the folded operator."""
        return self.interior @ u

    def apply(self, u: np.ndarray, data2: np.ndarray | None) -> np.ndarray:
        """``D [u; 2ĝ − S u]`` for a plain field, ``data2`` = 2ĝ at the ghosts (None: zero)."""
        out = self.interior @ u
        if data2 is not None:
            out[self.rows] += self.ghost @ data2
        return out

    def apply_product(self, product: np.ndarray, ghost_product: np.ndarray) -> np.ndarray:
        """``D [p; p_g]`` for a product field p whose ghost values ``p_g`` are given."""
        out = self.raw @ product
        out[self.rows] += self.ghost @ ghost_product
        return out

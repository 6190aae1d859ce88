"""Dirichlet walls through ghost particles (paper §3.3–3.4).

A wall axis (non-periodic, ``domain.walls = "dirichlet"``) gets layers of
ghost particles outside the domain, as deep as the kernel's support.  Each
ghost g is the mirror image of a real particle m(g) through the walls of the
axes M(g) it lies beyond, and carries the odd extension of the field about
each of those walls,

    u_g = 2 ĝ(w_g, t) − u_m(g)                       (one wall, w_g on it)
    u_g = Σ_{∅≠S⊆M} (−1)^{|M|−|S|} 2^{|S|} ĝ(P_S m, t) + (−1)^{|M|} u_m   (corners)

with ``P_S m`` the mirror projected onto the walls of the axes in S (in 2-D
corners: ``u_g = u_m − 2ĝ(P_x m) − 2ĝ(P_y m) + 4ĝ(corner)``, exact for
bilinear fields), so that the field interpolated between ghost and mirror
equals the Dirichlet data ĝ on the walls; its PC coefficients come from
Eq. 26 (``ĝ_l = E[g Φ_l]``).  Real particles near a wall then see a full
kernel support; the gradient-correction matrix of Eq. 27–28 is computed over it.

A derivative operator D over real + ghost particles splits into
``D = [D_rr  D_rg]``.  With ``S`` the (ghost × real) mirror selection carrying
the signs ``(−1)^{|M|}`` and ``d(t)`` the data terms above,

    D [u; S u + d] = (D_rr + D_rg S) u + D_rg d,

so for a derivative of a plain field the walls fold into one (N × N) sparse
matrix (:attr:`WallOperator.interior`) plus an affine part that exists only
where the data are non-zero.  A derivative of a product of fields (``∂x(u²)``)
takes the product of the ghost values instead (:meth:`WallOperator.apply_product`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import SceneError
from ..geometry.shapes import HalfSpacePiece
from .sph import ParticleSet


@dataclass(frozen=True)
class GhostLayer:
    """Ghost particles: positions, the real particle each mirrors, and where their wall data come from.

    ``u_g = sign_g u_mirror(g) + Σ_s coef[g, s] ĝ(points[s, g])``.

    Parameters
    ----------
    x : ndarray, shape (G, d)
        Ghost positions.
    mirror : ndarray of int, shape (G,)
        Index of the real particle each ghost mirrors.
    wall : ndarray, shape (G, d)
        Midpoint of ghost and mirror (on the wall, or the corner).
    sign : ndarray, shape (G,)
        ``(−1)^{number of mirrored axes}``.
    points : ndarray, shape (n_subsets, G, d)
        Wall points ``P_S m`` for every non-empty subset S of the axes.
    coef : ndarray, shape (G, n_subsets)
        ``(−1)^{|M|−|S|} 2^{|S|}`` where S ⊆ M, else 0.
    volume : ndarray, shape (G,), optional
        Ghost volumes (None: each ghost has its mirror's; a curved wall's mirror map changes them).
    """

    x: np.ndarray          # (G, d)
    mirror: np.ndarray     # (G,) indices of real particles
    wall: np.ndarray       # (G, d) midpoint of ghost and mirror (on the wall, or the corner)
    sign: np.ndarray       # (G,) (−1)^{number of mirrored axes}
    points: np.ndarray     # (n_subsets, G, d) wall points P_S m for every non-empty subset S of the axes
    coef: np.ndarray       # (G, n_subsets) (−1)^{|M|−|S|} 2^{|S|} where S ⊆ M, else 0
    volume: np.ndarray | None = None   # (G,) ghost volumes (None: each its mirror's)

    @property
    def n(self) -> int:
        """Number of ghosts G."""
        return self.x.shape[0]


def check_wall_layers(particles: ParticleSet, n_per_axis, wall_axes, radius: float) -> None:
    """Refuse a lattice too thin for its walls: the ghosts of a wall mirror as many layers as the kernel reaches.

    Parameters
    ----------
    particles : ParticleSet
        The lattice (its box gives the spacing).
    n_per_axis : sequence of int
        Cells per axis.
    wall_axes : sequence of bool
        Which axes have walls.
    radius : float
        Kernel support.

    Raises
    ------
    SceneError
        Naming ``particles.n[a]`` and the number of particles a wall needs across.
    """
    spacing = (particles.upper - particles.lower) / np.asarray(n_per_axis, float)
    for a, n in enumerate(n_per_axis):
        if wall_axes[a]:
            layers = int(math.ceil(radius / spacing[a] - 0.5 + 1e-12))
            if layers > int(n):
                raise SceneError(f"particles.n[{a}] = {n}: a wall needs at least {layers} particles across "
                                 f"(the kernel support is {layers} particle spacings); use more particles")


def mirror_ghosts(particles: ParticleSet, wall_axes, radius: float) -> GhostLayer:
    """Mirror ghosts of particles anywhere in the box: :func:`piece_ghosts` across the box's wall faces.

    Every real particle closer than ``radius`` to the walls of a set M of wall
    axes (one side per axis) gets a ghost mirrored through those walls, with
    the sign and wall-data coefficients of the module docstring; on a
    cell-centred lattice this is the lattice's ghost layer: each particle within
    reach of a wall mirrored through it, and through both walls at a corner.

    Parameters
    ----------
    particles : ParticleSet
        The real particles, inside the box.
    wall_axes : sequence of bool, length d
        Which axes have walls (at both ends).
    radius : float
        Kernel support.

    Returns
    -------
    GhostLayer
    """
    faces = []
    for a in range(particles.dim):
        if wall_axes[a]:
            for sign, bound in ((-1.0, -particles.lower[a]), (1.0, particles.upper[a])):
                n = np.zeros(particles.dim)
                n[a] = sign
                faces.append(HalfSpacePiece(n, float(bound)))

    def distance(x):
        return np.max([f.distance(x) for f in faces], axis=0)
    return piece_ghosts(particles, faces, distance, radius) if faces else _no_ghosts(particles)


def piece_ghosts(particles: ParticleSet, pieces, distance, radius: float, tol: float | None = None) -> GhostLayer:
    """Ghosts mirrored across the pieces of a boundary, flat or curved (Vela et al. 2019; paper §3.3).

    Each piece k (a :class:`ssph_core.geometry.Piece`: ``distance``, ``project``,
    ``mirror``, ``volume_ratio``) mirrors every real particle x within ``radius``
    on its inner side, ``x_g = x − 2 φ_k(x) ∇φ_k(x)``, when the foot
    ``x − φ_k ∇φ_k`` lies on the domain's boundary (``|distance(foot)| ≤ tol``, or
    the piece's own ``foot_tolerance``), the ghost lies outside
    (``distance(x_g) > 0``), and k owns the ghost: of the pieces whose foot of
    x_g lies on the boundary, k is the nearest to it (the lowest index on a tie).
    So pieces that share a plane (two boxes of a union with a common face) do not
    mirror the same particles twice, and at a reflex corner each face fills only
    the space nearest to it.  A particle within ``radius`` of the line or point
    where flat pieces at right angles meet (a box's corner or edge; at most d of
    them) also gets the ghost mirrored across each in turn, with the data terms of
    the module docstring (``P_S m`` the foot of m on the pieces of S in turn).
    Other corners (a polygon's vertex at another angle, a curved piece meeting
    another) get only the single mirrors: a sector of the kernel support near the
    vertex stays empty, as at a wall without ghosts, and the corrected gradient
    copes.  A ghost's volume is its mirror's times the mirror map's volume ratio
    (``((2R − r)/r)^{d−1}`` across a sphere).

    Parameters
    ----------
    particles : ParticleSet
        The real particles.
    pieces : sequence of pieces
        The boundary's smooth pieces, the domain on their negative side.
    distance : callable
        The domain's signed distance (N, d) → (N,), negative inside.
    radius : float
        Kernel support.
    tol : float, optional
        How far from the boundary a foot may lie (default 1e-9 of the box's size).

    Returns
    -------
    GhostLayer
        With :attr:`GhostLayer.volume` set.

    Raises
    ------
    SceneError
        When ``radius`` reaches the centre of curvature (its ``reach``) of a curved piece that mirrors a
        particle.
    """
    d, x = particles.dim, particles.x
    scale = float(np.max(particles.upper - particles.lower))
    if tol is None:
        tol = 1e-9 * scale
    tols = [max(tol, getattr(piece, "foot_tolerance", 0.0)) for piece in pieces]
    tie = 1e-12 * max(1.0, scale)

    def owned(points, k):
        """Whether piece k owns each ghost: no other piece whose foot of it lies on the boundary is nearer
        (or as near with a lower index).  So pieces on one plane, or two faces meeting at a reflex corner,
        do not both mirror into the same space.  Only the pieces nearer than k are asked for their feet."""
        own = np.abs(pieces[k].distance(points))
        keep = np.ones(points.shape[0], bool)
        for j, other in enumerate(pieces):
            if j == k:
                continue
            gap = np.abs(other.distance(points))
            nearer = (gap < own - tie) | ((j < k) & (np.abs(gap - own) <= tie))
            nearer &= keep
            if nearer.any():
                ask = np.flatnonzero(nearer)
                on = np.abs(distance(other.project(points[ask]))) <= tols[j]
                keep[ask[on]] = False
        return keep

    # per piece: the particles it mirrors
    accepted = []
    for k, piece in enumerate(pieces):
        phi = piece.distance(x)
        cand = np.flatnonzero((phi <= tol) & (phi > -radius))       # a particle on the wall has its ghost too
        foot = piece.project(x[cand])
        keep = np.abs(distance(foot)) <= tols[k]
        ghost = piece.mirror(x[cand[keep]])
        # outside; or, for a particle on the wall (its ghost coincides with it), the wall is a real one: just
        # past it lies the outside (not a face two shapes of a union share)
        on_wall = np.abs(phi[cand[keep]]) <= tol
        step = x[cand[keep]] + 1e-6 * radius * piece.normal(x[cand[keep]])
        valid = (distance(ghost) > 0.0) | (on_wall & (distance(step) > 0.0))
        valid[valid] = owned(ghost[valid], k)
        keep[keep] = valid
        if keep.any() and radius >= getattr(piece, "reach", np.inf):
            raise SceneError(f"domain.shapes: the kernel support {radius:.4g} reaches past the centre of curvature "
                             f"of {piece.describe()}, so ghosts mirrored across it would cross it; use more "
                             f"particles (particles.n) or a smaller particles.h_factor, so that the support is "
                             f"below {piece.reach:.4g}")
        accepted.append(set(cand[keep].tolist()))
    rows = []          # (mirror, tuple of pieces)
    for k, acc in enumerate(accepted):
        rows += [(m, (k,)) for m in sorted(acc)]
    # corners: flat pieces at right angles to each other (a box's), each mirroring the particle
    flat = [getattr(piece, "flat_normal", None) for piece in pieces]
    for size in range(2, min(d, len(pieces)) + 1):
        for combo in itertools.combinations(range(len(pieces)), size):
            normals = [flat[k] for k in combo]
            if any(n is None for n in normals) or \
                    any(abs(float(normals[i] @ normals[j])) > 1e-9 for i, j in itertools.combinations(range(size), 2)):
                continue
            common = sorted(set.intersection(*(accepted[k] for k in combo)))
            rows += [(m, combo) for m in common]
    if not rows:
        return _no_ghosts(particles)
    by_combo: dict = {}
    for m, combo in rows:
        by_combo.setdefault(combo, []).append(m)
    subsets = [s for s in itertools.product((False, True), repeat=d) if any(s)]
    gx, gm, gpoints, gcoef, gsign, gvol = [], [], [], [], [], []
    for combo, members in by_combo.items():
        m = np.asarray(members, int)
        xm = x[m]
        ghost, ratio = xm.copy(), np.ones(m.size)
        for k in combo:
            ratio *= pieces[k].volume_ratio(ghost)
            ghost = pieces[k].mirror(ghost)
        keep = np.ones(m.size, bool)
        if len(combo) > 1:         # a corner ghost: the meeting point within reach, the ghost outside
            corner = xm.copy()
            for k in combo:        # orthogonal planes: the feet in turn reach the line or point where they meet
                corner = pieces[k].project(corner)
            keep = (np.sum((corner - xm) ** 2, axis=1) < radius * radius) & \
                (np.abs(distance(corner)) <= tol) & (distance(ghost) > 0.0)
        m, xm, ghost, ratio = m[keep], xm[keep], ghost[keep], ratio[keep]
        size = len(combo)
        points = np.empty((len(subsets), m.size, d))
        coef = np.zeros((m.size, len(subsets)))
        for s, subset in enumerate(subsets):
            chosen = [combo[i] for i in range(d) if subset[i] and i < size]
            if any(subset[i] for i in range(size, d)):      # a slot this ghost does not use: coefficient 0
                points[s] = xm
                continue
            p = xm
            for k in chosen:
                p = pieces[k].project(p)
            points[s] = p
            coef[:, s] = (-1.0) ** (size - len(chosen)) * 2.0 ** len(chosen)
        gx.append(ghost)
        gm.append(m)
        gpoints.append(points)
        gcoef.append(coef)
        gsign.append(np.full(m.size, (-1.0) ** size))
        gvol.append(particles.volume[m] * ratio)
    x_g, mirror = np.concatenate(gx), np.concatenate(gm)
    if x_g.shape[0] == 0:
        return _no_ghosts(particles)
    return GhostLayer(x_g, mirror, 0.5 * (x_g + x[mirror]), np.concatenate(gsign), np.concatenate(gpoints, axis=1),
                      np.concatenate(gcoef), np.concatenate(gvol))


def _no_ghosts(particles: ParticleSet) -> GhostLayer:
    """An empty ghost layer (no axis has walls, or no particle is near one)."""
    d = particles.dim
    n_subsets = 2 ** d - 1
    return GhostLayer(np.zeros((0, d)), np.zeros(0, int), np.zeros((0, d)), np.zeros(0), np.zeros((n_subsets, 0, d)),
                      np.zeros((0, n_subsets)), np.zeros(0))


def with_ghosts(particles: ParticleSet, ghosts: GhostLayer) -> ParticleSet:
    """Real particles followed by the ghosts (same volumes, same h).

    Parameters
    ----------
    particles : ParticleSet
        The N real particles.
    ghosts : GhostLayer
        Their G ghosts.

    Returns
    -------
    ParticleSet
        N + G particles, each ghost with its own volume (:attr:`GhostLayer.volume`) or its mirror's.
    """
    if ghosts.volume is not None:
        vol = ghosts.volume
    else:
        vol = particles.volume[ghosts.mirror] if particles.n else np.zeros(ghosts.n)
    h_local = None if particles.h_local is None else np.concatenate([particles.h_local,
                                                                      particles.h_local[ghosts.mirror]])
    return ParticleSet(np.concatenate([particles.x, ghosts.x]), np.concatenate([particles.volume, vol]),
                       particles.h, particles.lower, particles.upper, particles.periodic, h_local)


@dataclass
class WallOperator:
    """A derivative operator with ghost particles, applied to real-particle arrays.

    ``interior`` = D_rr + D_rg S (walls with zero data folded in), ``raw`` =
    D_rr, ``ghost`` = D_rg restricted to ``rows`` (the real particles that see
    a ghost), ``mirror`` the ghosts' real particles.

    Parameters
    ----------
    interior : scipy.sparse.csr_matrix, shape (N, N)
        ``D_rr + D_rg S``.
    raw : scipy.sparse.csr_matrix, shape (N, N)
        ``D_rr``.
    ghost : scipy.sparse.csr_matrix, shape (len(rows), G)
        ``D_rg`` on ``rows``.
    rows : ndarray of int
        Real particles with a ghost neighbour.
    mirror : ndarray of int, shape (G,)
        Real particle mirrored by each ghost.
    """

    interior: sp.csr_matrix
    raw: sp.csr_matrix
    ghost: sp.csr_matrix
    rows: np.ndarray
    mirror: np.ndarray

    @classmethod
    def split(cls, full: sp.csr_matrix, n_real: int, mirror: np.ndarray, sign: np.ndarray) -> "WallOperator":
        """From a (N, N + G) operator over real and ghost particles.

        Parameters
        ----------
        full : sparse matrix, shape (N, N + G)
            The operator, ghost columns after the real ones.
        n_real : int
            N.
        mirror : ndarray of int, shape (G,)
            :attr:`GhostLayer.mirror`.
        sign : ndarray, shape (G,)
            :attr:`GhostLayer.sign`.

        Returns
        -------
        WallOperator
            The split operator.
        """
        full = sp.csr_matrix(full)
        raw = full[:, :n_real].tocsr()
        dg = full[:, n_real:].tocsr()
        select = sp.csr_matrix((np.asarray(sign, float), (np.arange(mirror.size), mirror)),
                               shape=(mirror.size, n_real))
        interior = (raw + dg @ select).tocsr()
        interior.eliminate_zeros()
        rows = np.flatnonzero(np.diff(dg.indptr))
        return cls(interior, raw, dg[rows].tocsr(), rows, np.asarray(mirror))

    def scaled(self, scale: float) -> "WallOperator":
        """The operator times a constant.

        Parameters
        ----------
        scale : float
            Factor applied to every part.

        Returns
        -------
        WallOperator
            A new operator; ``rows`` and ``mirror`` are shared.
        """
        return WallOperator((scale * self.interior).tocsr(), (scale * self.raw).tocsr(), (scale * self.ghost).tocsr(),
                            self.rows, self.mirror)

    @property
    def shape(self):
        """Shape (N, N) of :attr:`interior`."""
        return self.interior.shape

    def __matmul__(self, u: np.ndarray) -> np.ndarray:
        """Zero wall data: the folded operator.

        Parameters
        ----------
        u : ndarray, shape (N,) or (N, P)
            Real-particle values.

        Returns
        -------
        ndarray
            ``interior @ u``.
        """
        return self.interior @ u

    def apply(self, u: np.ndarray, data: np.ndarray | None) -> np.ndarray:
        """``D [u; S u + d]`` for a plain field, ``data`` = d, the ghosts' data terms (None: zero).

        Parameters
        ----------
        u : ndarray, shape (N,) or (N, P)
            Real-particle values.
        data : ndarray, shape (G,) or (G, P), or None
            The ghosts' data terms d.

        Returns
        -------
        ndarray
            Shaped like ``u``.
        """
        out = self.interior @ u
        if data is not None:
            out[self.rows] += self.ghost @ data
        return out

    def apply_product(self, product: np.ndarray, ghost_product: np.ndarray) -> np.ndarray:
        """``D [p; p_g]`` for a product field p whose ghost values ``p_g`` are given.

        Parameters
        ----------
        product : ndarray, shape (N,) or (N, P)
            Values of p at the real particles.
        ghost_product : ndarray, shape (G,) or (G, P)
            Values of p at the ghosts.

        Returns
        -------
        ndarray
            Shaped like ``product``.
        """
        out = self.raw @ product
        out[self.rows] += self.ghost @ ghost_product
        return out

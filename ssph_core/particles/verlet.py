"""The SPH operators of moving particles, rebuilt at every stage from a neighbour list kept over several steps.

Moving particles (paper Alg. 3, line 15) need their neighbours, ghosts and
operators at every stage's positions.  Built from scratch (a cKDTree, scipy's
COO → CSR conversions, a wall split through sparse products) that cost about
60 ms at 64² particles, several times a fixed-particle step.  Here:

* **A Verlet list with a skin.**  The candidate pairs are every real particle's
  neighbours, real and ghost, within ``support · h + skin`` at reference
  positions; a candidate ghost is a real particle within that reach of a box's
  wall (or walls, at a corner) mirrored across it.  While every particle has
  moved less than half the skin since, each pair now closer than ``support · h``
  is a candidate and each ghost now needed is one (:meth:`MovingStencil.needs_rebuild`:
  ``2 max|x − x_ref| + support (h_max − h_ref) < skin``), so the tree is built
  again only then.  Ghost positions and wall points follow their mirrors
  exactly, ``x_g = 2b − x_m`` on each mirrored axis.
* **Values in numba, one pattern.**  At each stage the candidates are filtered
  to the pairs inside the support (:func:`_inside_pairs`), and the corrected
  gradient (Eq. 27–28, 47) and the moved particles' Brookshaw Laplacian (first
  moment removed, per-particle tensor normalisation: the rules of
  :func:`~ssph_core.particles.sph.laplacian_brookshaw` with ``gradient`` given)
  are computed per row over them (:func:`_gradient_values`, :func:`_laplacian_values`).
  Every operator has the same sparsity (the pairs plus the diagonal, sorted), so
  the wall split ``D_rr + D_rg S`` (:class:`~ssph_core.particles.walls.WallOperator`)
  is one index map computed once per stage (:func:`_wall_pattern`), through which the
  value kernels add each row's values into the folded operator in the same pass.

The operators equal those of :mod:`.sph` and :func:`~.walls.mirror_ghosts` on the same
positions to rounding (``tests/particles/test_verlet.py``); a ghost that no real
particle reaches has zero weights, and a candidate that the from-scratch rule would
not make (a coincident ghost of a particle on a wall that another face owns) zero
volume (:func:`_owned`).  Only the box's faces are walls here (moving
particles in shaped domains are refused by the scene), and only the Brookshaw
Laplacian is built (a scene with ``particles.laplacian = "gradient_twice"`` takes the
from-scratch path).
"""
from __future__ import annotations

import itertools
import math

import numba
import numpy as np
import scipy.sparse as sp

from ..errors import SceneError
from .kernels import BUILTIN_KERNELS, normalisation
from .neighbors import Pairs, box_tree
from .sph import ParticleSet, too_few_neighbours
from .spmm import SparseOperator
from .walls import GhostLayer, WallOperator

#: Rows per block of the numba kernels' parallel loops (their scratch arrays are allocated per block).
_ROWS = 128

#: The skin, in units of the kernel support ``support · h``: candidates reach 1.3 supports.
SKIN_FRACTION = 0.3


def box_ghost_candidates(x: np.ndarray, lower, upper, wall_axes, reach: float):
    """Every real particle within ``reach`` of the box's wall faces, and the faces it is mirrored across.

    A particle within ``reach`` of the walls of a set M of wall axes (one face per axis, at
    distinct axes) gets one ghost for every non-empty subset of M: the face ghosts and the
    edge and corner ghosts of :func:`~ssph_core.particles.walls.mirror_ghosts`.

    Parameters
    ----------
    x : ndarray, shape (N, d)
    lower, upper : ndarray, shape (d,)
    wall_axes : sequence of bool
    reach : float

    Returns
    -------
    mirror : ndarray of int, shape (G,)
    faces : ndarray of int8, shape (G, d)
        Per axis: −1 mirrored across the lower face, +1 the upper one, 0 not mirrored.
    """
    d = x.shape[1]
    near = []                                          # per axis: (-1 near lower, +1 near upper) masks
    for a in range(d):
        if wall_axes[a]:
            near.append(((-1, (x[:, a] - lower[a]) < reach), (1, (upper[a] - x[:, a]) < reach)))
        else:
            near.append(())
    mirrors, faces = [], []
    for choice in itertools.product(*[((0, None),) + tuple(n) for n in near]):
        if all(side == 0 for side, _ in choice):
            continue
        mask = np.ones(x.shape[0], bool)
        for side, m in choice:
            if side != 0:
                mask &= m
        idx = np.flatnonzero(mask)
        mirrors.append(idx)
        faces.append(np.tile(np.array([side for side, _ in choice], np.int8), (idx.size, 1)))
    if not mirrors:
        return np.zeros(0, np.int64), np.zeros((0, d), np.int8)
    return np.concatenate(mirrors).astype(np.int64), np.concatenate(faces)


def _bounds(faces: np.ndarray, lower, upper) -> np.ndarray:
    """Per candidate ghost and axis, the coordinate of the face it is mirrored across (the upper one where not)."""
    return np.where(faces < 0, np.asarray(lower, float), np.asarray(upper, float))       # (G, d)


def _ghost_positions(xm: np.ndarray, faces: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Candidate ghosts' positions from their mirrors' ``xm``: ``2b − x_m`` on each mirrored axis (``b``: :func:`_bounds`)."""
    return np.where(faces != 0, 2.0 * bound - xm, xm)


def box_ghosts(x: np.ndarray, volume: np.ndarray, mirror: np.ndarray, faces: np.ndarray, lower, upper) -> GhostLayer:
    """The ghost layer of candidate ghosts (:func:`box_ghost_candidates`) at the mirrors' current positions.

    Positions ``2b − x_m`` on each mirrored axis, signs ``(−1)^{|M|}``, wall points ``P_S m`` and
    coefficients ``(−1)^{|M|−|S|} 2^{|S|}`` as in :mod:`~ssph_core.particles.walls` (slot s of
    ``points`` names the subset of the ghost's mirrored axes, in axis order, by its bits), and
    each ghost its mirror's volume.

    Returns
    -------
    GhostLayer
    """
    d = x.shape[1]
    xm = x[mirror]
    bound = _bounds(faces, lower, upper)
    mirrored = faces != 0
    xg = _ghost_positions(xm, faces, bound)
    size = mirrored.sum(axis=1)
    order = np.argsort(~mirrored, axis=1, kind="stable")        # each ghost's mirrored axes first, in axis order
    subsets = [s for s in itertools.product((False, True), repeat=d) if any(s)]
    points = np.empty((len(subsets), mirror.size, d))
    coef = np.zeros((mirror.size, len(subsets)))
    rows = np.arange(mirror.size)
    for s, subset in enumerate(subsets):
        chosen = np.zeros_like(mirrored)
        usable = np.ones(mirror.size, bool)
        for i in range(d):
            if subset[i]:
                usable &= i < size
                ok = i < size
                chosen[rows[ok], order[ok, i]] = True
        p = np.where(chosen, bound, xm)
        points[s] = np.where(usable[:, None], p, xm)
        count = chosen.sum(axis=1)
        coef[:, s] = np.where(usable, (-1.0) ** (size - count) * 2.0 ** count, 0.0)
    return GhostLayer(xg, mirror, 0.5 * (xg + xm), (-1.0) ** size, points, coef,
                      np.where(_owned(xm, faces, lower, upper), volume[mirror], 0.0))


def _owned(xm: np.ndarray, faces: np.ndarray, lower, upper) -> np.ndarray:
    """Whether :func:`~ssph_core.particles.walls.piece_ghosts` would make each candidate ghost (the others get
    zero volume, so the candidates' indices stay those the neighbour list was built with).

    Only particles on a wall (within the pieces' tolerance ``1e-9`` of the box's size) can differ
    from the plain rule: a face ghost of a particle on that face is made by the face that owns it
    (no other face within ``1e-12`` nearer, or as near with a lower piece index: axis 0's lower
    face first), an edge or corner ghost only when each of its faces makes its face ghost and it
    lies strictly outside the box.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    g, d = faces.shape
    if g == 0:
        return np.ones(0, bool)
    scale = float(np.max(upper - lower))
    tol, tie = 1e-9 * scale, 1e-12 * max(1.0, scale)
    dist = np.stack([xm - lower, upper - xm], axis=2).reshape(g, 2 * d)    # piece 2a: axis a's lower face, 2a + 1 upper
    mirrored = faces != 0
    keep = np.ones(g, bool)
    outside = np.zeros(g, bool)
    for a in range(d):
        for side in (-1, 1):
            on = faces[:, a] == side
            if not on.any():
                continue
            k = 2 * a + (side > 0)
            own = dist[:, k]
            outside |= on & (own > 0.0)
            lost = np.zeros(g, bool)
            for j in range(2 * d):
                if j != k:
                    lost |= (dist[:, j] < own - tie) | ((j < k) & (np.abs(dist[:, j] - own) <= tie))
            keep &= ~(on & (own <= tol) & lost)       # a coincident ghost that another face owns
    return keep & ((mirrored.sum(axis=1) == 1) | outside)


@numba.njit(cache=True, inline="always")
def _gap(x, i, j, a, length, periodic):
    """``(x_i − x_j)_a``, minimum image on a periodic axis."""
    v = x[i, a] - x[j, a]
    if periodic[a]:
        v -= length[a] * math.floor(v / length[a] + 0.5)
    return v


@numba.njit(cache=True, parallel=True)
def _inside_pairs(cand_ptr, cand_j, x, hl, support, length, periodic):
    """The candidates closer than ``support · (h_i + h_j)/2``: row pointers, j, x_i − x_j (minimum image), r."""
    n = cand_ptr.size - 1
    d = x.shape[1]
    count = np.zeros(n, np.int64)
    inside = np.empty(cand_j.size, np.bool_)      # the first pass's verdicts, for the second
    for i in numba.prange(n):
        kept = 0
        for c in range(cand_ptr[i], cand_ptr[i + 1]):
            j = cand_j[c]
            s = 0.0
            for a in range(d):
                v = _gap(x, i, j, a, length, periodic)
                s += v * v
            near = math.sqrt(s) < support * 0.5 * (hl[i] + hl[j])
            inside[c] = near
            kept += near
        count[i] = kept
    ptr = np.zeros(n + 1, np.int64)
    ptr[1:] = np.cumsum(count)
    m = ptr[n]
    jj = np.empty(m, np.int32)
    dx = np.empty((m, d))
    r = np.empty(m)
    for block in numba.prange((n + _ROWS - 1) // _ROWS):
        for i in range(block * _ROWS, min(n, (block + 1) * _ROWS)):
            k = ptr[i]
            for c in range(cand_ptr[i], cand_ptr[i + 1]):
                if inside[c]:
                    j = cand_j[c]
                    jj[k] = j
                    s = 0.0
                    for a in range(d):
                        v = _gap(x, i, j, a, length, periodic)
                        dx[k, a] = v
                        s += v * v
                    r[k] = math.sqrt(s)
                    k += 1
    return ptr, jj, dx, r


#: The built-in kernels whose dW/dr the build evaluates in numba (:func:`_ratios`); others through numpy.
_KERNEL_KINDS = {"cubic_spline": 0, "quintic": 1, "wendland_c2": 2}


@numba.njit(cache=True, inline="always")
def _dshape(kind, q, dim):
    """``df/dq`` of the built-in kernels (as :mod:`~ssph_core.particles.kernels`): 0 cubic spline, 1 quintic,
    2 Wendland C2 (its own 1-D shape)."""
    if kind == 0:
        if q < 1.0:
            return -3.0 * q + 2.25 * q * q
        if q < 2.0:
            return -0.75 * (2.0 - q) ** 2
        return 0.0
    if kind == 1:
        s = 0.0
        if q < 3.0:
            s += (3.0 - q) ** 4
        if q < 2.0:
            s -= 6.0 * (2.0 - q) ** 4
        if q < 1.0:
            s += 15.0 * (1.0 - q) ** 4
        return -5.0 * s
    t = q / 2.0
    if t >= 1.0:
        return 0.0
    if dim == 1:
        return 0.5 * (-12.0 * t * (1.0 - t) ** 2)
    return 0.5 * (-20.0 * t * (1.0 - t) ** 3)


@numba.njit(cache=True, parallel=True)
def _ratios(r, kind, scale, h, dim):
    """``W'(r)/r`` per pair (``scale = σ_d / h^{d+1}``); at r = 0 the limit, ``W'(10⁻⁸ h)/(10⁻⁸ h)``."""
    out = np.empty(r.size)
    for k in numba.prange(r.size):
        rk = r[k] if r[k] > 0 else 1e-8 * h
        out[k] = scale * _dshape(kind, rk / h, dim) / rk
    return out


@numba.njit(cache=True, inline="always")
def _invert(m, out):
    """``out = m⁻¹`` for d ≤ 3 (closed form); returns the determinant."""
    d = m.shape[0]
    if d == 1:
        det = m[0, 0]
        if det != 0.0:
            out[0, 0] = 1.0 / det
        return det
    if d == 2:
        det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        if det != 0.0:
            out[0, 0] = m[1, 1] / det
            out[0, 1] = -m[0, 1] / det
            out[1, 0] = -m[1, 0] / det
            out[1, 1] = m[0, 0] / det
        return det
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det != 0.0:
        out[0, 0] = c00 / det
        out[1, 0] = c01 / det
        out[2, 0] = c02 / det
        out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
        out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
        out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
        out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
        out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
        out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
    return det


@numba.njit(cache=True, inline="always")
def _entry(k, i, j):
    """Where pair ``k`` of row ``i`` (column ``j``) sits in the common pattern: the row's pairs sorted by
    column with the diagonal among them (:func:`_full_pattern`), ``indptr[i] = ptr[i] + i``."""
    return k + i + (1 if j > i else 0)


@numba.njit(cache=True, inline="always")
def _fold_sign(j, n, sign):
    """The factor a column's value takes in ``D_rr + D_rg S``: 1 for a real particle, its ghost's sign else."""
    return 1.0 if j < n else sign[j - n]


@numba.njit(cache=True, parallel=True)
def _gradient_values(ptr, jj, dx, ratio, vol, correct, diagpos, nnz, slot, sign, fold_nnz):
    """Per axis the full gradient's values on the common pattern: ``B_i V_j ∇_i W_ij`` off the diagonal
    (Eq. 27–28; ``B = I`` without ``correct``), minus their row sum on it; and the rows whose correction
    matrix is singular (``|det M| < 1e-10 |tr M|^d``, as :func:`sph.correction_matrices`).

    With walls (``fold_nnz > 0``) also the values of ``D_rr + D_rg S`` on the folded pattern
    (each entry added to its ``slot`` with its ghost's sign, in the same pass over the row).
    """
    n = ptr.size - 1
    d = dx.shape[1]
    values = np.zeros((d, nnz))
    folded = np.zeros((d, fold_nnz))
    singular = np.zeros(n, np.bool_)
    for block in numba.prange((n + _ROWS - 1) // _ROWS):
        m = np.empty((d, d))                                # scratch per block of rows, not per row
        b = np.empty((d, d))
        diag = np.empty(d)
        for i in range(block * _ROWS, min(n, (block + 1) * _ROWS)):
            b[:] = 0.0
            if d == 2:                   # the sums in registers (same operations, same order): 1.4x this kernel
                m00 = 0.0
                m01 = 0.0
                m10 = 0.0
                m11 = 0.0
                for k in range(ptr[i], ptr[i + 1]):
                    vj = vol[jj[k]]
                    g0 = vj * ratio[k] * dx[k, 0]
                    m00 -= g0 * dx[k, 0]
                    m01 -= g0 * dx[k, 1]
                    g1 = vj * ratio[k] * dx[k, 1]
                    m10 -= g1 * dx[k, 0]
                    m11 -= g1 * dx[k, 1]
                m[0, 0], m[0, 1], m[1, 0], m[1, 1] = m00, m01, m10, m11
            else:
                m[:] = 0.0
                for k in range(ptr[i], ptr[i + 1]):
                    vj = vol[jj[k]]
                    for a in range(d):
                        ga = vj * ratio[k] * dx[k, a]
                        for c in range(d):
                            m[a, c] -= ga * dx[k, c]          # V_j ∂_a W_ij (x_j − x_i)_c
            if correct:
                det = _invert(m, b)
                tr = 0.0
                for a in range(d):
                    tr += m[a, a]
                if abs(det) < 1e-10 * (abs(tr) ** d + 1e-300):
                    singular[i] = True
                    continue
            else:
                for a in range(d):
                    b[a, a] = 1.0
            diag[:] = 0.0                # the row sum, stored once (not a store per pair)
            if d == 2:
                b00, b01, b10, b11 = b[0, 0], b[0, 1], b[1, 0], b[1, 1]
                d0 = 0.0
                d1 = 0.0
                for k in range(ptr[i], ptr[i + 1]):
                    vj = vol[jj[k]]
                    e = _entry(k, i, jj[k])
                    s0 = 0.0
                    s0 += b00 * vj * ratio[k] * dx[k, 0]
                    s0 += b01 * vj * ratio[k] * dx[k, 1]
                    s1 = 0.0
                    s1 += b10 * vj * ratio[k] * dx[k, 0]
                    s1 += b11 * vj * ratio[k] * dx[k, 1]
                    values[0, e] = s0
                    values[1, e] = s1
                    d0 -= s0
                    d1 -= s1
                diag[0], diag[1] = d0, d1
            else:
                for k in range(ptr[i], ptr[i + 1]):
                    vj = vol[jj[k]]
                    for a in range(d):
                        s = 0.0
                        for c in range(d):
                            s += b[a, c] * vj * ratio[k] * dx[k, c]
                        values[a, _entry(k, i, jj[k])] = s
                        diag[a] -= s
            for a in range(d):
                values[a, diagpos[i]] = diag[a]
            if fold_nnz > 0:
                for k in range(ptr[i], ptr[i + 1]):
                    f = _fold_sign(jj[k], n, sign)
                    e = _entry(k, i, jj[k])
                    for a in range(d):
                        folded[a, slot[e]] += f * values[a, e]
                e = slot[diagpos[i]]
                for a in range(d):
                    folded[a, e] += values[a, diagpos[i]]
    return values, folded, singular


@numba.njit(cache=True, inline="always")
def _solve_small(a, rhs):
    """Solve ``a x = rhs`` in place (Gaussian elimination, partial pivoting); False where a pivot is 0."""
    n = a.shape[0]
    for c in range(n):
        p = c
        for q in range(c + 1, n):
            if abs(a[q, c]) > abs(a[p, c]):
                p = q
        if a[p, c] == 0.0 or not np.isfinite(a[p, c]):
            return False
        if p != c:
            for q in range(n):
                a[c, q], a[p, q] = a[p, q], a[c, q]
            rhs[c], rhs[p] = rhs[p], rhs[c]
        for q in range(c + 1, n):
            f = a[q, c] / a[c, c]
            for s in range(c, n):
                a[q, s] -= f * a[c, s]
            rhs[q] -= f * rhs[c]
    for c in range(n - 1, -1, -1):
        s = rhs[c]
        for q in range(c + 1, n):
            s -= a[c, q] * rhs[q]
        rhs[c] = s / a[c, c]
    return True


@numba.njit(cache=True, inline="always")
def _positive_definite(coef, d):
    """Whether the symmetric d × d matrix whose upper triangle is ``coef`` (row by row) is positive definite."""
    if d == 1:
        return coef[0] > 0.0
    if d == 2:
        return coef[0] > 0.0 and coef[0] * coef[2] - coef[1] * coef[1] > 0.0
    a00, a01, a02, a11, a12, a22 = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5]
    m2 = a00 * a11 - a01 * a01
    m3 = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    return a00 > 0.0 and m2 > 0.0 and m3 > 0.0


@numba.njit(cache=True, parallel=True)
def _laplacian_values(ptr, jj, dx, r, ratio, vol, diagpos, indptr, grad, indices, slot, sign, fold_nnz):
    """The moved particles' Brookshaw Laplacian on the common pattern, first moment removed.

    Per pair the weight ``w_ij s_ij``, ``w = 2 V_j W'(r)/r`` and ``s_ij = ê^T A_i ê`` making the
    first-moment-free operator exact on quadratics (the rules of :func:`sph._quadratic_normalisation`:
    the scalar ``2d / Σ_j (−w) r²`` where ``A_i`` is not positive definite, ``tr A / d`` for a
    coincident pair); ``−w s`` off the diagonal, the row sum on it; then ``− Σ_a m_a,i (G_a)_i·`` with
    ``m_a,i = Σ_j w_ij s_ij (x_i − x_j)_a`` and ``grad`` the gradient's values.  Also the rows whose
    system is singular, and with walls (``fold_nnz > 0``) the folded values as :func:`_gradient_values`.
    """
    n = ptr.size - 1
    d = dx.shape[1]
    size = d * (d + 1) // 2
    values = np.zeros(indptr[n])
    folded = np.zeros(fold_nnz)
    singular = np.zeros(n, np.bool_)
    for block in numba.prange((n + _ROWS - 1) // _ROWS):
        system = np.empty((size, size))                     # scratch per block of rows, not per row
        coef = np.empty(size)
        feat = np.empty(size)
        moment = np.empty(d)
        for i in range(block * _ROWS, min(n, (block + 1) * _ROWS)):
            moment[:] = 0.0
            scalar = 0.0
            if d == 2:                   # the 3 × 3 system's sums in registers (same operations, same order)
                s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
                for k in range(ptr[i], ptr[i + 1]):
                    base = -2.0 * vol[jj[k]] * ratio[k]
                    rk = r[k] if r[k] > 0 else 1.0
                    f0 = dx[k, 0] * dx[k, 0] / (rk * rk) * 1.0
                    f1 = dx[k, 0] * dx[k, 1] / (rk * rk) * 2.0
                    f2 = dx[k, 1] * dx[k, 1] / (rk * rk) * 1.0
                    weight = 0.5 * base * r[k] * r[k]
                    scalar += base * r[k] * r[k]
                    s00 += weight * f0 * f0
                    s01 += weight * f0 * f1
                    s02 += weight * f0 * f2
                    s10 += weight * f1 * f0
                    s11 += weight * f1 * f1
                    s12 += weight * f1 * f2
                    s20 += weight * f2 * f0
                    s21 += weight * f2 * f1
                    s22 += weight * f2 * f2
                system[0, 0], system[0, 1], system[0, 2] = s00, s01, s02
                system[1, 0], system[1, 1], system[1, 2] = s10, s11, s12
                system[2, 0], system[2, 1], system[2, 2] = s20, s21, s22
            else:
                system[:] = 0.0
                for k in range(ptr[i], ptr[i + 1]):
                    base = -2.0 * vol[jj[k]] * ratio[k]
                    rk = r[k] if r[k] > 0 else 1.0
                    q = 0
                    for a in range(d):
                        for c in range(a, d):
                            feat[q] = dx[k, a] * dx[k, c] / (rk * rk) * (1.0 if a == c else 2.0)
                            q += 1
                    weight = 0.5 * base * r[k] * r[k]
                    scalar += base * r[k] * r[k]
                    for p in range(size):
                        for q in range(size):
                            system[p, q] += weight * feat[p] * feat[q]
            q = 0
            for a in range(d):
                for c in range(a, d):
                    coef[q] = 1.0 if a == c else 0.0
                    q += 1
            if not _solve_small(system, coef):
                singular[i] = True
                continue
            if d > 1 and not _positive_definite(coef, d):
                q = 0
                for a in range(d):
                    for c in range(a, d):
                        coef[q] = 2.0 * d / scalar if a == c else 0.0
                        q += 1
            trace = 0.0
            q = 0
            for a in range(d):
                for c in range(a, d):
                    if a == c:
                        trace += coef[q]
                    q += 1
            diag = 0.0                   # the row sum and the first moment in registers, stored once
            m0 = m1 = m2 = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                w = 2.0 * vol[jj[k]] * ratio[k]
                if r[k] == 0.0:
                    w *= trace / d
                else:
                    s = 0.0
                    q = 0
                    for a in range(d):
                        for c in range(a, d):
                            s += coef[q] * dx[k, a] * dx[k, c] / (r[k] * r[k]) * (1.0 if a == c else 2.0)
                            q += 1
                    w *= s
                values[_entry(k, i, jj[k])] = -w
                diag += w
                m0 += w * dx[k, 0]
                if d > 1:
                    m1 += w * dx[k, 1]
                if d > 2:
                    m2 += w * dx[k, 2]
            values[diagpos[i]] = diag
            moment[0] = m0
            if d > 1:
                moment[1] = m1
            if d > 2:
                moment[2] = m2
            for e in range(indptr[i], indptr[i + 1]):
                for a in range(d):
                    values[e] -= moment[a] * grad[a, e]
                if fold_nnz > 0:
                    folded[slot[e]] += _fold_sign(indices[e], n, sign) * values[e]
    return values, folded, singular


@numba.njit(cache=True, parallel=True)
def _full_pattern(ptr, jj):
    """The operators' common CSR pattern (pairs plus the diagonal, columns sorted) and where each row's
    diagonal goes (a pair's place is :func:`_entry`)."""
    n = ptr.size - 1
    m = jj.size
    indptr = np.empty(n + 1, np.int64)
    for i in range(n + 1):
        indptr[i] = ptr[i] + i
    indices = np.empty(m + n, np.int32)
    diagpos = np.empty(n, np.int64)
    for i in numba.prange(n):
        e = indptr[i]
        placed = False
        for k in range(ptr[i], ptr[i + 1]):
            if not placed and jj[k] > i:
                diagpos[i] = e
                indices[e] = i
                e += 1
                placed = True
            indices[e] = jj[k]
            e += 1
        if not placed:
            diagpos[i] = e
            indices[e] = i
    return indptr, indices, diagpos


@numba.njit(cache=True, parallel=True)
def _wall_pattern(indptr, indices, n, mirror):
    """The folded pattern of ``D_rr + D_rg S`` (ghost columns onto their mirrors), per full entry its slot
    there, and per row how many of its entries are real (a sorted row's real columns come first)."""
    nnz = indices.size
    mapped = np.empty(nnz, np.int64)
    count = np.zeros(n, np.int64)
    real = np.zeros(n, np.int64)
    for i in numba.prange(n):
        a, b = indptr[i], indptr[i + 1]
        for e in range(a, b):
            c = indices[e]
            if c < n:
                real[i] += 1
                mapped[e] = c
            else:
                mapped[e] = mirror[c - n]
        for q in range(a + 1, b):                     # insertion sort (a row without ghosts is sorted)
            v = mapped[q]
            p = q - 1
            while p >= a and mapped[p] > v:
                mapped[p + 1] = mapped[p]
                p -= 1
            mapped[p + 1] = v
        u = 0
        for q in range(a, b):
            if q == a or mapped[q] != mapped[q - 1]:
                u += 1
        count[i] = u
    fold_ptr = np.zeros(n + 1, np.int64)
    fold_ptr[1:] = np.cumsum(count)
    fold_idx = np.empty(fold_ptr[n], np.int32)
    slot = np.empty(nnz, np.int64)
    for i in numba.prange(n):
        a, b = indptr[i], indptr[i + 1]
        f = fold_ptr[i]
        if real[i] == b - a:                          # no ghost in the row: the folded row is the row
            for e in range(a, b):
                fold_idx[f + e - a] = indices[e]
                slot[e] = f + e - a
            continue
        for q in range(a, b):
            if q == a or mapped[q] != mapped[q - 1]:
                fold_idx[f] = mapped[q]
                f += 1
        lo0, hi0 = fold_ptr[i], fold_ptr[i + 1]
        for e in range(a, b):
            c = indices[e]
            col = c if c < n else mirror[c - n]
            lo, hi = lo0, hi0 - 1
            while lo < hi:                            # binary search of col in the folded row
                mid = (lo + hi) // 2
                if fold_idx[mid] < col:
                    lo = mid + 1
                else:
                    hi = mid
            slot[e] = lo
    return fold_ptr, fold_idx, slot, real


@numba.njit(cache=True, parallel=True)
def _row_gradient_sums(ptr, jj, dx, ratio, vol):
    """Per row ``Σ_k ratio_k dx_k`` over its pairs (CSR row pointers ``ptr``) whose column has a volume (a
    candidate ghost that the from-scratch rule would not make has none, :func:`_owned`)."""
    n = ptr.size - 1
    out = np.zeros((n, dx.shape[1]))
    for i in numba.prange(n):
        for k in range(ptr[i], ptr[i + 1]):
            if vol[jj[k]] == 0.0:
                continue
            for a in range(dx.shape[1]):
                out[i, a] += ratio[k] * dx[k, a]
    return out


class StencilWallOperator(WallOperator):
    """A :class:`~ssph_core.particles.walls.WallOperator` of one stage whose ``raw`` and ``ghost`` parts are
    made on first use (zero wall data needs ``interior`` alone).

    Parameters
    ----------
    build : StencilBuild
    values : ndarray
        The full operator's values on the build's pattern.
    fast : bool
        Parts as :class:`~ssph_core.particles.spmm.SparseOperator` (else scipy CSR matrices).
    folded : ndarray
        The values of ``interior``, ``D_rr + D_rg S``, on the build's folded pattern (from the value kernels).
    """

    def __init__(self, build: "StencilBuild", values: np.ndarray, fast: bool, folded: np.ndarray):
        # the build's pattern, not the build (it holds this operator: no reference cycle keeps either alive)
        n = build.particles.n
        self._values, self._scale, self._fast = values, 1.0, fast      # raw and ghost parts: scale × values
        self._pattern = build._wall_parts
        self.rows, self.mirror = build._ghost_rows, build.ghosts.mirror
        self._folded = folded
        self.interior = StencilBuild._matrix(build._fold_ptr, build._fold_idx, self._folded, (n, n), fast)
        self._build_arrays = (build._fold_ptr, build._fold_idx, n)
        self._raw = self._ghost = None

    def scaled(self, scale: float) -> "StencilWallOperator":
        """``scale ×`` this operator: its folded values scaled (one pass), its raw and ghost parts on request."""
        new = object.__new__(StencilWallOperator)
        new._values, new._scale, new._fast, new._pattern = self._values, self._scale * scale, self._fast, self._pattern
        new.rows, new.mirror, new._build_arrays = self.rows, self.mirror, self._build_arrays
        new._folded = scale * self._folded
        fold_ptr, fold_idx, n = self._build_arrays
        new.interior = StencilBuild._matrix(fold_ptr, fold_idx, new._folded, (n, n), self._fast)
        new._raw = new._ghost = None
        return new

    def _part_values(self, at: np.ndarray) -> np.ndarray:
        """This operator's values at the full pattern's entries ``at``."""
        values = self._values[at]
        if self._scale != 1.0:
            values *= self._scale
        return values

    @property
    def raw(self):
        """``D_rr``."""
        if self._raw is None:
            n = self._build_arrays[2]
            pattern = self._pattern()
            self._raw = StencilBuild._matrix(pattern["raw_ptr"], pattern["raw_indices"],
                                             self._part_values(pattern["raw_at"]), (n, n), self._fast)
        return self._raw

    @property
    def ghost(self):
        """``D_rg`` on :attr:`rows`."""
        if self._ghost is None:
            pattern = self._pattern()
            self._ghost = StencilBuild._matrix(pattern["ghost_ptr"], pattern["ghost_indices"],
                                               self._part_values(pattern["ghost_at"]),
                                               (self.rows.size, pattern["ghosts"]), self._fast)
        return self._ghost


class _WallParts:
    """The raw (real columns) and ghost parts' patterns of one build, and where their values sit in its full
    pattern: made once, on first request, for every wall operator of the build (which hold this, not the
    build: no reference cycle)."""

    def __init__(self, indices, real, ghost_counts, n: int, ghosts: int):
        self._arrays, self._made = (indices, real, ghost_counts, n, ghosts), None

    def __call__(self) -> dict:
        if self._made is None:
            indices, real, ghost_counts, n, ghosts = self._arrays
            real_mask = indices < n
            ghost_at = np.flatnonzero(~real_mask)
            self._made = {
                "raw_at": np.flatnonzero(real_mask), "raw_indices": indices[real_mask],
                "raw_ptr": np.concatenate([[0], np.cumsum(real)]),
                "ghost_at": ghost_at, "ghost_indices": indices[ghost_at] - n, "ghosts": ghosts,
                "ghost_ptr": np.concatenate([[0], np.cumsum(ghost_counts)])}
        return self._made


class StencilBuild:
    """One stage's neighbours, ghosts and SPH operators of moved particles (from :meth:`MovingStencil.build`).

    Each operator's values are computed on first request (:meth:`operator`); with walls it is a
    :class:`StencilWallOperator`, else a matrix (N × N).

    Attributes
    ----------
    ghosts : GhostLayer or None
    pairs : Pairs
        Real rows, columns over the real particles followed by the ghosts.
    """

    def __init__(self, particles: ParticleSet, ghosts, pairs_ptr, pairs: Pairs, ratio, vol_all, correction: bool):
        self.particles, self.ghosts, self.pairs = particles, ghosts, pairs
        # contiguous volumes: a Monte Carlo sample's are a strided view, which would compile the value
        # kernels a second time (~40 s) for the 'A' layout
        self._ptr, self._ratio, self._correction = pairs_ptr, ratio, correction
        self._vol = np.ascontiguousarray(vol_all, np.float64)
        n = particles.n
        self._indptr, self._indices, self._diagpos = _full_pattern(pairs_ptr, pairs.j)
        self._values: dict = {}
        self._folded: dict = {}            # with walls: each operator's values on the folded pattern
        self._operators: dict = {}
        if ghosts is not None:
            self._fold_ptr, self._fold_idx, self._slot, real = _wall_pattern(
                self._indptr, self._indices, n, ghosts.mirror.astype(np.int64))
            ghost_counts = np.diff(self._indptr) - real
            self._ghost_rows = np.flatnonzero(ghost_counts)
            self._wall_parts = _WallParts(self._indices, real, ghost_counts[self._ghost_rows], n, ghosts.n)

    def _fold_arguments(self) -> tuple:
        """The value kernels' arguments that fold the walls in the same pass (none without walls)."""
        if self.ghosts is None:
            return np.zeros(0, np.int64), np.zeros(0), 0
        return self._slot, self.ghosts.sign.astype(np.float64), self._fold_idx.size

    @staticmethod
    def _matrix(indptr, indices, data, shape, fast: bool):
        """CSR arrays as a SparseOperator (``fast``) or a scipy matrix."""
        if fast:
            return SparseOperator.from_csr(indptr, indices, data, shape)
        return sp.csr_matrix((data, indices, indptr), shape=shape)

    def values(self, kind: tuple) -> np.ndarray:
        """The full (N × (N + G)) operator's values on the common pattern: ``("d", axis)`` or ``("laplacian",)``.

        Raises
        ------
        SceneError
            Where a correction matrix (Eq. 28) or a Laplacian's normalisation is singular.
        """
        if kind not in self._values:
            if kind[0] == "d":
                grad, folded, singular = _gradient_values(
                    self._ptr, self.pairs.j, self.pairs.dx, self._ratio, self._vol, self._correction,
                    self._diagpos, self._indices.size, *self._fold_arguments())
                if singular.any():
                    k = int(np.flatnonzero(singular)[0])
                    raise too_few_neighbours(k, self.particles.x[k])
                for a in range(self.particles.dim):
                    self._values["d", a] = grad[a]
                    self._folded["d", a] = folded[a]
                self._grad = grad
            elif kind == ("laplacian",):
                self.values(("d", 0))
                lap, folded, singular = _laplacian_values(
                    self._ptr, self.pairs.j, self.pairs.dx, self.pairs.r, self._ratio, self._vol,
                    self._diagpos, self._indptr, self._grad, self._indices, *self._fold_arguments())
                if singular.any():
                    k = int(np.flatnonzero(singular)[0])
                    raise SceneError(f"Brookshaw Laplacian of moved particles: the neighbours of particle {k} at "
                                     f"{self.particles.x[k].tolist()} do not span the second moments (too few of "
                                     f"them, or all in a line); increase particles.h_factor or use particles.h = "
                                     f"'adaptive'")
                self._values[kind] = lap
                self._folded[kind] = folded
            else:
                raise KeyError(kind)
        return self._values[kind]

    def operator(self, kind: tuple, scale: float = 1.0, fast: bool = False):
        """``scale ×`` the operator ``kind`` (see :meth:`values`) as the rest of the code applies it.

        ``fast``: made of :class:`~ssph_core.particles.spmm.SparseOperator` (for the right-hand
        side), else of scipy CSR matrices.
        """
        key = (kind, float(scale), bool(fast))
        if key not in self._operators:
            n = self.particles.n
            if self.ghosts is None:
                values = self.values(kind)
                self._operators[key] = self._matrix(self._indptr, self._indices,
                                                    values if scale == 1.0 else scale * values, (n, n), fast)
            elif scale != 1.0:       # the unscaled one, folded once, scaled (e.g. ν Δ and the ρ(Δ) estimate)
                self._operators[key] = self.operator(kind, 1.0, fast).scaled(float(scale))
            else:
                values = self.values(kind)
                self._operators[key] = StencilWallOperator(self, values, fast, self._folded[kind])
        return self._operators[key]

    def kernel_gradient_sums(self) -> np.ndarray:
        """``Σ_j ∇_i W_ij`` over each particle's real and ghost neighbours, shape (N, d) (the pairs' ``W'(r)/r``
        times ``x_i − x_j``, as :func:`sph.kernel_gradients`, without making the per-pair array; the
        zero-volume candidate ghosts left out, as the from-scratch ghosts do not have them)."""
        return _row_gradient_sums(self._ptr, self.pairs.j, self.pairs.dx, self._ratio, self._vol)

    def gradient(self) -> list:
        """Per-axis corrected SPH gradients (Eq. 27–28, 47) at this stage's positions (scipy parts)."""
        return [self.operator(("d", a)) for a in range(self.particles.dim)]

    def laplacian(self):
        """The moved particles' Brookshaw Laplacian (first moment removed, tensor-normalised; scipy parts)."""
        return self.operator(("laplacian",))


class MovingStencil:
    """The candidate neighbours of moving particles in a box, kept while they stay valid (module docstring).

    Parameters
    ----------
    kernel : Kernel
    lower, upper : ndarray, shape (d,)
    periodic : ndarray of bool, shape (d,)
    wall_axes : sequence of bool
        Per axis, whether its faces are Dirichlet walls (ghosts).
    correction : bool
        ``particles.correction``: the gradient's correction matrices (Eq. 27–28).
    keep_home : bool, optional
        Keep the first candidates (the lattice's) beside the current ones and go back to them where they
        fit again (``particles.remesh``: every step after a remesh starts on the lattice).

    Attributes
    ----------
    rebuilds : int
        How often the candidates were found again (the first time included).
    """

    def __init__(self, kernel, lower, upper, periodic, wall_axes, correction: bool, keep_home: bool = False):
        self.kernel, self.correction, self.keep_home = kernel, bool(correction), bool(keep_home)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.periodic = np.asarray(periodic, bool)
        self.walls = any(wall_axes)
        self.wall_axes = list(wall_axes)
        self.length = np.where(self.periodic, self.upper - self.lower, 1.0)
        self.rebuilds = 0
        self._ref = None
        self._home = None      # the first candidates (the lattice's): a remeshed run comes back to them

    def _reach(self, h_max: float) -> tuple[float, float]:
        radius = self.kernel.support * h_max
        return radius, SKIN_FRACTION * radius

    def needs_rebuild(self, x: np.ndarray, h_max: float) -> bool:
        """Whether the candidates may miss a pair or a ghost at positions ``x`` with largest smoothing length ``h_max``."""
        return not self._fits(self._ref, x, h_max)

    def _fits(self, ref, x: np.ndarray, h_max: float) -> bool:
        """Whether the candidates ``ref`` hold every pair and ghost at ``x`` (no particle moved half the skin)."""
        if ref is None or ref["n"] != x.shape[0]:
            return False
        shift = x - ref["x"]
        shift = np.where(self.periodic, shift - self.length * np.round(shift / self.length), shift)
        moved = float(np.sqrt(np.max(np.sum(shift * shift, axis=1)))) if x.shape[0] else 0.0
        return 2.0 * moved + self.kernel.support * max(0.0, h_max - ref["h"]) < ref["skin"]

    def _rebuild(self, x: np.ndarray, h_max: float) -> None:
        radius, skin = self._reach(h_max)
        n = x.shape[0]
        if self.walls:
            mirror, faces = box_ghost_candidates(x, self.lower, self.upper, self.wall_axes, radius + skin)
            xg = _ghost_positions(x[mirror], faces, _bounds(faces, self.lower, self.upper))
        else:
            mirror, faces, xg = np.zeros(0, np.int64), np.zeros((0, x.shape[1]), np.int8), np.zeros((0, x.shape[1]))
        tree, _ = box_tree(np.concatenate([x, xg]), self.lower, self.upper, self.periodic)
        ij = tree.query_pairs(radius + skin, output_type="ndarray")
        i = np.concatenate([ij[:, 0], ij[:, 1]])
        j = np.concatenate([ij[:, 1], ij[:, 0]])
        keep = i < n
        # rows sorted by scipy's COO → CSR (a counting sort) and each row's columns by sort_indices
        rows = sp.csr_matrix((np.ones(int(keep.sum()), np.int8), (i[keep], j[keep])), shape=(n, n + xg.shape[0]))
        rows.sort_indices()
        self._ref = {"n": n, "x": x.copy(), "h": h_max, "skin": skin, "mirror": mirror, "faces": faces,
                     "ptr": rows.indptr.astype(np.int64), "j": rows.indices.astype(np.int32)}
        if self._home is None and self.keep_home:
            self._home = self._ref
        self.rebuilds += 1

    def build(self, particles: ParticleSet) -> StencilBuild:
        """The neighbours, ghosts and (on request) operators of ``particles`` (moved, same count and order).

        Parameters
        ----------
        particles : ParticleSet
            Wrapped into the box on periodic axes; ``h_local`` per particle or None.

        Returns
        -------
        StencilBuild
        """
        x, n = particles.x, particles.n
        if self.needs_rebuild(x, particles.h):
            if self._fits(self._home, x, particles.h):       # back near the first positions (particles.remesh)
                self._ref = self._home
            else:
                self._rebuild(x, particles.h)
        ref = self._ref
        ghosts = box_ghosts(x, particles.volume, ref["mirror"], ref["faces"], self.lower, self.upper) \
            if self.walls else None
        x_all = x if ghosts is None else np.concatenate([x, ghosts.x])
        vol_all = particles.volume if ghosts is None else np.concatenate([particles.volume, ghosts.volume])
        if particles.h_local is None:
            hl = np.full(x_all.shape[0], particles.h)
        else:
            hl = particles.h_local if ghosts is None else np.concatenate([particles.h_local,
                                                                          particles.h_local[ghosts.mirror]])
        ptr, j, dx, r = _inside_pairs(ref["ptr"], ref["j"], x_all, hl, float(self.kernel.support), self.length,
                                      self.periodic)
        i = np.repeat(np.arange(n), np.diff(ptr))
        kind = _KERNEL_KINDS.get(self.kernel.name)
        if particles.h_local is None and kind is not None and BUILTIN_KERNELS[self.kernel.name] is self.kernel:
            scale = normalisation(self.kernel.sigma[particles.dim], particles.h, particles.dim + 1)
            ratio = _ratios(r, kind, scale, float(particles.h), particles.dim)
        else:
            hij = particles.h if particles.h_local is None else 0.5 * (hl[i] + hl[j])
            ratio = self.kernel.dW(r, hij, particles.dim) / np.where(r > 0, r, 1.0)
            coincident = np.flatnonzero(r == 0)   # a particle on a wall and its own ghost: the limit of W'(r)/r
            if coincident.size:
                h0 = np.broadcast_to(hij, r.shape)[coincident]
                ratio[coincident] = self.kernel.dW(1e-8 * h0, h0, particles.dim) / (1e-8 * h0)
        return StencilBuild(particles, ghosts, ptr, Pairs(i, j, dx, r), ratio, vol_all, self.correction)

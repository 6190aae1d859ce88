"""Remeshing moving particles back onto the scene's lattice (``particles.remesh``).

A compressive mean flow crowds moving particles: in ``burgers2d-random-viscosity``
at 128² they reach 54 neighbours each by t = 0.5 even with the strongest Fickian
shift that an explicit step allows (35 on the lattice), and every sparse product
and operator build grows with them (docs/stability.md#moving-particles).
Remeshing, as remeshed SPH and vortex methods do (Koumoutsakos 1997; Chaniotis,
Poulikakos & Koumoutsakos 2002, *J. Comput. Phys.* 182), puts the particles back
on the lattice every ``particles.remesh`` steps, with the fields they carry
interpolated there with the weights of Monaghan's (1985) M4' kernel, normalised and
corrected by the particles' SPH gradients (:class:`RemeshOperator`)::

    u(X_i) = Σ_j ŵ_ij (u_j − (x_j − X_i)·∇u_j),   ŵ_ij ∝ V_j M4'((X_i − x_j)/dx),  Σ_j ŵ_ij = 1

over the real particles and their wall ghosts (the odd extension, as every operator
sees them: ``u_g = sign_g u_mirror``, its gradient the mirror's reflected; walls
with Dirichlet data are refused, whose data's own gradient this does not build);
periodic axes wrap.  Memory: ``4^d (d + 2)`` numbers a particle while it is built
(about 2.5 kB in 3-D).  Particles on the lattice are left as
they are (``M4'(0) = 1``, ``M4'(±1) = M4'(±2) = 0``), linear fields come back
exactly, and the error on smoothly moved particles is second order in dx.  The
positions become the lattice's and the volumes the cell's.  Between remeshes the particles move as
without them (paper Alg. 3); ``particles.remesh = 0``, the default, never
remeshes, and builds nothing of this.  :class:`~.motion.Remesher` applies it to a
moving state (run every K steps by :func:`~.motion.remeshing`).
"""
from __future__ import annotations


import numba
import numpy as np
import scipy.sparse as sp

from ..errors import SceneError, StabilityError

#: M4' reaches two lattice spacings on each side.
REACH = 2.0

#: The least share of a full node's weight (1 on a lattice) that a node must get from the particles.
MIN_COVER = 0.1


class RemeshOperator:
    """Interpolation from sources at ``x`` (real particles and ghosts) onto the cell-centred lattice (Eq. R below).

    ``u(X_i) = Σ_j ŵ_ij (u_j − δ_ij · ∇u_j)``, ``ŵ_ij = w_ij / Σ_k w_ik``, ``w_ij = (V_j / V_cell) M4'((X_i − x_j)/dx)``,
    ``δ_ij = x_j − X_i`` (periodic axes: the nearest image).  Normalising (Shepard) keeps constants, and the
    gradient term cancels the first moment, so linear fields come back exactly on any particles; on particles
    displaced from the lattice by a smooth map the error is second order in dx.  (The plain M4' sum, without
    either, is exact for quadratics only on a translated lattice: on a stretched one its error is the stretch
    squared and does not fall with dx.)

    Parameters
    ----------
    x : ndarray, shape (S, d)
        Source positions.
    weight : ndarray, shape (S,)
        ``V_j / V_cell``.
    n_per_axis, lower, upper, periodic
        The lattice (:func:`~ssph_core.particles.sph.lattice`: node ``i`` of axis a at
        ``lower_a + (i + 1/2) dx_a``, C order).  Nodes outside a non-periodic axis are left out
        (a ghost's image stands in for them).

    Raises
    ------
    StabilityError
        When a node has no source within two spacings (the particles left a hole).
    """

    def __init__(self, x: np.ndarray, weight: np.ndarray, n_per_axis, lower, upper, periodic):
        n = np.asarray(n_per_axis, np.int64)
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        dx = (upper - lower) / n
        s = np.ascontiguousarray((np.asarray(x, float) - lower) / dx - 0.5)     # node i of axis a at s_a = i
        node, value, delta = _entries(s, np.ascontiguousarray(weight, np.float64), n,
                                      np.asarray(periodic, np.bool_), dx)
        self.nodes = int(np.prod(n))
        self.ptr, self.col, self.share, self.delta, empty, cover = _rows(node, value, delta, self.nodes, MIN_COVER)
        if empty >= 0:
            raise StabilityError(f"remeshing: lattice node {empty} gets {cover:.3g} of a full node's weight from the "
                                 f"particles within {REACH:g} spacings (at least {MIN_COVER:g} needed: the motion "
                                 f"opened a hole); remesh more often (a smaller particles.remesh) or use "
                                 f"particles.shifting")
        self.shape = (self.nodes, x.shape[0])

    @property
    def matrix(self) -> sp.csr_matrix:
        """The normalised weights ``ŵ`` as a sparse matrix (nodes, S)."""
        return sp.csr_matrix((self.share, self.col, self.ptr), shape=self.shape)

    @property
    def moments(self) -> list:
        """``ŵ_ij δ_ij,a`` per axis, as sparse matrices (nodes, S)."""
        return [sp.csr_matrix((self.share * self.delta[:, a], self.col, self.ptr), shape=self.shape)
                for a in range(self.delta.shape[1])]

    def apply(self, values: np.ndarray, gradients: list, ghosts=None, data=None) -> np.ndarray:
        """The lattice values (nodes, C) from the sources' ``values`` and gradients (per axis).

        Without ``ghosts`` every source's: (S, C) each.  With ``ghosts`` ``(mirror, sign, flip)`` (G,), (G,),
        (G, d), the real particles' only, (N, C) each: source ``N + g`` is ghost g, of value
        ``sign_g values[mirror_g] + data_g`` (``data``: (G, C), or None for zero wall data) and gradient
        ``sign_g flip_g,a gradients[a][mirror_g]`` (the mirror's, reflected), read in place.
        """
        values = np.ascontiguousarray(values, np.float64)
        grads = np.ascontiguousarray(np.stack(gradients), np.float64)
        out = np.empty((self.nodes, values.shape[1]))
        if ghosts is None:
            mirror, sign, flip = np.zeros(0, np.int64), np.zeros(0), np.zeros((0, grads.shape[0]))
        else:
            mirror, sign, flip = (np.ascontiguousarray(a) for a in ghosts)
        wall = np.zeros((0, values.shape[1])) if data is None else np.ascontiguousarray(data, np.float64)
        _apply(self.ptr, self.col, self.share, self.delta, values, grads, values.shape[0],
               mirror.astype(np.int64), sign.astype(np.float64), flip.astype(np.float64), wall, out)
        return out


@numba.njit(cache=True, inline="always")
def _m4(a):
    """Monaghan's M4' kernel at ``a`` (in lattice spacings): 1 − 5a²/2 + 3|a|³/2 within 1, (2 − |a|)²(1 − |a|)/2
    within 2, 0 beyond."""
    a = abs(a)
    if a < 1.0:
        return 1.0 - 2.5 * a * a + 1.5 * a * a * a
    if a < 2.0:
        return 0.5 * (2.0 - a) * (2.0 - a) * (1.0 - a)
    return 0.0


def m4prime(s: np.ndarray) -> np.ndarray:
    """:func:`_m4` elementwise on an array (lattice spacings)."""
    return np.vectorize(_m4, otypes=[float])(np.asarray(s, float))


@numba.njit(cache=True, parallel=True)
def _entries(s, weight, n, periodic, dx):
    """Per source and each of its 4^d nearest nodes: the node (−1: outside a wall axis or zero weight), the weight
    ``V_j/V_cell · Π_a M4'(s_a − i_a)`` and ``δ = x_j − X_i`` (the node's own image)."""
    count, d = s.shape
    k_all = 4 ** d
    node = np.full((count, k_all), -1, np.int64)
    value = np.zeros((count, k_all))
    delta = np.zeros((count, k_all, d))
    for j in numba.prange(count):
        for k in range(k_all):
            w = weight[j]
            flat = 0
            inside = True
            code = k
            for a in range(d):
                o = code % 4
                code //= 4
                i = np.int64(np.floor(s[j, a])) - 1 + o
                off = s[j, a] - i
                w *= _m4(off)
                delta[j, k, a] = off * dx[a]
                if periodic[a]:
                    i = i % n[a]
                elif i < 0 or i >= n[a]:
                    inside = False
                flat = flat * n[a] + i
            if inside and w != 0.0:
                node[j, k] = flat
                value[j, k] = w
    return node, value, delta


@numba.njit(cache=True)
def _rows(node, value, delta, nodes, least):
    """The entries sorted by node (a counting sort) and normalised per node; the first node whose total weight is
    below ``least`` (−1: none) and that total."""
    count, k_all, d = delta.shape
    ptr = np.zeros(nodes + 1, np.int64)
    for j in range(count):
        for k in range(k_all):
            if node[j, k] >= 0:
                ptr[node[j, k] + 1] += 1
    for i in range(nodes):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    col = np.empty(ptr[nodes], np.int64)
    share = np.empty(ptr[nodes])
    dl = np.empty((ptr[nodes], d))
    total = np.zeros(nodes)
    for j in range(count):
        for k in range(k_all):
            i = node[j, k]
            if i >= 0:
                e = fill[i]
                fill[i] += 1
                col[e] = j
                share[e] = value[j, k]
                total[i] += value[j, k]
                for a in range(d):
                    dl[e, a] = delta[j, k, a]
    empty = -1
    cover = 0.0
    for i in range(nodes):
        if total[i] < least:
            if empty < 0:
                empty = i
                cover = total[i]
            continue
        for e in range(ptr[i], ptr[i + 1]):
            share[e] /= total[i]
    return ptr, col, share, dl, empty, cover


@numba.njit(cache=True, parallel=True)
def _apply(ptr, col, share, delta, values, grads, n_real, mirror, sign, flip, wall, out):
    """``out[i] = Σ_e share_e (v[col_e] − Σ_a delta_e,a g_a[col_e])`` over node i's entries; a source
    ``j ≥ n_real`` is ghost ``j − n_real``: ``v = sign values[mirror] + wall``, ``g_a = sign flip_a grads[a, mirror]``."""
    nodes, size = out.shape
    d = grads.shape[0]
    has_wall = wall.shape[0] > 0
    for i in numba.prange(nodes):
        for c in range(size):
            out[i, c] = 0.0
        for e in range(ptr[i], ptr[i + 1]):
            j = col[e]
            w = share[e]
            if j < n_real:
                for c in range(size):
                    out[i, c] += w * values[j, c]
                for a in range(d):
                    wd = w * delta[e, a]
                    for c in range(size):
                        out[i, c] -= wd * grads[a, j, c]
            else:
                g = j - n_real
                m = mirror[g]
                ws = w * sign[g]
                for c in range(size):
                    out[i, c] += ws * values[m, c]
                if has_wall:
                    for c in range(size):
                        out[i, c] += w * wall[g, c]
                for a in range(d):
                    wd = ws * flip[g, a] * delta[e, a]
                    for c in range(size):
                        out[i, c] -= wd * grads[a, m, c]


def check_remesh(scene, particles, kernel_support: float, on_lattice: bool, moves: bool, walls: bool) -> None:
    """Refuse ``particles.remesh`` where it cannot work (SceneError naming the key and what to do)."""
    part = scene.data["particles"]
    every = part["remesh"]
    if not every:
        return
    if not moves:
        raise SceneError(f"particles.remesh = {every}: remeshing puts moving particles back on the lattice; with "
                         f"particles.motion = 'fixed' they never leave it (set particles.remesh = 0, or "
                         f"particles.motion = 'mean')")
    if not on_lattice:
        raise SceneError(f"particles.remesh = {every}: remeshing needs the scene's own particle lattice, and these "
                         f"particles are not it (domain.shapes, particles.file, or particles given to Problem); "
                         f"set particles.remesh = 0")
    dom = scene.data["domain"]
    dx = (np.asarray(dom["upper"], float) - np.asarray(dom["lower"], float)) / np.asarray(part["n"], float)
    if walls and kernel_support * particles.h < REACH * float(dx.max()):
        least = REACH * float(dx.max()) / (kernel_support * particles.h) * part["h_factor"]
        raise SceneError(f"particles.remesh = {every}: the M4' kernel reaches {REACH:g} spacings "
                         f"({REACH * dx.max():.3g}) beyond the walls, but the ghosts only "
                         f"{kernel_support * particles.h:.3g} (the kernel support); raise particles.h_factor "
                         f"to at least {least:.3g}")
    if walls and scene.data["boundary"]:
        raise SceneError(f"particles.remesh = {every}: the walls carry Dirichlet data for "
                         f"{', '.join(sorted(scene.data['boundary']))}; remeshing reflects the particles' gradients "
                         f"into the ghosts, which is exact for zero wall data only (the data's own gradient along "
                         f"the wall is not built); set particles.remesh = 0 or remove [boundary]")

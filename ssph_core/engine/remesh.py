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

over the real particles and their wall ghosts (the odd extension with the wall
data, as every operator sees them: ``u_g = sign_g u_mirror + data``, its gradient
the mirror's reflected; the data's own gradient along the wall is left out, exact
for constant wall data); periodic axes wrap.  Particles on the lattice are left as
they are (``M4'(0) = 1``, ``M4'(±1) = M4'(±2) = 0``), linear fields come back
exactly, and the error on smoothly moved particles is second order in dx.  The
positions become the lattice's and the volumes the cell's.  Between remeshes the particles move as
without them (paper Alg. 3); ``particles.remesh = 0``, the default, never
remeshes, and builds nothing of this.
"""
from __future__ import annotations


import numba
import numpy as np
import scipy.sparse as sp

from ..contract.terms import Derivative
from ..errors import SceneError, StabilityError
from ..particles.walls import WallOperator

#: M4' reaches two lattice spacings on each side.
REACH = 2.0


def m4prime(s: np.ndarray) -> np.ndarray:
    """Monaghan's M4' kernel at ``s`` (in lattice spacings): 1 − 5s²/2 + 3|s|³/2 within 1, (2 − |s|)²(1 − |s|)/2 within 2."""
    a = np.abs(s)
    inner = 1.0 - 2.5 * a * a + 1.5 * a * a * a
    outer = 0.5 * (2.0 - a) ** 2 * (1.0 - a)
    return np.where(a < 1.0, inner, np.where(a < 2.0, outer, 0.0))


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
        self.ptr, self.col, self.share, self.delta, empty = _rows(node, value, delta, self.nodes)
        if empty >= 0:
            raise StabilityError(f"remeshing: lattice node {empty} has no particle within {REACH:g} spacings "
                                 f"(the motion opened a hole); remesh more often (a smaller particles.remesh) or "
                                 f"use particles.shifting")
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

    def apply(self, values: np.ndarray, gradients: list) -> np.ndarray:
        """The lattice values (nodes, C) from the sources' ``values`` (S, C) and gradients (per axis, (S, C))."""
        out = np.empty((self.nodes, values.shape[1]))
        _apply(self.ptr, self.col, self.share, self.delta, np.ascontiguousarray(values, np.float64),
               np.ascontiguousarray(np.stack(gradients), np.float64), out)
        return out


@numba.njit(cache=True, inline="always")
def _m4(a):
    a = abs(a)
    if a < 1.0:
        return 1.0 - 2.5 * a * a + 1.5 * a * a * a
    if a < 2.0:
        return 0.5 * (2.0 - a) * (2.0 - a) * (1.0 - a)
    return 0.0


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
def _rows(node, value, delta, nodes):
    """The entries sorted by node (a counting sort) and normalised per node; the first node without any (−1: none)."""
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
    for i in range(nodes):
        if total[i] <= 0.0:
            if empty < 0:
                empty = i
            continue
        for e in range(ptr[i], ptr[i + 1]):
            share[e] /= total[i]
    return ptr, col, share, dl, empty


@numba.njit(cache=True, parallel=True)
def _apply(ptr, col, share, delta, values, grads, out):
    """``out[i] = Σ_e share_e (values[col_e] − Σ_a delta_e,a grads[a, col_e])`` over node i's entries."""
    nodes, size = out.shape
    d = grads.shape[0]
    for i in numba.prange(nodes):
        for c in range(size):
            out[i, c] = 0.0
        for e in range(ptr[i], ptr[i + 1]):
            j = col[e]
            w = share[e]
            for c in range(size):
                out[i, c] += w * values[j, c]
            for a in range(d):
                wd = w * delta[e, a]
                for c in range(size):
                    out[i, c] -= wd * grads[a, j, c]


def check_remesh(scene, particles, kernel_support: float, on_lattice: bool, moves: bool) -> None:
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
        raise SceneError(f"particles.remesh = {every}: remeshing needs the scene's own particle lattice "
                         f"(not domain.shapes or particles.file); set particles.remesh = 0")
    dom = scene.data["domain"]
    dx = (np.asarray(dom["upper"], float) - np.asarray(dom["lower"], float)) / np.asarray(part["n"], float)
    walls = dom["walls"] == "dirichlet" and not all(dom["periodic"])
    if walls and kernel_support * particles.h < REACH * float(dx.max()):
        raise SceneError(f"particles.remesh = {every}: the M4' kernel reaches {REACH:g} spacings "
                         f"({REACH * dx.max():.3g}) beyond the walls, but the ghosts only "
                         f"{kernel_support * particles.h:.3g} (the kernel support); raise particles.h_factor")


class Remesher:
    """Puts a moving state's particles back on the lattice (see the module docstring); counts what it did.

    Parameters
    ----------
    problem : Problem
        The fixed-particle problem (its particles are the lattice).
    algebra : Algebra
    cache : MovedProblems
        The run's moved problems: the ghosts and wall data at the particles' positions come from there.
    """

    def __init__(self, problem, algebra, cache):
        from . import motion                   # motion imports the rhs machinery; remesh stays import-light
        self.motion, self.problem, self.algebra, self.cache = motion, problem, algebra, cache
        self.shared = motion.shared_motion(algebra)
        dom = problem.scene.data["domain"]
        self.lattice = (problem.scene.data["particles"]["n"], dom["lower"], dom["upper"], dom["periodic"])
        self.cell = float(np.prod((np.asarray(dom["upper"], float) - np.asarray(dom["lower"], float))
                                  / np.asarray(self.lattice[0], float)))
        self.count = 0
        self.largest_shift = 0.0            # the largest distance a particle came back, over all remeshes

    def _column(self, t: float, u: np.ndarray, x: np.ndarray, volume: np.ndarray, column) -> np.ndarray:
        """The fields ``u`` (F, N, C) of particles at ``x`` with ``volume`` on the lattice (:class:`RemeshOperator`)."""
        moved, alg = self.cache.get(self.problem, self.algebra, np.ascontiguousarray(x, np.float64),
                                    np.ascontiguousarray(volume, np.float64), column)
        ops, dim = moved.operators, self.problem.scene.dim
        ghosts = ops.ghosts()
        walled = ghosts is not None and ghosts.n > 0
        if walled:
            gvol = volume[ghosts.mirror] if ghosts.volume is None else ghosts.volume
            src, vol = np.concatenate([x, ghosts.x]), np.concatenate([volume, gvol])
            # a ghost's gradient is its mirror's reflected: ∇u_g = sign_g R ∇u_m (R flips the mirrored axes)
            flips = [np.where(np.abs(ghosts.x[:, a] - x[ghosts.mirror, a]) > 0, -1.0, 1.0) for a in range(dim)]
        else:
            src, vol = x, volume
        remesh = RemeshOperator(src, vol / self.cell, *self.lattice)
        out = np.empty_like(u)
        for k, field in enumerate(self.problem.fields):
            data = alg.boundary(field, t) if walled else None
            values, grads = u[k], []
            for a in range(dim):
                op = ops.fast_operator(Derivative((field,), a))
                grads.append(op.apply(u[k], data) if isinstance(op, WallOperator) else op @ u[k])
            if walled:
                image = ghosts.sign[:, None] * values[ghosts.mirror]
                values = np.concatenate([values, image if data is None else image + data])
                grads = [np.concatenate([g, (ghosts.sign * flips[a])[:, None] * g[ghosts.mirror]])
                         for a, g in enumerate(grads)]
            out[k] = remesh.apply(values, grads)
        gone = x - self.problem.particles.x
        box = np.asarray(self.lattice[2], float) - np.asarray(self.lattice[1], float)
        gone = np.where(np.asarray(self.lattice[3], bool), gone - box * np.round(gone / box), gone)   # periodic: nearest image
        self.largest_shift = max(self.largest_shift, float(np.abs(gone).max()))
        return out

    def __call__(self, t: float, state: np.ndarray) -> np.ndarray:
        """The state at time ``t`` with its particles on the lattice (a new array)."""
        p, motion = self.problem, self.motion
        lattice_rows = np.concatenate([p.particles.x, np.log(p.particles.volume)[:, None]], axis=1)   # (N, d + 1)
        if state.ndim == 1:                   # the shared motion: one set of positions
            x, volume = motion.shared_positions(p, state)
            new = state.copy()
            fields = motion.fields_of(p, new)
            fields[:] = self._column(t, motion.fields_of(p, state), x, volume, None)
            motion.motion_of(p, new)[:] = lattice_rows
            if self.cache.pinned_key is None:     # the lattice's operators, kept: each step after a remesh starts there
                self.cache.pin(*(np.ascontiguousarray(a, np.float64) for a in motion.shared_positions(p, new)))
        else:                                 # samples: every column moves on its own
            nf, d = len(p.fields), p.scene.dim
            new = state.copy()
            for c in range(state.shape[2]):
                x = np.ascontiguousarray(state[nf:nf + d, :, c].T)
                with np.errstate(over="ignore"):
                    volume = np.exp(state[nf + d, :, c])
                new[:nf, :, c:c + 1] = self._column(t, state[:nf, :, c:c + 1], x, volume, c)
            new[nf:, :, :] = lattice_rows.T[:, :, None]
        self.count += 1
        return new

    def describe(self) -> dict:
        """For ``meta["motion"]``: how often the run remeshed and how far the particles had gone."""
        every = self.problem.scene.data["particles"]["remesh"]
        return {"remesh": every, "remeshes": self.count, "remesh_largest_return": self.largest_shift,
                "remesh_kernel": "M4' (Monaghan 1985), normalised and gradient-corrected, real particles and wall ghosts"}


def remeshing(step, remesher: Remesher, every: int, dt: float):
    """``step`` followed, after every ``every``-th step (counted from t = 0 by the step's time), by ``remesher``."""
    def stepped(rhs, t, u, h):
        out = step(rhs, t, u, h)
        n = int(round((t + h) / dt))
        if n % every == 0:
            out = remesher(t + h, out)
        return out
    return stepped

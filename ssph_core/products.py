"""numba kernels for the Galerkin product of two expanded fields.

``z_{n,k} = Σ_{i,j} E[Φ_i Φ_j Φ_k] x_{n,i} y_{n,j}`` for every particle n, with
the triple tensor stored as its non-zeros (i, j, k, value).  This is the
Galerkin projection of a quadratic term such as ``u ∂u/∂x`` (paper App. B,
B.1.2).

The kernel works on blocks of 64 particles transposed to (P, 64), so that the
innermost loop runs over particles with unit stride and vectorises; blocks are
spread over the cores for large particle counts.  Measured here (2 cores)
against a naive particle-by-particle loop (~0.9 GFMA/s) and a pseudo-spectral
product through tensor Gauss nodes: P = 10, N = 512: 0.021 ms blocked vs
0.073 naive vs 0.035 pseudo-spectral; P = 56, N = 16384: 9.1 ms (serial) vs
35.5 vs 370.  The blocked triple-tensor kernel is used everywhere.  Compiled
once and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numba
import numpy as np

BLOCK = 64
PARALLEL_MIN_PARTICLES = 4096
PARALLEL_MIN_WORK = 2_000_000     # multiply-adds per call below which threads cost more than they save


@numba.njit(cache=True, inline="always", fastmath={"contract"})
def _block(xs, ys, scales, ti, tj, tk, tv, out, n0):
    """``out[n0:n0+64] = Σ_q scales[q] · (xs[q] ⊛ ys[q])`` on one block of particles.

    The innermost loop runs over the block's 64 particles with a fixed trip
    count on row views, which LLVM vectorises (the earlier form, indexing
    ``ob[k, b]`` up to a variable count, compiled to scalar code: 3.6 vs
    4.3 GFMA/s serial at P = 56).  In a short last block the columns past
    the particles are zeros and are not written out.
    """
    n_particles, size = out.shape
    nb = min(BLOCK, n_particles - n0)
    xb = np.zeros((size, BLOCK))
    yb = np.zeros((size, BLOCK))
    ob = np.zeros((size, BLOCK))
    for q in range(len(xs)):
        x = xs[q]
        y = ys[q]
        s = scales[q]
        for b in range(nb):
            for p in range(size):
                xb[p, b] = x[n0 + b, p]
                yb[p, b] = s * y[n0 + b, p]
        for e in range(tv.shape[0]):
            orow = ob[tk[e]]
            xrow = xb[ti[e]]
            yrow = yb[tj[e]]
            v = tv[e]
            for b in range(BLOCK):
                orow[b] += v * xrow[b] * yrow[b]
    for b in range(nb):
        for p in range(size):
            out[n0 + b, p] = ob[p, b]


@numba.njit(cache=True)
def _galerkin_product(xs, ys, scales, ti, tj, tk, tv, out):
    for n0 in range(0, out.shape[0], BLOCK):
        _block(xs, ys, scales, ti, tj, tk, tv, out, n0)
    return out


@numba.njit(cache=True, parallel=True)
def _galerkin_product_parallel(xs, ys, scales, ti, tj, tk, tv, out):
    n_blocks = (out.shape[0] + BLOCK - 1) // BLOCK
    for blk in numba.prange(n_blocks):
        _block(xs, ys, scales, ti, tj, tk, tv, out, blk * BLOCK)
    return out


class TripleProduct:
    """Apply the sparse triple tensor to pairs of (N, P) coefficient arrays."""

    def __init__(self, i, j, k, v, size: int):
        self.i = np.ascontiguousarray(i, np.int64)
        self.j = np.ascontiguousarray(j, np.int64)
        self.k = np.ascontiguousarray(k, np.int64)
        self.v = np.ascontiguousarray(v, np.float64)
        self.size = size

    @property
    def nnz(self) -> int:
        return int(self.v.size)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.sum([(x, y)], [1.0])

    def sum(self, pairs, scales, out: np.ndarray | None = None) -> np.ndarray:
        """``Σ_q scales[q] · (x_q ⊛ y_q)`` in one pass (a sum of quadratic terms, e.g. ``−u ∂x u − v ∂y u``)."""
        xs = tuple(np.ascontiguousarray(x) for x, _ in pairs)
        ys = tuple(np.ascontiguousarray(y) for _, y in pairs)
        n = xs[0].shape[0]
        if out is None:
            out = np.empty((n, self.size))
        parallel = n >= PARALLEL_MIN_PARTICLES and n * self.nnz * len(pairs) >= PARALLEL_MIN_WORK
        kernel = _galerkin_product_parallel if parallel else _galerkin_product
        return kernel(xs, ys, np.asarray(scales, float), self.i, self.j, self.k, self.v, out)

    def compile(self, terms: int = 1) -> None:
        """Trigger (or load from cache) the compilation of both kernels for sums of ``terms`` products."""
        z = np.zeros((1, self.size))
        for count in sorted({1, int(terms)}):
            pairs = [(z, z)] * count
            xs, ys = tuple(x for x, _ in pairs), tuple(y for _, y in pairs)
            _galerkin_product(xs, ys, np.ones(count), self.i, self.j, self.k, self.v, np.empty_like(z))
            _galerkin_product_parallel(xs, ys, np.ones(count), self.i, self.j, self.k, self.v, np.empty_like(z))


@numba.njit(cache=True, parallel=True, fastmath={"contract"})
def _field_coupling(x, mean, modes, ci, cj, cv, cm, out):
    """``out[n] = mean[n] x[n] + Σ_m modes[n, m] (C_m x[n])`` for every particle n (rows in parallel)."""
    n_particles, size = x.shape
    for n in numba.prange(n_particles):
        a = mean[n]
        for p in range(size):
            out[n, p] = a * x[n, p]
        for e in range(cv.shape[0]):
            out[n, ci[e]] += modes[n, cm[e]] * cv[e] * x[n, cj[e]]
    return out


class FieldCoupling:
    """A KL random-field coefficient acting on PC coefficients (paper Eq. 29 in Eq. 23).

    ``a(x, ξ) = ā(x) + Σ_m c_m(x) ξ_m`` multiplies a field u as
    ``(a u)_i = ā u_i + Σ_m c_m Σ_j E[ξ_m Φ_i Φ_j] u_j`` at each particle: the
    sparse ``E[ξ_m Φ_i Φ_j]`` of all modes in one list of non-zeros, applied
    row by row in one pass (the earlier form, one scipy product per mode on
    transposed arrays, cost ~60 ms per application at 128², P = 56, 5 modes).
    """

    def __init__(self, mean: np.ndarray, modes: np.ndarray, couplings):
        self.mean = np.ascontiguousarray(mean, np.float64)
        self.modes = np.ascontiguousarray(modes, np.float64)
        rows, cols, vals, which = [], [], [], []
        for m, mat in enumerate(couplings):
            coo = mat.tocoo()
            rows.append(coo.row)
            cols.append(coo.col)
            vals.append(coo.data)
            which.append(np.full(coo.nnz, m))
        cat = (lambda parts, dtype: np.ascontiguousarray(np.concatenate(parts) if parts else np.zeros(0), dtype))
        self.ci, self.cj, self.cm = cat(rows, np.int64), cat(cols, np.int64), cat(which, np.int64)
        self.cv = cat(vals, np.float64)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float64)
        return _field_coupling(x, self.mean, self.modes, self.ci, self.cj, self.cv, self.cm, np.empty_like(x))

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
35.5 vs 370.  The blocked triple-tensor kernel is the generic one, used
everywhere; for small bases a run may instead use kernels generated for its
tensor (:mod:`ssph_core.stochastic.generated`, :meth:`TripleProduct.specialise`; 1.9x
faster at P = 21).  Compiled once and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numba
import numpy as np

from . import generated

BLOCK = 64
PARALLEL_MIN_PARTICLES = 4096
PARALLEL_MIN_WORK = 2_000_000     # multiply-adds per call below which threads cost more than they save


@numba.njit(cache=True, inline="always", fastmath={"contract"})
def _block(xs, ys, scales, ti, tj, tk, tv, outs, n0):
    """``outs[f][n0:n0+64] = Σ_q scales[fQ+q] · (xs[q] ⊛ ys[fQ+q])`` on one block of particles.

    F outputs share the Q left operands ``xs`` (``−u ∂x u − v ∂y u`` and
    ``−u ∂x v − v ∂y v`` share u, v), which are transposed once per block.
    The innermost loop runs over the block's 64 particles with a fixed trip
    count on row views, which LLVM vectorises (the earlier form, indexing
    ``ob[k, b]`` up to a variable count, compiled to scalar code: 3.6 vs
    4.3 GFMA/s serial at P = 56).  In a short last block the columns past
    the particles are zeros and are not written out.
    """
    n_out = len(outs)
    n_pairs = len(xs)
    n_particles, size = outs[0].shape
    nb = min(BLOCK, n_particles - n0)
    xb = np.zeros((n_pairs, size, BLOCK))
    yb = np.zeros((n_out * n_pairs, size, BLOCK))
    ob = np.zeros((n_out, size, BLOCK))
    for q in range(n_pairs):
        x = xs[q]
        for b in range(nb):
            for p in range(size):
                xb[q, p, b] = x[n0 + b, p]
    for q in range(n_out * n_pairs):
        y = ys[q]
        s = scales[q]
        for b in range(nb):
            for p in range(size):
                yb[q, p, b] = s * y[n0 + b, p]
    for e in range(tv.shape[0]):
        i = ti[e]
        j = tj[e]
        k = tk[e]
        v = tv[e]
        for f in range(n_out):
            orow = ob[f, k]
            for q in range(n_pairs):
                xrow = xb[q, i]
                yrow = yb[f * n_pairs + q, j]
                for b in range(BLOCK):
                    orow[b] += v * xrow[b] * yrow[b]
    for f in range(n_out):
        out = outs[f]
        for b in range(nb):
            for p in range(size):
                out[n0 + b, p] = ob[f, p, b]


@numba.njit(cache=True)
def _galerkin_product(xs, ys, scales, ti, tj, tk, tv, outs):
    """:func:`_block` over all blocks of particles, one thread."""
    for n0 in range(0, outs[0].shape[0], BLOCK):
        _block(xs, ys, scales, ti, tj, tk, tv, outs, n0)
    return outs


@numba.njit(cache=True, parallel=True)
def _galerkin_product_parallel(xs, ys, scales, ti, tj, tk, tv, outs):
    """:func:`_block` over all blocks of particles, blocks over the threads."""
    n_blocks = (outs[0].shape[0] + BLOCK - 1) // BLOCK
    for blk in numba.prange(n_blocks):
        _block(xs, ys, scales, ti, tj, tk, tv, outs, blk * BLOCK)
    return outs


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Whether two arrays are views of the same data (``x ⊛ x``), e.g. two ``U[0]``."""
    if x is y:
        return True
    return (x.base is not None and x.base is y.base and x.shape == y.shape and x.strides == y.strides
            and x.__array_interface__["data"][0] == y.__array_interface__["data"][0])


def _overlaps(outs, inputs) -> bool:
    """Whether an output may share memory with an input (the generic kernel copes: it reads a block first)."""
    return any(np.may_share_memory(o, a) for o in outs for a in inputs)


def _generated_pairs(gen, pairs, scales, out) -> None:
    """``out = Σ_q scales[q] · (x_q ⊛ y_q)`` through a generated module (``x ⊛ x`` by its square kernel)."""
    for q, (x, y) in enumerate(pairs):
        if _same(x, y):
            gen.square(x, float(scales[q]), out, q > 0)
        else:
            gen.product(x, y, float(scales[q]), out, q > 0)


class TripleProduct:
    """Apply the sparse triple tensor to pairs of (N, P) coefficient arrays.

    Parameters
    ----------
    i, j, k : array_like of int, shape (nnz,)
        Indices of the non-zeros of ``E[Φ_i Φ_j Φ_k]``.
    v : array_like of float, shape (nnz,)
        Their values.
    size : int
        P, the basis size.
    """

    def __init__(self, i, j, k, v, size: int):
        self.i = np.ascontiguousarray(i, np.int64)
        self.j = np.ascontiguousarray(j, np.int64)
        self.k = np.ascontiguousarray(k, np.int64)
        self.v = np.ascontiguousarray(v, np.float64)
        self.size = size
        self.generated = None      # kernels unrolled for this tensor (:meth:`specialise`)

    def specialise(self) -> bool:
        """Use kernels generated for this tensor (:mod:`ssph_core.stochastic.generated`) for serial-sized calls.

        Worth it for small bases (P ≤ ``generated.MAX_SIZE``): 1.9–3.5x faster
        than the generic kernel; the first use per tensor compiles for a few
        seconds, later processes load it from the disk cache.  Returns whether
        the generated kernels are in use.

        Returns
        -------
        bool
            True if the generated kernels are in use.
        """
        if self.generated is None and 0 < self.size <= generated.MAX_SIZE and self.nnz:
            self.generated = generated.load(self.i, self.j, self.k, self.v, self.size)
        return self.generated is not None

    @property
    def nnz(self) -> int:
        """Number of non-zeros of the tensor."""
        return int(self.v.size)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The Galerkin product ``x ⊛ y``.

        Parameters
        ----------
        x, y : ndarray, shape (N, P)
            Coefficients of the two fields.

        Returns
        -------
        ndarray, shape (N, P)
            ``z_{n,k} = Σ_{i,j} E[Φ_i Φ_j Φ_k] x_{n,i} y_{n,j}``.
        """
        return self.sum([(x, y)], [1.0])

    def sum(self, pairs, scales, out: np.ndarray | None = None) -> np.ndarray:
        """``Σ_q scales[q] · (x_q ⊛ y_q)`` in one pass (a sum of quadratic terms, e.g. ``−u ∂x u − v ∂y u``).

        Parameters
        ----------
        pairs : sequence of (ndarray, ndarray)
            The operands ``(x_q, y_q)``, each (N, P).
        scales : sequence of float
            One factor per pair.
        out : ndarray, shape (N, P), optional
            C-contiguous float64 output, written and returned.

        Returns
        -------
        ndarray, shape (N, P)
            The sum.

        Raises
        ------
        ValueError
            If ``out`` is not a C-contiguous float64 array (from :meth:`sums`).
        """
        if self.generated is not None:
            done = self._generated_sum(pairs, scales, out)
            if done is not None:
                return done
        xs = [x for x, _ in pairs]
        n = np.shape(xs[0])[0]
        if out is None:
            out = np.empty((n, self.size))
        self.sums(xs, [[y for _, y in pairs]], [scales], [out])
        return out

    def _generated_sum(self, pairs, scales, out):
        """:meth:`sum` through the generated kernels, with the fewest checks; None where they do not
        apply (other dtypes or layouts, a parallel-sized call, an output overlapping an input)."""
        arrays = [a for pair in pairs for a in pair]
        n = arrays[0].shape[0]
        if n >= PARALLEL_MIN_PARTICLES or len(scales) != len(pairs):
            return None
        for a in arrays:
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                return None
        if out is None:
            out = np.empty((n, self.size))
        elif out.dtype != np.float64 or not out.flags.c_contiguous or _overlaps((out,), arrays):
            return None
        _generated_pairs(self.generated, pairs, scales, out)
        return out

    def sums(self, xs, ys, scales, outs) -> list:
        """Several outputs sharing their left operands in one pass.

        ``outs[f] = Σ_q scales[f][q] · (xs[q] ⊛ ys[f][q])``; with two fields
        (2-D Burgers: ``−u ∂x u − v ∂y u`` and ``−u ∂x v − v ∂y v``) this is
        ~10 % faster than two calls of :meth:`sum` (measured serially, P = 56,
        N = 16384: 30.3 vs 33.0 ms), as u and v are read and transposed once.

        Parameters
        ----------
        xs : sequence of ndarray, shape (N, P) each
            The Q left operands.
        ys : sequence of sequences of ndarray
            ``ys[f]``: the Q right operands of output f.
        scales : sequence of sequences of float
            ``scales[f]``: Q factors.
        outs : sequence of ndarray, shape (N, P) each
            C-contiguous float64 outputs, written.

        Returns
        -------
        list of ndarray
            ``outs``.

        Raises
        ------
        ValueError
            If a row of ``ys`` has not one operand per ``xs``, ``scales`` or ``outs`` has not one entry
            per row of ``ys``, or an output is not C-contiguous float64.
        """
        xs = tuple(np.ascontiguousarray(x, np.float64) for x in xs)
        flat_y = tuple(np.ascontiguousarray(y, np.float64) for row in ys for y in row)
        if any(len(row) != len(xs) for row in ys) or len(scales) != len(ys) or len(outs) != len(ys):
            raise ValueError("sums: every output needs one right operand and one scale per left operand")
        flat_s = np.asarray([s for row in scales for s in row], np.float64)
        outs = tuple(outs)
        for o in outs:
            if not (o.flags.c_contiguous and o.dtype == np.float64):
                raise ValueError("sums: outputs must be C-contiguous float64 arrays")
        n = xs[0].shape[0]
        parallel = n >= PARALLEL_MIN_PARTICLES and n * self.nnz * len(flat_y) >= PARALLEL_MIN_WORK
        if self.generated is not None and not parallel and not _overlaps(outs, xs + flat_y):
            for f, out in enumerate(outs):   # (the generated kernel writes before reading later operands)
                q = len(xs)
                _generated_pairs(self.generated, list(zip(xs, flat_y[f * q:(f + 1) * q])), flat_s[f * q:(f + 1) * q],
                                 out)
            return list(outs)
        kernel = _galerkin_product_parallel if parallel else _galerkin_product
        kernel(xs, flat_y, flat_s, self.i, self.j, self.k, self.v, outs)
        return list(outs)

    def compile(self, terms: int = 1, outputs: int = 1) -> None:
        """Trigger (or load from cache) the kernels for sums of ``terms`` products into 1 and ``outputs`` arrays.

        Parameters
        ----------
        terms : int, optional
            Products per sum (1 is always compiled too).
        outputs : int, optional
            Outputs per call (1 is always compiled too).
        """
        z = np.zeros((1, self.size))
        for count in sorted({1, int(terms)}):
            for n_out in sorted({1, int(outputs)}):
                xs = (z,) * count
                ys = (z,) * (count * n_out)
                outs = tuple(np.empty_like(z) for _ in range(n_out))
                for kernel in (_galerkin_product, _galerkin_product_parallel):
                    kernel(xs, ys, np.ones(count * n_out), self.i, self.j, self.k, self.v, outs)


@numba.njit(cache=True, inline="always", fastmath={"contract"})
def _coupling_block(x, mean, modes, ci, cj, cv, cm, out, n0):
    """``out[n] = mean[n] x[n] + Σ_m modes[n, m] (C_m x[n])`` on one block of 64 particles.

    Transposed to (P, 64) like :func:`_block`, so each non-zero of ``C_m``
    updates a whole row of the block with unit stride (vectorised).
    """
    n_particles, size = out.shape
    nb = min(BLOCK, n_particles - n0)
    xb = np.zeros((size, BLOCK))
    mb = np.zeros((modes.shape[1], BLOCK))
    ob = np.zeros((size, BLOCK))
    for b in range(nb):
        a = mean[n0 + b]
        for p in range(size):
            xb[p, b] = x[n0 + b, p]
            ob[p, b] = a * x[n0 + b, p]
        for m in range(modes.shape[1]):
            mb[m, b] = modes[n0 + b, m]
    for e in range(cv.shape[0]):
        orow = ob[ci[e]]
        xrow = xb[cj[e]]
        mrow = mb[cm[e]]
        v = cv[e]
        for b in range(BLOCK):
            orow[b] += v * mrow[b] * xrow[b]
    for b in range(nb):
        for p in range(size):
            out[n0 + b, p] = ob[p, b]


@numba.njit(cache=True, parallel=True)
def _field_coupling(x, mean, modes, ci, cj, cv, cm, out):
    """:func:`_coupling_block` over all blocks of particles (in parallel)."""
    n_blocks = (out.shape[0] + BLOCK - 1) // BLOCK
    for blk in numba.prange(n_blocks):
        _coupling_block(x, mean, modes, ci, cj, cv, cm, out, blk * BLOCK)
    return out


class FieldCoupling:
    """A KL random-field coefficient acting on PC coefficients (paper Eq. 29 in Eq. 23).

    ``a(x, ξ) = ā(x) + Σ_m c_m(x) ξ_m`` multiplies a field u as
    ``(a u)_i = ā u_i + Σ_m c_m Σ_j E[ξ_m Φ_i Φ_j] u_j`` at each particle: the
    sparse ``E[ξ_m Φ_i Φ_j]`` of all modes in one list of non-zeros, applied
    in one pass over transposed blocks of particles (:func:`_coupling_block`;
    1.2 ms per application at 128², P = 56, 5 modes, against 2.1 ms row by
    row and ~60 ms for one scipy product per mode).

    Parameters
    ----------
    mean : ndarray, shape (N,)
        ``ā`` at the particles.
    modes : ndarray, shape (N, M)
        ``c_m`` at the particles.
    couplings : sequence of sparse matrices, shape (P, P) each
        ``E[ξ_m Φ_i Φ_j]`` per mode (:meth:`~ssph_core.stochastic.basis.PolynomialBasis.linear_coupling`).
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

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``a · x``; ``out`` (C-contiguous float64, the shape of x) is written when given.

        Parameters
        ----------
        x : ndarray, shape (N, P)
            PC coefficients of u.
        out : ndarray, optional
            Output buffer.

        Returns
        -------
        ndarray, shape (N, P)
            The coefficients of ``a u`` (``out`` when given).

        Raises
        ------
        ValueError
            If ``out`` is not a C-contiguous float64 array of x's shape.
        """
        x = np.ascontiguousarray(x, np.float64)
        if out is None:
            out = np.empty_like(x)
        elif out.shape != x.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {x.shape}")
        return _field_coupling(x, self.mean, self.modes, self.ci, self.cj, self.cv, self.cm, out)


class RandomCoupling:
    """``X ↦ X · M`` for a random coefficient's dense Galerkin matrix ``M = E[a Φ_i Φ_l]`` (Eq. 23).

    ``matrix`` is M (P × P, already scaled by the term's constant).  A term
    ``a(ξ) · D u`` whose derivative is a :class:`~ssph_core.particles.spmm.SparseOperator`
    is applied as one fused pass, ``D.apply_right(u, matrix)`` (see
    :func:`ssph_core.engine.rhs.build_rhs`).

    Parameters
    ----------
    matrix : ndarray, shape (P, P)
        M.
    """

    def __init__(self, matrix: np.ndarray):
        self.matrix = np.ascontiguousarray(matrix, np.float64)

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``x @ M``.

        Parameters
        ----------
        x : ndarray, shape (N, P)
            PC coefficients.
        out : ndarray, shape (N, P), optional
            Written and returned when given.

        Returns
        -------
        ndarray, shape (N, P)
            The product.
        """
        if out is None:
            return x @ self.matrix
        out[...] = x @ self.matrix
        return out

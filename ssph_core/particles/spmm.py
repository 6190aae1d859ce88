"""Sparse (CSR) times dense products for the SPH operators, in numba.

The SPH derivative operators are CSR matrices ``D`` (N × M) applied to dense
coefficient arrays ``X`` of shape (M, P) in C order.  scipy's ``D @ X`` is
single-threaded; :class:`SparseOperator` wraps one CSR matrix and applies it
with a numba kernel: rows are spread over the cores (``prange``), each row
walks its non-zeros four at a time and updates the contiguous output row

    ``y[i, :] = (((y[i, :] + a_0 x[j_0, :]) + a_1 x[j_1, :]) + a_2 x[j_2, :]) + a_3 x[j_3, :]``

so the innermost loop runs over the P contiguous columns and vectorises, and
the output row is loaded and stored once per four non-zeros rather than once
per non-zero.  The summation order is scipy's (non-zeros in storage order);
the kernels are compiled with ``fastmath={"contract"}`` so multiply-adds fuse
into FMAs, which makes them 10–15 % faster and changes the result only by
rounding (max |Δ| ≈ 5e-16 · max |y| against scipy on the SPH Laplacian; the
strict variant was bitwise identical to scipy).

:func:`apply_many` applies k matrices to the same X in one pass over the union
of their sparsity patterns (built once by :class:`FusedOperator`, zero-filled):
each group of four neighbour rows of X is read once and accumulated into the k
outputs.

Measured figures
----------------
On this machine (2-core Intel Xeon, AVX-512, 2 MiB L2 per core; shared, so
each figure is the minimum over several idle-gated runs of ``benchmark()``),
numba 0.68 with 2 threads (OpenMP layer): the 128 × 128 periodic lattice,
cubic spline, h = 1.6 dx, N = 16384; the Brookshaw Laplacian L has 37
non-zeros per row (606 208), each corrected gradient 35.7.  One product L @ X:

==========================  ======================  ======================
method                      P = 56                  P = 112
==========================  ======================  ======================
scipy ``L @ X``             7.2 ms    4.7 GFMA/s    19.7 ms   3.4 GFMA/s
numba serial                3.1 ms   11 GFMA/s       6.0 ms  11 GFMA/s
numba parallel, 2 threads   1.5 ms   22 GFMA/s       3.1 ms  22 GFMA/s
==========================  ======================  ======================

(``op @ X`` allocating its output costs the same as ``op.apply(X, out)``.)
Few columns gain less: at P = 10 serial ≈ scipy (2.0 vs 1.8 ms), parallel
1.0 ms.  A vector (1-D X, or P = 1) goes to a scalar kernel: 0.29 ms serial,
0.16–0.20 ms parallel, scipy 0.31 ms.
Gx, Gy and L on the same X, three products (1.78 M useful FMAs per column):

==========================  ======================  ======================
method                      P = 56                  P = 112
==========================  ======================  ======================
scipy, three products       21.5 ms   4.6 GFMA/s    62.0 ms   3.2 GFMA/s
numba parallel, three       4.8 ms   20 GFMA/s      10.1 ms  20 GFMA/s
fused, serial               8.1 ms   12 GFMA/s      17.2 ms  12 GFMA/s
fused, parallel             3.9 ms   25 GFMA/s       9.0 ms  22 GFMA/s
==========================  ======================  ======================

Fusion saves 15–25 % at P = 56 and ~12 % at P = 112 even though the union
pattern (that of L) gives the gradients 3.7 % extra zero entries: a row's X
neighbourhood (≈ 5 lattice rows, 290 kB at P = 56) already sits in L2, so
what fusion saves is loop overhead and L2→L1 traffic, not DRAM bandwidth.
The parallel figures need the second core idle: while another process kept
it busy, the parallel kernel was no faster than the serial one (static row
chunks wait for the slower thread), e.g. 4.2 vs 3.7 ms at P = 56, and with
spinning OpenMP threads (``OMP_WAIT_POLICY=ACTIVE``) it was 1.8x *slower*
(5.9 vs 3.3 ms).  ``ssph_core/__init__`` now sets ``PASSIVE`` waiting; the
tables above were (as far as could be told) taken with numba's default,
spinning-then-sleeping threads.  Idle-machine runs with ``PASSIVE`` forced
gave L @ X at P = 56 in 1.9 ms (serial 3.7) and the fused three in 4.6 ms:
each parallel call pays ~0.3 ms to wake the second thread on this VM.
``PARALLEL_MIN_WORK`` follows the policy.

What did not help (measured, then dropped): a specialised three-output fused
kernel (no faster than the generic k-output one, slower at P = 112);
register-tiled kernels with 8 or 16 scalar accumulators (numba/LLVM did not
vectorise them: half the speed); a constant-width 8-column inner loop (zmm
code, but 2x slower); unrolling by eight non-zeros instead of four (≤ 5 %).
What did: four non-zeros per output-row update (1.5x over one at a time),
FMA contraction (10–15 %), unsigned indices (15–20 %, see the kernels).
Compilation of the six kernels takes ~3.5 s once, then ~0.15 s from the
on-disk cache (:func:`compile`).

Few columns (a low-order PC state, P ≤ ``NARROW_MAX_COLUMNS`` = 8) are a
different regime: the generic kernel's run-time column loop is scalar code
there, ~12 µs for the 512-particle 1-D gradient (2048 non-zeros) at P = 3,
scipy 7.3 µs.  :func:`_spmm_narrow` gets P at compile time (the length of a
tuple argument; one cached specialisation per P), so its column loops are
unrolled with the accumulators in registers: 2.8 µs at P = 3, 4.9 µs at P = 6,
6.3 vs 7.3 µs at P = 8; at P = 10–16 it was no faster and at 12–16 slower, so
it stops at 8.  (A ``numba.literally`` column count compiles the same code but
costs ~12 ms a call in dispatch.)  :func:`_spmm_narrow_right` also multiplies
each finished row by a small dense matrix: a random coefficient's Galerkin
coupling, ``(D X) M`` in one pass.
"""
from __future__ import annotations

import os
import time
from collections import OrderedDict

import numba
import numpy as np
import scipy.sparse as sp

from ..memory import aligned_empty

_FASTMATH = {"contract"}

#: Below this many multiply-adds (nnz × P) per call the serial kernel is used.
#: It depends on how the OpenMP threads wait between kernels (read once, at
#: import; ``ssph_core/__init__`` sets ``OMP_WAIT_POLICY=PASSIVE`` unless the
#: user chose).  Measured on SPH Laplacians (37 nnz/row), serial vs parallel:
#:
#: * spinning threads (``ACTIVE``): ~1.5 µs a call, parallel loses below
#:   ~25 000 FMA (N = 64, P = 10: 9.6 vs 8.8 µs; N = 256, P = 1: 6.3 vs
#:   6.2 µs) and wins above (N = 64, P = 56: 14.3 vs 10.1 µs; from N = 256,
#:   P = 10 on it is ~2x);
#: * sleeping threads (``PASSIVE``): waking the second thread costs ~0.1–0.3
#:   ms on this VM, so parallel only breaks even at ~2 M FMA (N = 1024,
#:   P = 56: 191 vs 196 µs; N = 4096, P = 10: 475 vs 461 µs), wins at N =
#:   4096, P = 56 (751 vs 653 µs) and at N = 16384, P = 56 (3.7 vs 1.9 ms).
_PASSIVE_WAIT = os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "PASSIVE"
PARALLEL_MIN_WORK = 2_000_000 if _PASSIVE_WAIT else 30_000

#: :class:`FusedOperator` only fuses when the union pattern adds at most this
#: fraction of extra (zero-filled) multiply-adds over the separate products.
FUSE_MAX_OVERHEAD = 0.10


# ---------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------
#
# The index arrays are unsigned (indptr uint64, indices uint32) and the
# non-zero counter ``e`` stays unsigned (steps ``_U1`` … ``_U8``, not the
# literals 1 … 8, which would turn it into int64): numba then omits the
# negative-index wrap-around test on every ``data[e]`` and ``x[indices[e]]``.
# Measured: 15–20 % faster for P = 56 and 112, and 2x for the vector kernel.

_U1, _U2, _U3, _U4 = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
_U5, _U6, _U7, _U8 = np.uint64(5), np.uint64(6), np.uint64(7), np.uint64(8)


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _row_product(indptr, indices, data, x, out, i):
    """``out[i, :] = Σ_e data[e] · x[indices[e], :]`` over the non-zeros e of row i.

    Non-zeros are taken eight at a time, then four, so that the output row is
    loaded and stored once per eight of them (four until session 20: the
    eight-step is 1.16-1.27x faster on the 128² Laplacian, P = 56, with the
    same sums); the sum runs in storage order (scipy's).
    """
    p = x.shape[1]
    o = out[i]
    for c in range(p):
        o[c] = 0.0
    e = indptr[i]
    stop = indptr[i + 1]
    while e + _U7 < stop:
        a0 = data[e]
        a1 = data[e + _U1]
        a2 = data[e + _U2]
        a3 = data[e + _U3]
        a4 = data[e + _U4]
        a5 = data[e + _U5]
        a6 = data[e + _U6]
        a7 = data[e + _U7]
        x0 = x[indices[e]]
        x1 = x[indices[e + _U1]]
        x2 = x[indices[e + _U2]]
        x3 = x[indices[e + _U3]]
        x4 = x[indices[e + _U4]]
        x5 = x[indices[e + _U5]]
        x6 = x[indices[e + _U6]]
        x7 = x[indices[e + _U7]]
        for c in range(p):
            o[c] = (((((((o[c] + a0 * x0[c]) + a1 * x1[c]) + a2 * x2[c]) + a3 * x3[c]) + a4 * x4[c])
                     + a5 * x5[c]) + a6 * x6[c]) + a7 * x7[c]
        e += _U8
    while e + _U3 < stop:
        a0 = data[e]
        a1 = data[e + _U1]
        a2 = data[e + _U2]
        a3 = data[e + _U3]
        x0 = x[indices[e]]
        x1 = x[indices[e + _U1]]
        x2 = x[indices[e + _U2]]
        x3 = x[indices[e + _U3]]
        for c in range(p):
            o[c] = (((o[c] + a0 * x0[c]) + a1 * x1[c]) + a2 * x2[c]) + a3 * x3[c]
        e += _U4
    while e < stop:
        a0 = data[e]
        x0 = x[indices[e]]
        for c in range(p):
            o[c] += a0 * x0[c]
        e += _U1


@numba.njit(cache=True, fastmath=_FASTMATH)
def _spmm_serial(indptr, indices, data, x, out):
    """``out = A @ x`` for CSR ``A`` = (indptr, indices, data), one thread."""
    for i in range(out.shape[0]):
        _row_product(indptr, indices, data, x, out, i)
    return out


@numba.njit(cache=True, parallel=True, fastmath=_FASTMATH)
def _spmm_parallel(indptr, indices, data, x, out):
    """``out = A @ x`` for CSR ``A`` = (indptr, indices, data), rows over the threads."""
    for i in numba.prange(out.shape[0]):
        _row_product(indptr, indices, data, x, out, i)
    return out


#: Column counts up to this go to :func:`_spmm_narrow` (serial calls only).
NARROW_MAX_COLUMNS = 8


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _narrow_row(indptr, indices, data, x, acc, i, p):
    """``acc[:p] = Σ_e data[e] · x[indices[e], :p]`` over the non-zeros of row i, in storage order."""
    for c in range(p):
        acc[c] = 0.0
    for e in range(indptr[i], indptr[i + 1]):
        a = data[e]
        xr = x[indices[e]]
        for c in range(p):
            acc[c] += a * xr[c]


@numba.njit(cache=True, fastmath=_FASTMATH)
def _spmm_narrow(indptr, indices, data, x, out, width):
    """``out = A @ x`` for few columns P, with P known at compile time.

    ``width`` is a tuple of P zeros: numba compiles one specialisation per
    tuple length (each cached on disk), so the column loops have a constant
    trip count and LLVM unrolls them and keeps the P accumulators in
    registers.  The generic kernel's run-time column loop costs ~4x at
    P = 3 (1-D advection at order 2: 512 rows, 2048 non-zeros: 12.4 µs a
    call against 2.8 µs).  Sums run in storage order, as in the other kernels.
    """
    p = len(width)
    acc = np.zeros(p)
    for i in range(out.shape[0]):
        _narrow_row(indptr, indices, data, x, acc, i, p)
        o = out[i]
        for c in range(p):
            o[c] = acc[c]
    return out


@numba.njit(cache=True, fastmath=_FASTMATH)
def _spmm_narrow_right(indptr, indices, data, x, right, out, width):
    """``out = (A @ x) @ right`` for few columns (``right`` P × P), one row at a time.

    A random coefficient's Galerkin coupling ``E[c Φ_i Φ_l]`` (Eq. 23) on
    the right of a derivative: the P-vector of a row is multiplied while it is
    still in registers, so ``c · ∂x u`` is one pass instead of a product, a
    matrix product and a copy.
    """
    p = len(width)
    acc = np.zeros(p)
    for i in range(out.shape[0]):
        _narrow_row(indptr, indices, data, x, acc, i, p)
        o = out[i]
        for c in range(p):
            o[c] = 0.0
        for k in range(p):
            rk = right[k]
            for c in range(p):
                o[c] += acc[k] * rk[c]
    return out


_WIDTHS = tuple((0.0,) * p for p in range(NARROW_MAX_COLUMNS + 1))


@numba.njit(cache=True, inline="always")
def _row_dot(indptr, indices, data, x, out, i):
    """``out[i] = Σ_e data[e] · x[indices[e]]``: one row times a vector (P = 1).

    Compiled without FMA contraction: the single accumulator is a dependency
    chain, and the add (2 cycles here) is shorter than the FMA (4 cycles):
    with FMAs this kernel ran 15 % slower (N = 16384: 0.33 vs 0.29 ms).
    """
    acc = 0.0
    for e in range(indptr[i], indptr[i + 1]):
        acc += data[e] * x[indices[e]]
    out[i] = acc


@numba.njit(cache=True)
def _spmv_serial(indptr, indices, data, x, out):
    """``out = A @ x`` for a vector x, one thread."""
    for i in range(out.shape[0]):
        _row_dot(indptr, indices, data, x, out, i)
    return out


@numba.njit(cache=True, parallel=True)
def _spmv_parallel(indptr, indices, data, x, out):
    """``out = A @ x`` for a vector x, rows over the threads."""
    for i in numba.prange(out.shape[0]):
        _row_dot(indptr, indices, data, x, out, i)
    return out


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _row_product_many(indptr, indices, data, x, out, i):
    """``out[m, i, :] = Σ_e data[m, e] · x[indices[e], :]`` for every m, row i.

    The k matrices share one pattern (indptr, indices); each group of four
    neighbour rows of x is fetched once and accumulated into all k outputs.
    """
    p = x.shape[1]
    k = data.shape[0]
    for m in range(k):
        o = out[m, i]
        for c in range(p):
            o[c] = 0.0
    e = indptr[i]
    stop = indptr[i + 1]
    while e + _U3 < stop:
        x0 = x[indices[e]]
        x1 = x[indices[e + _U1]]
        x2 = x[indices[e + _U2]]
        x3 = x[indices[e + _U3]]
        for m in range(k):
            d = data[m]
            a0 = d[e]
            a1 = d[e + _U1]
            a2 = d[e + _U2]
            a3 = d[e + _U3]
            o = out[m, i]
            for c in range(p):
                o[c] = (((o[c] + a0 * x0[c]) + a1 * x1[c]) + a2 * x2[c]) + a3 * x3[c]
        e += _U4
    while e < stop:
        x0 = x[indices[e]]
        for m in range(k):
            a0 = data[m][e]
            o = out[m, i]
            for c in range(p):
                o[c] += a0 * x0[c]
        e += _U1


@numba.njit(cache=True, fastmath=_FASTMATH)
def _spmm_many_serial(indptr, indices, data, x, out):
    """``out[m] = A_m @ x`` for k CSR matrices sharing a pattern, one thread."""
    for i in range(out.shape[1]):
        _row_product_many(indptr, indices, data, x, out, i)
    return out


@numba.njit(cache=True, parallel=True, fastmath=_FASTMATH)
def _spmm_many_parallel(indptr, indices, data, x, out):
    """``out[m] = A_m @ x`` for k CSR matrices sharing a pattern, rows over the threads."""
    for i in numba.prange(out.shape[1]):
        _row_product_many(indptr, indices, data, x, out, i)
    return out


# ---------------------------------------------------------------------------
# Python side
# ---------------------------------------------------------------------------

def _index_arrays(indptr, indices, n_cols: int):
    """Index arrays in the kernels' dtypes: uint64 row pointers, uint32 columns where they fit."""
    itype = np.uint32 if n_cols <= np.iinfo(np.uint32).max else np.uint64
    return np.ascontiguousarray(indptr, np.uint64), np.ascontiguousarray(indices, itype)


def _is_real(dtype) -> bool:
    """Whether the kernels take this dtype (float, integer or bool; not complex)."""
    return np.dtype(dtype).kind in "fiub"      # float, signed / unsigned integer, bool


def _as_columns(X, n_rows: int):
    """(X as a C-contiguous float64 (M, P) array, whether X was 1-D); checks the shape."""
    X = np.asarray(X)
    if X.ndim not in (1, 2):
        raise ValueError(f"expected a 1-D or 2-D array, got {X.ndim}-D")
    if X.shape[0] != n_rows:
        raise ValueError(f"dimension mismatch: operator has {n_rows} columns, X has {X.shape[0]} rows")
    vector = X.ndim == 1
    X = np.ascontiguousarray(X, np.float64)
    return (X.reshape(n_rows, 1) if vector else X), vector


def _check_out(out, shape):
    """``out`` if it is a C-contiguous float64 array of ``shape`` (ValueError otherwise), a new one if None."""
    if out is None:
        return aligned_empty(shape)
    if out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape {shape}")
    return out


class SparseOperator:
    """One CSR matrix applied to dense (M, P) arrays by a numba kernel.

    ``op @ X`` equals ``op.matrix @ X`` (to rounding: FMAs) for 1-D and 2-D
    real X; X is made C-contiguous float64 first when it is not.  Complex
    matrices or X, and sparse X, go to scipy.

    ``matrix`` is a canonical copy (sorted indices, duplicates summed) of the
    given matrix, and the kernels work on their own copies of its arrays: the
    operator is a snapshot, later in-place changes to either matrix are not
    seen.  (Sharing the arrays is unsafe: scipy canonicalises a matrix in
    place in e.g. ``abs(A)``, which would scramble the kernel's view of it.)

    Parameters
    ----------
    matrix : sparse matrix, array_like or SparseOperator, shape (N, M)
        The matrix (copied; a SparseOperator's own matrix is taken).
    copy : bool
        False: a CSR ``matrix`` that nothing else will change becomes ``self.matrix`` itself (the kernels
        still take their own arrays); the operators of moving particles, rebuilt at every stage, skip a copy.
    """

    def __init__(self, matrix, copy: bool = True):
        if isinstance(matrix, SparseOperator):
            matrix = matrix.matrix
        self._matrix = sp.csr_matrix(matrix, copy=copy)
        self._matrix.sum_duplicates()
        self.shape = self._matrix.shape
        self._real = _is_real(self._matrix.dtype)
        if self._real:
            self._indptr, self._indices = _index_arrays(self._matrix.indptr, self._matrix.indices, self.shape[1])
            self._data = np.array(self._matrix.data, np.float64)

    @classmethod
    def from_csr(cls, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, shape) -> "SparseOperator":
        """An operator on CSR arrays taken as they are (no copies, no checks): canonical, and not changed later.

        For operators rebuilt at every stage (moving particles, :mod:`~ssph_core.particles.verlet`):
        ``indptr`` int64 or uint64, ``indices`` int32 or uint32 (each row's columns sorted, no
        duplicates), ``data`` float64, all C-contiguous.  :attr:`matrix` is made on first use.
        """
        op = object.__new__(cls)
        op.shape = (int(shape[0]), int(shape[1]))
        op._real = True
        op._indptr = np.ascontiguousarray(indptr).view(np.uint64)
        op._indices = np.ascontiguousarray(indices).view(np.uint32)
        op._data = np.ascontiguousarray(data, np.float64)
        op._matrix = None
        return op

    @property
    def matrix(self) -> sp.csr_matrix:
        """The operator as a scipy CSR matrix (canonical)."""
        if self._matrix is None:
            self._matrix = sp.csr_matrix((self._data, self._indices.view(np.int32), self._indptr.view(np.int64)),
                                         shape=self.shape)
            self._matrix.has_canonical_format = True
        return self._matrix

    @property
    def nnz(self) -> int:
        """Stored non-zeros of the matrix."""
        return int(self._data.size) if self._real else int(self.matrix.nnz)

    def apply(self, X, out: np.ndarray | None = None, parallel: bool | None = None) -> np.ndarray:
        """``matrix @ X``; ``out`` (C-contiguous float64, (N, P) or (N,)) is reused when given.

        ``parallel`` forces the kernel; by default the threaded one runs from
        ``PARALLEL_MIN_WORK`` multiply-adds up.

        Parameters
        ----------
        X : array_like or sparse matrix, shape (M,) or (M, P)
            The right operand.
        out : ndarray, optional
            Output buffer, written and returned.
        parallel : bool, optional
            True: threaded kernel; False: serial; None (default): by work size.

        Returns
        -------
        ndarray
            ``matrix @ X``, shape (N,) or (N, P) (``out`` when given; scipy's result for
            sparse or complex operands).

        Raises
        ------
        ValueError
            If X is not 1-D or 2-D with M rows, or ``out`` does not fit.
        """
        width = None if parallel else self._narrow_width(X)
        if width is not None:
            # the common small case (a few PC coefficients) without the general path's checks: ~2 µs less a call
            out = _check_out(out, (self.shape[0], X.shape[1]))
            return _spmm_narrow(self._indptr, self._indices, self._data, X, out, width)
        if sp.issparse(X) or not self._real or not _is_real(np.asarray(X).dtype):
            result = self.matrix @ X
            if out is not None:
                out[...] = result
                return out
            return result
        X2, vector = _as_columns(X, self.shape[1])
        shape = (self.shape[0], X2.shape[1])
        out = _check_out(out, shape[:1] if vector else shape)
        if parallel is None:
            parallel = self.nnz * X2.shape[1] >= PARALLEL_MIN_WORK
        if X2.shape[1] == 1:         # a vector: the scalar kernel (the P loop costs ~4x here)
            kernel = _spmv_parallel if parallel else _spmv_serial
            kernel(self._indptr, self._indices, self._data, X2.reshape(-1), out.reshape(-1))
        else:
            if not parallel and X2.shape[1] <= NARROW_MAX_COLUMNS:
                _spmm_narrow(self._indptr, self._indices, self._data, X2, out.reshape(shape), _WIDTHS[X2.shape[1]])
            else:
                kernel = _spmm_parallel if parallel else _spmm_serial
                kernel(self._indptr, self._indices, self._data, X2, out.reshape(shape))
        return out

    def apply_right(self, X, right: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``(matrix @ X) @ right`` for a dense square ``right`` (P × P, X of P columns).

        One fused pass for few columns (up to ``NARROW_MAX_COLUMNS``, serial
        work sizes); otherwise the product and then the matrix product.

        Parameters
        ----------
        X : array_like, shape (M, P)
            The right operand of the sparse matrix.
        right : ndarray, shape (P, P)
            Dense matrix applied to the result.
        out : ndarray, shape (N, P), optional
            Output buffer, written and returned.

        Returns
        -------
        ndarray, shape (N, P)
            ``(matrix @ X) @ right``.

        Raises
        ------
        ValueError
            If X or ``out`` does not fit (as in :meth:`apply`).
        """
        right = np.asarray(right)
        width = self._narrow_width(X)
        if width is not None and right.dtype == np.float64 and right.flags.c_contiguous \
                and right.shape == (X.shape[1], X.shape[1]):
            out = _check_out(out, (self.shape[0], X.shape[1]))
            return _spmm_narrow_right(self._indptr, self._indices, self._data, X, right, out, width)
        result = self.apply(X) @ right
        if out is None:
            return result
        out[...] = result
        return out

    def _narrow_width(self, X):
        """The narrow kernels' width tuple for X, or None where they do not apply.

        They take a C-contiguous float64 (M, P) ndarray with 1 < P ≤
        ``NARROW_MAX_COLUMNS`` and serial work sizes (below ``PARALLEL_MIN_WORK``).
        """
        if type(X) is np.ndarray and X.ndim == 2 and X.dtype == np.float64 and X.flags.c_contiguous \
                and X.shape[0] == self.shape[1]:
            return self._narrow_columns(X.shape[1])
        return None

    def _narrow_columns(self, columns: int):
        """The width tuple for ``columns`` columns if the narrow kernels apply to this matrix, else None."""
        if self._real and 1 < columns <= NARROW_MAX_COLUMNS and self.nnz * columns < PARALLEL_MIN_WORK:
            return _WIDTHS[columns]
        return None

    def __matmul__(self, X):
        """``op @ X``: :meth:`apply` with a new output and the default kernel choice.

        Parameters
        ----------
        X : array_like or sparse matrix, shape (M,) or (M, P)
            The right operand.

        Returns
        -------
        ndarray
            ``matrix @ X``.
        """
        return self.apply(X)

    def __repr__(self) -> str:
        return f"SparseOperator(shape={self.shape}, nnz={self.nnz})"


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two arrays hold the same values: the same memory, or equal."""
    if a.shape != b.shape:
        return False
    if a.__array_interface__["data"][0] == b.__array_interface__["data"][0] and a.strides == b.strides:
        return True
    return bool(np.array_equal(a, b))


def _same_pattern(a: "SparseOperator", b: "SparseOperator") -> bool:
    """Whether two real operators of one shape have the same CSR pattern."""
    return a.shape == b.shape and a._real and b._real and _same_array(a._indptr, b._indptr) \
        and _same_array(a._indices, b._indices)


def _operator(op) -> SparseOperator:
    """``op`` as a SparseOperator (itself if it is one)."""
    return op if isinstance(op, SparseOperator) else SparseOperator(op)


class FusedOperator:
    """k matrices of one shape applied to the same X in a single pass.

    The matrices are merged once onto the union of their sparsity patterns
    (columns sorted within each row, as in the canonical CSR each
    :class:`SparseOperator` holds; missing entries zero-filled).  When the
    union would add more than ``FUSE_MAX_OVERHEAD`` extra multiply-adds, or
    any matrix is complex, the products are done one by one instead
    (``self.fused`` is False).  Caveat of the zero-filling: a zero-filled
    entry times an inf/nan in X gives nan where the separate product would not.

    Parameters
    ----------
    ops : sequence of SparseOperator or sparse matrix
        The k matrices, all of shape (N, M).

    Raises
    ------
    ValueError
        If ``ops`` is empty or the shapes differ.
    """

    def __init__(self, ops):
        self.ops = [_operator(op) for op in ops]
        if not self.ops:
            raise ValueError("FusedOperator needs at least one matrix")
        self.shape = self.ops[0].shape
        if any(op.shape != self.shape for op in self.ops):
            raise ValueError(f"all matrices must have the same shape, got {[op.shape for op in self.ops]}")
        self.fused = False
        self.shared = False        # whether the matrices came on one pattern (taken as it is, :meth:`_share`)
        self.datas = None          # per matrix its values on the common pattern (views; no copies when shared)
        self._stacked = None
        if all(op._real for op in self.ops):
            if all(_same_pattern(op, self.ops[0]) for op in self.ops[1:]):
                self._share()
            else:
                self._merge()

    def _share(self) -> None:
        """The matrices already share one pattern (moving particles' operators): it is taken as it is."""
        self._indptr, self._indices = self.ops[0]._indptr, self.ops[0]._indices
        self.datas = tuple(op._data for op in self.ops)
        self.fused = self.shared = True

    @property
    def pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """The common CSR pattern ``(indptr, indices)`` (uint64, uint32) of a fused operator."""
        if not self.fused:
            raise ValueError("FusedOperator: these matrices are applied one by one (no common pattern)")
        return self._indptr, self._indices

    def _data_rows(self) -> np.ndarray:
        """The (k, nnz) values the many-matrix kernels take (stacked once where the pattern was shared)."""
        if self._stacked is None:
            self._stacked = np.stack(self.datas)
        return self._stacked

    def _merge(self) -> None:
        """Build the union pattern and its (k, nnz) data if the overhead allows; sets ``fused``."""
        n, m = self.shape
        keys = []
        for op in self.ops:
            rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(op._indptr.astype(np.int64)))
            keys.append(rows * m + op._indices.astype(np.int64))
        union = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
        extra = len(self.ops) * union.size - sum(op.nnz for op in self.ops)
        if extra > FUSE_MAX_OVERHEAD * max(sum(op.nnz for op in self.ops), 1):
            return
        data = np.zeros((len(self.ops), union.size))
        for row, (op, k) in enumerate(zip(self.ops, keys)):
            data[row, np.searchsorted(union, k)] = op._data      # canonical: no duplicate keys
        indptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(union // max(m, 1), minlength=n), out=indptr[1:])
        self._indptr, self._indices = _index_arrays(indptr, union % max(m, 1), m)
        self._stacked = data
        self.datas = tuple(data[row] for row in range(len(self.ops)))
        self.fused = True

    @property
    def nnz(self) -> int:
        """Non-zeros of the shared (union) pattern, or the sum over the matrices when not fused."""
        return int(self._indices.size) if self.fused else sum(op.nnz for op in self.ops)

    def apply(self, X, out: np.ndarray | None = None, parallel: bool | None = None) -> list[np.ndarray]:
        """``[A_m @ X for A_m in matrices]``; ``out`` of shape (k, N, P) (or (k, N)) is reused when given.

        The results are the k (C-contiguous) slices of one (k, N, P) array.

        Parameters
        ----------
        X : array_like or sparse matrix, shape (M,) or (M, P)
            The shared right operand.
        out : ndarray, optional
            Output buffer of shape (k, N, P), or (k, N) for a vector.
        parallel : bool, optional
            Force the threaded (True) or serial (False) kernel; None decides by work size.

        Returns
        -------
        list of ndarray
            The k products, each (N, P) or (N,).

        Raises
        ------
        ValueError
            If X has the wrong shape or ``out`` does not fit.
        """
        k = len(self.ops)
        X_ = X if sp.issparse(X) else np.asarray(X)
        if not self.fused or sp.issparse(X_) or not _is_real(X_.dtype) or X_.ndim != 2 or X_.shape[1] == 1:
            # one by one; vectors (P = 1) too: the scalar kernel beats the fused P loop there
            return [op.apply(X_, None if out is None else out[m], parallel) for m, op in enumerate(self.ops)]
        X2, _ = _as_columns(X_, self.shape[1])
        shape = (k, self.shape[0], X2.shape[1])
        out = _check_out(out, shape)
        if parallel is None:
            parallel = self.nnz * X2.shape[1] >= PARALLEL_MIN_WORK
        kernel = _spmm_many_parallel if parallel else _spmm_many_serial
        kernel(self._indptr, self._indices, self._data_rows(), X2, out.reshape(shape))
        return [out[m] for m in range(k)]

    def __repr__(self) -> str:
        return f"FusedOperator(k={len(self.ops)}, shape={self.shape}, nnz={self.nnz}, fused={self.fused})"


_FUSED_CACHE: OrderedDict = OrderedDict()
_FUSED_CACHE_SIZE = 16


def apply_many(ops, X, out: np.ndarray | None = None) -> list[np.ndarray]:
    """``[A @ X for A in ops]`` in one fused pass (see :class:`FusedOperator`).

    ``ops`` is a :class:`FusedOperator` (build it once and keep it), or a
    sequence of :class:`SparseOperator` / CSR matrices of one shape.  A
    sequence of SparseOperators is fused once and kept in a small cache keyed
    by the operators' identities (the cache holds references to them, so an
    identity is never reused while cached); a sequence with raw CSR matrices
    is merged afresh on every call, which costs about one product.

    Parameters
    ----------
    ops : FusedOperator or sequence of SparseOperator / sparse matrix
        The k matrices.
    X : array_like, shape (M,) or (M, P)
        The shared right operand.
    out : ndarray, shape (k, N, P) or (k, N), optional
        Output buffer.

    Returns
    -------
    list of ndarray
        ``A @ X`` for each matrix, in order.

    Raises
    ------
    ValueError
        As :class:`FusedOperator` and :meth:`FusedOperator.apply` do.
    """
    if isinstance(ops, FusedOperator):
        return ops.apply(X, out)
    return fused(ops).apply(X, out)


def fused(ops) -> FusedOperator:
    """The :class:`FusedOperator` of ``ops``, kept in a small cache when they are all SparseOperators.

    The cache is keyed by the operators' identities and holds references to them, so an identity is
    never reused while cached; a sequence with raw CSR matrices is merged afresh, and operators that
    already share one pattern (moving particles' operators, rebuilt at every stage) are not cached.

    Parameters
    ----------
    ops : sequence of SparseOperator / sparse matrix

    Returns
    -------
    FusedOperator
    """
    ops = tuple(ops)
    if not (ops and all(isinstance(op, SparseOperator) for op in ops)):
        return FusedOperator(ops)
    key = tuple(id(op) for op in ops)
    entry = _FUSED_CACHE.get(key)
    if entry is not None:
        _FUSED_CACHE.move_to_end(key)
        return entry[1]
    fused_op = FusedOperator(ops)
    if not fused_op.shared:             # (a shared pattern costs nothing to fuse again: nothing is kept)
        _FUSED_CACHE[key] = (ops, fused_op)
        if len(_FUSED_CACHE) > _FUSED_CACHE_SIZE:
            _FUSED_CACHE.popitem(last=False)
    return fused_op


def compile() -> None:
    """Trigger (or load from numba's disk cache) the compilation of all kernels on tiny inputs."""
    indptr, indices = _index_arrays(np.array([0, 1]), np.zeros(1), 1)
    x = np.ones((1, 1))
    _spmm_serial(indptr, indices, np.ones(1), x, np.empty((1, 1)))
    _spmm_parallel(indptr, indices, np.ones(1), x, np.empty((1, 1)))
    _spmv_serial(indptr, indices, np.ones(1), np.ones(1), np.empty(1))
    _spmv_parallel(indptr, indices, np.ones(1), np.ones(1), np.empty(1))
    _spmm_many_serial(indptr, indices, np.ones((1, 1)), x, np.empty((1, 1, 1)))
    _spmm_many_parallel(indptr, indices, np.ones((1, 1)), x, np.empty((1, 1, 1)))
    for p in range(2, NARROW_MAX_COLUMNS + 1):
        compile_narrow(p)


def narrow_right_kernel(op: "SparseOperator", columns: int):
    """``kernel(X, right, out)``: :meth:`SparseOperator.apply_right` for C-contiguous float64
    X of ``columns`` columns without its checks (None where the narrow kernel does not apply).

    Parameters
    ----------
    op : SparseOperator
        The sparse matrix.
    columns : int
        P, the column count of X.

    Returns
    -------
    callable or None
        ``kernel(X, right, out) -> out``, or None.
    """
    width = op._narrow_columns(columns)
    if width is None:
        return None
    indptr, indices, data = op._indptr, op._indices, op._data

    def kernel(X, right, out):
        return _spmm_narrow_right(indptr, indices, data, X, right, out, width)
    return kernel


def compile_narrow(columns: int) -> None:
    """Compile (or load from the disk cache) the narrow kernels for ``columns`` columns, if they apply.

    Each column count is its own specialisation (:func:`compile` warms all of
    them; a solver's :func:`ssph_core.engine.rhs.warm_up` warms what it uses).

    Parameters
    ----------
    columns : int
        P; outside ``2..NARROW_MAX_COLUMNS`` nothing is done.
    """
    if not 1 < columns <= NARROW_MAX_COLUMNS:
        return
    indptr, indices = _index_arrays(np.array([0, 1]), np.zeros(1), 1)
    x = np.ones((1, columns))
    _spmm_narrow(indptr, indices, np.ones(1), x, np.empty((1, columns)), _WIDTHS[columns])
    _spmm_narrow_right(indptr, indices, np.ones(1), x, np.eye(columns), np.empty((1, columns)), _WIDTHS[columns])


# ---------------------------------------------------------------------------
# benchmark
# ---------------------------------------------------------------------------

def sph_operators(n_side: int = 128, h_factor: float = 1.6, kernel: str = "cubic_spline"):
    """Gx, Gy (corrected gradient) and the Brookshaw Laplacian on a periodic n_side² lattice.

    Parameters
    ----------
    n_side : int, optional
        Particles per axis of the unit square.
    h_factor : float, optional
        Smoothing length in particle spacings.
    kernel : str, optional
        A name in ``BUILTIN_KERNELS``.

    Returns
    -------
    gx, gy : scipy.sparse.csr_matrix, shape (n_side², n_side²)
        The corrected gradient.
    lap : scipy.sparse.csr_matrix, shape (n_side², n_side²)
        The Brookshaw Laplacian.
    """
    from . import sph
    from .kernels import BUILTIN_KERNELS
    particles = sph.lattice([n_side, n_side], [0.0, 0.0], [1.0, 1.0], [True, True], h_factor)
    w = BUILTIN_KERNELS[kernel]
    pairs = sph.pairs_for(particles, w)
    gx, gy = sph.gradient(particles, w, pairs=pairs)
    return gx, gy, sph.laplacian_brookshaw(particles, w, pairs=pairs)


def benchmark(n_side: int = 128, columns: int = 56, repeats: int = 5, verbose: bool = True) -> dict:
    """Time scipy against the numba kernels on the SPH Laplacian (and Gx, Gy, L fused).

    Every method runs ``repeats`` rounds, interleaved, three calls a round; the
    minimum is reported (the machine is shared).  Returns
    ``{name: {"ms": ..., "gfma_s": ...}}`` plus ``"n"``, ``"columns"``,
    ``"nnz_per_row"``, ``"threads"``; GFMA/s counts the useful multiply-adds
    (the separate matrices' non-zeros × P), also for the fused pass.

    Parameters
    ----------
    n_side : int, optional
        Lattice side (N = n_side²).
    columns : int, optional
        P, the columns of the random X.
    repeats : int, optional
        Rounds per method.
    verbose : bool, optional
        Print a table.

    Returns
    -------
    dict
        As described above.
    """
    gx, gy, lap = sph_operators(n_side)
    n = lap.shape[0]
    rng = np.random.default_rng(0)
    X = rng.standard_normal((n, columns))
    op = SparseOperator(lap)
    ops = [SparseOperator(m) for m in (gx, gy, lap)]
    fused = FusedOperator(ops)
    out = np.empty((n, columns))
    outs = np.empty((3, n, columns))
    compile()

    # correctness first
    ref = lap @ X
    scale = np.abs(ref).max()
    assert np.abs(op.apply(X, parallel=False) - ref).max() <= 1e-13 * scale
    assert np.abs(op.apply(X, parallel=True) - ref).max() <= 1e-13 * scale
    for m, y in zip((gx, gy, lap), fused.apply(X)):
        r = m @ X
        assert np.abs(y - r).max() <= 1e-13 * np.abs(r).max()

    methods = {
        "scipy": (lambda: lap @ X, lap.nnz),
        "numba_serial": (lambda: op.apply(X, out, parallel=False), lap.nnz),
        "numba_parallel": (lambda: op.apply(X, out, parallel=True), lap.nnz),
        "numba_parallel_alloc": (lambda: op @ X, lap.nnz),
        "scipy_3ops": (lambda: [m @ X for m in (gx, gy, lap)], gx.nnz + gy.nnz + lap.nnz),
        "numba_parallel_3ops": (lambda: [o.apply(X, outs[k], parallel=True) for k, o in enumerate(ops)],
                                gx.nnz + gy.nnz + lap.nnz),
        "fused_3ops_serial": (lambda: fused.apply(X, outs, parallel=False), gx.nnz + gy.nnz + lap.nnz),
        "fused_3ops_parallel": (lambda: fused.apply(X, outs, parallel=True), gx.nnz + gy.nnz + lap.nnz),
    }
    best = {name: np.inf for name in methods}
    for _ in range(repeats):
        for name, (f, _nnz) in methods.items():
            for _ in range(3):
                t0 = time.perf_counter()
                f()
                best[name] = min(best[name], time.perf_counter() - t0)
    result = {"n": n, "columns": columns, "nnz_per_row": lap.nnz / n, "threads": numba.get_num_threads()}
    for name, (_f, nnz) in methods.items():
        result[name] = {"ms": best[name] * 1e3, "gfma_s": nnz * columns / best[name] / 1e9}
    if verbose:
        print(f"N = {n}, P = {columns}, nnz/row = {lap.nnz / n:.1f} (L), {gx.nnz / n:.1f} (Gx), "
              f"numba threads = {result['threads']}, fused union nnz/row = {fused.nnz / n:.1f}")
        for name in methods:
            print(f"  {name:22s} {result[name]['ms']:8.2f} ms  {result[name]['gfma_s']:6.2f} GFMA/s")
    return result


if __name__ == "__main__":
    import sys
    benchmark(columns=int(sys.argv[1]) if len(sys.argv) > 1 else 56,
              repeats=int(sys.argv[2]) if len(sys.argv) > 2 else 5)

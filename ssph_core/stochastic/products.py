"""numba kernels for the Galerkin product of two expanded fields.

``z_{n,k} = Σ_{i,j} E[Φ_i Φ_j Φ_k] x_{n,i} y_{n,j}`` for every particle n, with
the triple tensor stored as its non-zeros (i, j, k, value).  This is the
Galerkin projection of a quadratic term such as ``u ∂u/∂x`` (paper App. B,
B.1.2).

The generic kernel (:mod:`ssph_core.stochastic.lanes`, written by
:mod:`~ssph_core.stochastic.lanegen`) works on blocks of 32 particles
transposed to (P, 32), with the non-zeros grouped by their output k and a
block's 32 outputs summed in registers (compiled with LLVM's SLP vectoriser on,
:mod:`ssph_core.stochastic.slp`); blocks are spread over the cores for large particle
counts.  Measured on one core (AMD EPYC, AVX2), P = 56, N = 16384: 4.8–5.0 G
multiply-adds/s against 3.1–3.2 for the first form (blocks of 64, one
load–add–store of an output row per non-zero) and ~0.9 for a naive
particle-by-particle loop; a pseudo-spectral product through tensor Gauss
nodes was 40x slower than the first form.  For small bases a run may instead
use kernels generated for its tensor (:mod:`ssph_core.stochastic.generated`,
:meth:`TripleProduct.specialise`; 1.9x faster than the first form at P = 21).
Compiled once and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numpy as np

from ..memory import aligned_empty
from . import generated, lanes

PARALLEL_MIN_PARTICLES = 4096
PARALLEL_MIN_WORK = 2_000_000     # multiply-adds per call below which threads cost more than they save


def galerkin_product(xs, ys, scales, tensor: "TripleProduct", outs, parallel: bool):
    """The generic kernel: ``outs[f] = Σ_q scales[fQ+q] · (xs[q] ⊛ ys[fQ+q])`` (tuples of (N, P) arrays).

    ``parallel``: blocks of particles over the threads.
    """
    if len(outs) == 2:                   # two outputs sharing their left operands: one pass for both
        kernel = lanes.product_parallel_two if parallel else lanes.product_serial_two
    else:
        kernel = lanes.product_parallel if parallel else lanes.product_serial
    return kernel(xs, ys, scales, tensor.lane_i, tensor.lane_j, tensor.lane_ptr, tensor.lane_v, outs)


def _grouped(key: np.ndarray, size: int):
    """The stable order grouping non-zeros by ``key`` (each in 0 … size − 1) and the groups' starts.

    Returns ``(order, ptr)``: group g is ``order[ptr[g]:ptr[g + 1]]``, in the non-zeros' own order
    (so each output adds its terms in the order the first form did).
    """
    ptr = np.zeros(size + 1, np.int64)
    ptr[1:] = np.cumsum(np.bincount(key, minlength=size))
    return np.argsort(key, kind="stable"), ptr


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Whether two arrays are views of the same data (``x ⊛ x``), e.g. two ``U[0]``."""
    if x is y:
        return True
    return (x.base is not None and x.base is y.base and x.shape == y.shape and x.strides == y.strides
            and x.__array_interface__["data"][0] == y.__array_interface__["data"][0])


def overlaps(outs, inputs) -> bool:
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
        for name, idx in (("i", self.i), ("j", self.j), ("k", self.k)):
            if idx.size and (idx.min() < 0 or idx.max() >= size):
                raise ValueError(f"TripleProduct: index {name} outside 0 … {size - 1} (the basis size is {size})")
        if not (self.i.size == self.j.size == self.k.size == self.v.size):
            raise ValueError("TripleProduct: i, j, k and v must have one entry per non-zero")
        self.generated = None      # kernels unrolled for this tensor (:meth:`specialise`)
        # the generic kernel's order (:mod:`.lanes`); unsigned indices, so that numba tests none for wrap-around
        # (the two-output call, P = 56, one thread: 20.24 against 22.52 ms)
        order, ptr = _grouped(self.k, size)
        self.lane_ptr = ptr.astype(np.uint64)
        self.lane_i, self.lane_j = self.i[order].astype(np.uint64), self.j[order].astype(np.uint64)
        self.lane_v = self.v[order]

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
            out = aligned_empty((n, self.size))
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
            out = aligned_empty((n, self.size))
        elif out.dtype != np.float64 or not out.flags.c_contiguous or overlaps((out,), arrays):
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
        if any(a.ndim != 2 or a.shape != (n, self.size) for a in xs + flat_y + outs):
            raise ValueError(f"sums: every operand and output must be ({n}, {self.size}): N particles by the basis size")
        parallel = n >= PARALLEL_MIN_PARTICLES and n * self.nnz * len(flat_y) >= PARALLEL_MIN_WORK
        if self.generated is not None and not parallel and not overlaps(outs, xs + flat_y):
            for f, out in enumerate(outs):   # (the generated kernel writes before reading later operands)
                q = len(xs)
                _generated_pairs(self.generated, list(zip(xs, flat_y[f * q:(f + 1) * q])), flat_s[f * q:(f + 1) * q],
                                 out)
            return list(outs)
        galerkin_product(xs, flat_y, flat_s, self, outs, parallel)
        return list(outs)

    def fuses(self, n: int, n_products: int) -> bool:
        """Whether :meth:`derivative_sums` runs its fused kernel for ``n`` particles and ``n_products``
        products: the sizes at which :meth:`sums` takes the threaded generic kernel."""
        return n >= PARALLEL_MIN_PARTICLES and n * self.nnz * n_products >= PARALLEL_MIN_WORK

    def derivative_sums(self, xs, derivatives, indptr, indices, datas, slots, scales, outs, keep: bool = False):
        """:meth:`sums` whose right operands are derivatives ``D_d = A_d @ f_d`` on one CSR pattern, each
        computed block by block inside the product's pass (:func:`~ssph_core.stochastic.lanes.derivative_product_parallel`):
        no derivative is written out unless ``keep``.  Values equal the separate kernels' to rounding.

        Parameters
        ----------
        xs : sequence of ndarray, shape (N, P) each
            The Q left operands.
        derivatives : sequence of (ndarray, int)
            Per derivative its field (M, P) and the index of its values in ``datas``.
        indptr, indices : ndarray
            The common pattern (N rows, M columns): uint64 row pointers, uint32 columns.
        datas : sequence of ndarray
            Each matrix's values on the pattern.
        slots : sequence of sequence of int
            ``slots[f][q]``: the derivative output f multiplies with ``xs[q]``.
        scales : sequence of sequence of float
        outs : sequence of ndarray, shape (N, P) each
            C-contiguous float64 outputs, written.
        keep : bool
            Also write the derivatives and return them.

        Returns
        -------
        list of ndarray or None
            The derivatives (N, P) where ``keep``, else None.

        Raises
        ------
        ValueError
            For operands of another shape, slots or scales that do not fit, or outputs that are not
            C-contiguous float64.
        """
        xs = tuple(np.ascontiguousarray(x, np.float64) for x in xs)
        outs = tuple(outs)
        n = outs[0].shape[0] if outs else 0
        fields, dfield = [], []
        for f, _ in derivatives:                 # one entry per distinct field (the same array object)
            where = next((g for g, known in enumerate(fields) if known is f), None)
            if where is None:
                fields.append(f)
                where = len(fields) - 1
            dfield.append(where)
        fields = tuple(np.ascontiguousarray(f, np.float64) for f in fields)
        dfield = np.asarray(dfield, np.int64)
        dop = np.asarray([m for _, m in derivatives], np.int64)
        slot = np.asarray([d for row in slots for d in row], np.int64)
        flat_s = np.asarray([c for row in scales for c in row], np.float64)
        datas = tuple(np.ascontiguousarray(d, np.float64) for d in datas)
        if any(len(row) != len(xs) for row in slots) or len(scales) != len(slots) or len(outs) != len(slots) \
                or flat_s.size != slot.size:
            raise ValueError("derivative_sums: every output needs one derivative and one scale per left operand")
        if slot.size and (slot.min() < 0 or slot.max() >= len(derivatives)) or \
                dop.size and (dop.min() < 0 or dop.max() >= len(datas)):
            raise ValueError("derivative_sums: a slot or matrix index outside the derivatives or matrices given")
        for o in outs:
            if not (o.flags.c_contiguous and o.dtype == np.float64):
                raise ValueError("derivative_sums: outputs must be C-contiguous float64 arrays")
        if any(a.ndim != 2 or a.shape != (n, self.size) for a in xs + outs) or \
                any(f.ndim != 2 or f.shape[1] != self.size for f in fields) or indptr.size != n + 1 or \
                any(d.size != indices.size for d in datas):
            raise ValueError(f"derivative_sums: operands and outputs must be ({n}, {self.size}), the matrices "
                             f"{n} rows on one pattern")
        order = np.argsort(dfield, kind="stable")
        fptr = np.zeros(len(fields) + 1, np.int64)
        fptr[1:] = np.cumsum(np.bincount(dfield, minlength=len(fields)))
        kept = np.empty((len(derivatives), n, self.size)) if keep else np.zeros((0, 0, 0))
        kernel = lanes.derivative_product_parallel_two if len(outs) == 2 else lanes.derivative_product_parallel
        indptr = np.ascontiguousarray(indptr, np.uint64)       # (unsigned counters in the kernel: no wrap-around tests)
        if indices.dtype.kind != "u":                          # unsigned columns, as wide as they need
            indices = np.ascontiguousarray(indices, np.uint32 if indices.size == 0 or indices.max() < 2**32
                                           else np.uint64)
        kernel(xs, fields, indptr, indices, datas, dop, fptr, order, slot, flat_s,
               self.lane_i, self.lane_j, self.lane_ptr, self.lane_v, outs, kept)
        return [kept[d] for d in range(len(derivatives))] if keep else None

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
                for parallel in (False, True):
                    galerkin_product(xs, ys, np.ones(count * n_out), self, outs, parallel)


class FieldCoupling:
    """A KL random-field coefficient acting on PC coefficients (paper Eq. 29 in Eq. 23).

    ``a(x, ξ) = ā(x) + Σ_m c_m(x) ξ_m`` multiplies a field u as
    ``(a u)_i = ā u_i + Σ_m c_m Σ_j E[ξ_m Φ_i Φ_j] u_j`` at each particle: the
    sparse ``E[ξ_m Φ_i Φ_j]`` of all modes in one list of non-zeros, applied
    in one pass over transposed blocks of particles, the non-zeros grouped by
    output and each block's outputs summed in registers
    (:func:`ssph_core.stochastic.lanes.coupling_parallel`; first form, one load-add-store per non-zero:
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
        shapes = {tuple(np.shape(mat)) for mat in couplings}
        if len(shapes) > 1 or any(len(t) != 2 or t[0] != t[1] for t in shapes):
            raise ValueError(f"FieldCoupling: the couplings must be square and of one size, got {sorted(shapes)}")
        size = shapes.pop()[0] if shapes else 0
        if self.modes.ndim != 2 or self.modes.shape[1] != len(couplings) or self.modes.shape[0] != self.mean.shape[0]:
            raise ValueError(f"FieldCoupling: modes must be (N, {len(couplings)}) for {self.mean.shape[0]} particles, "
                             f"got {self.modes.shape}")
        order, self.cptr = _grouped(self.ci, size)             # grouped by output i, as lanes.coupling_parallel reads
        self.ci, self.cj, self.cm, self.cv = self.ci[order], self.cj[order], self.cm[order], self.cv[order]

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
            out = aligned_empty(x.shape)
        elif out.shape != x.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {x.shape}")
        cptr = self.cptr if len(self.cptr) > 1 else np.zeros(x.shape[1] + 1, np.int64)   # (no modes: a = ā)
        if x.ndim != 2 or cptr.size != x.shape[1] + 1 or x.shape[0] != self.mean.shape[0]:
            raise ValueError(f"x must be ({self.mean.shape[0]}, {cptr.size - 1}): the particles by the couplings' "
                             f"size, got {x.shape}")
        return lanes.coupling_parallel(x, self.mean, self.modes, cptr, self.cj, self.cv, self.cm, out)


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

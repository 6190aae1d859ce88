import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ssph_core.stochastic.products import TripleProduct


def normal(name):
    return askey_germ(name, make_distribution(name, {"dist": "Normal", "mu": 0.0, "sigma": 1.0}),
                      {"mu": 0.0, "sigma": 1.0})


@settings(max_examples=15, deadline=None)
@given(p=st.integers(1, 3), q=st.integers(0, 3), seed=st.integers(0, 1000))
def test_galerkin_product_is_the_projection_of_the_pointwise_product(p, q, seed):
    b = PolynomialBasis([normal(f"g{i}") for i in range(p)], multi_indices(p, q))
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(4, b.size)), rng.normal(size=(4, b.size))
    z = TripleProduct(*b.triple_tensor(), b.size)(x, y)
    nodes, w = b.tensor_rule(list(range(p)), extra=2)
    phi = b.evaluate(nodes)
    ref = ((x @ phi.T) * (y @ phi.T)) @ (w[:, None] * phi)      # E[(Σ x_i Φ_i)(Σ y_j Φ_j) Φ_k]
    assert np.allclose(z, ref, atol=1e-10)


def test_numba_kernel_is_cached_on_disk():
    code = ("from ssph_core.stochastic.products import TripleProduct\n"
            "from ssph_core.stochastic.lanes import product_serial\n"
            "import numpy as np\n"
            "TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), 1).compile()\n"
            "print(sum(product_serial.stats.cache_hits.values()))\n")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            for _ in range(2)]
    assert int(runs[1].stdout.strip()) >= 1


#: (outputs, products per output) whose kernels other default tests and the built-in scenes compile too;
#: each other count is a specialisation of its own (~10 s of compiling), left to the slow run.
SHARED_COUNTS = [(1, 1), (1, 2), (2, 2)]


@settings(max_examples=10, deadline=None)
@given(n=st.sampled_from([5, 64, 130, 4500]), counts=st.sampled_from(SHARED_COUNTS), seed=st.integers(0, 1000))
def test_fused_sums_of_several_fields_equal_one_sum_per_field(n, counts, seed):
    """``sums`` (left operands shared by the outputs) = one ``sum`` per output, in both kernels."""
    check_fused_sums(n, *counts, seed)


@pytest.mark.slow
@settings(max_examples=10, deadline=None)
@given(n=st.sampled_from([5, 64, 130, 4500]), fields=st.integers(1, 3), pairs=st.integers(1, 3),
       seed=st.integers(0, 1000))
def test_fused_sums_of_several_fields_at_any_count_equal_one_sum_per_field(n, fields, pairs, seed):
    """As above, with one to three outputs of one to three products each."""
    check_fused_sums(n, fields, pairs, seed)


def check_fused_sums(n, fields, pairs, seed):
    """``tp.sums`` of ``fields`` outputs of ``pairs`` products each equals one ``tp(x, y)`` per product."""
    b = PolynomialBasis([normal(f"g{i}") for i in range(2)], multi_indices(2, 3))
    tp = TripleProduct(*b.triple_tensor(), b.size)
    rng = np.random.default_rng(seed)
    xs = [rng.normal(size=(n, b.size)) for _ in range(pairs)]
    ys = [[rng.normal(size=(n, b.size)) for _ in range(pairs)] for _ in range(fields)]
    scales = [list(rng.normal(size=pairs)) for _ in range(fields)]
    outs = tp.sums(xs, ys, scales, [np.empty((n, b.size)) for _ in range(fields)])
    for f in range(fields):
        ref = sum(s * tp(x, y) for x, y, s in zip(xs, ys[f], scales[f]))
        assert np.allclose(outs[f], ref, rtol=1e-12, atol=1e-12)


def test_fused_sums_refuse_mismatched_operands():
    import pytest
    tp = TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), 1)
    x = np.ones((3, 1))
    with pytest.raises(ValueError, match="one right operand"):
        tp.sums([x, x], [[x]], [[1.0]], [np.empty((3, 1))])


@settings(max_examples=8, deadline=None)
@given(n=st.sampled_from([3, 64, 200]), modes=st.integers(1, 4), seed=st.integers(0, 1000))
def test_blocked_field_coupling_equals_the_row_by_row_form(n, modes, seed):
    from ssph_core.stochastic.products import FieldCoupling
    b = PolynomialBasis([normal(f"g{i}") for i in range(modes)], multi_indices(modes, 2))
    rng = np.random.default_rng(seed)
    couplings = [b.linear_coupling(d) for d in range(modes)]
    fc = FieldCoupling(rng.normal(size=n), rng.normal(size=(n, modes)), couplings)
    x = rng.normal(size=(n, b.size))
    # row by row: (a x)_n = ā_n x_n + Σ_m c_nm E[ξ_m Φ Φ] x_n
    ref = fc.mean[:, None] * x + sum(fc.modes[:, m:m + 1] * (x @ c.toarray().T) for m, c in enumerate(couplings))
    assert np.allclose(fc(x), ref, rtol=1e-13, atol=1e-13)


def test_lanes_module_is_the_generators_output():
    """ssph_core/stochastic/lanes.py is what ``python -m ssph_core.stochastic.lanegen`` writes (regenerate it if not)."""
    from ssph_core.stochastic import lanegen
    assert lanegen.path().read_text() == lanegen.source()


def _load_add_store(tp, x, y):
    """The first form: one load-add-store of an output column per non-zero, in the tensor's order."""
    expected = np.zeros_like(x)
    for i, j, k, v in zip(tp.i, tp.j, tp.k, tp.v):
        expected[:, k] += v * x[:, i] * y[:, j]
    return expected


def test_generic_kernel_equals_the_load_add_store_form():
    """The register-accumulator kernel equals the first form to rounding: fewer particles than a block, a tail
    block, several tasks of the parallel kernel (called directly: these sizes are below the work threshold)."""
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    from ssph_core.stochastic.products import galerkin_product
    basis = PolynomialBasis([normal(f"g{d}") for d in range(2)], multi_indices(2, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(5)
    for n in (5, LANES + 3, 3 * BLOCKS_PER_TASK * LANES + 7):
        x, y = rng.standard_normal((n, basis.size)), rng.standard_normal((n, basis.size))
        expected = _load_add_store(tp, x, y)
        for parallel in (False, True):
            out = np.full_like(x, np.nan)
            galerkin_product((x,), (y,), np.ones(1), tp, (out,), parallel)
            np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("pairs", [pytest.param(1, marks=pytest.mark.slow), 2, pytest.param(3, marks=pytest.mark.slow)])
def test_two_output_kernel_equals_the_load_add_store_form(pairs):
    """Two outputs sharing their left operands (the 2-D Burgers shape, :func:`lanes._accumulate_two`) equal the
    first form per output to rounding, serial and parallel, with a tail block and several tasks.  One, two and
    three products per output are three kernel specialisations (~10 s of compiling each, serial and parallel):
    the default run takes two, the 2-D Burgers count, and the slow run the others."""
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    from ssph_core.stochastic.products import galerkin_product
    basis = PolynomialBasis([normal(f"g{d}") for d in range(3)], multi_indices(3, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(8)
    for n in (5, 2 * BLOCKS_PER_TASK * LANES + 11):
        xs = tuple(rng.standard_normal((n, basis.size)) for _ in range(pairs))
        ys = tuple(rng.standard_normal((n, basis.size)) for _ in range(2 * pairs))
        scales = rng.standard_normal(2 * pairs)
        expected = [sum(scales[f * pairs + q] * _load_add_store(tp, xs[q], ys[f * pairs + q])
                        for q in range(pairs)) for f in range(2)]
        for parallel in (False, True):
            outs = tuple(np.full_like(xs[0], np.nan) for _ in range(2))
            galerkin_product(xs, ys, scales, tp, outs, parallel)
            for f in range(2):
                np.testing.assert_allclose(outs[f], expected[f], rtol=1e-12, atol=1e-12)


def test_two_output_kernel_is_bit_identical_to_one_output_at_a_time():
    """``_accumulate_two`` adds the same terms in the same order as ``_accumulate``: equal to the last bit."""
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    from ssph_core.stochastic.products import galerkin_product
    basis = PolynomialBasis([normal(f"g{d}") for d in range(3)], multi_indices(3, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(9)
    n = 2 * BLOCKS_PER_TASK * LANES + 13
    xs = tuple(rng.standard_normal((n, basis.size)) for _ in range(2))
    ys = tuple(rng.standard_normal((n, basis.size)) for _ in range(4))
    scales = rng.standard_normal(4)
    for parallel in (False, True):
        both = tuple(np.empty_like(xs[0]) for _ in range(2))
        galerkin_product(xs, ys, scales, tp, both, parallel)
        for f in range(2):
            one = np.empty_like(xs[0])
            galerkin_product(xs, ys[2 * f:2 * f + 2], scales[2 * f:2 * f + 2], tp, (one,), parallel)
            np.testing.assert_array_equal(both[f], one)


def test_generic_kernel_writes_in_place_and_copes_with_no_non_zeros():
    """``out`` may be an operand (a block is read before it is written); an empty tensor gives zeros."""
    basis = PolynomialBasis([normal("g0")], multi_indices(1, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(6)
    x, y = rng.standard_normal((70, basis.size)), rng.standard_normal((70, basis.size))
    expected = _load_add_store(tp, x, y)
    tp.sums([x], [[y]], [[1.0]], [x])                      # x ⊛ y into x
    np.testing.assert_allclose(x, expected, rtol=1e-13, atol=1e-13)
    empty = TripleProduct(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), basis.size)
    assert np.array_equal(empty(y, y), np.zeros_like(y))


def test_triple_product_refuses_indices_and_shapes_that_do_not_fit():
    import pytest
    with pytest.raises(ValueError, match="index k outside 0 … 1"):
        TripleProduct(np.array([0]), np.array([0]), np.array([2]), np.array([1.0]), 2)
    with pytest.raises(ValueError, match="index i outside"):
        TripleProduct(np.array([-1]), np.array([0]), np.array([0]), np.array([1.0]), 2)
    tp = TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), 2)
    with pytest.raises(ValueError, match=r"must be \(4, 2\)"):
        tp.sums([np.ones((4, 2))], [[np.ones((4, 2))]], [[1.0]], [np.empty((4, 3))])


def test_field_coupling_in_several_tasks_in_place_and_refusing_a_wrong_shape():
    """The coupling over several parallel tasks equals the row-by-row form, also written into its input."""
    import pytest
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    from ssph_core.stochastic.products import FieldCoupling
    b = PolynomialBasis([normal(f"g{i}") for i in range(3)], multi_indices(3, 2))
    rng = np.random.default_rng(7)
    n = 3 * BLOCKS_PER_TASK * LANES + 5
    couplings = [b.linear_coupling(d) for d in range(3)]
    fc = FieldCoupling(rng.normal(size=n), rng.normal(size=(n, 3)), couplings)
    x = rng.normal(size=(n, b.size))
    ref = fc.mean[:, None] * x + sum(fc.modes[:, m:m + 1] * (x @ c.toarray().T) for m, c in enumerate(couplings))
    np.testing.assert_allclose(fc(x), ref, rtol=1e-13, atol=1e-13)
    fc(x, out=x)
    np.testing.assert_allclose(x, ref, rtol=1e-13, atol=1e-13)
    with pytest.raises(ValueError, match=r"x must be \(\d+, 10\)"):
        fc(np.ones((n, b.size + 1)))
    with pytest.raises(ValueError, match="modes must be"):
        FieldCoupling(np.ones(4), np.ones((4, 2)), couplings)


@pytest.mark.slow      # compiles the kernels afresh (no cache) to read their assembly: ~11 s on a clean machine
def test_generic_kernel_compiles_to_packed_vector_multiply_adds(tmp_path):
    """On x86-64 the compiled kernel's arithmetic is packed on vector registers (``vmulpd``/``vaddpd``/``vfmadd…pd``
    on ymm or zmm; scalar code has ``vmulsd``/``vaddsd`` on xmm): the SLP vectoriser was on when it compiled (:func:`ssph_core.stochastic.slp.compiled_vectorised`).  Compiled afresh in
    a subprocess with its own numba cache, as the disk cache keeps machine code only."""
    import os
    import platform
    import pytest
    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("the instruction check is written for x86-64")
    code = ("import re, numpy as np\n"
            "from ssph_core.stochastic.products import TripleProduct\n"
            "from ssph_core.stochastic.lanes import product_serial\n"
            "TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), 1).compile()\n"
            "asm = '\\n'.join(product_serial.inspect_asm().values())\n"
            "print(len(re.findall(r'\\bv(?:mulpd|addpd|fmadd\\w*pd)\\b[^\\n]*%[yz]mm', asm)),\n"
            "      len(re.findall(r'\\bv(?:mulsd|addsd|fmadd\\w*sd)\\b', asm)))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    packed, scalar = map(int, done.stdout.split()[-2:])
    assert packed > scalar, done.stdout       # measured (AVX-512): 41 packed, 9 scalar; compiled without SLP 5 and 105


def _random_pattern_operators(rng, n, m, per_row, k, shared):
    """k sparse operators of n × m with ~per_row entries a row: on one pattern, or each its own."""
    import scipy.sparse as sp
    from ssph_core.particles.spmm import SparseOperator
    base = sp.random(n, m, density=per_row / m, random_state=rng, format="csr")
    ops = []
    for _ in range(k):
        mat = base.copy()
        mat.data = rng.standard_normal(mat.nnz)
        if not shared:                        # drop a few entries: patterns that differ
            mat.data[rng.random(mat.nnz) < 0.05] = 0.0
            mat.eliminate_zeros()
        ops.append(SparseOperator(mat))
    return ops


def test_derivative_sums_equal_the_derivatives_then_the_products():
    """The fused kernel (derivatives block by block inside the product) equals applying the operators and then
    :meth:`TripleProduct.sums`, to rounding: two fields, two operators each, several parallel tasks and a tail
    block, operators on one pattern or merged onto their union (explicit zeros), derivatives kept or not."""
    from ssph_core.particles.spmm import FusedOperator
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    basis = PolynomialBasis([normal(f"g{d}") for d in range(2)], multi_indices(2, 2))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(8)
    n = 2 * BLOCKS_PER_TASK * LANES + 9
    u, v = rng.standard_normal((n, basis.size)), rng.standard_normal((n, basis.size))
    for shared in (True, False):
        ops = _random_pattern_operators(rng, n, n, 7, 2, shared)
        fused = FusedOperator(ops)
        assert fused.fused and (fused.datas[0] is ops[0]._data) == shared     # a shared pattern is not copied
        derivs = [(u, 0), (u, 1), (v, 0), (v, 1)]                 # ∂x u, ∂y u, ∂x v, ∂y v
        slots, scales = [[0, 1], [2, 3]], [[-1.0, -0.5], [2.0, -1.0]]
        values = [ops[m].apply(f) for f, m in derivs]
        expected = [np.empty_like(u), np.empty_like(u)]
        tp.sums([u, v], [[values[d] for d in row] for row in slots], scales, expected)
        for keep in (False, True):
            outs = [np.full_like(u, np.nan), np.full_like(u, np.nan)]
            indptr, indices = fused.pattern
            kept = tp.derivative_sums([u, v], derivs, indptr, indices, fused.datas, slots, scales, outs, keep)
            for got, ref in zip(outs, expected):
                np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)
            assert (kept is None) != keep
            for got, ref in zip(kept or (), values):
                np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("outputs", [2, pytest.param(1, marks=pytest.mark.slow)])
def test_derivative_sums_with_any_derivative_count_equal_the_sparse_operators(outputs):
    """The fused kernel takes a field's derivatives two at a time (one pass over a row's neighbours) and an
    odd last one alone: with 1, 3 and 4 derivatives of a field and rows of 0, 1 and 3 non-zeros (shorter than
    the kernel's steps of eight and four; the other rows have 4 to 19), the kept derivatives equal the sparse
    operators' own products and the products :meth:`TripleProduct.sums`, to rounding (the same order of summation; where LLVM fuses a multiply-add may
    differ).  Two matrices and two fields, as in 2-D Burgers, so the two-output case runs the kernel a 2-D
    solve compiles (a field's third and fourth derivatives repeat a matrix); the one-output kernel, which no
    built-in scene calls, is compiled in the slow run only (~30 s)."""
    import scipy.sparse as sp
    from ssph_core.particles.spmm import FusedOperator, SparseOperator
    from ssph_core.stochastic.lanes import BLOCKS_PER_TASK, LANES
    basis = PolynomialBasis([normal(f"g{d}") for d in range(2)], multi_indices(2, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(11)
    n = BLOCKS_PER_TASK * LANES + 5
    base = sp.random(n, n, density=9 / n, random_state=rng, format="lil")
    for row, keep in ((0, 0), (1, 1), (2, 3)):                 # rows shorter than the steps of four and eight
        cols = list(base.rows[row])[:keep] or [row][:keep]
        base.rows[row], base.data[row] = cols, [1.0] * len(cols)
    base = base.tocsr()
    assert np.diff(base.indptr)[:3].tolist() == [0, 1, 3]
    ops = []
    for _ in range(2):
        mat = base.copy()
        mat.data = rng.standard_normal(mat.nnz)
        ops.append(SparseOperator(mat))
    fused = FusedOperator(ops)
    indptr, indices = fused.pattern
    u, v = rng.standard_normal((n, basis.size)), rng.standard_normal((n, basis.size))
    for derivs in ([(u, 0), (u, 1), (u, 0), (v, 1)], [(u, 0), (u, 1), (u, 1), (u, 0), (v, 0), (v, 1), (v, 1)]):
        assert sorted(sum(1 for f, _ in derivs if f is g) for g in (u, v)) in ([1, 3], [3, 4])
        values = [ops[m].apply(f) for f, m in derivs]
        last = len(derivs) - 1
        slots, scales = (([[0, 1], [2, last]], [[-1.0, -0.5], [2.0, -1.0]]) if outputs == 2 else
                         ([[0, last]], [[-1.0, 0.5]]))
        expected = [np.empty_like(u) for _ in slots]
        tp.sums([u, v], [[values[d] for d in row] for row in slots], scales, expected)
        outs = [np.full_like(u, np.nan) for _ in slots]
        kept = tp.derivative_sums([u, v], derivs, indptr, indices, fused.datas, slots, scales, outs, True)
        for got, ref in zip(kept, values):
            np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
        for got, ref in zip(outs, expected):
            np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


def test_derivative_sums_refuse_what_does_not_fit():
    import pytest
    from ssph_core.particles.spmm import FusedOperator
    basis = PolynomialBasis([normal("g0")], multi_indices(1, 2))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(9)
    u = rng.standard_normal((40, basis.size))
    fused = FusedOperator(_random_pattern_operators(rng, 40, 40, 5, 1, True))
    indptr, indices = fused.pattern
    call = (lambda slots, scales, outs, derivs=((u, 0),):
            tp.derivative_sums([u], list(derivs), indptr, indices, fused.datas, slots, scales, outs))
    with pytest.raises(ValueError, match="one derivative and one scale per left operand"):
        call([[0, 0]], [[1.0]], [np.empty_like(u)])
    with pytest.raises(ValueError, match="slot or matrix index outside"):
        call([[1]], [[1.0]], [np.empty_like(u)])
    with pytest.raises(ValueError, match="slot or matrix index outside"):
        call([[0]], [[1.0]], [np.empty_like(u)], derivs=((u, 3),))
    with pytest.raises(ValueError, match="C-contiguous float64"):
        call([[0]], [[1.0]], [np.empty((basis.size, 40)).T])
    with pytest.raises(ValueError, match=r"must be \(40, 3\)"):
        call([[0]], [[1.0]], [np.empty((40, 4))])

"""The numba sparse × dense products (ssph_core.particles.spmm) against scipy."""
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st

from ssph_core.particles import spmm
from ssph_core.particles.spmm import FusedOperator, SparseOperator, apply_many


def random_csr(rng, n, m, density, empty_rows=0.0, canonical=True):
    """A random n × m CSR matrix; some rows forced empty; optionally unsorted with duplicates."""
    if canonical:
        a = sp.random(n, m, density=density, format="csr", random_state=rng)
        a.data = rng.standard_normal(a.nnz)
        if n and empty_rows:
            keep = np.repeat(rng.random(n) >= empty_rows, np.diff(a.indptr))
            a.data[~keep] = 0.0
            a.eliminate_zeros()
        return a
    counts = rng.integers(0, 2 * max(int(density * m), 1) + 1, size=n) if m else np.zeros(n, int)
    counts[rng.random(n) < empty_rows] = 0
    indptr = np.concatenate([[0], np.cumsum(counts)])
    indices = rng.integers(0, max(m, 1), size=indptr[-1])           # unsorted, with duplicates
    return sp.csr_matrix((rng.standard_normal(indptr[-1]), indices, indptr), shape=(n, m))


def assert_close(y, ref, a, x):
    """|y − ref| ≤ 1e-12 |ref| + 1e-13 (|A| |x|): rtol 1e-12 without cancellation, round-off scale with it."""
    y, ref = np.asarray(y), np.asarray(ref)
    assert y.shape == ref.shape and y.dtype == np.float64
    bound = 1e-12 * np.abs(ref) + 1e-13 * (abs(a) @ np.abs(x))
    assert np.all(np.abs(y - ref) <= bound)


shapes = st.tuples(st.integers(0, 60), st.integers(0, 60))


@settings(max_examples=80, deadline=None)
@given(shape=shapes, p=st.integers(0, 20), density=st.floats(0.0, 1.0), empty=st.floats(0.0, 0.7),
       canonical=st.booleans(), parallel=st.sampled_from([None, False, True]), seed=st.integers(0, 2**32 - 1))
def test_matches_scipy_on_random_matrices(shape, p, density, empty, canonical, parallel, seed):
    rng = np.random.default_rng(seed)
    a = random_csr(rng, *shape, density, empty, canonical)
    x = rng.standard_normal((shape[1], p))
    op = SparseOperator(a)
    assert op.shape == a.shape and op.matrix.has_canonical_format
    assert np.allclose(op.matrix.toarray(), a.toarray(), rtol=1e-14, atol=1e-14)
    assert op.nnz == op.matrix.nnz <= a.nnz
    assert_close(op.apply(x, parallel=parallel), a @ x, a, x)
    assert_close(op @ x, a @ x, a, x)


@settings(max_examples=40, deadline=None)
@given(shape=shapes, density=st.floats(0.0, 1.0), canonical=st.booleans(),
       parallel=st.sampled_from([None, False, True]), seed=st.integers(0, 2**32 - 1))
def test_vectors(shape, density, canonical, parallel, seed):
    rng = np.random.default_rng(seed)
    a = random_csr(rng, *shape, density, 0.2, canonical)
    v = rng.standard_normal(shape[1])
    y = SparseOperator(a).apply(v, parallel=parallel)
    assert y.shape == (shape[0],)
    assert_close(y, a @ v, a, v)
    col = SparseOperator(a) @ v[:, None]                  # a single column as a 2-D array
    assert col.shape == (shape[0], 1)
    assert_close(col, a @ v[:, None], a, v[:, None])


def test_large_sph_operator_threaded_and_serial_agree_with_scipy():
    gx, gy, lap = spmm.sph_operators(32)
    rng = np.random.default_rng(1)
    for p in (1, 7, 56):
        x = rng.standard_normal((lap.shape[0], p))
        for a in (gx, lap):
            op = SparseOperator(a)
            for parallel in (False, True):
                y = op.apply(x, parallel=parallel)
                ref = a @ x
                assert np.abs(y - ref).max() <= 1e-14 * np.abs(ref).max()


def test_non_contiguous_and_non_float_input():
    rng = np.random.default_rng(2)
    a = random_csr(rng, 30, 40, 0.2)
    op = SparseOperator(a)
    x = rng.standard_normal((40, 12))
    for xx in (np.asfortranarray(x), x[:, ::2], x[::-1], x.T.copy().T):
        assert_close(op @ xx, a @ xx, a, xx)
    xi = rng.integers(-5, 5, size=(40, 3))
    assert_close(op @ xi, a @ xi, a, xi)
    xf = x.astype(np.float32)
    assert_close(op @ xf, a @ xf.astype(np.float64), a, xf)
    v = x[:, 3]                                          # a strided vector
    assert_close(op @ v, a @ v, a, v)


def test_out_is_reused_and_checked():
    rng = np.random.default_rng(3)
    a = random_csr(rng, 20, 25, 0.3)
    op = SparseOperator(a)
    x = rng.standard_normal((25, 6))
    out = np.full((20, 6), np.nan)
    assert op.apply(x, out) is out
    assert_close(out, a @ x, a, x)
    v = np.empty(20)
    y = op.apply(x[:, 0], v)
    assert np.shares_memory(y, v)
    assert_close(v, a @ x[:, 0], a, x[:, 0])
    with pytest.raises(ValueError):
        op.apply(x, np.empty((20, 5)))
    with pytest.raises(ValueError):
        op.apply(x, np.empty((6, 20)).T)                 # not C-contiguous


def test_shape_mismatch_and_bad_ndim():
    op = SparseOperator(sp.eye(5, 4, format="csr"))
    with pytest.raises(ValueError):
        op @ np.ones((5, 2))
    with pytest.raises(ValueError):
        op @ np.ones((4, 2, 2))


def test_other_formats_complex_and_sparse_fall_back():
    rng = np.random.default_rng(4)
    a = random_csr(rng, 15, 15, 0.3)
    op = SparseOperator(a.tocoo())                       # converted to CSR
    assert op.matrix.format == "csr"
    x = rng.standard_normal((15, 3))
    assert_close(op @ x, a @ x, a, x)
    xc = x + 1j * rng.standard_normal((15, 3))
    assert np.allclose(op @ xc, a @ xc, rtol=1e-14)
    ac = a * (1 + 2j)
    assert np.allclose(SparseOperator(ac) @ x, ac @ x, rtol=1e-14)
    xs = sp.random(15, 4, density=0.5, format="csr", random_state=rng)
    assert abs(op @ xs - a @ xs).max() < 1e-14


@settings(max_examples=60, deadline=None)
@given(shape=shapes, k=st.integers(1, 4), p=st.integers(0, 12), density=st.floats(0.0, 1.0),
       same_pattern=st.booleans(), canonical=st.booleans(), parallel=st.sampled_from([None, False, True]),
       seed=st.integers(0, 2**32 - 1))
def test_fused_equals_separate(shape, k, p, density, same_pattern, canonical, parallel, seed):
    rng = np.random.default_rng(seed)
    base = random_csr(rng, *shape, density, 0.2, canonical)
    mats = []
    for _ in range(k):
        if same_pattern:
            m = base.copy()
            m.data = rng.standard_normal(m.nnz)
        else:
            m = random_csr(rng, *shape, density, 0.2, canonical)
        mats.append(m)
    x = rng.standard_normal((shape[1], p))
    fused = FusedOperator(mats)
    if same_pattern and canonical:
        assert fused.fused
    ys = fused.apply(x, parallel=parallel)
    assert len(ys) == k
    for y, m in zip(ys, mats):
        assert_close(y, m @ x, m, x)
        assert_close(y, SparseOperator(m).apply(x, parallel=parallel), m, x)
    v = x[:, 0] if p else np.zeros(shape[1])
    for y, m in zip(apply_many(mats, v), mats):
        assert y.shape == (shape[0],)
        assert_close(y, m @ v, m, v)


def test_fused_sph_operators_and_cache():
    gx, gy, lap = spmm.sph_operators(32)
    ops = [SparseOperator(m) for m in (gx, gy, lap)]
    x = np.random.default_rng(5).standard_normal((lap.shape[0], 56))
    first = apply_many(ops, x)
    fused = next(v[1] for v in spmm._FUSED_CACHE.values() if v[0] == tuple(ops))
    assert fused.fused and fused.nnz == lap.nnz              # the Laplacian's pattern holds the gradients'
    second = apply_many(ops, x)
    assert next(v[1] for v in spmm._FUSED_CACHE.values() if v[0] == tuple(ops)) is fused
    for y1, y2, m in zip(first, second, (gx, gy, lap)):
        assert np.array_equal(y1, y2)
        assert np.abs(y1 - m @ x).max() <= 1e-14 * np.abs(m @ x).max()
        assert np.array_equal(y1, SparseOperator(m) @ x)   # same pattern order: identical to the unfused kernel
    out = np.empty((3,) + x.shape)
    ys = apply_many(fused, x, out)
    assert all(np.shares_memory(y, out) for y in ys)


def test_unrelated_patterns_are_not_fused():
    rng = np.random.default_rng(6)
    a, b = random_csr(rng, 50, 50, 0.1), random_csr(rng, 50, 50, 0.1)
    fused = FusedOperator([a, b])
    assert not fused.fused
    x = rng.standard_normal((50, 4))
    for y, m in zip(fused.apply(x), (a, b)):
        assert_close(y, m @ x, m, x)
    with pytest.raises(ValueError):
        FusedOperator([a, random_csr(rng, 50, 40, 0.1)])


def test_compile_runs():
    spmm.compile()


def test_operator_is_a_snapshot_of_the_matrix():
    """scipy canonicalises a matrix in place (abs, sum_duplicates, sort_indices); the operator must not care."""
    rng = np.random.default_rng(7)
    a = random_csr(rng, 40, 30, 0.3, canonical=False)
    ref = a.toarray()
    op = SparseOperator(a)
    abs(a)                                     # sums a's duplicates in place
    a.sort_indices()
    a.data *= 2.0
    x = rng.standard_normal((30, 5))
    assert_close(op @ x, ref @ x, sp.csr_matrix(ref), x)


@settings(max_examples=60, deadline=None)
@given(shape=shapes, p=st.integers(1, 12), density=st.floats(0.0, 1.0), canonical=st.booleans(),
       seed=st.integers(0, 2**32 - 1))
def test_apply_right_is_the_product_then_the_matrix(shape, p, density, canonical, seed):
    """``(A @ X) @ M``: the fused narrow kernel (P ≤ NARROW_MAX_COLUMNS) and the fallback."""
    rng = np.random.default_rng(seed)
    a = random_csr(rng, *shape, density, 0.2, canonical)
    x = rng.standard_normal((shape[1], p))
    m = rng.standard_normal((p, p))
    op = SparseOperator(a)
    ref = (a @ x) @ m
    y = op.apply_right(x, m)
    assert y.shape == ref.shape
    assert np.allclose(y, ref, rtol=1e-12, atol=1e-12 * (1 + (abs(a) @ np.abs(x)).max(initial=0) * np.abs(m).max()))
    out = np.full(ref.shape, np.nan)
    assert op.apply_right(x, m, out=out) is out and np.allclose(out, y, rtol=1e-13, atol=1e-13)


def test_narrow_kernel_agrees_with_the_generic_one():
    """Few columns go to the compile-time-width kernel; it agrees with the generic kernel and scipy."""
    rng = np.random.default_rng(3)
    a = random_csr(rng, 300, 300, 0.02)
    op = SparseOperator(a)
    for p in range(2, spmm.NARROW_MAX_COLUMNS + 1):
        x = rng.standard_normal((300, p))
        generic = spmm._spmm_serial(op._indptr, op._indices, op._data, x, np.empty((300, p)))
        narrow = spmm._spmm_narrow(op._indptr, op._indices, op._data, x, np.empty((300, p)), spmm._WIDTHS[p])
        assert_close(narrow, generic, a, x)
        assert_close(op.apply(x), a @ x, a, x)

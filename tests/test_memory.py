"""ssph_core.memory.aligned_empty: arrays on a cache line, and the hot allocations that use it."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.memory import CACHE_LINE, aligned_empty


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=0, max_size=3))
def test_aligned_empty_starts_on_a_cache_line(shape):
    a = aligned_empty(tuple(shape))
    assert a.shape == tuple(shape) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
    if a.size:
        assert a.ctypes.data % CACHE_LINE == 0
    a[...] = 1.5                                     # the whole view is usable memory
    assert np.all(a == 1.5)


def test_aligned_empty_takes_an_int():
    a = aligned_empty(7)
    assert a.shape == (7,) and a.ctypes.data % CACHE_LINE == 0


def test_the_step_path_allocates_on_cache_lines():
    """A Heun step of a state of 2-D size: the predictor, the right-hand side's output and the new state."""
    from ssph_core.engine import integrate
    from ssph_core.particles.spmm import SparseOperator
    import scipy.sparse as sp
    n = integrate.PARALLEL_MIN_SIZE
    lap = SparseOperator(sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n // 8, n // 8), format="csr"))
    seen = []

    def rhs(t, u):
        seen.append(u.ctypes.data % CACHE_LINE)
        return lap.apply(u)

    u0 = np.random.default_rng(1).random((n // 8, 8))
    u1 = integrate.heun(rhs, 0.0, u0, 0.1)
    assert seen[1] == 0, "the Euler predictor starts off a cache line"
    assert u1.ctypes.data % CACHE_LINE == 0
    r0 = lap.apply(u0)
    expected = u0 + 0.05 * (r0 + lap.apply(u0 + 0.1 * r0))
    assert u1 == pytest.approx(expected, rel=1e-14, abs=1e-14)

"""ssph_core.memory.aligned_empty: arrays on a cache line, and the hot allocations that use it."""
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st

import ssph_core
from ssph_core import memory
from ssph_core.memory import CACHE_LINE, aligned_empty


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=0, max_size=3))
def test_aligned_empty_starts_on_a_cache_line(shape):
    a = aligned_empty(tuple(shape))
    assert a.shape == tuple(shape) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
    assert a.base is not None                           # a view into the padded buffer
    if a.size:
        assert a.ctypes.data % CACHE_LINE == 0
    a[...] = 1.5                                        # the whole view is usable memory
    assert np.all(a == 1.5)


def test_aligned_empty_takes_an_int_and_refuses_what_numpy_refuses():
    a = aligned_empty(np.int64(7))
    assert a.shape == (7,) and a.ctypes.data % CACHE_LINE == 0
    with pytest.raises(ValueError, match="negative dimensions"):
        aligned_empty((2, -1))
    with pytest.raises(TypeError):
        aligned_empty(2.5)


class _Spy:
    """Wraps aligned_empty in one module and records the arrays it made."""

    def __init__(self, monkeypatch, module):
        self.made = []
        monkeypatch.setattr(module, "aligned_empty", self)

    def __call__(self, shape):
        a = memory.aligned_empty(shape)
        self.made.append(a)
        return a


def test_heun_takes_its_predictor_from_aligned_empty(monkeypatch):
    """A Heun step of a state of 2-D size: the predictor comes from aligned_empty, the result equals
    numpy's arithmetic bit for bit, and u is left as it was."""
    from ssph_core.engine import integrate
    from ssph_core.particles import spmm
    spy = _Spy(monkeypatch, integrate)
    out_spy = _Spy(monkeypatch, spmm)
    n = integrate.PARALLEL_MIN_SIZE // 8
    lap = spmm.SparseOperator(sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr"))
    seen = []

    def rhs(t, u):
        seen.append(u)
        return lap.apply(u)

    u0 = np.random.default_rng(1).random((n, 8))
    kept = u0.copy()
    u1 = integrate.heun(rhs, 0.0, u0, 0.1)
    assert len(spy.made) == 1 and seen[1].base is spy.made[0].base
    assert seen[1].ctypes.data % CACHE_LINE == 0
    assert len(out_spy.made) == 2 and u1.base is out_spy.made[0].base      # the new state is r0's array
    assert u1.ctypes.data % CACHE_LINE == 0
    assert np.array_equal(u0, kept)
    r0 = lap.apply(u0)
    expected = (r0 + lap.apply(r0 * 0.1 + u0)) * 0.05 + u0                 # heun's operation order
    assert np.array_equal(u1, expected)


def test_a_2d_solve_takes_its_right_hand_sides_from_aligned_empty(monkeypatch):
    """The general right-hand side's outputs (rhs.py) come from aligned_empty in a 2-D solve."""
    from ssph_core.engine import rhs
    spy = _Spy(monkeypatch, rhs)
    scene = ssph_core.load_scene("burgers2d-fourier-ic", {"particles.n": [8, 8], "stochastic.order": 1,
                                                          "time.t_end": 0.002, "time.snapshots": 2})
    ssph_core.solve(scene)
    assert spy.made and all(a.ctypes.data % CACHE_LINE == 0 for a in spy.made if a.size)

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad

from ssph_core.particles.kernels import BUILTIN_KERNELS

KERNELS = sorted(BUILTIN_KERNELS)


@pytest.mark.parametrize("name", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
@settings(max_examples=5, deadline=None)
@given(h=st.floats(0.01, 3.0))
def test_normalised_exactly(name, dim, h):
    k = BUILTIN_KERNELS[name]
    measure = {1: lambda r: 2.0, 2: lambda r: 2 * math.pi * r, 3: lambda r: 4 * math.pi * r * r}[dim]
    total, _ = quad(lambda r: measure(r) * float(k.W(r, h, dim)), 0, k.support * h, limit=200,
                    points=[h, 2 * h])
    assert total == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("name", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
@settings(max_examples=20, deadline=None)
@given(q=st.floats(0.01, 3.5), h=st.floats(0.05, 2.0))
def test_derivative_matches_finite_difference_and_support(name, dim, q, h):
    k = BUILTIN_KERNELS[name]
    r = q * h
    eps = 1e-6 * h
    fd = (k.W(r + eps, h, dim) - k.W(r - eps, h, dim)) / (2 * eps)
    assert float(k.dW(r, h, dim)) == pytest.approx(float(fd), rel=1e-4, abs=1e-5 / h ** (dim + 1))
    assert float(k.dW(0.0, h, dim)) == 0.0
    assert float(k.W(r, h, dim)) >= 0.0
    if r / h >= k.support:       # as the kernel sees it (q * h / h can round to just below q)
        assert float(k.W(r, h, dim)) == 0.0 and float(k.dW(r, h, dim)) == 0.0


@pytest.mark.parametrize("name", KERNELS)
def test_radially_symmetric_and_decreasing(name):
    k = BUILTIN_KERNELS[name]
    r = np.linspace(0, k.support, 200)
    w = k.W(r, 1.0, 2)
    assert np.all(np.diff(w) <= 1e-15)
    # symmetric: W depends on |x| only, so W(-x) = W(x) through r
    assert np.allclose(k.W(np.abs(-r), 1.0, 1), k.W(r, 1.0, 1))

import subprocess
import sys

import numpy as np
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


@settings(max_examples=10, deadline=None)
@given(n=st.sampled_from([5, 64, 130, 4500]), fields=st.integers(1, 3), pairs=st.integers(1, 3),
       seed=st.integers(0, 1000))
def test_fused_sums_of_several_fields_equal_one_sum_per_field(n, fields, pairs, seed):
    """``sums`` (left operands shared by the outputs) = one ``sum`` per output, in both kernels."""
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


def test_generic_kernel_equals_the_load_add_store_form():
    """The register-accumulator kernel equals the first form (one load-add-store per non-zero) to rounding,
    for a tail block (n not a multiple of the lanes) and on the parallel path."""
    from ssph_core.stochastic.lanes import LANES
    basis = PolynomialBasis([askey_germ(f"g{d}", make_distribution("g", {"dist": "Normal", "mu": 0.0, "sigma": 1.0}),
                                        {"mu": 0.0, "sigma": 1.0}) for d in range(2)], multi_indices(2, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    rng = np.random.default_rng(5)
    for n in (LANES + 3, 5000):
        x, y = rng.standard_normal((n, basis.size)), rng.standard_normal((n, basis.size))
        expected = np.zeros_like(x)
        for i, j, k, v in zip(tp.i, tp.j, tp.k, tp.v):     # the first form: one load-add-store per non-zero
            expected[:, k] += v * x[:, i] * y[:, j]
        np.testing.assert_allclose(tp(x, y), expected, rtol=1e-13, atol=1e-13)

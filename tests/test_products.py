import subprocess
import sys

import numpy as np
from hypothesis import given, settings, strategies as st

from ssph_core.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ssph_core.products import TripleProduct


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
    code = ("from ssph_core.products import TripleProduct, _galerkin_product\n"
            "import numpy as np\n"
            "TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), 1).compile()\n"
            "print(sum(_galerkin_product.stats.cache_hits.values()))\n")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            for _ in range(2)]
    assert int(runs[1].stdout.strip()) >= 1

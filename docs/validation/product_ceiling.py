"""The triple-product kernel against dgemm and against its first form's ceiling, measured on one thread.

    python docs/validation/product_ceiling.py [--repeat 5]

Prints, each on one thread (numba's serial kernel; BLAS limited to one thread through threadpoolctl,
so the three rates are per core and no threading effect enters):

* numpy's dgemm rate (1500 × 1500);
* the rate of the generic triple-product kernel's first form's innermost update ``o[b] += v · x[b] · y[b]`` over
  64 lanes with its three rows held in L1 and nothing else in the loop: no index loads, no transposes,
  no cache misses, 32-byte aligned rows (:func:`ssph_core.cli.bench.update_ceiling`, which ``ssph bench``
  prints too), the most a kernel of that form can do on this core (the present kernel,
  :mod:`ssph_core.stochastic.lanes`, keeps its outputs in registers and can pass it);
* the generic kernel itself (:func:`ssph_core.stochastic.products.galerkin_product`, serial) for the 2-D
  Burgers shape: 5 inputs, q = 3, P = 56, 1941 non-zeros, 16384 particles, one product.

Counts are those of ``ssph bench``: tensor non-zeros × particles per call.
"""
import argparse

import numpy as np

from ssph_core.cli.bench import _best, update_ceiling
from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ssph_core.stochastic.products import TripleProduct, galerkin_product


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    loop, gemm = update_ceiling(args.repeat)
    germs = [askey_germ(f"g{d}", make_distribution("g", {"dist": "Normal", "mu": 0.0, "sigma": 1.0}),
                        {"mu": 0.0, "sigma": 1.0}) for d in range(5)]
    basis = PolynomialBasis(germs, multi_indices(5, 3))
    tp = TripleProduct(*basis.triple_tensor(), basis.size)
    n = 16384
    rng = np.random.default_rng(2)
    a, b = rng.random((n, basis.size)), rng.random((n, basis.size))
    out = (np.empty_like(a),)
    call = (lambda: galerkin_product((a,), (b,), np.ones(1), tp, out, parallel=False))
    call()
    kernel = tp.nnz * n / _best(call, args.repeat)
    print(f"one thread: numpy dgemm {gemm / 1e9:.2f} G multiply-adds/s")
    print(f"one thread: the first form's update loop alone, rows in L1 {loop / 1e9:.2f} G/s "
          f"({100 * loop / gemm:.1f} % of dgemm)")
    print(f"one thread: generic triple-product kernel, P = {basis.size}, nnz = {tp.nnz}, N = {n}: "
          f"{kernel / 1e9:.2f} G/s ({100 * kernel / gemm:.1f} % of dgemm, {100 * kernel / loop:.0f} % of the loop's)")


if __name__ == "__main__":
    main()

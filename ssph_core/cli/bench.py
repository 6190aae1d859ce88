"""Benchmarks that print figures (speed targets are checked here, never by timed tests).

``ssph bench`` measures, in one process:

* the Galerkin triple-product kernel's throughput in multiply-adds per second
  (non-zeros of E[Φ_i Φ_j Φ_k] × particles per call) for the shapes of the
  built-in scenes, next to
  — the generic kernel and, for bases up to ``generated.MAX_SIZE``, the
  kernels generated for the tensor (:mod:`ssph_core.stochastic.generated`) — next to
* numpy's dgemm rate on the same machine (a square matrix product), so the
  kernel's efficiency reads as a fraction of the BLAS peak.
"""
from __future__ import annotations

import time

import numpy as np

from ..stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ..stochastic.products import TripleProduct

CASES = [
    ("1-D Burgers, 2 inputs, q = 3", 2, 3, 512),
    ("1-D Burgers, 2 inputs, q = 5", 2, 5, 512),
    ("2-D Burgers, 5 inputs, q = 3", 5, 3, 16384),
]


def _best(fn, repeat: int, min_time: float = 0.2) -> float:
    """Best of ``repeat`` mean times per call of ``fn()``, each over at least ``min_time`` seconds."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        n, start = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        best = min(best, elapsed / n)
    return best


def dgemm_rate(n: int = 1500, repeat: int = 3) -> float:
    """Multiply-adds per second of numpy's matrix product (n × n).

    Parameters
    ----------
    n : int
        Matrix size.
    repeat : int
        Timings taken; the best counts.

    Returns
    -------
    float
        ``n**3`` divided by the best time of one product.
    """
    a = np.random.default_rng(0).random((n, n))
    b = np.random.default_rng(1).random((n, n))
    return n ** 3 / _best(lambda: a @ b, repeat)


def product_rates(repeat: int = 3) -> list[dict]:
    """Time the triple-product kernels for each shape of :data:`CASES`.

    Parameters
    ----------
    repeat : int
        Best of this many timings per kernel.

    Returns
    -------
    list of dict
        Per case: ``case``, ``particles``, ``P``, ``nnz`` and, per kernel (``generic``, and ``generated`` and
        ``generated_square`` where the tensor is small enough), ``{"seconds", "fma_per_s"}``.
    """
    rows = []
    for label, p, q, n in CASES:
        germs = [askey_germ(f"g{d}", make_distribution("g", {"dist": "Normal", "mu": 0.0, "sigma": 1.0}),
                            {"mu": 0.0, "sigma": 1.0}) for d in range(p)]
        basis = PolynomialBasis(germs, multi_indices(p, q))
        tp = TripleProduct(*basis.triple_tensor(), basis.size)
        tp.compile()
        rng = np.random.default_rng(2)
        x, y = rng.random((n, basis.size)), rng.random((n, basis.size))
        out = np.empty_like(x)
        row = {"case": label, "particles": n, "P": basis.size, "nnz": tp.nnz}
        special = TripleProduct(tp.i, tp.j, tp.k, tp.v, tp.size)
        kernels = {"generic": lambda: tp(x, y)}
        if special.specialise():         # kernels unrolled for this tensor (compiled once, then cached)
            kernels["generated"] = lambda: special.generated.product(x, y, 1.0, out, False)
            kernels["generated_square"] = lambda: special.generated.square(x, 1.0, out, False)
        for name, fn in kernels.items():
            sec = _best(fn, repeat)
            row[name] = {"seconds": sec, "fma_per_s": tp.nnz * n / sec}
        rows.append(row)
    return rows


def main() -> int:
    """Print the dgemm rate and every kernel's throughput (``ssph bench``).

    Returns
    -------
    int
        Exit code 0.
    """
    gemm = dgemm_rate()
    print(f"numpy dgemm (1500 x 1500): {gemm / 1e9:.2f} G multiply-adds/s")
    for r in product_rates():
        print(f"triple product, {r['case']}: N = {r['particles']}, P = {r['P']}, nnz = {r['nnz']}:")
        for name in ("generic", "generated", "generated_square"):
            if name in r:
                k = r[name]
                print(f"  {name + ' kernel':<24} {k['seconds'] * 1e3:8.3f} ms/call, {k['fma_per_s'] / 1e9:6.2f} G "
                      f"multiply-adds/s ({100 * k['fma_per_s'] / gemm:.1f} % of dgemm)")
    print("(multiply-adds: tensor non-zeros x particles per call; the square kernel, x * x, does about half "
          "of them and is counted at the full number)")
    return 0

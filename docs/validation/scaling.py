"""Scaling of the S-SPH solve time: in particles (32² … 128²) and in the triple tensor's non-zeros.

    python docs/validation/scaling.py [--scenes ...] [--sizes 32 64 128] [--orders 1 2 3 4] [--n-orders 64]

For each scene: solve time at total degree 3 for each size n² (exponent b of
time ∝ N^b by a least-squares fit of the logs), then at n = --n-orders for
each order, with P and the tensor's non-zeros (exponent of time ∝ nnz^b).
One process, one run after the other.
"""
import argparse

import numpy as np

import ssph_core
from ssph_core.engine.problem import Problem


def fit(x, y):
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[32, 64, 128])
    ap.add_argument("--orders", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--n-orders", type=int, default=64)
    args = ap.parse_args()
    for name in args.scenes:
        times = []
        for n in args.sizes:
            sol = ssph_core.solve(ssph_core.load_scene(name, {"particles.n": [n, n]}), order=3)
            times.append(sol.timings["solve_s"])
            print(f"{name}: {n}² = {n * n} particles, q = 3: solve {sol.timings['solve_s']:.2f} s", flush=True)
        print(f"{name}: solve time ∝ N^{fit([n * n for n in args.sizes], times):.2f} (N = particles)")
        nnz, ot = [], []
        scene = ssph_core.load_scene(name, {"particles.n": [args.n_orders] * 2})
        for q in args.orders:
            basis = Problem(scene).basis(q)
            k = len(basis.triple_tensor()[0])
            sol = ssph_core.solve(scene, order=q)
            nnz.append(k)
            ot.append(sol.timings["solve_s"])
            print(f"{name}: {args.n_orders}², q = {q}: P = {basis.size}, {k} tensor non-zeros, solve "
                  f"{sol.timings['solve_s']:.2f} s", flush=True)
        print(f"{name}: solve time ∝ nnz^{fit(nnz, ot):.2f} at {args.n_orders}² (orders {args.orders})")


if __name__ == "__main__":
    main()

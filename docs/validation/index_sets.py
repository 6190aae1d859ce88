"""Index sets beyond total degree on the 2-D scenes: error against total degree q + 1, P and solve time.

    python docs/validation/index_sets.py [--n 32] [--order 3] [--scenes burgers2d-fourier-ic ...]

For each scene: the reference is S-SPH with total degree ``order + 1``; then
total degree ``order``, hyperbolic cross (q_norm 0.5, 0.7), anisotropic
(automatic weights) and adaptive (tolerances 1e-3, 1e-4) at ``order``, each
with its relative L2 error of mean and std at t_end (largest over the
fields), P and solve time (adaptive: the final run's, and all passes').
All runs in one process, one after the other.
"""
import argparse

import numpy as np

import ssph_core


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--scenes", nargs="+", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    args = ap.parse_args()
    q = args.order
    for name in args.scenes:
        base = {"particles.n": [args.n, args.n]}
        ref = ssph_core.solve(ssph_core.load_scene(name, base), order=q + 1)
        print(f"\n{name} at {args.n}², t = {ref.t[-1]:g}; reference total degree q = {q + 1} "
              f"(P = {ref.coeffs.shape[-1]}, solve {ref.timings['solve_s']:.2f} s)")
        print(f"{'index set':<34}{'P':>5}{'mean err':>11}{'std err':>11}{'solve s':>9}{'passes s':>10}")
        runs = [("total", {}), ("hyperbolic q_norm 0.7", {"stochastic.q_norm": 0.7, "stochastic.index_set": "hyperbolic"}),
                ("hyperbolic q_norm 0.5", {"stochastic.q_norm": 0.5, "stochastic.index_set": "hyperbolic"}),
                ("anisotropic (automatic weights)", {"stochastic.index_set": "anisotropic"}),
                ("adaptive tol 1e-3", {"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-3}),
                ("adaptive tol 1e-4", {"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-4}),
                ("adaptive tol 1e-5", {"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-5})]
        for label, over in runs:
            sol = ssph_core.solve(ssph_core.load_scene(name, dict(base, **over)), order=q)
            em = max(rel(sol.mean[-1, :, f], ref.mean[-1, :, f]) for f in range(len(sol.fields)))
            es = max(rel(sol.std[-1, :, f], ref.std[-1, :, f]) for f in range(len(sol.fields)))
            own = sol.meta["index_set"].get("result_solve_s", sol.timings["solve_s"])   # the result run alone
            passes = sol.timings["solve_s"] if "result_solve_s" in sol.meta["index_set"] else None   # every pass
            extra = f"{passes:10.2f}" if passes is not None else f"{'':>10}"
            print(f"{label:<34}{sol.coeffs.shape[-1]:5d}{em:11.2e}{es:11.2e}{own:9.2f}{extra}")


if __name__ == "__main__":
    main()

"""Pruned index sets (``stochastic.adaptive.method = "prune"``) on the 2-D scenes against total degree.

    python docs/validation/pruned_sets.py [--n 128] [--reference 4] [--order 4] [--pilot 16]
                                          [--tolerances 1e-4 3e-5 3e-6 1e-6] [--scenes ...] [--paired K]

For each scene at n², in one process: the reference (S-SPH, total degree ``--reference``), total
degree 3, the enriched adaptive set (tolerance 1e-3, up to degree 3, passes on the pilot lattice),
and for each tolerance the pruned set: one run of total degree ``--order`` on the pilot lattice, the
terms holding at least the tolerance of the variance kept with their backward neighbours, that set
run at n².  Prints P (and the kept terms by degree), the relative L2 errors of mean and std at
t_end against the reference (largest over the fields), and the solve time charged to each run (an
adaptive run's: its pilot passes and its final run).  A pruned set of degree ``--order`` judged
against a reference of the same total degree is a subset of it: take ``--reference`` above
``--order`` for an unbiased error (at 32² or 64²).  The defaults (reference 4 at 128²) are the
biased reading, chosen for cost: total degree 5 at 128² is P = 252.

``--paired K`` prints timings only: total degree 3, then each pruned set, K times over in one
process, each pruned run's cost (pilot and run) as a fraction of the total-degree run just before it.
"""
import argparse

import numpy as np

import ssph_core


def pruned(pilot, tol):
    """The overrides of a pruned run at tolerance ``tol`` on the pilot lattice of ``pilot``."""
    return dict(pilot, **{"stochastic.adaptive.method": "prune", "stochastic.adaptive.tolerance": tol})


def paired(name, base, pilot, args):
    """``--paired``: total degree 3, then each pruned set, ``args.paired`` times; the cost ratios."""
    for _ in range(args.paired):
        total = ssph_core.solve(ssph_core.load_scene(name, base), order=3)
        line = f"{name} at {args.n}²: total q = 3 solve {total.timings['solve_s']:.1f} s"
        for tol in args.tolerances:
            run = ssph_core.solve(ssph_core.load_scene(name, dict(base, **pruned(pilot, tol))), order=args.order)
            final = run.meta["index_set"]["final"]
            line += (f"; pruned {tol:g} (P = {run.coeffs.shape[-1]}) solve {run.timings['solve_s']:.1f} s (pilot "
                     f"{final['pilot_passes_s']:.1f} s + run {final['solve_s']:.1f} s): "
                     f"{run.timings['solve_s'] / total.timings['solve_s']:.2f} of total 3")
        print(line, flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--reference", type=int, default=4)
    ap.add_argument("--order", type=int, default=4)
    ap.add_argument("--pilot", type=int, default=16)
    ap.add_argument("--tolerances", nargs="+", type=float, default=[1e-4, 3e-5, 3e-6, 1e-6])
    ap.add_argument("--scenes", nargs="+", default=["burgers2d-random-viscosity", "burgers2d-fourier-ic"])
    ap.add_argument("--paired", type=int, default=0, help="timings only: K rounds of total 3 then each pruned set")
    args = ap.parse_args()
    for name in args.scenes:
        base = {"particles.n": [args.n, args.n]}
        pilot = {"stochastic.index_set": "adaptive", "stochastic.adaptive.pilot": [args.pilot, args.pilot]}
        if args.paired:
            paired(name, base, pilot, args)
            continue
        ref = ssph_core.solve(ssph_core.load_scene(name, base), order=args.reference)
        print(f"\n{name} at {args.n}², t = {ref.t[-1]:g}; reference total degree {args.reference} "
              f"(P = {ref.coeffs.shape[-1]}, solve {ref.timings['solve_s']:.1f} s); pilot {args.pilot}²", flush=True)
        print(f"{'index set':<32}{'P':>5}  {'by degree':<22}{'mean err':>11}{'std err':>11}{'solve s':>9}")
        runs = [("total q = 3", 3, {}), ("enriched 1e-3, q ≤ 3", 3, pilot)]
        runs += [(f"pruned {tol:g}, q ≤ {args.order}", args.order, pruned(pilot, tol)) for tol in args.tolerances]
        for label, q, over in runs:
            sol = ssph_core.solve(ssph_core.load_scene(name, dict(base, **over)), order=q)
            e = ssph_core.errors(sol, ref)
            degrees = np.bincount(np.asarray(sol.meta["multi_indices"]).sum(axis=1)).tolist()
            print(f"{label:<32}{sol.coeffs.shape[-1]:>5}  {str(degrees):<22}{e['mean']:11.3e}{e['std']:11.3e}"
                  f"{sol.timings['solve_s']:9.2f}", flush=True)


if __name__ == "__main__":
    main()

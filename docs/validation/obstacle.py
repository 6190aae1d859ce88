"""The channel past a circular obstacle (issue 21): S-SPH against Monte Carlo of the same discretisation.

    python docs/validation/obstacle.py [--samples 500] [--orders 3 4 5] [--mc DIR] [--figures docs/figures]

Prints the S-SPH solve time, the relative L2 difference of its mean and std
fields from Monte Carlo's at t_end next to Monte Carlo's standard-error band
(2 se: "within the band" when the difference is below it), Monte Carlo's
measured time per sample, and the 5,000-sample time extrapolated from it (said
so).  With --figures it also draws the mean and std of u around the obstacle
(obstacle-plots/u_t1.000.png); ``ssph particles burgers2d-obstacle`` draws the
particles with their ghosts.
"""
import argparse
from pathlib import Path

import ssph_core
from ssph_core.methods.reference import errors, mc_band

NAME = "burgers2d-obstacle"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--orders", type=int, nargs="+", default=[3])
    ap.add_argument("--mc", type=Path, default=None, help="a saved Monte Carlo run to reuse (else run and save it)")
    ap.add_argument("--batch", type=int, default=250)
    ap.add_argument("--figures", type=Path, default=None)
    args = ap.parse_args()
    if args.mc is not None and (args.mc / "meta.json").exists():
        mc = ssph_core.Solution.load(args.mc)
        print(f"Monte Carlo: {mc.meta['samples']} samples from {args.mc}")
    else:
        mc = ssph_core.monte_carlo(NAME, samples=args.samples, seed=0, batch=args.batch)
        per_sample = mc.timings["solve_s"] / args.samples
        print(f"Monte Carlo: {args.samples} samples in {mc.timings['solve_s']:.1f} s, {per_sample * 1e3:.2f} ms a "
              f"sample; 5,000 samples extrapolated from that: {5000 * per_sample:.1f} s")
        if args.mc is not None:
            mc.save(args.mc)
    band = mc_band(mc)
    for order in args.orders:
        sol = ssph_core.solve(ssph_core.load_scene(NAME, {"stochastic.order": order}))
        e = errors(sol, mc)
        verdict = ", ".join(f"{stat} {e[stat]:.3e} (band {2 * band[stat]:.3e}: "
                            f"{'within' if e[stat] <= 2 * band[stat] else 'outside'})" for stat in ("mean", "std"))
        print(f"S-SPH q = {order}, P = {sol.meta['basis_size']}, {sol.x.shape[0]} particles: solve "
              f"{sol.timings['solve_s']:.2f} s; |S-SPH − MC| / |MC|: {verdict}")
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
        from ssph_core.output.plotting import plot_solution
        for f in plot_solution(sol, args.figures / "obstacle-plots", times=[sol.t[-1]], fields=["u"]):
            print(f"wrote {f}")


if __name__ == "__main__":
    main()

"""The channel past a circular obstacle (issue 21): S-SPH against Monte Carlo of the same discretisation.

    python docs/validation/obstacle.py [--samples 2000] [--figures docs/figures]

Prints the S-SPH solve time, the relative L2 difference of its mean and std
fields from Monte Carlo's at t_end next to Monte Carlo's standard-error band
(2 se: "within the band" when the difference is below it), Monte Carlo's
measured time per sample, and the 5,000-sample time extrapolated from it (said
so).  With --figures it also draws the particles with their ghosts
(obstacle-particles.png) and the mean and std of u around the obstacle
(obstacle-u.png).
"""
import argparse
from pathlib import Path

import numpy as np

import ssph_core
from ssph_core.engine.problem import Problem
from ssph_core.methods.reference import errors, mc_band

NAME = "burgers2d-obstacle"


def draw_particles(path):
    """The real particles and their ghosts, the wall pieces drawn over them."""
    from matplotlib.figure import Figure
    problem = Problem(ssph_core.load_scene(NAME))
    p, g = problem.particles, problem.operators.ghosts()
    fig = Figure(figsize=(11, 5.6), layout="constrained")
    ax = fig.subplots()
    ax.scatter(p.x[:, 0], p.x[:, 1], s=2, c="tab:blue", label=f"{p.n} particles")
    ax.scatter(g.x[:, 0], g.x[:, 1], s=2, c="tab:red", label=f"{g.n} ghosts")
    theta = np.linspace(0, 2 * np.pi, 200)
    ax.plot(0.5 + 0.15 * np.cos(theta), 0.5 + 0.15 * np.sin(theta), "k-", lw=0.8)
    ax.plot([0, 2, 2, 0, 0], [0, 0, 1, 1, 0], "k-", lw=0.8)
    ax.set_aspect("equal")
    ax.legend(loc="upper right")
    ax.set_title(f"{NAME}: particles (blue) and ghost particles (red) mirrored across the walls")
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=250)
    ap.add_argument("--figures", type=Path, default=None)
    args = ap.parse_args()
    sol = ssph_core.solve(NAME)
    print(f"{NAME}: S-SPH q = {sol.meta['order']}, P = {sol.meta['basis_size']}, {sol.x.shape[0]} particles: "
          f"solve {sol.timings['solve_s']:.2f} s")
    mc = ssph_core.monte_carlo(NAME, samples=args.samples, seed=0, batch=args.batch)
    per_sample = mc.timings["solve_s"] / args.samples
    e, band = errors(sol, mc), mc_band(mc)
    for stat in ("mean", "std"):
        print(f"  {stat}: |S-SPH − MC| / |MC| = {e[stat]:.3e}, MC band (2 se) = {2 * band[stat]:.3e}: "
              f"{'within' if e[stat] <= 2 * band[stat] else 'outside'}")
    print(f"Monte Carlo: {args.samples} samples in {mc.timings['solve_s']:.1f} s, {per_sample * 1e3:.2f} ms a sample; "
          f"5,000 samples extrapolated from that: {5000 * per_sample:.1f} s, "
          f"{5000 * per_sample / sol.timings['solve_s']:.0f}× the S-SPH solve")
    if args.figures is not None:
        draw_particles(args.figures / "obstacle-particles.png")
        sol.save("/tmp/ssph-obstacle")
        from ssph_core.output.plotting import plot_solution
        for f in plot_solution(sol, args.figures / "obstacle-plots", times=[sol.t[-1]], fields=["u"]):
            print(f"wrote {f}")


if __name__ == "__main__":
    main()

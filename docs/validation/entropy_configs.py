"""burgers1d-random-ic against the exact entropy solution: S-SPH over particle counts and orders, Monte Carlo
with 5,000 samples at the paper's discretisation (issue 20).

    python docs/validation/entropy_configs.py [--particles 512,1024,2048] [--orders 5,6,8] [--seeds 0,1,2]
                                              [--points N]

For each particle count J (``time.dt`` scaled with the spacing, 1e-3 at J = 512) and order: the S-SPH
solve time (the scene's germs) and its mean and std errors (relative L2 at T = 0.5) against the
entropy solution (``exact_like``: the Hopf–Lax solution averaged over the inputs by a tensor Gauss rule
on the scene's germs, the operator's 24 points a germ, or ``--points N``; the integrand jumps where a
sample's shock passes, so the rule converges slowly; with ``--points`` the default rule's distance from
the finer one is printed at J = 512).  At J = 512, Monte Carlo with 5,000 samples for each seed, against the same entropy solution.
Each S-SPH line also prints its "ceiling" against that Monte Carlo run, ``M (512 / J)² / P``: its
speed-up at equal cost per column (a Galerkin run applies the same SPH operators to its P coefficient
columns as Monte Carlo to its M samples, on J particles for J / 512 times the steps, and adds the triple
products); the kernels move the real ratio by the cost of a sample over a term's, which
``bounded_germs.py`` prints (0.22-0.40 on this scene: a term costs 2.5-4.5 samples).
Used in docs/stability.md ("Bounded germs").
"""
import argparse

import ssph_core
from ssph_core.errors import StabilityError
from ssph_core.methods.reference import errors, exact_like


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="512,1024,2048")
    ap.add_argument("--orders", default="5,6,8")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--points", type=int, default=None, help="Gauss points a germ of the entropy solution's rule "
                    "(default: the operator's, 24; at most 70: the operator refuses more than 5000 nodes)")
    args = ap.parse_args()
    for J in [int(j) for j in args.particles.split(",")]:
        scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [J], "time.dt": 1e-3 * 512 / J})
        exact = None
        for q in [int(q) for q in args.orders.split(",")]:
            try:
                sol = ssph_core.solve(scene, order=q)
            except StabilityError as exc:
                print(f"S-SPH J={J:5d} q={q:2d}: blew up: {str(exc)[:70]}", flush=True)
                continue
            exact = exact_like(sol, scene, points=args.points) if exact is None else exact
            e = errors(sol, exact)
            ceiling = args.samples * (512 / J) ** 2 / sol.coeffs.shape[-1]
            print(f"S-SPH J={J:5d} q={q:2d}: solve {sol.timings['solve_s']:6.2f} s  against the entropy solution: "
                  f"mean {e['mean']:.2e}  std {e['std']:.2e}  (ceiling against MC-{args.samples} at J = 512: "
                  f"{ceiling:.0f}x)", flush=True)
        if J == 512 and args.points and exact is not None:
            coarse = errors(exact_like(sol, scene), exact)
            print(f"entropy solution J=  512: the default rule (the operator's points) against {args.points}² "
                  f"nodes: mean {coarse['mean']:.2e}  std {coarse['std']:.2e}", flush=True)
        if J == 512 and args.seeds:
            for seed in [int(s) for s in args.seeds.split(",")]:
                mc = ssph_core.monte_carlo(scene, samples=args.samples, seed=seed)
                exact = exact_like(mc, scene, points=args.points) if exact is None else exact
                e = errors(mc, exact)
                print(f"MC-{args.samples} J=  512 seed {seed}: solve {mc.timings['solve_s']:6.2f} s  against the "
                      f"entropy solution: mean {e['mean']:.2e}  std {e['std']:.2e}", flush=True)


if __name__ == "__main__":
    main()

"""A tensor Gauss reference on the Monte Carlo samples' own solver, checked against itself and Monte Carlo (issue 20).

    python docs/validation/quadrature_reference.py [--scene burgers1d-random-ic] [--levels 40,80]
                                                   [--mc REF ...] [--orders 4,5,6,8,10] [--out DIR]

For a scene with two or three random inputs a tensor Gauss rule on the scene's germs
(:func:`ssph_core.collocation`, ``level + 1`` points a germ) integrates the deterministic solver's
statistics far more accurately than a sampling run of the same solver: its error is the rule's,
estimated by two levels against each other, not a standard error.  Printed: each level's node count
and time; the two finest levels against each other (at T and at t = 0); every ``--mc`` reference (a
Monte Carlo directory, e.g. ``ssph mc SCENE --samples 40000 --seed 1000000 --out REF``) against the
finest level, in its own bands; S-SPH at each of ``--orders`` against the finest level (at T and at
t = 0, where the difference is the projection of the initial data onto the basis).  ``--out`` saves the
finest level as a reference directory (``Solution.save``) for the other scripts.
Used in docs/stability.md ("Bounded germs").
"""
import argparse
import time

import ssph_core
from ssph_core.methods.reference import mc_band


def line(label, sol, ref):
    e, e0 = ssph_core.errors(sol, ref), ssph_core.errors(sol, ref, index=0)
    return (f"{label}: at T mean {e['mean']:.2e}  std {e['std']:.2e};  at t = 0 mean {e0['mean']:.2e}  "
            f"std {e0['std']:.2e}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="burgers1d-random-ic")
    ap.add_argument("--levels", default="40,80")
    ap.add_argument("--mc", nargs="*", default=[], metavar="REF")
    ap.add_argument("--orders", default="4,5,6,8,10")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    scene = ssph_core.load_scene(args.scene)
    cols = {}
    for level in [int(v) for v in args.levels.split(",")]:
        t0 = time.perf_counter()
        cols[level] = ssph_core.collocation(scene, level=level, order=1)
        print(f"tensor Gauss level {level}: {cols[level].meta['nodes']} nodes, {time.perf_counter() - t0:.1f} s",
              flush=True)
    levels = sorted(cols)
    finest = cols[levels[-1]]
    if len(levels) > 1:
        print(line(f"level {levels[-2]} against level {levels[-1]}", cols[levels[-2]], finest))
    for path in args.mc:
        ref = ssph_core.Solution.load(path)
        e, band = ssph_core.errors(ref, finest), mc_band(ref)
        print(f"Monte Carlo {ref.meta.get('samples', '?')} (seed {ref.meta.get('seed', '?')}) against level "
              f"{levels[-1]}: mean {e['mean']:.2e} ({e['mean'] / band['mean']:.2f} bands)  std {e['std']:.2e} "
              f"({e['std'] / band['std']:.2f} bands)", flush=True)
    for q in [int(v) for v in args.orders.split(",") if v]:
        sol = ssph_core.solve(scene, order=q)
        print(line(f"S-SPH q = {q:2d} (P = {sol.coeffs.shape[-1]:3d}, solve {sol.timings['solve_s']:.2f} s)", sol,
                   finest), flush=True)
    if args.out:
        finest.save(args.out)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

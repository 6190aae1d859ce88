"""Are Monte Carlo's standard-error bands right for a scene? Independent runs against a sharper reference (issue 20).

    python docs/validation/band_check.py REF [--scene burgers1d-random-ic] [--runs 16] [--samples 2000]
                                             [--seed 100]

REF is a reference far closer to the discretisation's statistics than the runs checked, e.g. the
tensor Gauss rule of ``quadrature_reference.py --out REF``.  ``--runs`` independent Monte Carlo runs of
``--samples`` samples each (seeds ``--seed``, ``--seed`` + 1, …) are measured against it, and each
error is divided by the run's own band (:func:`ssph_core.methods.reference.mc_band`, one standard
error, relative L2).  Printed per statistic, at T and at t = 0: the root mean square of those ratios
over the runs (about 1 where the bands are right), their median and largest.
Used in docs/stability.md ("Bounded germs").
"""
import argparse

import numpy as np

import ssph_core
from ssph_core.methods.reference import mc_band


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference")
    ap.add_argument("--scene", default="burgers1d-random-ic")
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=100)
    args = ap.parse_args()
    ref = ssph_core.Solution.load(args.reference)
    scene = ssph_core.load_scene(args.scene)
    ratios = {(stat, when): [] for when in ("T", "t = 0") for stat in ("mean", "std")}
    for r in range(args.runs):
        mc = ssph_core.monte_carlo(scene, samples=args.samples, seed=args.seed + r)
        for when, index in (("T", -1), ("t = 0", 0)):
            e, band = ssph_core.errors(mc, ref, index=index), mc_band(mc, index=index)
            for stat in ("mean", "std"):
                ratios[stat, when].append(e[stat] / band[stat])
    print(f"{args.scene}: {args.runs} Monte Carlo runs of {args.samples} samples against "
          f"{ref.meta.get('method', 'the reference')} ({ref.meta.get('nodes', ref.meta.get('samples', '?'))} "
          f"runs); error / own band:")
    for (stat, when), values in ratios.items():
        v = np.asarray(values)
        print(f"   {stat:4s} at {when:5s}: rms {np.sqrt(np.mean(v ** 2)):.2f}  median {np.median(v):.2f}  "
              f"largest {v.max():.2f}")


if __name__ == "__main__":
    main()

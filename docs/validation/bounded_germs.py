"""burgers1d-random-ic through the shocks by order, Hermite germs against bounded (Legendre) germs (issue 20).

    python docs/validation/bounded_germs.py REF [--scene burgers1d-random-ic] [--orders 1-10]
                                                [--bases askey,uniform] [--samples 5000] [--seed 0]
                                                [--set KEY=VALUE ...]

REF is the directory of an independent Monte Carlo run of the same discretisation (``ssph mc
burgers1d-random-ic --samples 40000 --seed 1000000 --out REF``; another ``--scene``, its own), or of a
tensor Gauss reference on the same solver (``quadrature_reference.py --out REF``: no band of its own).  For each ``stochastic.basis`` and
order: the S-SPH solve time and its mean and std errors against REF (relative L2 at T), or where it
blows up.  Then, in the same process, Monte Carlo with ``--samples`` samples: its solve time, its
realised errors against REF, and its expected errors (its own standard-error band combined with
REF's, ``√(b_MC² + b_REF²)``); and for each basis the cheapest order no worse than that expectation
in both statistics, with the ratio of the Monte Carlo solve time to its solve time, split as
``M / P`` (samples over chaos terms) times a sample's cost over a term's: a Galerkin run applies the
same SPH operators to its P coefficient columns as Monte Carlo does to its M sample columns and adds
the triple products, so ``M / P`` is the ratio at equal cost per column and the second factor is how
far the kernels move it.
Used in docs/stability.md ("Bounded germs").
"""
import argparse
import math

import ssph_core
from ssph_core.errors import StabilityError
from ssph_core.methods.reference import mc_band


def orders(text):
    if "-" in text:
        lo, hi = map(int, text.split("-"))
        return list(range(lo, hi + 1))
    return [int(q) for q in text.split(",")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference")
    ap.add_argument("--scene", default="burgers1d-random-ic")
    ap.add_argument("--orders", default="1-10")
    ap.add_argument("--bases", default="askey,uniform")
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], help="a scene override KEY=VALUE (TOML value)")
    args = ap.parse_args()
    import tomllib
    overrides = {k: tomllib.loads(f"v = {v}")["v"] for k, v in (s.split("=", 1) for s in args.set)}
    ref = ssph_core.Solution.load(args.reference)
    if ref.meta.get("method") == "collocation":    # a quadrature reference (quadrature_reference.py --out): no band
        ref_band = {"mean": 0.0, "std": 0.0}
        print(f"reference: tensor Gauss level {ref.meta.get('level', '?')} ({ref.meta.get('nodes', '?')} nodes)")
    else:
        ref_band = mc_band(ref)
        print(f"reference: {ref.meta.get('samples', '?')} Monte Carlo samples, band mean {ref_band['mean']:.2e} / "
              f"std {ref_band['std']:.2e}")
    runs = {}
    for basis in args.bases.split(","):
        for q in orders(args.orders):
            scene = ssph_core.load_scene(args.scene, dict(overrides, **{"stochastic.basis": basis}))
            try:
                sol = ssph_core.solve(scene, order=q)
            except StabilityError as exc:
                print(f"{basis:7s} q={q:2d} blew up: {str(exc)[:80]}", flush=True)
                continue
            e = ssph_core.errors(sol, ref)
            runs[basis, q] = (sol.timings["solve_s"], e, sol.coeffs.shape[-1])
            print(f"{basis:7s} q={q:2d} P={sol.coeffs.shape[-1]:3d} solve {sol.timings['solve_s']:6.2f} s  "
                  f"mean {e['mean']:.2e}  std {e['std']:.2e}", flush=True)
    scene = ssph_core.load_scene(args.scene, overrides)
    mc = ssph_core.monte_carlo(scene, samples=args.samples, seed=args.seed)
    e = ssph_core.errors(mc, ref)
    band = mc_band(mc, ref)
    expected = {s: math.hypot(band[s], ref_band[s]) for s in ("mean", "std")}
    mc_s = mc.timings["solve_s"]
    print(f"Monte Carlo {args.samples} (seed {args.seed}): solve {mc_s:.2f} s  realised mean {e['mean']:.2e}  std "
          f"{e['std']:.2e}; expected (own band with the reference's) mean {expected['mean']:.2e}  std "
          f"{expected['std']:.2e}")
    for basis in args.bases.split(","):
        matched = [(q, t, p) for (b, q), (t, err, p) in sorted(runs.items())
                   if b == basis and err["mean"] <= expected["mean"] and err["std"] <= expected["std"]]
        if matched:
            q, t, p = min(matched, key=lambda qtp: qtp[1])
            print(f"{basis:7s}: cheapest order no worse than MC-{args.samples}'s expected errors: q = {q} "
                  f"(solve {t:.2f} s), {mc_s / t:.0f}x faster = M/P {args.samples / p:.0f} (samples / terms) "
                  f"x sample/term cost {(mc_s / args.samples) / (t / p):.2f}")
        else:
            print(f"{basis:7s}: no order no worse than MC-{args.samples}'s expected errors")


if __name__ == "__main__":
    main()

"""S-SPH against two independent Monte Carlo references and their pool: is its error the references' own noise? (issue 20)

    python docs/validation/two_references.py REF_A REF_B [--scene burgers1d-random-field] [--orders 2,3,4]
                                             [--basis askey] [--set KEY=VALUE ...]

REF_A and REF_B are Monte Carlo runs of the same scene with different seeds (``ssph mc SCENE --samples
40000 --seed 1000000 --out REF_A``, then ``--seed 2000000 --out REF_B``).  A converged S-SPH run differs
from a reference by that reference's sampling error, whose expected size (relative L2) is the
reference's standard-error band (:func:`ssph_core.methods.reference.mc_band`, one standard error).
Printed: each reference's band; the two references' distance against the band it is expected to be,
``√(b_A² + b_B²)``; and for each order the S-SPH errors against A, against B and against their pool
(the 2n samples' mean and std, band ``√(b_A² + b_B²) / 2`` to first order), each as a multiple of that
reference's band.  The project's test of agreement is "within 2 bands" (tests/plugins/
test_paper_figures.py); an error that stays at a fixed multiple of the band against every reference
and falls with the pool is the references' noise, not the method's.  The same comparison at t = 0,
where S-SPH holds the initial data's projection onto its basis (exact for Gaussian inputs on Hermite
germs, as for burgers1d-random-field), shows the references' noise alone; and
``--collocation LEVEL`` runs a sparse grid on the samples' own deterministic solver, which a converged
S-SPH run must match far inside the band.
Used in docs/stability.md ("Bounded germs").
"""
import argparse
import dataclasses
import math

import numpy as np

import ssph_core
from ssph_core.methods.reference import mc_band


def sample_count(sol) -> int:
    """The samples a Monte Carlo run holds (``samples_completed`` of a partial run)."""
    return int(sol.meta.get("samples_completed", sol.meta.get("samples", 0)))


def pooled(a, b):
    """The pool of two Monte Carlo runs of n samples each: mean, std (ddof 1) and standard errors of the 2n.

    With ``s²`` the runs' unbiased variances, the pool's is ``((n − 1)(s_A² + s_B²) + n/2 (m_A − m_B)²) / (2n − 1)``;
    its standard errors are the two runs' combined, ``√(se_A² + se_B²) / 2``.  Runs of different sizes, or a
    partial run, are refused (their pool would need weights this script does not take).
    """
    n, nb = sample_count(a), sample_count(b)
    if n != nb or a.meta.get("partial") or b.meta.get("partial"):
        raise SystemExit(f"two_references.py: the references hold {n} and {nb} samples"
                         f"{' (one is partial)' if a.meta.get('partial') or b.meta.get('partial') else ''}; "
                         f"pool two complete runs of the same size")
    mean = (a.mean + b.mean) / 2
    var = ((n - 1) * (a.std ** 2 + b.std ** 2) + n / 2 * (a.mean - b.mean) ** 2) / (2 * n - 1)
    return dataclasses.replace(a, mean=mean, std=np.sqrt(var), samples=None, timings={},
                               mean_se=np.hypot(a.mean_se, b.mean_se) / 2, std_se=np.hypot(a.std_se, b.std_se) / 2,
                               meta={"method": "monte-carlo", "samples": 2 * n,
                                     "seed": f"{a.meta.get('seed')} + {b.meta.get('seed')}"})


def ratio_line(label, e, band):
    return (f"{label:>8s}: mean {e['mean']:.2e} ({e['mean'] / band['mean']:.2f} bands)  "
            f"std {e['std']:.2e} ({e['std'] / band['std']:.2f} bands)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference_a")
    ap.add_argument("reference_b")
    ap.add_argument("--scene", default="burgers1d-random-field")
    ap.add_argument("--orders", default="2,3,4")
    ap.add_argument("--basis", default=None, help="stochastic.basis (default: the scene's)")
    ap.add_argument("--collocation", type=int, default=0, metavar="LEVEL",
                    help="also a Smolyak sparse grid of this level on the same deterministic solver")
    ap.add_argument("--set", action="append", default=[], help="a scene override KEY=VALUE (TOML value)")
    args = ap.parse_args()
    import tomllib
    overrides = {k: tomllib.loads(f"v = {v}")["v"] for k, v in (s.split("=", 1) for s in args.set)}
    if args.basis:
        overrides["stochastic.basis"] = args.basis
    refs = {"A": ssph_core.Solution.load(args.reference_a), "B": ssph_core.Solution.load(args.reference_b)}
    refs["pool"] = pooled(refs["A"], refs["B"])
    bands = {k: mc_band(r) for k, r in refs.items()}
    for k in ("A", "B"):
        r = refs[k]
        print(f"reference {k}: {sample_count(r)} samples (seed {r.meta.get('seed', '?')}), band mean "
              f"{bands[k]['mean']:.2e} / std {bands[k]['std']:.2e}")
    d = ssph_core.errors(refs["A"], refs["B"])
    expected = {s: math.hypot(bands["A"][s], bands["B"][s]) for s in ("mean", "std")}
    print(f"A against B: mean {d['mean']:.2e}  std {d['std']:.2e}; expected from their bands "
          f"√(b_A² + b_B²): mean {expected['mean']:.2e}  std {expected['std']:.2e}")
    print(f"pool ({refs['pool'].meta['samples']} samples): band mean {bands['pool']['mean']:.2e} / std "
          f"{bands['pool']['std']:.2e}")
    scene = ssph_core.load_scene(args.scene, overrides)
    for q in [int(q) for q in args.orders.split(",")]:
        sol = ssph_core.solve(scene, order=q)
        print(f"S-SPH q = {q} ({scene.data['stochastic'].get('basis', 'askey')} germs, P = {sol.coeffs.shape[-1]}, "
              f"solve {sol.timings['solve_s']:.2f} s):", flush=True)
        for k, r in refs.items():
            print("   " + ratio_line(k, ssph_core.errors(sol, r), bands[k]), flush=True)
        first = {k: mc_band(r, index=0) for k, r in refs.items()}
        print("   at t = 0 (the initial data: S-SPH holds their projection onto its basis, exact for Gaussian "
              "inputs on Hermite germs):")
        for k, r in refs.items():
            print("   " + ratio_line(k, ssph_core.errors(sol, r, index=0), first[k]), flush=True)
    if args.collocation:
        col = ssph_core.collocation(scene, level=args.collocation, order=min(args.collocation, 3), sparse=True)
        e = ssph_core.errors(col, sol)
        print(f"sparse grid level {args.collocation} ({col.meta['nodes']} nodes, the Monte Carlo samples' solver) "
              f"against S-SPH q = {q}: mean {e['mean']:.1e}  std {e['std']:.1e}")
        print("   " + ratio_line("pool", ssph_core.errors(col, refs["pool"]), bands["pool"]), flush=True)


if __name__ == "__main__":
    main()

"""burgers1d-random-ic through the shocks (T = 0.5): S-SPH by order against a Monte Carlo reference.

    ssph mc burgers1d-random-ic --samples 40000 --seed 1000000 --out REF     # the reference (about 7 min)
    python docs/validation/shock_orders.py REF [--orders 1-10] [--dt 1e-3 2.5e-4] [--basis askey] [--set KEY=VALUE ...]
    python docs/validation/shock_orders.py --viscosity [--orders 4,5,6]

The first form prints, for each step and order, whether the run stays finite,
and its mean and std errors (relative L2 at t = 0.5) against REF.  With
``--viscosity`` it prints the smallest value over the particles and over a
41 × 41 grid of germ values (±3.5σ) of the pairwise Galerkin square
Proj_q(u²) (what the triple-tensor product feeds into the viscosity
ν(u) = nu_linear + nu_quad u²), and of ν itself, at t = 0.25, 0.30, 0.35.
"""
import argparse

import numpy as np

import ssph_core
from ssph_core import StabilityError
from ssph_core.engine.problem import Problem


def orders(text):
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def sweep(args):
    ref = ssph_core.Solution.load(args.reference)
    print(f"reference: {ref.meta.get('samples')} Monte Carlo samples (seed {ref.meta.get('seed')}), "
          f"standard errors up to {ref.mean_se[-1].max():.2e} (mean) / {ref.std_se[-1].max():.2e} (std)")
    extra = dict(kv.split("=", 1) for kv in args.set)
    extra = {k: ssph_core.scene.loading.parse_value(v) for k, v in extra.items()}
    for dt in args.dt:
        for q in orders(args.orders):
            scene = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.basis": args.basis, **extra,
                                                                 "time.dt": dt})
            try:
                sol = ssph_core.solve(scene, order=q)
                e = ssph_core.errors(sol, ref)
                print(f"dt={dt:g} q={q:2d} P={sol.coeffs.shape[-1]:3d} solve {sol.timings['solve_s']:7.2f} s  "
                      f"mean {e['mean']:.2e}  std {e['std']:.2e}", flush=True)
            except StabilityError as exc:
                print(f"dt={dt:g} q={q:2d} blew up: {str(exc)[:80]}", flush=True)


def viscosity(args):
    scene = ssph_core.load_scene("burgers1d-random-ic", {"time.t_end": 0.35, "time.snapshots": 8,
                                                         "stochastic.basis": "askey"})   # (Hermite germs: ±3.5σ)
    g = np.linspace(-3.5, 3.5, 41)
    X, Y = np.meshgrid(g, g, indexing="ij")
    xi = np.stack([X.ravel(), Y.ravel()], 1)
    for q in orders(args.orders):
        sol = ssph_core.solve(scene, order=q)
        problem = Problem(scene)
        basis = problem.basis(q)
        i, j, k, v = basis.triple_tensor()
        phi = basis.evaluate(xi)
        h = sol.meta["problem"]["h"]
        nu_lin, nu_quad = 0.5 * h * 0.25 / 2, 0.5 * h / (2 * 0.25)
        for ti in (5, 6, 7):
            c = sol.coeffs[ti, :, 0, :]
            square = np.zeros_like(c)
            np.add.at(square.T, k, v[:, None] * c[:, i].T * c[:, j].T)
            values = square @ phi.T
            print(f"q={q} t={sol.t[ti]:.2f}: min Proj(u²) = {values.min():.3e}, min ν = "
                  f"{(nu_lin + nu_quad * values).min():.3e} (nu_linear = {nu_lin:.3e})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("reference", nargs="?")
    ap.add_argument("--orders", default="1-10")
    ap.add_argument("--dt", nargs="+", type=float, default=[1e-3])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--viscosity", action="store_true")
    ap.add_argument("--basis", default="askey", help="stochastic.basis of the sweep (default askey: Hermite germs, "
                    "as the figures of docs/stability.md were measured; the scene itself now takes 'uniform')")
    args = ap.parse_args()
    if args.viscosity:
        viscosity(args)
    else:
        if not args.reference:
            ap.error("give the Monte Carlo reference's run directory (or --viscosity)")
        sweep(args)


if __name__ == "__main__":
    main()

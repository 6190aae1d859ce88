"""Whole solves with the derivatives fused into the Galerkin product against the separate kernels, in one process.

    python docs/validation/fused_pair.py [SCENE ...] [--n 128] [--repeat 2] [--set KEY=VALUE ...]

The plan's step 8 (:func:`ssph_core.engine.plan.derivative_products`) marks the product calls whose
right operands are plain SPH derivatives (2-D Burgers' ``−u ∂x f − v ∂y f``); the Galerkin algebra
then computes those derivatives block by block inside the product's pass
(:func:`ssph_core.stochastic.lanes.derivative_product_parallel`).  Each repeat solves the scene with
step 8 switched off (the derivatives stored, then the product), then with it; the best solve time of
each is printed, with the two runs' largest difference in mean and std.
Used in docs/results.md ("Derivatives inside the product").
"""
import argparse

import numpy as np

import ssph_core
from ssph_core.engine import plan as plan_module


def solve(scene, fused: bool):
    original = plan_module.derivative_products
    if not fused:
        plan_module.derivative_products = lambda *args: frozenset()
    try:
        return ssph_core.solve(scene)
    finally:
        plan_module.derivative_products = original


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    ap.add_argument("--n", type=int, default=128, help="particles per axis")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="a scene override KEY=VALUE (TOML value)")
    args = ap.parse_args()
    import tomllib
    overrides = {"particles.n": [args.n, args.n],
                 **{k: tomllib.loads(f"v = {v}")["v"] for k, v in (s.split("=", 1) for s in args.set)}}
    for name in args.scenes:
        scene = ssph_core.load_scene(name, overrides)
        best = {False: np.inf, True: np.inf}
        runs = {}
        for _ in range(args.repeat):
            for fused in (False, True):
                runs[fused] = solve(scene, fused)
                best[fused] = min(best[fused], runs[fused].timings["solve_s"])
        a, b = runs[False], runs[True]
        diff = max(float(np.abs(a.mean - b.mean).max()), float(np.abs(a.std - b.std).max()))
        print(f"{name} at {args.n}², q = {scene.data['stochastic']['order']}: separate kernels solve "
              f"{best[False]:.1f} s, derivatives fused into the product {best[True]:.1f} s (best of {args.repeat} "
              f"each, alternated): {best[False] / best[True]:.2f}x; largest difference in mean or std {diff:.1e}",
              flush=True)


if __name__ == "__main__":
    main()

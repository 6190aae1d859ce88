"""Observed convergence order of the 2-D spatial operator on an exact solution (issue 7).

Usage: python docs/validation/convergence2d.py [--t-end T]

The manufactured scene burgers2d-manufactured with its random amplitude
replaced by A = 1 (deterministic, P = 1): walls with time-dependent data,
the forcing term, both SPH Laplacians, at 32², 64² and 128² particles.
Prints the relative L2 errors at t_end and the observed orders log2(e_n / e_2n).
"""
import argparse
import copy
import math

import ssph_core
from ssph_core.methods import reference
from ssph_core.scene.loading import validate


def deterministic(scene):
    data = copy.deepcopy(scene.data)
    data["stochastic"]["inputs"] = {}
    data["stochastic"]["order"] = 0
    for table in ("initial", "boundary", "forcing", "exact"):
        data[table] = {f: e.replace("A", "1.0") for f, e in data[table].items()}
    return validate(data, scene.source)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=0.2)
    args = ap.parse_args()
    for lap in ("brookshaw", "gradient_twice"):
        prev = None
        for n in (32, 64, 128):
            scene = deterministic(ssph_core.load_scene("burgers2d-manufactured", {
                "particles.n": [n, n], "particles.laplacian": lap, "time.t_end": args.t_end}))
            sol = ssph_core.solve(scene)
            e = reference.errors(sol, reference.exact(scene))["mean"]
            order = "" if prev is None else f"  order {math.log2(prev / e):.2f}"
            print(f"{lap:>15} {n:4d}^2: relative L2 error {e:.3e}{order}  "
                  f"(solve {sol.timings['solve_s']:.2f} s)", flush=True)
            prev = e


if __name__ == "__main__":
    main()

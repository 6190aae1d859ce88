"""The box scenes' walls before and after ghosts became mirrors across wall pieces (issue 21).

    python docs/validation/box_walls.py save DIR      # on the tree before the change
    python docs/validation/box_walls.py compare DIR   # on the tree after it: prints the differences

Runs the walled 2-D scenes (burgers2d-fourier-ic, burgers2d-random-viscosity,
burgers2d-manufactured) at 32² by S-SPH and stores their mean and std at every
snapshot; ``compare`` prints the largest difference of each relative to the
field's largest magnitude, and the manufactured scene's error against its exact
solution on both trees.
"""
import sys
from pathlib import Path

import numpy as np

import ssph_core
from ssph_core.methods.reference import errors, exact_like

SCENES = ("burgers2d-fourier-ic", "burgers2d-random-viscosity", "burgers2d-manufactured")


def run(name):
    scene = ssph_core.load_scene(name, {"particles.n": [32, 32]})
    sol = ssph_core.solve(scene)
    err = errors(sol, exact_like(sol, scene)) if name.endswith("manufactured") else {}
    return sol, err


def main():
    mode, folder = sys.argv[1], Path(sys.argv[2])
    folder.mkdir(parents=True, exist_ok=True)
    for name in SCENES:
        sol, err = run(name)
        path = folder / f"{name}.npz"
        if mode == "save":
            np.savez(path, mean=sol.mean, std=sol.std, err=[err.get("mean", np.nan), err.get("std", np.nan)])
            print(f"saved {path}")
            continue
        old = np.load(path)
        dm = np.abs(sol.mean - old["mean"]).max() / np.abs(old["mean"]).max()
        ds = np.abs(sol.std - old["std"]).max() / np.abs(old["std"]).max()
        line = f"{name:28s} max |Δmean| / max|mean| = {dm:.2e}, max |Δstd| / max|std| = {ds:.2e}"
        if err:
            line += (f"; against the exact solution: before {old['err'][0]:.6e} / {old['err'][1]:.6e}, "
                     f"after {err['mean']:.6e} / {err['std']:.6e}")
        print(line)


if __name__ == "__main__":
    main()

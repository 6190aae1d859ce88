"""Bit-identity check across a refactoring: save every built-in scene's arrays, compare later.

Runs each registered scene at a small resolution through the three methods
(S-SPH, Monte Carlo with a fixed seed in two batches, collocation; the
unreduced ``-full`` Fourier scene by Monte Carlo only, as it is meant), plus the
code paths the defaults do not reach (generated product kernels, the
gradient-twice Laplacian, ``time.dt = "auto"``, substeps), and stores
``mean``, ``std`` and ``coeffs`` of each run.

Usage (from the repository root)::

    python docs/validation/bit_identity.py save DIR       # on the old tree (its ssph-heat first on PYTHONPATH)
    python docs/validation/bit_identity.py compare DIR    # on the new tree: exits 1 on any difference

Only the public API is used (``ssph_core.load_scene``, ``solve``,
``monte_carlo``, ``collocation``), so the same script runs on both trees.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

import ssph_core
try:                                   # the layout after the redesign, and before it
    from ssph_core.contract.registry import registry
except ImportError:
    from ssph_core.plugins import registry

SMALL = {1: {"particles.n": [48]}, 2: {"particles.n": [10, 10]}, 3: {"particles.n": [6, 6, 6]}}
STEPS = 12


def cases():
    """(label, scene name, overrides, methods, environment) for every check."""
    out = []
    for name in sorted(registry().entries["scenes"]):
        scene = ssph_core.load_scene(name)
        dt = scene.data["time"]["dt"]
        dt = 1e-3 if dt == "auto" else float(dt)
        # curved walls need the scene's own particles (a coarser lattice's support reaches past their curvature)
        small = {} if scene.data["domain"].get("shapes") else SMALL[scene.dim]
        base = dict(small, **{"time.t_end": STEPS * dt, "time.dt": dt, "time.snapshots": 3})
        full = name.endswith("-full")    # 81 germs and a per-sample normalisation: a Monte Carlo scene
        base["stochastic.order"] = 1 if full else 2
        out.append((name, name, base, ("mc",) if full else ("s-sph", "mc", "collocation"), {}))
    more = [
        ("burgers1d-generated", "burgers1d-random-ic", {"particles.n": [48], "time.t_end": 0.012,
                                                         "stochastic.order": 3}, ("s-sph",),
         {"SSPH_GENERATED_KERNELS": "1"}),
        ("burgers2d-gradient-twice", "burgers2d-random-viscosity",
         {"particles.n": [10, 10], "time.t_end": 0.012, "stochastic.order": 2,
          "particles.laplacian": "gradient_twice"}, ("s-sph", "mc"), {}),
        ("burgers2d-nosplit-substeps", "burgers2d-fourier-ic",
         {"particles.n": [12, 12], "time.t_end": 0.01, "stochastic.order": 2, "time.splitting": "none",
          "time.substeps": "auto", "time.dt": 2e-3}, ("s-sph", "mc"), {}),
        ("advection-dt-auto", "advection-gaussian", {"particles.n": [48], "time.t_end": 0.05,
                                                      "time.dt": "auto", "stochastic.order": 3},
         ("s-sph", "mc", "collocation"), {}),
        ("advection-lognormal-rk4", "advection-lognormal", {"particles.n": [48], "time.t_end": 0.012,
                                                             "time.integrator": "rk4"}, ("s-sph",), {}),
    ]
    return out + more


def run(label, name, overrides, methods, env):
    """The arrays of each method for one case: {f"{label}/{method}/{key}": array}."""
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        scene = ssph_core.load_scene(name, overrides=overrides)
        arrays = {}
        for method in methods:
            if method == "s-sph":
                sol = ssph_core.solve(scene)
            elif method == "mc":
                sol = ssph_core.monte_carlo(scene, samples=16, seed=3, batch=8)
            else:
                sol = ssph_core.collocation(scene)
            for key in ("mean", "std", "coeffs"):
                value = getattr(sol, key, None)
                if value is not None:
                    arrays[f"{label}/{method}/{key}"] = np.asarray(value)
        return arrays
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def main(argv) -> int:
    if len(argv) != 2 or argv[0] not in ("save", "compare"):
        print(__doc__)
        return 2
    mode, folder = argv[0], Path(argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    bad = 0
    for label, name, overrides, methods, env in cases():
        arrays = run(label, name, overrides, methods, env)
        path = folder / f"{label}.npz"
        if mode == "save":
            np.savez(path, **{k.replace("/", "|"): v for k, v in arrays.items()})
            print(f"saved {label}: {len(arrays)} arrays", flush=True)
            continue
        if not path.exists():
            bad += 1
            print(f"{label}: MISSING from the saved run ({path})", flush=True)
            continue
        saved = {k.replace("|", "/"): v for k, v in np.load(path).items()}
        diff = []
        for key in sorted(set(saved) | set(arrays)):
            if key not in saved or key not in arrays:
                diff.append(f"{key}: only in the {'new' if key in arrays else 'old'} run")
            elif saved[key].shape != arrays[key].shape or not np.array_equal(saved[key], arrays[key],
                                                                              equal_nan=True):
                d = np.abs(saved[key] - arrays[key]).max() if saved[key].shape == arrays[key].shape else "shape"
                diff.append(f"{key}: differs (max |Δ| = {d})")
        bad += bool(diff)
        print(f"{label}: {'identical' if not diff else 'DIFFERENT'} ({len(arrays)} arrays)", flush=True)
        for line in diff:
            print("   ", line)
    if mode == "compare":
        print("all bit-identical" if not bad else f"{bad} case(s) differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

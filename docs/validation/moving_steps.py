"""Time per step of a 2-D scene with fixed and with moving particles, one after the other in one process.

A whole run's solve time includes its first steps, which compile and warm caches; this
times each step of ``--steps`` steps of both runs and prints the median over the steps
after the first tenth, and their ratio (issue 18: a moving run at most 2x the fixed one).
Used in docs/stability.md#moving-particles.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import ssph_core.engine.integrate as integrate_module
from ssph_core.methods.solvers import solve
from ssph_core.scene.loading import load_scene


def step_times(name: str, n: int, steps: int, motion: str, shifting: float, remesh: int = 0) -> np.ndarray:
    """Seconds of each of ``steps`` steps of scene ``name`` at n² (after a 2-step run that compiles)."""
    dt = load_scene(name).data["time"]["dt"]
    over = {"particles.n": [n, n], "time.t_end": steps * dt, "time.snapshots": 2, "particles.motion": motion}
    if motion == "mean":
        over["particles.shifting"] = shifting
        over["particles.remesh"] = remesh
    solve(load_scene(name, overrides=dict(over, **{"time.t_end": 2 * dt})))
    march, stamps = integrate_module._march, []

    def timed_march(rhs, u, step, *args, **kwargs):
        def timed(*a):
            t0 = time.perf_counter()
            out = step(*a)
            stamps.append(time.perf_counter() - t0)
            return out
        return march(rhs, u, timed, *args, **kwargs)
    integrate_module._march = timed_march
    try:
        solve(load_scene(name, overrides=over))
    finally:
        integrate_module._march = march
    return np.array(stamps)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", help="a 2-D scene (repeatable; default both)")
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--shifting", type=float, default=0.0)
    ap.add_argument("--remesh", type=int, default=0, help="particles.remesh of the moving run (default 0: never)")
    args = ap.parse_args()
    for name in args.scene or ("burgers2d-fourier-ic", "burgers2d-random-viscosity"):
        fixed = step_times(name, args.n, args.steps, "fixed", 0.0)
        moving = step_times(name, args.n, args.steps, "mean", args.shifting, args.remesh)
        skip = args.steps // 10
        a, b = 1e3 * np.median(fixed[skip:]), 1e3 * np.median(moving[skip:])
        print(f"{name} at {args.n}², steps {skip + 1}…{args.steps}: fixed {a:.1f} ms a step, moving "
              f"(shifting {args.shifting:g}{f', remesh {args.remesh}' if args.remesh else ''}) {b:.1f} ms a step "
              f"(median), {b / a:.2f}x", flush=True)

"""Moving particles (particles.motion = "mean", issue 18): the figures of docs/stability.md#moving-particles.

    python docs/validation/moving.py [--only 1d|2d] [--n2d 64] [--shifting 0,3] [--h fixed,adaptive] [--scene NAME]
                                     [--reference same]

1. deterministic inviscid Burgers (order 0, u0 = sin 2πx, no stabilisation) to t = 0.15 against the
   method of characteristics, fixed against moving particles;
2. advection-gaussian against its closed form;
3. burgers1d-random-ic at T = 0.2 and 0.5 against the exact entropy solution (fixed, moving, moving with
   particle shifting), with the smallest and largest particle spacing at T and the solve times;
4. both 2-D scenes at --n2d² (q = 3): finite, the particles inside the walls, fixed and moving (with each
   --shifting strength and --h rule) against a fixed run at twice the resolution, solve times measured one after the
   other in this process, the neighbours per particle at T and the diffusion substeps the moving run took.
"""
import argparse

import numpy as np
from scipy.spatial import cKDTree

from ssph_core.errors import SSPHError
from ssph_core.methods.reference import errors, exact_like, relative_l2
from ssph_core.methods.solvers import solve
from ssph_core.scene.loading import load_scene


def one_d():
    over = {"stochastic.order": 0, "time.t_end": 0.15, "initial.u": "sin(2*pi*x)", "parameters.nu_linear": 0.0,
            "parameters.nu_quad": 0.0}
    print("1. deterministic Burgers, u0 = sin 2πx, order 0, no stabilisation, t = 0.15, J = 512, dt = 1e-3")
    for motion in ("fixed", "mean"):
        scene = load_scene("burgers1d-random-ic", overrides=dict(over, **{"particles.motion": motion}))
        sol = solve(scene)
        e = errors(sol, exact_like(sol, scene))
        print(f"   {motion:5s}: relative L2 of u against the characteristics {e['mean']:.3e}, "
              f"solve {sol.timings['solve_s']:.2f} s")
    print("2. advection-gaussian (q = 5, J = 512) against the closed form at t = 0.5")
    for motion in ("fixed", "mean"):
        scene = load_scene("advection-gaussian", overrides={"particles.motion": motion})
        sol = solve(scene)
        e = errors(sol, exact_like(sol, scene))
        print(f"   {motion:5s}: mean {e['mean']:.3e}, std {e['std']:.3e}, solve {sol.timings['solve_s']:.2f} s")
    print("3. burgers1d-random-ic (q = 5, J = 512, dt = 1e-3) against the exact entropy solution")
    print("   T     particles               mean err   std err    min spacing  max spacing  solve")
    for t_end in (0.2, 0.5):
        for label, extra in (("fixed", {}), ("mean", {"particles.motion": "mean"}),
                             ("mean + shifting 2", {"particles.motion": "mean", "particles.shifting": 2.0})):
            scene = load_scene("burgers1d-random-ic", overrides=dict(extra, **{"time.t_end": t_end}))
            sol = solve(scene)
            e = errors(sol, exact_like(sol, scene))
            motion = sol.meta.get("motion", {"spacing_min": [1 / 512], "spacing_max": [1 / 512]})   # fixed: dx
            lo, hi = motion["spacing_min"][-1], motion["spacing_max"][-1]
            print(f"   {t_end:.1f}  {label:22s}  {e['mean']:.3e}  {e['std']:.3e}  {lo:.3e}    {hi:.3e}    "
                  f"{sol.timings['solve_s']:.2f} s  finite: {bool(np.isfinite(sol.mean).all())}")


def neighbours_per_particle(x, h):
    """Mean number of neighbours inside the kernel support 2h (cubic spline) of particles at x."""
    tree = cKDTree(x)
    return (tree.count_neighbors(tree, 2.0 * h) - len(x)) / len(x)


def two_d(n, fine_reference=True, shifting=(0.0,), scenes=("burgers2d-fourier-ic", "burgers2d-random-viscosity"),
          rules=("fixed",), remesh=(0,)):
    label_ref = f"{2 * n}²" if fine_reference else f"{n}²"
    print(f"4. 2-D scenes at {n}², q = 3, T = 0.5: fixed, then moving, one after the other; both against a fixed "
          f"run at {label_ref} (the reference, interpolated linearly to each run's positions; points within 0.1 of "
          f"a wall left out, where the moving particles' hull ends)")
    for name in scenes:
        fixed = solve(load_scene(name, overrides={"particles.n": [n, n]}))
        fine = solve(load_scene(name, overrides={"particles.n": [2 * n, 2 * n]})) if fine_reference else fixed
        h = 1.6 / n
        print(f"   {name}: fixed solve {fixed.timings['solve_s']:.1f} s, {neighbours_per_particle(fixed.x, h):.1f} "
              f"neighbours per particle", flush=True)
        runs = [("fixed", fixed)]
        for a, rule, k in [(a, rule, k) for rule in rules for a in shifting for k in remesh]:
            over = {"particles.motion": "mean", "particles.n": [n, n], "particles.shifting": a, "particles.h": rule,
                    "particles.remesh": k}
            label = (f"moving, shifting {a:g}" + ("" if rule == "fixed" else f", h {rule}")
                     + (f", remesh {k}" if k else ""))
            try:
                moving = solve(load_scene(name, overrides=over))
            except SSPHError as exc:
                print(f"   {label}: {type(exc).__name__}: {exc}", flush=True)
                continue
            x = moving.x_at(-1)
            stepping = moving.meta["time_stepping"]
            print(f"   {label}: solve {moving.timings['solve_s']:.1f} s "
                  f"({moving.timings['solve_s'] / fixed.timings['solve_s']:.2f}x the fixed run); finite: "
                  f"{bool(np.isfinite(moving.mean).all() and np.isfinite(moving.std).all())}; every particle inside "
                  f"the walls: {bool(((x > 0) & (x < 1)).all())} (nearest {np.min(np.minimum(x, 1 - x)):.4f}); "
                  f"{neighbours_per_particle(x, h):.1f} neighbours per particle at T; diffusion substeps "
                  f"{stepping.get('diffusion_substeps_min', 1)}…{stepping.get('diffusion_substeps_max', 1)}",
                  flush=True)
            runs.append((label, moving))
        for label, sol in runs:
            pts = sol.x_at(-1)
            inner = np.all((pts > 0.1) & (pts < 0.9), axis=1)
            ref = fine.on_points(pts)
            print(f"      {label:30s} against {label_ref} fixed: mean "
                  f"{relative_l2(sol.mean[-1][inner], ref.mean[-1][inner]):.3e}, std "
                  f"{relative_l2(sol.std[-1][inner], ref.std[-1][inner]):.3e}", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("1d", "2d"))
    ap.add_argument("--n2d", type=int, default=64)
    ap.add_argument("--shifting", default="0", help="comma-separated particles.shifting values of the 2-D moving "
                    "runs (default 0)")
    ap.add_argument("--scene", action="append", help="a 2-D scene (repeatable; default both)")
    ap.add_argument("--h", default="fixed", help="comma-separated particles.h rules of the 2-D moving runs "
                    "(fixed, adaptive; default fixed)")
    ap.add_argument("--remesh", default="0", help="comma-separated particles.remesh values of the 2-D moving runs "
                    "(steps between remeshes onto the lattice; default 0: never)")
    ap.add_argument("--reference", choices=("fine", "same"), default="fine",
                    help="2-D reference: a fixed run at twice the resolution (default), or the fixed run itself")
    args = ap.parse_args()
    if args.only != "2d":
        one_d()
    if args.only != "1d":
        two_d(args.n2d, args.reference == "fine", [float(a) for a in args.shifting.split(",")],
              args.scene or ("burgers2d-fourier-ic", "burgers2d-random-viscosity"), args.h.split(","),
              [int(k) for k in args.remesh.split(",")])

"""Curved walls (issue 21): diffusion in an annulus against its closed form, at three resolutions.

    python docs/validation/curved_walls.py [--n 40 80 160] [--fill lattice|conforming]

For each lattice (particles.n of the box [-1, 1]² the annulus clips):
the relative L2 errors of mean and std against the exact solution at t = 1, the
observed orders between successive resolutions, and the wall trace: the mean and
std of the discrete solution on both circles, reconstructed from the real
particles alone (a one-sided cubic least-squares fit,
ssph_core.particles.interpolate.least_squares_at), against the wall data's
closed-form mean and std (an independent formula, not the code's quadrature).
"""
import argparse

import numpy as np

from ssph_core.methods.reference import relative_l2
from ssph_core.methods.solvers import solve
from ssph_core.particles.interpolate import least_squares_at
from ssph_core.scene.loading import load_scene

K_LO, K_HI, B_MU, B_SIGMA = 0.01, 0.03, 1.0, 0.3


def e_exp(a):
    """E[exp(−a κ)] for κ ~ U(K_LO, K_HI)."""
    return (np.exp(-a * K_LO) - np.exp(-a * K_HI)) / ((K_HI - K_LO) * a)


def wall_statistics(x, t):
    """Closed-form mean and std of u = b (x² − y²) + e^{−2π²κt} sin πx sin πy at points x."""
    harmonic = x[:, 0] ** 2 - x[:, 1] ** 2
    mode = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])
    a = 2 * np.pi ** 2 * t
    m1, m2 = e_exp(a), e_exp(2 * a)
    mean = B_MU * harmonic + m1 * mode
    var = B_SIGMA ** 2 * harmonic ** 2 + (m2 - m1 ** 2) * mode ** 2
    return mean, np.sqrt(var)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[40, 80, 160])
    ap.add_argument("--fill", default="lattice", choices=["lattice", "conforming"])
    args = ap.parse_args()
    theta = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    walls = np.concatenate([0.9 * circle, 0.3 * circle])
    print(f"diffusion-annulus, q = 3, t = 1, particles.fill = {args.fill}: errors against the closed form; the wall "
          f"trace from the real particles")
    print("   n    particles  dx       mean err   std err    order(mean, std)  wall |mean err|  wall |std err|  solve")
    prev = None
    for n in args.n:
        scene = load_scene("diffusion-annulus", overrides={"particles.n": [n, n], "particles.fill": args.fill})
        sol = solve(scene)
        t = float(sol.t[-1])
        ref_mean, ref_std = wall_statistics(sol.x, t)
        e = {"mean": relative_l2(sol.mean[-1, :, 0], ref_mean), "std": relative_l2(sol.std[-1, :, 0], ref_std)}
        dx = 2.0 / n
        mean_w = least_squares_at(sol.x, sol.mean[-1, :, 0], walls, 4.5 * dx, degree=3)
        std_w = least_squares_at(sol.x, sol.std[-1, :, 0], walls, 4.5 * dx, degree=3)
        ex_mean, ex_std = wall_statistics(walls, t)
        order = "" if prev is None else \
            f"{np.log(prev[1] / e['mean']) / np.log(n / prev[0]):.2f}, {np.log(prev[2] / e['std']) / np.log(n / prev[0]):.2f}"
        print(f"   {n:3d}  {sol.x.shape[0]:8d}  {dx:.4f}  {e['mean']:.3e}  {e['std']:.3e}  {order:16s}  "
              f"{np.max(np.abs(mean_w - ex_mean)):.3e}        {np.max(np.abs(std_w - ex_std)):.3e}       "
              f"{sol.timings['solve_s']:.2f} s")
        prev = (n, e["mean"], e["std"])


if __name__ == "__main__":
    main()

"""Issue 16's checks of the chaos statistics against Monte Carlo through the same engine.

    python docs/validation/sobol_check.py [--samples N] [--mc-samples M] [--particles J]

1. ``advection-random-ic`` (inputs c, alpha, beta) at t = 0.5: the S-SPH
   Sobol indices (first-order and total, variance-weighted spatial summary)
   against pick-freeze Monte Carlo estimates (Saltelli/Jansen, N rows each)
   with their standard errors; agreement is |S-SPH − MC| ≤ 3 SE.
2. Quantiles 5 %, 50 %, 95 % at x = 0.25, 0.5, 0.75: the surrogate
   (200,000 surrogate samples, so its own sampling error is small) against
   the quantiles of an M-sample Monte Carlo run (``keep_samples=True``),
   with MC's 95 % distribution-free confidence interval from the order
   statistics (binomial ranks ``M p ± 1.96 √(M p (1 − p))``); agreement is
   the surrogate quantile inside that interval.

Prints one table each and the times, all in one process.
"""
import argparse
import time

import numpy as np

import ssph_core


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000, help="pick-freeze rows N")
    ap.add_argument("--mc-samples", type=int, default=20_000, help="Monte Carlo samples M for the quantiles")
    ap.add_argument("--particles", type=int, default=512)
    args = ap.parse_args()
    scene = ssph_core.load_scene("advection-random-ic", {"particles.n": [args.particles]})
    t0 = time.perf_counter()
    sol = ssph_core.solve(scene)
    t_ssph = time.perf_counter() - t0
    pf = ssph_core.pick_freeze(scene, samples=args.samples, seed=1)
    print(f"advection-random-ic, J = {args.particles}, t = {sol.t[-1]:g}: S-SPH q = {sol.meta['order']} "
          f"({t_ssph:.2f} s) against pick-freeze MC with N = {args.samples} ({pf.runs} runs, {pf.seconds:.1f} s)")
    print(f"{'input':<7}{'kind':<7}{'S-SPH':>9}{'MC':>9}{'MC se':>9}{'|diff|/se':>11}")
    worst = 0.0
    for kind in ("first", "total"):
        ours = sol.sobol_summary(kind)
        for name in ours:
            a, b, se = ours[name][-1, 0], pf.summary[kind][name][0], pf.summary_se[kind][name][0]
            worst = max(worst, abs(a - b) / se)
            print(f"{name:<7}{kind:<7}{a:9.4f}{b:9.4f}{se:9.4f}{abs(a - b) / se:11.2f}")
    print(f"largest |S-SPH − MC| / se = {worst:.2f} (agreement: ≤ 3)")

    t0 = time.perf_counter()
    mc = ssph_core.monte_carlo(scene, samples=args.mc_samples, seed=7, keep_samples=True)
    t_mc = time.perf_counter() - t0
    q = np.array([0.05, 0.5, 0.95])
    surrogate = sol.quantiles(q, samples=200_000, seed=3)
    m = mc.samples.shape[0]
    print(f"\nquantiles at t = {sol.t[-1]:g}: surrogate (200,000 samples) against Monte Carlo "
          f"(M = {m}, {t_mc:.1f} s) with MC's 95 % order-statistic interval")
    print(f"{'x':>7}{'q':>6}{'surrogate':>12}{'MC':>12}{'MC 95% interval':>26}  inside")
    inside_all = True
    for x in (0.25, 0.5, 0.75):
        j = int(np.argmin(np.abs(sol.x[:, 0] - x)))
        values = np.sort(mc.samples[:, j, 0])
        for i, p in enumerate(q):
            half = 1.96 * np.sqrt(m * p * (1 - p))
            lo, hi = values[max(0, int(np.floor(m * p - half)))], values[min(m - 1, int(np.ceil(m * p + half)))]
            mcq = np.quantile(values, p)
            s = surrogate[i, j, 0]
            inside = lo <= s <= hi
            inside_all &= inside
            print(f"{sol.x[j, 0]:7.4f}{p:6.2f}{s:12.5f}{mcq:12.5f}   [{lo:9.5f}, {hi:9.5f}]  {inside}")
    print(f"all surrogate quantiles inside MC's interval: {inside_all}")


if __name__ == "__main__":
    main()

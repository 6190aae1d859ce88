"""S-SPH against its non-intrusive peers on the 2-D scenes: sparse-grid collocation and regression chaos.

    python docs/validation/peers.py [--n 64] [--scenes ...] [--mc-samples 1000] [--high]

Reference: S-SPH, total degree 4.  For each scene, in one process: S-SPH at
total degree 1, 2 and 3 and with the adaptive index set (tolerance 1e-3, up to
degree 3; its solve time is every pass's), also with its passes on a pilot
lattice of n/4 per axis; Smolyak sparse-grid collocation at levels 2 and 3;
regression chaos (2x oversampled, scrambled Sobol) at degrees 2 and 3; Monte
Carlo's per-sample solve time from a run of ``--mc-samples`` (default 1,000:
one full batch, as 5,000 samples would run; a batch of 20 costs 1.6x more per
sample at 64²), extrapolated to 5,000 samples (stated as such).  Prints errors
(relative L2 at t_end, largest over the fields), solve times, and for each
peer the cheapest S-SPH run at least as accurate in both mean and std, with
the solve-time ratio.  ``--high`` takes the reference at total degree 5 and adds a step
of accuracy on every side: S-SPH total degree 4, the enriched adaptive set up to degree 4
(tolerance 3e-4, pilot n/4) and the pruned one (``stochastic.adaptive.method = "prune"``,
tolerances 3e-5, 3e-6 and 1e-6, pilot n/4), sparse grid level 4 and regression degree 4.  Against Monte Carlo the same match is made with the
errors 5,000 samples are expected to have, from the reference's statistics:
mean ‖σ‖ / (√S ‖E u‖), std ‖σ √((κ − 1)/4)‖ / (√S ‖σ‖), with the kurtosis κ
per particle from 4,000 draws of the reference's surrogate (relative L2,
largest over the fields, as the errors).
"""
import argparse

import numpy as np

import ssph_core


def rel(a, b):
    return max(float(np.linalg.norm(a[-1, :, f] - b[-1, :, f]) / np.linalg.norm(b[-1, :, f]))
               for f in range(a.shape[-1]))


def mc_expected_errors(ref, samples: int, draws: int = 4000) -> tuple[float, float]:
    """The relative L2 errors (mean, std; largest over the fields) Monte Carlo with ``samples`` samples is
    expected to have at t_end, from the reference's σ and its kurtosis (``draws`` surrogate samples)."""
    u = ref.sample(draws, seed=11)                                         # (draws, N, F)
    centred = u - u.mean(axis=0)
    var = np.mean(centred ** 2, axis=0)
    kurtosis = np.mean(centred ** 4, axis=0) / np.where(var > 0, var ** 2, 1.0)
    sigma, mean = ref.std[-1], ref.mean[-1]
    em = max(float(np.linalg.norm(sigma[:, f]) / (np.sqrt(samples) * np.linalg.norm(mean[:, f])))
             for f in range(sigma.shape[-1]))
    es = max(float(np.linalg.norm(sigma[:, f] * np.sqrt(np.maximum(kurtosis[:, f] - 1, 0) / 4))
                   / (np.sqrt(samples) * np.linalg.norm(sigma[:, f]))) for f in range(sigma.shape[-1]))
    return em, es


def split(m: int, seconds: float, ssph_row) -> str:
    """The ratio split as (M / P) x (a node's cost / a term's cost): ``M`` nodes or samples against ``P`` terms.

    A Galerkin run applies the same SPH operators to its P coefficient columns as the
    deterministic solver does to M sample columns, in the same batched kernels, and adds the
    triple products: at equal cost per column the ratio is M / P, and the second factor says
    how far the kernels move it (measured 0.61-1.20: a term costs 0.83-1.6 nodes, docs/results.md).
    """
    p, t = ssph_row[4], ssph_row[3]
    return f" = M/P {m / p:.1f} x node/term cost {(seconds / m) / (t / p):.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--scenes", nargs="+", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    ap.add_argument("--mc-samples", type=int, default=1000)
    ap.add_argument("--high", action="store_true", help="reference at degree 5; degree-4 runs of every method")
    args = ap.parse_args()
    ref_order = 5 if args.high else 4
    for name in args.scenes:
        scene = ssph_core.load_scene(name, {"particles.n": [args.n, args.n]})
        adaptive = ssph_core.load_scene(name, {"particles.n": [args.n, args.n], "stochastic.index_set": "adaptive"})
        pilot = max(2, args.n // 4)
        piloted = adaptive.with_overrides({"stochastic.adaptive.pilot": [pilot, pilot]})
        ref = ssph_core.solve(scene, order=ref_order)
        runs = [("S-SPH total q = 1", ssph_core.solve(scene, order=1)),
                ("S-SPH total q = 2", ssph_core.solve(scene, order=2)),
                ("S-SPH total q = 3", ssph_core.solve(scene, order=3)),
                ("S-SPH adaptive 1e-3, q ≤ 3", ssph_core.solve(adaptive, order=3)),
                (f"S-SPH adaptive, pilot {pilot}²", ssph_core.solve(piloted, order=3)),
                ("sparse grid level 2", ssph_core.collocation(scene, level=2, order=2, sparse=True)),
                ("sparse grid level 3", ssph_core.collocation(scene, level=3, order=3, sparse=True)),
                ("regression q = 2", ssph_core.regression(scene, order=2)),
                ("regression q = 3", ssph_core.regression(scene, order=3))]
        if args.high:
            high = piloted.with_overrides({"stochastic.adaptive.tolerance": 3e-4})
            pruned = {"stochastic.adaptive.method": "prune"}
            runs[5:5] = [("S-SPH total q = 4", ssph_core.solve(scene, order=4)),
                         (f"S-SPH adaptive 3e-4, q ≤ 4, {pilot}²", ssph_core.solve(high, order=4))] + [
                (f"S-SPH pruned {tol:g}, q ≤ 4, {pilot}²",
                 ssph_core.solve(piloted.with_overrides(dict(pruned, **{"stochastic.adaptive.tolerance": tol})), order=4))
                for tol in (3e-5, 3e-6, 1e-6)]
            runs += [("sparse grid level 4", ssph_core.collocation(scene, level=4, order=4, sparse=True)),
                     ("regression q = 4", ssph_core.regression(scene, order=4))]
        mc = ssph_core.monte_carlo(scene, samples=args.mc_samples, seed=0)
        per_sample = mc.timings["solve_s"] / args.mc_samples
        print(f"\n{name} at {args.n}², t = {ref.t[-1]:g}; reference S-SPH total q = {ref_order} (P = {ref.coeffs.shape[-1]}, "
              f"solve {ref.timings['solve_s']:.1f} s)")
        print(f"{'run':<34}{'P / nodes':>10}{'mean err':>11}{'std err':>11}{'solve s':>10}")
        rows = []
        for label, sol in runs:
            size = sol.meta.get("nodes") or sol.meta.get("samples") if not label.startswith("S-SPH") else \
                sol.coeffs.shape[-1]
            em, es = rel(sol.mean, ref.mean), rel(sol.std, ref.std)
            rows.append((label, em, es, sol.timings["solve_s"], size))
            print(f"{label:<34}{size:>10}{em:11.2e}{es:11.2e}{sol.timings['solve_s']:10.2f}")
        print(f"Monte Carlo: {per_sample:.3f} s per sample (from {args.mc_samples} samples); 5,000 samples "
              f"extrapolated: {5000 * per_sample:.0f} s")
        ssph = [r for r in rows if r[0].startswith("S-SPH")]
        for label, em, es, ts, size in rows:
            if label.startswith("S-SPH"):
                continue
            ok = [r for r in ssph if r[1] <= em and r[2] <= es]
            if ok:
                best = min(ok, key=lambda r: r[3])
                print(f"  {label}: matched by {best[0]} ({best[3]:.2f} s): {ts / best[3]:.1f}x{split(size, ts, best)}")
            else:
                print(f"  {label}: no S-SPH run of the list is as accurate in both")
        em, es = mc_expected_errors(ref, 5000)
        ok = [r for r in ssph if r[1] <= em and r[2] <= es]
        if ok:
            best = min(ok, key=lambda r: r[3])
            print(f"  Monte Carlo 5,000 (extrapolated; expected errors {em:.1e} / {es:.1e}): matched by {best[0]} "
                  f"({best[3]:.2f} s, errors {best[1]:.1e} / {best[2]:.1e}): {5000 * per_sample / best[3]:.0f}x"
                  f"{split(5000, 5000 * per_sample, best)}")
        else:
            print(f"  Monte Carlo 5,000 (expected errors {em:.1e} / {es:.1e}): no S-SPH run of the list is as accurate")


if __name__ == "__main__":
    main()

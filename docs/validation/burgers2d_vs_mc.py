"""S-SPH vs Monte Carlo for the 2-D Burgers scenes at the paper's parameters (issue 7).

Usage: python docs/validation/burgers2d_vs_mc.py [--budget SECONDS] [--scenes ...] [--skip-full]

For each scene: the S-SPH run (wall time, peak memory), a pilot Monte Carlo
batch that measures the time per sample, then as many samples as fit in the
budget (whole batches), and the relative L2 errors of S-SPH's mean and std
fields at t_end against that Monte Carlo, next to Monte Carlo's own
standard-error band.  For burgers2d-fourier-ic also Monte Carlo of the full
model (burgers2d-fourier-ic-full): the truncation error of the reduction.
Prints one JSON line per result; nothing is hard-coded.
"""
import argparse
import json
import resource
import time

import numpy as np

import ssph_core
from ssph_core.methods.reference import errors, mc_band


def peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def budgeted_mc(name, budget, batch, seed=0):
    scene = ssph_core.load_scene(name)
    t0 = time.perf_counter()
    pilot = ssph_core.monte_carlo(scene, samples=batch, seed=seed + 1000, batch=batch)
    per_sample = pilot.timings["solve_s"] / batch
    n = max(2 * batch, int(budget / per_sample) // batch * batch)
    mc = ssph_core.monte_carlo(scene, samples=n, seed=seed, batch=batch, progress=True)
    return mc, per_sample, n, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=1200.0, help="Monte Carlo seconds per scene")
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--scenes", nargs="*", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    ap.add_argument("--skip-full", action="store_true", help="skip Monte Carlo of the full Fourier model")
    args = ap.parse_args()
    for name in args.scenes:
        sol = ssph_core.solve(name, progress=True)
        print(json.dumps({"scene": name, "method": "s-sph", "timings": sol.timings, "peak_mib": peak_mib(),
                          "P": sol.meta["basis_size"], "time_stepping": sol.meta["time_stepping"],
                          "kl": sol.meta["problem"]["kl"]}), flush=True)
        mc, per_sample, n, wall = budgeted_mc(name, args.budget, args.batch)
        e, band = errors(sol, mc), mc_band(mc)
        print(json.dumps({"scene": name, "method": "monte-carlo", "samples": n, "seconds_per_sample": per_sample,
                          "mc_solve_s": mc.timings["solve_s"], "wall_s": wall,
                          "ssph_vs_mc": e, "mc_band": band,
                          "speedup_at_5000_extrapolated": 5000 * per_sample / sol.timings["solve_s"],
                          "speedup_measured_samples": mc.timings["solve_s"] / sol.timings["solve_s"]}), flush=True)
        if name == "burgers2d-fourier-ic" and not args.skip_full:
            full, per_full, n_full, _ = budgeted_mc("burgers2d-fourier-ic-full", args.budget / 2, args.batch)
            print(json.dumps({"scene": name, "method": "full-model-mc", "samples": n_full,
                              "seconds_per_sample": per_full,
                              "reduced_mc_vs_full_mc": errors(mc, full), "full_mc_band": mc_band(full),
                              "ssph_vs_full_mc": errors(sol, full),
                              "std_rms": {"reduced": float(np.sqrt(np.mean(mc.std[-1] ** 2))),
                                          "full": float(np.sqrt(np.mean(full.std[-1] ** 2))),
                                          "reduced_t0": float(np.sqrt(np.mean(mc.std[0] ** 2))),
                                          "full_t0": float(np.sqrt(np.mean(full.std[0] ** 2)))}}), flush=True)
            full.save("/tmp/ssph-burgers2d/full-mc")
        mc.save(f"/tmp/ssph-burgers2d/{name}-mc")
        sol.save(f"/tmp/ssph-burgers2d/{name}-ssph")


if __name__ == "__main__":
    main()

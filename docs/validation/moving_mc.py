"""S-SPH with moving particles against Monte Carlo with moving particles on burgers1d-random-ic (issue 18).

    python docs/validation/moving_mc.py [--samples 1000] [--t-end 0.2] [--out DIR]

Each Monte Carlo sample moves its particles with its own velocity (plain Lagrangian SPH) and is
interpolated onto the lattice (particles/interpolate.py); the S-SPH run (q = 5) moves them with the
mean velocity and is interpolated onto the lattice the same way.  The samples are marched in chunks
of 100 through ``final_states`` (the engine path ``ssph mc`` takes), each chunk saved under --out, so a
long run can be inspected while it goes; ``--from DIR`` only reads chunks saved before.
Prints the relative L2 differences of mean and std and Monte Carlo's standard-error band.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from ssph_core.engine.problem import Problem
from ssph_core.methods.reference import relative_l2
from ssph_core.methods.solvers import final_states, sample_run_state, solve
from ssph_core.scene.loading import load_scene
from ssph_core.stochastic.basis import germs_from_uniforms

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--samples", type=int, default=1000)
ap.add_argument("--t-end", type=float, default=0.2)
ap.add_argument("--seed", type=int, default=12345)
ap.add_argument("--out", default="moving-mc")
ap.add_argument("--from", dest="source", help="read the chunks saved in this folder instead of running")
ap.add_argument("--h", choices=("fixed", "adaptive"), default="adaptive",
                help="particles.h of both runs (default adaptive: a sample's expansion fan keeps its neighbours)")
args = ap.parse_args()

scene = load_scene("burgers1d-random-ic", overrides={"particles.motion": "mean", "time.t_end": args.t_end,
                                                    "particles.h": args.h})
problem = Problem(scene)
if args.source is None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    xi = germs_from_uniforms(problem.germs, rng.random((args.samples, len(problem.germs))))
    run = sample_run_state(problem, xi)
    t0 = time.perf_counter()
    for start in range(0, args.samples, 100):
        states, info = final_states(problem, xi[start:start + 100], batch=100, run=run)
        np.save(out / f"chunk{start:04d}.npy", states)
        print(f"{start + len(states)} samples, {time.perf_counter() - t0:.0f} s", flush=True)
    folder = out
else:
    folder = Path(args.source)
samples = np.concatenate([np.load(f) for f in sorted(folder.glob("chunk*.npy"))])[:, :, 0]     # (M, N)
m = samples.shape[0]
mc_mean, mc_std = samples.mean(axis=0), samples.std(axis=0, ddof=1)
se_mean = mc_std / np.sqrt(m)
se_std = np.sqrt(np.maximum(((samples - mc_mean) ** 4).mean(axis=0) - mc_std ** 4, 0.0) / m) / (2 * mc_std + 1e-300)
t0 = time.perf_counter()
sol = solve(scene)
lattice = sol.on_points(problem.particles.x)
print(f"burgers1d-random-ic, T = {args.t_end}, J = 512, moving particles (particles.h = {args.h}): S-SPH q = 5 (solve "
      f"{sol.timings['solve_s']:.2f} s) against Monte Carlo with {m} samples, both on the lattice")
band_mean = np.linalg.norm(se_mean) / np.linalg.norm(mc_mean)
band_std = np.linalg.norm(se_std) / np.linalg.norm(mc_std)
e_mean = relative_l2(lattice.mean[-1, :, 0], mc_mean)
e_std = relative_l2(lattice.std[-1, :, 0], mc_std)
print(f"  mean: relative L2 difference {e_mean:.3e}, Monte Carlo band (‖se‖/‖mean‖) {band_mean:.3e}, "
      f"within {'yes' if e_mean <= 2 * band_mean else 'NO'} (≤ 2 bands)")
print(f"  std:  relative L2 difference {e_std:.3e}, Monte Carlo band (‖se‖/‖std‖) {band_std:.3e}, "
      f"within {'yes' if e_std <= 2 * band_std else 'NO'} (≤ 2 bands)")

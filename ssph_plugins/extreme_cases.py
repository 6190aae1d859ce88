"""The built-in extreme-case suite run by ``ssph extreme`` (see docs/stability.md).

Registered through the ``ssph_extreme_cases`` hook, as a third-party plugin adds its own cases.
"""
from ssph_core import ExtremeCase as Case
from ssph_core import hookimpl

CASES = [
    Case("heavy-tailed lognormal speed (mean 0.06, std 0.1 of c)", "advection-lognormal-heavy", {},
         "underlying σ = 1.153, q = 5, RK4"),
    Case("lognormal speed, large sigma, high order", "advection-lognormal-heavy",
         {"stochastic.inputs.c.sigma": 1.5, "stochastic.order": 8}, "underlying σ = 1.5, q = 8, RK4"),
    Case("Gaussian speed, sigma = 0.5", "advection-gaussian", {"stochastic.inputs.c.sigma": 0.5}, "q = 5"),
    Case("long horizon T = 5, q = 5", "advection-gaussian", {"time.t_end": 5.0}, "needed order ~ (kσt)²"),
    Case("long horizon T = 5, q = 10", "advection-gaussian", {"time.t_end": 5.0, "stochastic.order": 10}, ""),
    Case("high order q = 10", "advection-gaussian", {"stochastic.order": 10}, ""),
    Case("stiff viscosity nu = 1 at dt = 1e-3", "burgers1d-random-ic",
         {"parameters.nu_linear": 1.0, "particles.n": [128], "time.t_end": 0.05, "stochastic.order": 3},
         "Burgers + ν Δu, J = 128; no exact reference for the viscous problem", exact_applies=False),
    Case("shock-forming Burgers, twice the amplitude", "burgers1d-random-ic",
         {"stochastic.inputs.alpha.mu": 0.5, "stochastic.inputs.alpha.sigma": 0.2, "stochastic.order": 3},
         "α ~ N(0.5, 0.2)"),
    Case("stronger shock at high order (T = 1, q = 8)", "burgers1d-random-ic",
         {"stochastic.inputs.alpha.mu": 0.5, "stochastic.inputs.alpha.sigma": 0.2, "time.t_end": 1.0,
          "stochastic.order": 8},
         "α ~ N(0.5, 0.2), twice the scene's amplitude, to T = 1, on the scene's bounded germs (with Hermite germs, "
         "stochastic.basis = askey, it blows up at step 21, and at time.dt = auto too)"),
    Case("moving particles through the mean shock (T = 1)", "burgers1d-random-ic",
         {"particles.motion": "mean", "particles.h": "adaptive", "time.t_end": 1.0, "stochastic.order": 3},
         "particles.motion = mean, adaptive h, q = 3: the particles collapse onto the mean shock at x = 0.5 and "
         "spread 2.7× in the fan at x = 0 ≡ 1 (with a fixed h they lose their neighbours there at t = 0.84)"),
    Case("many inputs: 15 KL modes at order 2", "advection-random-field",
         {"stochastic.fields.u0.modes": 15, "stochastic.order": 2}, "degree ≤ 1 per mode"),
    Case("near-inviscid 2-D Burgers, nu = 1e-4", "burgers2d-fourier-ic",
         {"parameters.nu": 1e-4, "particles.n": [16, 16], "stochastic.order": 2, "time.t_end": 0.25,
          "initial.u": "10 * w / 28.7", "initial.v": "10 * w / 28.7"},
         "16², q = 2, T = 0.25, u0 = v0 = 10 w / 28.7: 5× the scene's, max|u0| ≈ 2 as Eq. 43 normalises; "
         "no exact reference", exact_applies=False),
    Case("stiff 2-D viscosity nu = 1 at dt = 1e-3", "burgers2d-fourier-ic",
         {"parameters.nu": 1.0, "particles.n": [16, 16], "stochastic.order": 2, "time.t_end": 0.05},
         "16², q = 2", exact_applies=False),
    Case("curved wall grazing a particle (1e-9 from the inner circle)", "diffusion-annulus",
         {"domain.shapes": [{"kind": "disc", "center": [0.0, 0.0], "radius": 0.9},
                            {"kind": "disc", "center": [0.0, 0.0], "radius": 0.2761340244296815,
                             "op": "difference"}]},
         "40², q = 3: the cell centre (0.025, 0.275) lies 1e-9 inside the wall, its ghost 2e-9 from it"),
    Case("front against the obstacle on a coarse lattice", "burgers2d-obstacle", {"particles.n": [60, 30]},
         "60 × 30, q = 3, ν ~ U(0.02, 0.05): samples with ν = 0.02 under-resolve the front; no exact reference",
         exact_applies=False),
    Case("Gaussian KL viscosity negative at the Gauss nodes", "burgers2d-random-viscosity",
         {"stochastic.fields.nu.variance": 1e-3, "particles.n": [16, 16]},
         "σ = 0.032: ν̄ − 2.33 σ < 0", exact_applies=False),
]


@hookimpl
def ssph_extreme_cases():
    return list(CASES)

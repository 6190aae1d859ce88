import numpy as np
import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.engine.stability import stability_report
from ssph_core.engine.integrate import BUILTIN_INTEGRATORS
from ssph_core.engine.stability import amplification, max_stable_dt


def test_amplification_polynomials_of_the_builtin_integrators():
    z = np.array([0.3 + 0.2j, -1.0, 1.5j])
    assert np.allclose(amplification(BUILTIN_INTEGRATORS["heun"], z), 1 + z + z ** 2 / 2)
    assert np.allclose(amplification(BUILTIN_INTEGRATORS["rk4"], z), 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)
    assert np.allclose(amplification(BUILTIN_INTEGRATORS["ssprk3"], z), 1 + z + z ** 2 / 2 + z ** 3 / 6)


def test_diffusive_limit_of_heun_is_two_over_lambda():
    dt = max_stable_dt(np.array([-1000.0]), BUILTIN_INTEGRATORS["heun"], t_end=1.0, growth=1.0)
    assert dt == pytest.approx(2e-3, rel=1e-3)


def small(name, **over):
    base = {"particles.n": [128], "stochastic.order": 5}
    base.update({k.replace("__", "."): v for k, v in over.items()})
    return ssph_core.load_scene(name, base)


@pytest.mark.parametrize("name, integrator", [("advection-lognormal-heavy", "heun"), ("advection-gaussian", "heun"),
                                              ("advection-lognormal-heavy", "rk4"), ("advection-lognormal", "heun"),
                                              ("advection-lognormal", "rk4")])
def test_estimate_is_conservative_on_linear_scenes(name, integrator):
    scene = small(name, time__integrator=integrator, time__dt=1e-3)
    dt_max = stability_report(scene)["dt_max"]
    ok = ssph_core.solve(scene.with_overrides({"time.dt": dt_max}))
    assert np.all(np.isfinite(ok.mean)) and np.abs(ok.mean[-1]).max() < 10.0       # growth ≤ 10 was allowed
    with pytest.raises(ssph_core.StabilityError):
        ssph_core.solve(scene.with_overrides({"time.dt": 2 * dt_max, "time.t_end": 5.0}))


def test_auto_dt_picks_a_safe_step_and_says_so():
    scene = small("advection-lognormal-heavy", time__integrator="heun", time__dt="auto", particles__n=[512])
    sol = ssph_core.solve(scene)
    st = sol.meta["stability"]
    assert st["dt_used"] == pytest.approx(0.8 * st["dt_max"]) and sol.meta["dt"] <= st["dt_used"]
    with pytest.raises(ssph_core.StabilityError):
        ssph_core.solve(scene.with_overrides({"time.dt": 1e-3}))       # the fixed paper step blows up


def test_stability_command_flags_an_unstable_scene(capsys):
    assert main(["stability", "advection-lognormal", "--set", "time.integrator='heun'"]) == 0
    out = capsys.readouterr().out
    assert "predicted largest stable dt" in out and "UNSTABLE" in out


def test_stability_command_says_what_basis_an_adaptive_scene_is_checked_on(capsys):
    small = ["--set", "stochastic.order=3", "--set", "particles.n=[64]"]
    assert main(["stability", "advection-random-ic", "--set", "stochastic.index_set='adaptive'"] + small) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "P = 20 (adaptive index set: the total-degree set of stochastic.order" in first
    assert main(["stability", "advection-random-ic"] + small) == 0
    assert capsys.readouterr().out.splitlines()[0].endswith("P = 20")


def test_extreme_case_runner_reports_instead_of_writing_nans():
    from ssph_core import ExtremeCase as Case
    from ssph_core.cli.extreme import run_case, table
    case = Case("stiff viscosity, tiny", "burgers1d-random-ic",
                {"parameters.nu_linear": 1.0, "particles.n": [64], "time.t_end": 0.02, "stochastic.order": 1,
                 "time.dt": 1e-3}, "test")
    r = run_case(case)
    assert r["outcome"].startswith("unstable at the scene's dt") and "auto" in r["outcome"]
    assert r["dt_predicted"] < 1e-3 and r["dt_observed"] is not None
    assert 0.5 * r["dt_predicted"] <= r["dt_observed"] <= 4 * r["dt_predicted"]   # close to reality
    assert "stiff viscosity, tiny" in table([r])


#: A viscous Burgers scene stiffer than its step, one step per dt: it blows up at once.
STIFF_ONE_STEP = {"stochastic.order": 1, "parameters.nu_linear": 1.0, "particles.n": [64], "time.t_end": 0.02,
                  "time.substeps": 1}


def test_a_blow_up_names_the_term_that_grew_and_the_predicted_step():
    scene = ssph_core.load_scene("burgers1d-random-ic", STIFF_ONE_STEP)
    with pytest.raises(ssph_core.StabilityError) as info:
        ssph_core.solve(scene)
    msg = str(info.value)
    assert "of 20 (t = " in msg and "The largest term at the last finite step was u:" in msg and "laplacian" in msg
    assert "predicts a stable limit" in msg and "diffusive" in msg


def test_a_blow_up_of_a_large_state_skips_the_spectrum(monkeypatch):
    """Above PREDICTION_UNKNOWNS the blow-up is reported as it is: ARPACK on a large sample batch took longer
    than the run (issue 21's obstacle scene, 400 samples)."""
    from ssph_core.engine import run
    monkeypatch.setattr(run, "PREDICTION_UNKNOWNS", 10)
    scene = ssph_core.load_scene("burgers1d-random-ic", STIFF_ONE_STEP)
    with pytest.raises(ssph_core.StabilityError) as info:
        ssph_core.solve(scene)
    msg = str(info.value)
    assert "of 20 (t = " in msg and "predicts a stable limit" not in msg


def test_auto_dt_in_monte_carlo_and_collocation():
    scene = small("advection-lognormal", time__integrator="heun", time__dt="auto", particles__n=[256],
                  stochastic__order=2)
    mc = ssph_core.monte_carlo(scene, samples=40, seed=0, batch=20)
    col = ssph_core.collocation(scene, level=3)
    for sol in (mc, col):
        assert sol.meta["stability"]["dt_used"] > 0 and np.all(np.isfinite(sol.mean))


def test_automatic_substeps_keep_a_stiff_diffusion_stable_and_say_so():
    """The same stiff case with time.substeps = "auto" (the default) runs, in substeps recorded in the metadata."""
    scene = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.order": 1, "parameters.nu_linear": 1.0,
                                                         "particles.n": [64], "time.t_end": 0.02})
    sol = ssph_core.solve(scene)
    stepping = sol.meta["time_stepping"]
    assert stepping["substeps"] > 1 and "diffusion limit" in stepping["reason"]
    assert stepping["dt_step"] <= stepping["dt_max"]
    assert np.all(np.isfinite(sol.mean)) and float(np.abs(sol.mean[-1]).max()) <= float(np.abs(sol.mean[0]).max())
    # substeps are the bare integrator at a smaller dt: the same as asking for that dt
    k = stepping["substeps"]
    fine = ssph_core.solve(scene.with_overrides({"time.dt": 1e-3 / k, "time.substeps": 1}))
    np.testing.assert_allclose(sol.mean[-1], fine.mean[-1], rtol=1e-10, atol=1e-12)


@pytest.mark.slow      # the case runs to its blow-up and its spectrum is estimated: ~20 s
def test_extreme_runner_reports_growing_modes_instead_of_bisecting_towards_zero():
    """Near-inviscid 2-D Burgers at a shock-forming amplitude: the linearised operator has Re λ > 0."""
    from ssph_core import ExtremeCase as Case
    from ssph_core.cli.extreme import run_case, table
    case = Case("near-inviscid, tiny", "burgers2d-fourier-ic",
                {"parameters.nu": 1e-4, "particles.n": [16, 16], "stochastic.order": 1, "time.t_end": 0.25,
                 "initial.u": "10 * w / 28.7", "initial.v": "10 * w / 28.7"}, "16², q = 1", exact_applies=False)
    r = run_case(case)
    assert "growing modes" in r["outcome"] and r["dt_predicted"] < 1e-9
    if r["outcome"].startswith("unstable"):
        assert "time.dt = auto does not apply" in r["outcome"]
    assert "none (growing modes)" in table([r])


@pytest.mark.slow
def test_the_stronger_shock_case_runs_at_high_order_on_bounded_germs():
    """The suite's case "stronger shock at high order" (α ~ N(0.5, 0.2), T = 1, q = 8) is stable at the scene's
    dt with the scene's bounded germs (issue 20; with Hermite germs it blows up at step 21)."""
    from ssph_core.cli.extreme import run_case
    from ssph_plugins.extreme_cases import CASES
    case = next(c for c in CASES if c.name == "stronger shock at high order (T = 1, q = 8)")
    r = run_case(case, bisect=False)
    assert r["outcome"] == "stable at the scene's dt", r["outcome"]
    assert r["error_mean"] < 0.05 and r["error_std"] < 0.15

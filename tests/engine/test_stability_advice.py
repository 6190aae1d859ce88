"""A blow-up's message never suggests a step at or above the one that failed.

Where the spectrum at t = 0 predicts a stable limit at or above the failed step (a nonlinear
instability: a Burgers shock, Gibbs oscillations in the random space), the message says that the
linearised prediction does not explain it and suggests half the step, a stabilisation or a lower
order; where the linearised operator itself has growing modes, that no step helps.
"""
import re

import pytest

import ssph_core
from ssph_core.cli.commands import main

STEP = re.compile(r"(?<!with )time\.dt = (\d[\d.e+-]*)")         # suggested steps, not the failed one


def blow_up(name, **over):
    with pytest.raises(ssph_core.StabilityError) as info:
        ssph_core.solve(ssph_core.load_scene(name, over))
    return str(info.value)


def suggested_steps(msg):
    return [float(v.rstrip(".,;")) for v in STEP.findall(msg)]


def failed_step(msg):
    return float(re.search(r"with time\.dt = (\S+?)(?: in| and)", msg).group(1))


def test_a_nonlinear_blow_up_says_the_prediction_does_not_explain_it():
    """Unstabilised Burgers at q = 6 (128 particles, 1.5 s): the t = 0 limit 1.2e-2 is far above dt = 1e-3."""
    msg = blow_up("burgers1d-random-ic", **{"particles.n": [128], "stochastic.order": 6,
                                             "parameters.nu_linear": 0.0, "parameters.nu_quad": 0.0,
                                             "time.snapshots": 2})
    failed = failed_step(msg)
    assert failed == 1e-3
    assert all(s < failed for s in suggested_steps(msg)), msg
    assert "time.dt = 0.0005" in msg and "does not explain this blow-up" in msg and "nonlinear" in msg
    assert "parameters.nu_linear" in msg and "lower stochastic.order (now 6)" in msg
    assert "time.dt = 'auto' would not help" in msg and "or time.dt = 'auto')" not in msg


def test_a_blow_up_at_the_automatic_step_suggests_a_smaller_one():
    msg = blow_up("burgers1d-random-ic", **{"particles.n": [128], "stochastic.order": 6,
                                             "parameters.nu_linear": 0.0, "parameters.nu_quad": 0.0,
                                             "time.snapshots": 2, "time.dt": "auto",
                                             "stochastic.basis": "askey"})     # Hermite germs: a blow-up
    failed = failed_step(msg)
    assert failed < 0.0124 and "does not explain this blow-up" in msg
    assert all(s < failed for s in suggested_steps(msg)), msg


def test_a_blow_up_the_step_explains_keeps_the_predicted_step():
    msg = blow_up("burgers1d-random-ic", **{"stochastic.order": 1, "parameters.nu_linear": 1.0,
                                             "particles.n": [64], "time.t_end": 0.02, "time.substeps": 1})
    failed = failed_step(msg)
    assert "predicts a stable limit" in msg and "does not explain" not in msg
    assert all(s < failed for s in suggested_steps(msg)), msg


def test_monte_carlo_gets_the_same_advice_without_an_order():
    scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [128], "parameters.nu_linear": 0.0,
                                                         "parameters.nu_quad": 0.0, "time.snapshots": 2})
    with pytest.raises(ssph_core.StabilityError) as info:
        ssph_core.monte_carlo(scene, samples=20)
    msg = str(info.value)
    assert "does not explain this blow-up" in msg and "stochastic.order" not in msg
    assert all(s < failed_step(msg) for s in suggested_steps(msg)), msg


GROWING = {"parameters.nu": 1e-4, "particles.n": [16, 16], "stochastic.order": 1, "time.t_end": 0.25,
           "initial.u": "10 * w / 28.7", "initial.v": "10 * w / 28.7"}


def test_growing_modes_refuse_an_automatic_step_without_suggesting_one():
    scene = ssph_core.load_scene("burgers2d-fourier-ic", dict(GROWING, **{"time.dt": "auto"}))
    with pytest.raises(ssph_core.StabilityError) as info:
        ssph_core.solve(scene)
    msg = str(info.value)
    assert "no stable step exists" in msg and "growing modes" in msg and not suggested_steps(msg)
    assert "a stabilisation (the numerical viscosity: parameters.nu)" in msg


def test_the_stability_command_on_growing_modes_does_not_advise_a_smaller_step(capsys):
    args = ["stability", "burgers2d-fourier-ic"]
    for key, value in GROWING.items():
        args += ["--set", f"{key}={value!r}" if isinstance(value, str) else f"{key}={value}"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "none: the operator itself has growing modes" in out and "UNSTABLE at any step" in out
    assert "lower time.dt" not in out and "neither a smaller time.dt nor time.dt = 'auto' helps" in out


@pytest.mark.slow
def test_burgers_at_order_6_blows_up_without_suggesting_a_larger_step():
    """The scene at q = 6 (512 particles) with Hermite germs: step 395 of 500 at dt = 1e-3, the t = 0 limit 2.2e-3
    (30–70 s on 2 cores).  (The scene's own bounded germs run through: tests/plugins/test_burgers1d.py.)"""
    msg = blow_up("burgers1d-random-ic", **{"stochastic.order": 6, "time.t_end": 0.4, "time.snapshots": 2,
                                             "stochastic.basis": "askey"})
    assert "step 395 of 400" in msg and "does not explain this blow-up" in msg
    assert all(s < 1e-3 for s in suggested_steps(msg)), msg
    assert "a lower stochastic.order (now 6)" in msg and "parameters.nu_quad" in msg

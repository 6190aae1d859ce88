"""Every declared diffusion term ``a · Δu`` of any plugin is checked before time stepping.

Its diffusivity (the term's constant times its parameters) must not be negative: a constant ≥ 0,
``E[a Φ_i Φ_j]`` positive semidefinite (S-SPH), ``a ≥ 0`` in every sample (Monte Carlo, collocation).
The operators here do not declare ``positive``: the check is the core's, for every plugin.
"""
import types
from pathlib import Path

import numpy as np
import pytest

import ssph_core
from ssph_core import Field, Operator, Param, hookimpl, laplacian
from ssph_core.cli.commands import main
from ssph_core.contract import registry as plugins
from ssph_core.engine.stability import stability_report

HEAT = Path(__file__).resolve().parents[2] / "docs/examples/ssph-heat/ssph_heat/scenes/heat-random-diffusivity.toml"


class Diff(Operator):
    """u_t = nu Δu, no ``positive`` declared."""
    name = "diff"
    fields = ("u",)
    parameters = {"nu": None}
    dims = (1,)
    description = "u_t = nu u_xx"

    def rhs(self):
        return {"u": Param("nu") * laplacian(Field("u"))}


class AntiDiff(Operator):
    """u_t = -0.5 nu Δu: anti-diffusion for nu > 0 by its declared sign."""
    name = "antidiff"
    fields = ("u",)
    parameters = {"nu": None}
    dims = (1,)
    description = "u_t = -0.5 nu u_xx"

    def rhs(self):
        return {"u": -0.5 * Param("nu") * laplacian(Field("u"))}


@pytest.fixture
def scene(tmp_path):
    """The heat scene for an inline operator, κ renamed ν, with overrides (a short run)."""
    mod = types.ModuleType("ssph_test_diffusion")
    mod.ssph_operators = hookimpl(lambda: [Diff, AntiDiff])
    text = HEAT.read_text().replace("kappa", "nu").replace('k = "2 * pi"\n', "")

    def load(operator="diff", **over):
        path = tmp_path / f"{operator}.toml"
        path.write_text(text.replace('operator = "heat"', f'operator = "{operator}"'))
        return ssph_core.load_scene(str(path), {"time.t_end": 0.05, "particles.n": [64], **over})

    with plugins.activate(mod):
        yield load


def uniform(lo, hi):
    return {"stochastic.inputs.nu": {"dist": "Uniform", "lower": lo, "upper": hi}}


def normal(mu, sigma):
    return {"stochastic.inputs.nu": {"dist": "Normal", "mu": mu, "sigma": sigma}}


@pytest.fixture
def no_steps(monkeypatch):
    """Fail loudly if a time step is taken: the check must come before."""
    def refuse(*args, **kwargs):
        raise AssertionError("a time step was taken before the diffusion check")
    monkeypatch.setattr("ssph_core.engine.run.integrate", refuse)
    return refuse


def refused(run, *pieces):
    with pytest.raises(ssph_core.SceneError) as info:
        run()
    msg = str(info.value)
    for piece in pieces:
        assert piece in msg, msg
    return msg


def test_valid_and_zero_diffusivities_run(scene):
    for sol in (ssph_core.solve(scene()), ssph_core.solve(scene(**{"parameters.nu": 0.0})),
                ssph_core.solve(scene(**normal(0.05, 0.005)))):          # Gauss nodes at q = 4 stay > 0
        assert np.all(np.isfinite(sol.mean))
    ssph_core.monte_carlo(scene(), samples=8)


def test_a_negative_constant_is_refused_before_any_step(scene, no_steps):
    refused(lambda: ssph_core.solve(scene(**{"parameters.nu": -0.01})),
            "parameters.nu = -0.01:", "'nu * laplacian(u)'", "negative diffusivity -0.01", "anti-diffusion",
            "value ≥ 0 (0: no diffusion)")


def test_a_uniform_law_straddling_zero_names_its_range(scene, no_steps):
    msg = refused(lambda: ssph_core.solve(scene(**uniform(-0.01, 0.01))),
                  "parameters.nu: the diffusivity of term 'nu * laplacian(u)' can be negative",
                  "its law Uniform(-0.01, 0.01) has the range [-0.01, 0.01]",
                  "give it a positive law in stochastic.inputs.nu (e.g. LogNormal, or Uniform with lower > 0)")
    assert "stochastic.order = 4" in msg and "nu = -0.00906" in msg      # the lowest Legendre node of 5
    refused(lambda: ssph_core.monte_carlo(scene(**uniform(-0.01, 0.01)), samples=50),
            "its law Uniform(-0.01, 0.01) has the range [-0.01, 0.01]", "in sample")
    refused(lambda: ssph_core.collocation(scene(**uniform(-0.01, 0.01))), "Uniform(-0.01, 0.01)")
    refused(lambda: ssph_core.solve(scene(**uniform(-0.01, 0.01), **{"time.dt": "auto"})), "Uniform(-0.01, 0.01)")


def test_a_normal_law_says_its_gauss_nodes_reach_below_zero(scene, no_steps):
    nodes = np.polynomial.hermite_e.hermegauss(5)[0]           # q = 4: the 5-point rule
    low = 0.005 + 0.01 * nodes.min()
    refused(lambda: ssph_core.solve(scene(**normal(0.005, 0.01))),
            "its law Normal(0.005, 0.01) has unbounded support", "at stochastic.order = 4 its Gauss nodes reach",
            f"nu = {low:.3g}", "LogNormal")
    refused(lambda: ssph_core.monte_carlo(scene(**normal(0.005, 0.01)), samples=50),
            "its law Normal(0.005, 0.01) has unbounded support", "in sample")


def test_monte_carlo_checks_every_sample_before_the_first_batch(scene, no_steps):
    # substeps "auto" bounds the diffusion over all samples, so a late batch cannot fail after hours: with
    # seed 0 only sample 269 (in the sixth batch of 50) is negative, and no batch is marched
    refused(lambda: ssph_core.monte_carlo(scene(**uniform(-0.0001, 0.05)), samples=400, batch=50),
            "in sample 269 of this batch")


def test_anti_diffusion_by_the_terms_sign_is_refused(scene, no_steps):
    refused(lambda: ssph_core.solve(scene("antidiff")),
            "operator 'antidiff': the term '-0.5 * nu * laplacian(u)' of field 'u' is anti-diffusion",
            "nu ~ Uniform(0.005, 0.015) is ≥ 0", "fix the sign of the term in the operator's rhs()")
    refused(lambda: ssph_core.solve(scene("antidiff", **{"parameters.nu": 0.01})),
            "operator 'antidiff'", "-0.5 × nu = -0.005 is negative")
    refused(lambda: ssph_core.solve(scene("antidiff", **uniform(-0.01, 0.01))),
            "parameters.nu:", "negative where nu > 0")


def test_anti_diffusion_made_diffusion_by_a_negative_binding_runs(scene):
    sol = ssph_core.solve(scene("antidiff", **{"parameters.nu": -0.01}))
    assert np.all(np.isfinite(sol.mean))


def test_a_function_of_x_and_an_expression_of_inputs(scene, no_steps):
    refused(lambda: ssph_core.solve(scene(**{"parameters.nu": "0.01 - 0.02 * x"})),
            "parameters.nu = '0.01 - 0.02 * x'", "at particle", "≥ 0 everywhere")
    refused(lambda: ssph_core.solve(scene(**{"parameters.nu": "nu - 0.012"})),
            "parameters.nu = 'nu - 0.012' of random inputs", "E[nu Φ_i Φ_j] has the eigenvalue")


def test_a_gaussian_field_diffusivity(scene, no_steps):
    field = {"stochastic.inputs": {}, "stochastic.fields.nu": {"mean": "0.01", "covariance": "squared_exponential",
                                                               "variance": 1e-4, "length": 0.2, "modes": 2}}
    msg = refused(lambda: ssph_core.solve(scene(**field)), "random field stochastic.fields.nu",
                  "at particle", "lower the field's variance")
    assert "stochastic.inputs" not in msg
    refused(lambda: ssph_core.monte_carlo(scene(**field), samples=200), "random field stochastic.fields.nu")


def test_a_gaussian_field_of_small_variance_runs(scene):
    field = {"stochastic.inputs": {}, "stochastic.fields.nu": {"mean": "0.01", "covariance": "squared_exponential",
                                                               "variance": 1e-7, "length": 0.2, "modes": 2}}
    assert np.all(np.isfinite(ssph_core.solve(scene(**field)).mean))


def test_the_stability_command_says_no_step_helps(scene, capsys):
    bad = scene(**uniform(-0.01, 0.01))
    with pytest.raises(ssph_core.SceneError):
        stability_report(bad)                        # as a run: refused before the spectrum
    report = stability_report(bad, refuse=False)
    assert report["refused"].startswith("parameters.nu:") and report["stable_at_scene_dt"] is False
    assert main(["stability", str(Path(bad.source))] + ["--set", "stochastic.inputs.nu.lower=-0.01",
                                                        "--set", "stochastic.inputs.nu.upper=0.01"]) == 0
    out = capsys.readouterr().out
    assert "eigenvalues in [-0.00906" in out and "negative: the diffusion term has growing modes" in out
    assert "none: the operator itself has growing modes" in out and "UNSTABLE at any step" in out
    assert "does not help" in out and "ssph run refuses the scene: parameters.nu:" in out
    assert "lower time.dt" not in out


def test_burgers2d_keeps_its_own_positive_message():
    scene = ssph_core.load_scene("burgers2d-fourier-ic", {"particles.n": [8, 8], "stochastic.order": 1,
                                                          "parameters.nu": -0.01, "time.t_end": 0.01})
    refused(lambda: ssph_core.solve(scene), "parameters.nu", "must stay positive")


class CrossDiff(Operator):
    """u_t = nu Δu, v_t = nu Δv − nu Δu: a triangular diffusion matrix (eigenvalues nu > 0), well-posed."""
    name = "crossdiff"
    fields = ("u", "v")
    parameters = {"nu": None}
    dims = (1,)

    def rhs(self):
        u, v, nu = Field("u"), Field("v"), Param("nu")
        return {"u": nu * laplacian(u), "v": nu * laplacian(v) - nu * laplacian(u)}


def test_a_negative_cross_diffusion_term_is_not_anti_diffusion(tmp_path):
    """Only ``a·Δf`` in the equation of f is checked: ``−ν Δu`` in v's equation is a coupling."""
    mod = types.ModuleType("ssph_test_cross_diffusion")
    mod.ssph_operators = hookimpl(lambda: [CrossDiff])
    text = HEAT.read_text().replace("kappa", "nu").replace('k = "2 * pi"\n', "")
    text = text.replace('operator = "heat"', 'operator = "crossdiff"')
    path = tmp_path / "cross.toml"
    path.write_text(text.replace("[initial]\n", "[initial]\nv = \"0.0\"\n"))
    with plugins.activate(mod):
        sol = ssph_core.solve(ssph_core.load_scene(str(path), {"time.t_end": 0.02, "particles.n": [32],
                                                               "stochastic.order": 2}))
    assert np.all(np.isfinite(sol.mean)) and np.abs(sol.mean[-1, :, 1]).max() > 0

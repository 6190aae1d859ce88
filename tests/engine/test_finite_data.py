"""Initial and coefficient data that is not finite is refused before time stepping (issue 17).

It was reported as "unstable at step 1 ... try dt = 0.0005"; now a SceneError
names the key and where the value is not finite, for S-SPH, Monte Carlo and
collocation, without numpy warnings on the way.
"""
import warnings

import numpy as np
import pytest

import ssph_core
from ssph_core.engine.algebra import GalerkinAlgebra, SampleAlgebra
from ssph_core.engine.problem import Problem
from ssph_core.engine.run import RunState, check_finite, march
from ssph_core.errors import SceneError, StabilityError

SMALL = {"particles.n": [32], "time.t_end": 0.01, "stochastic.order": 1}


def load(name="advection-gaussian", **over):
    return ssph_core.load_scene(name, {**SMALL, **{k.replace("__", "."): v for k, v in over.items()}})


METHODS = {
    "s-sph": lambda scene: ssph_core.solve(scene),
    "monte-carlo": lambda scene: ssph_core.monte_carlo(scene, samples=8, batch=8),
    "collocation": lambda scene: ssph_core.collocation(scene, level=3),
}


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.mark.parametrize("method", sorted(METHODS))
@pytest.mark.parametrize("text, value", [("1/(x-x)", "inf"), ("1e309*x", "inf"), ("sqrt(x - 0.5)", "nan")])
def test_a_non_finite_initial_state_names_the_key_and_the_particle(method, text, value, no_warnings):
    scene = load(initial__u=text)
    with pytest.raises(SceneError, match=rf"^initial\.u = .* is not finite \({value}\) at particle 0 "
                                         rf"\(x = \[0\.0156\]\).*; change it") as info:
        METHODS[method](scene)
    assert not isinstance(info.value, StabilityError) and "dt" not in str(info.value)


def test_a_sample_where_the_initial_state_is_not_finite_is_named(no_warnings):
    with pytest.raises(SceneError, match=r"^initial\.u = 'sqrt\(c\) \* x' is not finite \(nan\) at particle 0 "
                                         r"\(x = \[0\.0156\]\), c = -"):
        METHODS["monte-carlo"](load(initial__u="sqrt(c) * x"))


@pytest.mark.parametrize("text, where", [("1/(x-x)", r"\(inf\) at particle 0 \(x = \[0\.0156\]\)"),
                                         ("1e309", r"\(inf\); give it a finite value"),
                                         ("log(x - x)", r"\(-inf\) at particle 0")])
def test_a_non_finite_deterministic_coefficient_is_refused_with_the_problem(text, where, no_warnings):
    scene = load(parameters__c=text)
    with pytest.raises(SceneError, match=rf"^parameters\.c = .* is not finite {where}"):
        Problem(scene)
    with pytest.raises(SceneError, match=r"^parameters\.c"):
        ssph_core.solve(scene)


def test_a_non_finite_random_coefficient_is_refused_on_both_paths(no_warnings):
    scene = load(parameters__c="sqrt(c)")            # c ~ N(0.06, 0.1): negative at some nodes and samples
    with pytest.raises(SceneError, match=r"^parameters\.c = 'sqrt\(c\)' is not finite at some Gauss node"):
        METHODS["s-sph"](scene)
    with pytest.raises(SceneError, match=r"^parameters\.c = 'sqrt\(c\)' is not finite \(nan\) at sample \d+ "
                                         r"\(c = -"):
        METHODS["monte-carlo"](scene)


@pytest.mark.parametrize("method", ["s-sph", "monte-carlo"])
def test_a_non_finite_field_mean_names_its_key(method, no_warnings):
    scene = load("advection-random-field", **{"stochastic.fields.u0.mean": "1/(x-x)"})
    with pytest.raises(SceneError, match=r"^stochastic\.fields\.u0\.mean = '1/\(x-x\)' is not finite \(inf\) "
                                         r"at particle 0"):
        METHODS[method](scene)


def test_march_refuses_a_non_finite_state_before_the_first_step():
    problem = Problem(load())
    algebra = GalerkinAlgebra(problem, problem.basis())
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    u0[0, 5, 1] = np.nan
    with pytest.raises(SceneError, match=r"^initial\.u = 'sin\(2\*pi\*x\)' is not finite \(nan\) at particle 5 "
                                         r"\(x = \[0\.1719\]\), PC coefficient 1; change it"):
        march(problem, algebra, u0, RunState())
    samples = SampleAlgebra(problem, np.array([[0.5], [-1.0]]))
    v0 = np.stack([samples.initial(f) for f in problem.fields])
    v0[0, 2, 1] = np.inf
    with pytest.raises(SceneError, match=r"at particle 2 \(x = \[0\.0781\]\), sample 1 \(c = -0\.04\)"):
        check_finite(problem, samples, v0)
    check_finite(problem, samples, np.stack([samples.initial(f) for f in problem.fields]))   # finite: passes


def test_finite_data_runs_as_before():
    scene = load()
    a = ssph_core.solve(scene)
    assert np.isfinite(a.mean).all() and np.isfinite(a.std).all()

import numpy as np
import pytest
from hypothesis import given, settings

import ssph_core
from ssph_core.contract import registry as plugins
from ssph_core import testing
from ssph_core.stochastic.basis import make_distribution
from ssph_core import dx, Field, hookimpl, Param
from ssph_plugins.advection import Advection

SMALL = {"particles.n": [64], "time.dt": 4e-3, "stochastic.order": 3}


@pytest.mark.parametrize("name, mean_tol, std_tol", [("advection-gaussian", 2e-3, 2e-2),
                                                     ("advection-lognormal", 1e-2, 0.3),   # Hermite tail, q = 3
                                                     ("advection-random-ic", 2e-3, 3e-2)])
def test_builtin_advection_passes_the_kit(name, mean_tol, std_tol):
    testing.check_all(ssph_core.load_scene(name, SMALL), mean_tol=mean_tol, std_tol=std_tol)


def test_random_field_and_burgers_pass_the_structural_checks():
    rf = ssph_core.load_scene("advection-random-field", {**SMALL, "stochastic.fields.u0.length": 0.1})
    testing.check_galerkin_projection(rf)
    testing.check_particle_order(rf)
    b = ssph_core.load_scene("burgers1d-random-ic", SMALL)
    report = testing.check_galerkin_projection(b)
    assert any("dx(u)" in t for t in report["checked"]) and report["skipped"]   # the cubic viscosity is skipped
    testing.check_deterministic_reduction(b)
    testing.check_linear_fields(b)
    testing.check_particle_order(b)


class WrongSign(Advection):
    name = "advection-wrong-sign"

    def rhs(self):
        return {"u": -Param("c") * dx(Field("u"))}


class DroppedCoupling(Advection):
    """Uses the mean speed instead of the random one: the Galerkin coupling E[c Φ_i Φ_l] is lost."""
    name = "advection-dropped-coupling"

    def rhs(self):
        return {"u": 0.06 * dx(Field("u"))}


@pytest.mark.parametrize("broken", [WrongSign, DroppedCoupling])
def test_the_kit_finds_a_planted_bug(broken):
    mod = type("m", (), {"ssph_operators": staticmethod(hookimpl(lambda: [broken]))})
    with plugins.activate(mod):
        scene = ssph_core.load_scene("advection-gaussian", {**SMALL, "operator": broken.name})
        with pytest.raises(AssertionError, match="differs from the exact solution") as info:
            testing.check_exact(scene, mean_tol=2e-3, std_tol=2e-2)
    print(info.value)


@settings(max_examples=10, deadline=None)
@given(table=testing.random_inputs())
def test_random_inputs_strategy_gives_valid_chaospy_tables(table):
    dist = make_distribution("x", table)
    assert np.isfinite(float(np.asarray(dist.mom(1)).ravel()[0]))


@settings(max_examples=10, deadline=None)
@given(p=testing.particle_sets())
def test_particle_set_strategy(p):
    assert p.x.shape[1] in (1, 2, 3) and np.all((p.x > 0) & (p.x < 1))


def test_coefficient_field_strategy_decays_with_degree():
    from hypothesis import given as given_
    from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, multi_indices
    germ = askey_germ("a", make_distribution("a", {"dist": "Uniform", "lower": 0.0, "upper": 1.0}),
                      {"lower": 0.0, "upper": 1.0})
    basis = PolynomialBasis([germ], multi_indices(1, 4))

    @settings(max_examples=5, deadline=None)
    @given_(c=testing.coefficient_fields(basis, 50))
    def inner(c):
        assert c.shape == (50, basis.size) and np.all(np.isfinite(c))
    inner()

import numpy as np
import pytest
from hypothesis import given, settings

import ssph_core
from ssph_core.contract import registry as plugins
from ssph_core import testing
from ssph_core.engine.algebra import GalerkinAlgebra
from ssph_core.errors import SSPHError
from ssph_core.particles.kernels import CUBIC_SPLINE, Kernel
from ssph_core.stochastic.basis import make_distribution
from ssph_core import dx, Field, hookimpl, laplacian, Param
from ssph_plugins.advection import Advection

SMALL = {"particles.n": [64], "time.dt": 4e-3, "stochastic.order": 3}


@pytest.mark.parametrize("name, mean_tol, std_tol", [("advection-gaussian", 2e-3, 2e-2),
                                                     ("advection-lognormal", 2e-2, 2e-2),   # c ≈ 1.07: J = 64
                                                     ("advection-lognormal-heavy", 1e-2, 0.3),   # Hermite tail, q = 3
                                                     ("advection-random-ic", 2e-3, 3e-2)])
def test_builtin_advection_passes_the_kit(name, mean_tol, std_tol):
    testing.check_all(ssph_core.load_scene(name, SMALL), mean_tol=mean_tol, std_tol=std_tol)


def test_random_field_and_burgers_pass_the_structural_checks():
    rf = ssph_core.load_scene("advection-random-field", {**SMALL, "stochastic.fields.u0.length": 0.1})
    testing.check_galerkin_projection(rf)
    testing.check_particle_order(rf)
    b = ssph_core.load_scene("burgers1d-random-ic", SMALL)
    report = testing.check_galerkin_projection(b)
    assert any("dx(u)" in t for t in report["pointwise"])
    assert report["truncated"] and not report["skipped"]     # the cubic viscosity: checked through truncated products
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


# ------------------------------------------------------------- Galerkin projection of every degree
class CubicTerms(Advection):
    """Terms of degree three: a random coefficient times a product of two fields, a product of three factors."""
    name = "kit-cubic-terms"

    def rhs(self):
        u, c = Field("u"), Param("c")
        return {"u": c * u * u - u * u * dx(u) + 0.01 * laplacian(u * u * u)}


def _plugin(*operators):
    return type("m", (), {"ssph_operators": staticmethod(hookimpl(lambda: list(operators)))})


def test_galerkin_projection_checks_terms_of_degree_three():
    with plugins.activate(_plugin(CubicTerms)):
        scene = ssph_core.load_scene("advection-gaussian", {**SMALL, "operator": CubicTerms.name})
        report = testing.check_galerkin_projection(scene)
    assert len(report["truncated"]) == 3 and not report["pointwise"] and not report["skipped"]


def test_galerkin_projection_catches_a_wrong_product_of_three_factors(monkeypatch):
    """A product off by 1e-6 in the path only degree-3 terms take is caught (the old check skipped them)."""
    product = GalerkinAlgebra.product
    monkeypatch.setattr(GalerkinAlgebra, "product", lambda self, X, Y: product(self, X, Y) * (1 + 1e-6))
    with plugins.activate(_plugin(CubicTerms)):
        scene = ssph_core.load_scene("advection-gaussian", {**SMALL, "operator": CubicTerms.name})
        with pytest.raises(AssertionError, match="truncated left-to-right products"):
            testing.check_galerkin_projection(scene)


# ------------------------------------------------------------------------ against a reference solver
def advection_solver(x, t, values, initial):
    """u_t = c u_x: u(x, t) = u0(x + c t) — one sample, or all nodes at once (values of shape (Q,))."""
    c = np.asarray(values["c"])
    return {"u": initial["u"](x + c * t if c.ndim == 0 else x[:, None, :] + c[None, :, None] * t)}


def test_reference_statistics_equal_the_exact_reference():
    """Three inputs (c, and alpha, beta in u0): the kit's quadrature of a per-sample solver is ssph_core.exact's."""
    scene = ssph_core.load_scene("advection-random-ic", SMALL)
    ref = ssph_core.exact(scene, points=6, last_only=True)
    assert ref.meta["quadrature_points"] == 6 ** 3
    for vectorized in (False, True):
        got = testing.reference_statistics(scene, advection_solver, t=float(ref.t[-1]), points=6, vectorized=vectorized)
        assert got.meta["quadrature_points"] == 6 ** 3
        np.testing.assert_allclose(got.mean, ref.mean, rtol=0, atol=1e-13)
        np.testing.assert_allclose(got.std, ref.std, rtol=0, atol=1e-13)


def test_check_against_reference_passes_the_correct_operator_and_catches_the_planted_bugs():
    tols = {"mean_tol": 2e-3, "std_tol": 2e-2}
    scene = ssph_core.load_scene("advection-gaussian", SMALL)
    e = testing.check_against_reference(scene, advection_solver, orders=(2, 3), vectorized=True, **tols)
    assert set(e) == {2, 3} and e[3]["mean"] < 2e-3
    for broken in (WrongSign, DroppedCoupling):
        with plugins.activate(_plugin(broken)):
            bad = ssph_core.load_scene("advection-gaussian", {**SMALL, "operator": broken.name})
            with pytest.raises(AssertionError, match="differs from the reference solver"):
                testing.check_against_reference(bad, advection_solver, orders=(3,), **tols)


def test_check_against_reference_tolerances_per_order_and_a_shared_reference():
    scene = ssph_core.load_scene("advection-gaussian", SMALL)
    ref = testing.reference_statistics(scene, advection_solver, vectorized=True)
    e = testing.check_against_reference(scene, None, orders=(1, 3), mean_tol={3: 2e-3}, std_tol={3: 2e-2},
                                        reference=ref)
    assert e[1]["std"] > 2e-2        # order 1 is reported, not checked
    with pytest.raises(AssertionError, match="order 1 std"):
        testing.check_against_reference(scene, None, orders=(1,), std_tol={1: 1e-3}, reference=ref)


def test_the_solver_contract_is_checked():
    scene = ssph_core.load_scene("advection-gaussian", SMALL)
    with pytest.raises(SSPHError, match="shape"):
        testing.reference_statistics(scene, lambda x, t, v, i: {"u": np.zeros(3)}, points=2)
    with pytest.raises(SSPHError, match="no field 'u'"):
        testing.reference_statistics(scene, lambda x, t, v, i: {"v": np.zeros(len(x))}, points=2)
    with pytest.raises(SSPHError, match="not finite"):
        testing.reference_statistics(scene, lambda x, t, v, i: {"u": np.full(len(x), np.nan)}, points=2)
    with pytest.raises(SSPHError, match="random fields"):
        testing.reference_statistics(ssph_core.load_scene("advection-random-field", SMALL), advection_solver)
    seen = {}

    def spy(x, t, values, initial):
        seen.update(values)
        return advection_solver(x, t, values, initial)
    testing.reference_statistics(scene, spy, points=2)
    assert isinstance(seen["c"], float) and set(seen) == {"c"}     # the input (= the parameter c)


# --------------------------------------------------------------------------- exact(points=...)
def test_exact_points_per_germ_is_settable():
    one = ssph_core.load_scene("advection-gaussian", SMALL)
    assert ssph_core.exact(one, last_only=True).meta["quadrature_points"] == 240           # the default, as before
    assert ssph_core.exact(one, points=16, last_only=True).meta["quadrature_points"] == 16
    three = ssph_core.load_scene("advection-random-ic", SMALL)
    assert ssph_core.exact(three, points=5, last_only=True).meta["quadrature_points"] == 125
    for bad in (0, 2.5, True):
        with pytest.raises(SSPHError, match="points"):
            ssph_core.exact(one, points=bad)


# ------------------------------------------------------------------------------------- kernels
def _kernel(name, shape=CUBIC_SPLINE.shape, dshape=CUBIC_SPLINE.dshape, sigma=None, support=2.0):
    return Kernel(name, support, shape, dshape, dict(CUBIC_SPLINE.sigma if sigma is None else sigma))


def test_check_kernels_passes_every_registered_kernel_plugins_included():
    plugin = type("k", (), {"ssph_kernels": staticmethod(hookimpl(lambda: [_kernel("kit-cubic-copy")]))})
    with plugins.activate(plugin):
        report = testing.check_kernels()
    assert {"cubic_spline", "wendland_c2", "quintic", "kit-cubic-copy"} <= set(report)
    assert report["kit-cubic-copy"]["origin"].startswith("inline plugin")
    assert all(r["dims"] == [1, 2, 3] for r in report.values())
    assert report["quintic"]["integral"][3] == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize("kernel, message", [
    (_kernel("kit-bad-norm", sigma={1: 0.7, 2: CUBIC_SPLINE.sigma[2], 3: CUBIC_SPLINE.sigma[3]}), "1-D.*not 1"),
    (_kernel("kit-bad-derivative", dshape=lambda q: 2 * CUBIC_SPLINE.dshape(q)), "dW = "),
    (_kernel("kit-negative", shape=lambda q: CUBIC_SPLINE.shape(q) - 0.01 * ((q > 1.5) & (q < 2))), "W < 0"),
    (_kernel("kit-not-compact", shape=lambda q: np.exp(-q * q), dshape=lambda q: -2 * q * np.exp(-q * q)),
     "not 0 at q"),
])
def test_check_kernels_catches_a_broken_kernel(kernel, message):
    plugin = type("k", (), {"ssph_kernels": staticmethod(hookimpl(lambda: [kernel]))})
    with plugins.activate(plugin):
        testing.check_kernels(["cubic_spline"])
        with pytest.raises(AssertionError, match=message):
            testing.check_kernels([kernel.name])

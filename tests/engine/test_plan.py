"""The typed right-hand-side plan: which path each scene takes, and that each planner step does its job."""
import numpy as np
import pytest

from ssph_core.contract.terms import Derivative, Laplacian
from ssph_core.engine.algebra import GalerkinAlgebra, SampleAlgebra
from ssph_core.engine.coefficients import ConstantCoefficient, FieldCoefficient, RandomCoefficient
from ssph_core.engine.plan import GeneralTerm, plan_rhs
from ssph_core.engine.problem import Problem
from ssph_core.engine.rhs import build_rhs


def galerkin(small, name, order=2, **over):
    problem = Problem(small(name, **over))
    return problem, GalerkinAlgebra(problem, problem.basis(order))


def state(problem, algebra, seed=0):
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    return u0 + 0.05 * np.random.default_rng(seed).standard_normal(u0.shape)


def test_linear_advection_takes_the_one_kernel_path(small):
    problem, algebra = galerkin(small, "advection-gaussian", particles__n=[32])
    plan = plan_rhs(problem, algebra)
    assert isinstance(problem.coefficients["c"], RandomCoefficient)
    assert plan.single is not None and len(plan.single) == 1
    assert type(plan.single[0].coupling).__name__ == "RandomCoupling"


def test_burgers_products_sharing_a_left_operand_are_one_group(small):
    """``−u ∂x u − ½ν u Δ(u²)``: one Galerkin product ``u ⊛ (−∂x u − ½ν Δ(u²))`` (bilinearity)."""
    problem, algebra = galerkin(small, "burgers1d-random-ic", particles__n=[32])
    fp = plan_rhs(problem, algebra).fields[0]
    lefts = {g.left.fields: g for g in fp.products}
    assert set(lefts) == {(0,), (0, 0)}                 # u ⊛ (...) and (u·u) ⊛ Δu
    assert len(lefts[(0,)].rights) == 2
    assert sorted(c for c, _ in lefts[(0,)].rights) == [-1.0, -0.5 * problem.coefficients["nu_quad"].value]
    general = [t for t in fp.terms if isinstance(t, GeneralTerm)]
    assert len(general) == 2 and all(t.scalar == 1.0 and not t.coefficients for t in general)  # pre-scaled
    assert all(isinstance(t.factors[0].key, tuple) for t in general)      # (factor, scale): the folded key


def test_two_dimensional_burgers_fields_share_one_product_pass(small):
    problem, algebra = galerkin(small, "burgers2d-manufactured", particles__n=[8, 8])
    plan = plan_rhs(problem, algebra, "rest")
    assert plan.joint == (0, 1)
    diffusion = plan_rhs(problem, algebra, "diffusion")
    assert diffusion.joint == () and all(not fp.products for fp in diffusion.fields)
    assert all(t.term.is_diffusion for fp in diffusion.fields for t in fp.terms)


def test_a_gradient_twice_laplacian_shares_the_first_derivatives(small):
    problem, algebra = galerkin(small, "burgers2d-manufactured", particles__n=[8, 8],
                                particles__laplacian="gradient_twice")
    shared = plan_rhs(problem, algebra).shared
    assert {Derivative(("u",), 0), Derivative(("u",), 1), Derivative(("v",), 0)} <= shared


def test_constant_coefficients_fold_and_fields_stay_couplings(small):
    problem, algebra = galerkin(small, "burgers2d-fourier-ic", particles__n=[8, 8])
    assert isinstance(problem.coefficients["nu"], ConstantCoefficient)
    diffusion = plan_rhs(problem, algebra, "diffusion").fields[0].terms[0]
    assert not diffusion.coefficients and diffusion.factors[0].key == (Laplacian(("u",)), problem.coefficients["nu"].value)
    problem, algebra = galerkin(small, "burgers2d-random-viscosity", particles__n=[8, 8])
    assert isinstance(problem.coefficients["nu"], FieldCoefficient)
    term = plan_rhs(problem, algebra, "diffusion").fields[0].terms[0]
    assert type(term.coefficients[0]).__name__ == "FieldCoupling" and term.writes_into_output


@pytest.mark.parametrize("name,over", [
    ("burgers1d-random-ic", {"particles__n": [32]}),
    ("burgers2d-manufactured", {"particles__n": [8, 8]}),
    ("advection-random-field", {"particles__n": [32]}),
])
def test_the_right_hand_side_is_the_sum_of_its_terms(small, name, over):
    """``build_rhs(terms=...)`` term by term adds up to the whole (Galerkin and samples alike)."""
    problem, algebra = galerkin(small, name, **over)
    samples = SampleAlgebra(problem, np.random.default_rng(1).standard_normal((5, len(problem.germs))))
    for alg in (algebra, samples):
        U = state(problem, alg)
        whole = build_rhs(problem, alg)(0.1, U)
        parts = sum(build_rhs(problem, alg, terms={g: ((term,) if g == f else ()) for g in problem.terms})(0.1, U)
                    for f, terms in problem.terms.items() for term in terms)
        forcing = np.stack([alg.forcing(f, 0.1) if f in problem.forcing_exprs else np.zeros(U.shape[1:])
                            for f in problem.fields])
        n_terms = sum(len(t) for t in problem.terms.values())     # every one-term call adds the forcing too
        np.testing.assert_allclose(whole, parts - (n_terms - 1) * forcing, rtol=1e-10,
                                   atol=1e-10 * np.abs(whole).max())


def test_the_problem_is_immutable(small):
    problem = Problem(small("advection-gaussian", particles__n=[16]))
    with pytest.raises(AttributeError, match="immutable"):
        problem.resolved_dt = 1e-3
    with pytest.raises(TypeError):
        problem.terms["u"] = ()
    with pytest.raises(TypeError):
        problem.coefficients["c"] = None


def test_plain_derivative_products_are_planned_as_one_fused_call(small):
    """Step 8: a product call whose right operands are all plain derivatives (2-D Burgers' advection) is marked;
    1-D Burgers' group ``u ⊛ (−∂x u − ½ν Δ(u²))`` sums two right operands and is not."""
    problem, algebra = galerkin(small, "burgers2d-manufactured", particles__n=[8, 8])
    assert plan_rhs(problem, algebra, "rest").fused == frozenset({"joint"})
    assert plan_rhs(problem, algebra, "diffusion").fused == frozenset()
    problem, algebra = galerkin(small, "burgers1d-random-ic", particles__n=[32])
    assert plan_rhs(problem, algebra).fused == frozenset()


@pytest.mark.parametrize("name", ["burgers2d-fourier-ic", "burgers2d-manufactured"])
def test_fused_derivative_products_equal_the_separate_kernels(small, name, monkeypatch):
    """At 64² (the threaded kernels' sizes) the fused call equals the derivatives-then-products form to rounding,
    and hands the moving particles' transport term the same derivatives; a wall with data (the manufactured
    scene) takes the separate form, as the fused kernel knows no ghost data."""
    from ssph_core.engine import plan as plan_module
    problem, algebra = galerkin(small, name, order=3, particles__n=[64, 64])
    U = state(problem, algebra)
    calls = []
    original = type(algebra).derivative_product_sums
    monkeypatch.setattr(type(algebra), "derivative_product_sums",
                        lambda self, *a, **k: calls.append(1) or original(self, *a, **k))
    seen = {}
    fused = build_rhs(problem, algebra, "rest")(0.0, U, derivatives=seen)
    monkeypatch.setattr(plan_module, "derivative_products", lambda *args: frozenset())
    plain_seen = {}
    plain = build_rhs(problem, algebra, "rest")(0.0, U, derivatives=plain_seen)
    np.testing.assert_allclose(fused, plain, rtol=1e-12, atol=1e-12 * np.abs(plain).max())
    assert sorted(seen) == sorted(plain_seen) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for key in seen:
        np.testing.assert_allclose(seen[key], plain_seen[key], rtol=1e-12, atol=1e-12 * np.abs(plain_seen[key]).max())
    assert len(calls) == (1 if name == "burgers2d-fourier-ic" else 0)


def test_fused_derivative_products_written_over_their_field_take_the_plain_form(small):
    """``rhs(t, U, out=U)``: an output that is a differentiated field would feed the fused kernel's later blocks
    overwritten values; the algebra then takes the plain form, and the result is the out-of-place one."""
    problem, algebra = galerkin(small, "burgers2d-fourier-ic", order=3, particles__n=[64, 64])
    U = state(problem, algebra)
    rhs = build_rhs(problem, algebra, "rest")
    expected = rhs(0.0, U)
    inplace = U.copy()
    rhs(0.0, inplace, out=inplace)
    np.testing.assert_allclose(inplace, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())

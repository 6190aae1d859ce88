"""Coefficient filters (stochastic.filter) and quadrature products (stochastic.products = "quadrature")."""
import numpy as np
import pytest

import ssph_core
from ssph_core import SceneError
from ssph_core.engine import filters
from ssph_core.stochastic.basis import multi_indices


def test_filter_factors():
    idx = multi_indices(2, 4)
    degree = idx.sum(axis=1)
    exp = filters.factors("exponential", 50.0, 2, idx, 1e-2)
    l2 = filters.factors("l2", 1.0, 4, idx, 1e-2)
    for sigma in (exp, l2):
        assert sigma[0] == 1.0 and np.all((sigma > 0) & (sigma <= 1))
        assert np.all(np.diff([sigma[degree == d][0] for d in range(5)]) < 0)     # higher degree, more damping
    assert exp[degree == 4][0] == pytest.approx(np.exp(-50.0 * 1e-2))
    assert l2[degree == 1][0] == pytest.approx(1 / (1 + 1e-2 * 4))
    assert filters.factors("none", 5.0, 4, idx, 1e-2) is None and filters.factors("l2", 0.0, 4, idx, 1e-2) is None


def test_a_filter_keeps_the_mean_and_damps_the_variance(small):
    plain = ssph_core.solve(small("burgers1d-random-ic"))
    damped = ssph_core.solve(small("burgers1d-random-ic", **{"stochastic.filter.kind": "exponential",
                                                             "stochastic.filter.strength": 200.0}))
    # the mean coefficient is never filtered, but it feels the other modes through the products
    assert np.abs(damped.mean - plain.mean).max() < 0.1 * np.abs(plain.mean).max()
    top = np.asarray(plain.meta["multi_indices"]).sum(axis=1) == 3
    assert np.abs(damped.coeffs[-1][..., top]).max() < 0.5 * np.abs(plain.coeffs[-1][..., top]).max()
    with pytest.raises(SceneError, match="stochastic.filter.kind"):
        small("burgers1d-random-ic", **{"stochastic.filter.kind": "lasso"})
    with pytest.raises(SceneError, match="stochastic.filter.strength"):
        small("burgers1d-random-ic", **{"stochastic.filter.strength": -1.0})


def test_quadrature_products_equal_galerkin_ones_for_a_quadratic_nonlinearity(small):
    """Inviscid Burgers (−u ∂x u only): both project the quadratic exactly, so they agree to round-off."""
    over = {"parameters.nu_linear": 0.0, "parameters.nu_quad": 0.0, "time.t_end": 0.1}
    pairwise = ssph_core.solve(small("burgers1d-random-ic", **over))
    nodes = ssph_core.solve(small("burgers1d-random-ic", **dict(over, **{"stochastic.products": "quadrature"})))
    np.testing.assert_allclose(nodes.coeffs, pairwise.coeffs, rtol=0, atol=1e-11)
    assert "quadrature_products" in nodes.meta["problem"]["built"]
    assert "triple_tensor" not in nodes.meta["problem"]["built"]


def test_quadrature_products_project_the_cubic_viscosity_exactly(small):
    """With ν(u) = a + b u² the pairwise products truncate u² before Δu; the quadrature ones do not.
    Both approximate the same statistics (a Monte Carlo run of the same discretisation)."""
    scene = small("burgers1d-random-ic", **{"time.t_end": 0.2, "stochastic.order": 4})
    pairwise = ssph_core.solve(scene)
    nodes = ssph_core.solve(small("burgers1d-random-ic", **{"time.t_end": 0.2, "stochastic.order": 4,
                                                            "stochastic.products": "quadrature"}))
    assert not np.allclose(nodes.coeffs, pairwise.coeffs, atol=1e-12)
    mc = ssph_core.monte_carlo(scene, samples=2000, seed=0)
    for sol in (pairwise, nodes):
        e = ssph_core.errors(sol, mc)
        assert e["mean"] < 3e-2 and e["std"] < 3e-2, e          # MC-2000 noise is about 1e-2


def test_quadrature_products_count_random_coefficients_in_the_degree():
    """Fisher-KPP's r·u·u with a random rate: degree 3 in the fields and coefficients, so the rule is
    exact, and the testing kit's projection check (every term untruncated) passes."""
    fisher = pytest.importorskip("ssph_fisher")
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.problem import Problem
    from ssph_core.testing import check_galerkin_projection
    scene = ssph_core.load_scene("fisher-kpp-random-rate", {"particles.n": [32], "stochastic.order": 3,
                                                "stochastic.products": "quadrature"})
    problem = Problem(scene)
    assert problem.product_degree() == 3
    algebra = GalerkinAlgebra(problem, problem.basis(3))
    assert algebra.quadrature_points == [7]
    report = check_galerkin_projection(scene, rtol=1e-10)
    assert report["truncated"] == []

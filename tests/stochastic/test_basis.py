import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ssph_core.errors import SceneError

DISTS = {
    "Normal": {"mu": 0.3, "sigma": 0.2},
    "LogNormal": {"mu": -1.0, "sigma": 0.4},
    "Uniform": {"lower": -2.0, "upper": 3.0},
    "Gamma": {"shape": 2.0},
    "Beta": {"alpha": 2.0, "beta": 3.0},
}


def germ(name, kind):
    params = DISTS[kind]
    return askey_germ(name, make_distribution(name, {"dist": kind, **params}), params)


def brute(germs, indices, func, n=24):
    """Brute-force tensor Gauss quadrature of func(phi_rows) over all germs."""
    rules = [g.gauss(n) for g in germs]
    nodes = np.array(list(itertools.product(*[r[0] for r in rules])))
    w = np.prod(np.array(list(itertools.product(*[r[1] for r in rules]))), axis=1)
    b = PolynomialBasis(germs, indices)
    return func(b.evaluate(nodes), nodes, w)


@pytest.mark.parametrize("kind", sorted(DISTS))
def test_families_are_orthonormal(kind):
    g = germ("a", kind)
    nodes, w = g.gauss(20)
    phi = g.evaluate(nodes, 6)
    assert np.allclose(phi.T @ (w[:, None] * phi), np.eye(7), atol=1e-8)


def test_germ_families_follow_the_askey_scheme():
    assert germ("a", "Normal").family == "Hermite"
    assert germ("a", "LogNormal").family.startswith("Hermite")
    assert germ("a", "Uniform").family == "Legendre"
    assert "Stieltjes" in germ("a", "Gamma").family
    # the lognormal germ maps the underlying normal to the variable itself
    g = germ("a", "LogNormal")
    assert g.to_value(np.array([0.0]))[0] == pytest.approx(math.exp(-1.0))


@given(p=st.integers(1, 4), q=st.integers(0, 5))
def test_total_degree_set_size(p, q):
    idx = multi_indices(p, q)
    assert len(idx) == math.comb(p + q, q)
    assert not idx[0].any() and idx.sum(axis=1).max(initial=0) <= q


def test_anisotropic_caps():
    idx = multi_indices(3, 4, caps=[4, 1, 1])
    assert idx[:, 1].max() == 1 and idx[:, 2].max() == 1 and idx[:, 0].max() == 4


index_sets = st.tuples(st.lists(st.sampled_from(sorted(DISTS)), min_size=1, max_size=3),
                       st.integers(0, 3), st.lists(st.integers(0, 3), min_size=3, max_size=3))


@settings(max_examples=25, deadline=None)
@given(case=index_sets)
def test_triple_tensor_matches_brute_force(case):
    kinds, q, caps = case
    germs = [germ(f"g{i}", k) for i, k in enumerate(kinds)]
    idx = multi_indices(len(germs), q, caps[: len(germs)])
    b = PolynomialBasis(germs, idx)
    i, j, k, v = b.triple_tensor()
    dense = np.zeros((b.size,) * 3)
    dense[i, j, k] = v
    ref = brute(germs, idx, lambda phi, nodes, w: np.einsum("q,qi,qj,qk->ijk", w, phi, phi, phi), n=10)
    assert np.allclose(dense, ref, atol=1e-8)
    assert np.allclose(b.mass_matrix(), np.eye(b.size), atol=1e-8)


@settings(max_examples=20, deadline=None)
@given(case=index_sets, m=st.integers(0, 2))
def test_linear_and_coefficient_couplings_match_brute_force(case, m):
    kinds, q, caps = case
    germs = [germ(f"g{i}", k) for i, k in enumerate(kinds)]
    m = m % len(germs)
    idx = multi_indices(len(germs), q, caps[: len(germs)])
    b = PolynomialBasis(germs, idx)
    lin = b.linear_coupling(m).toarray()
    ref = brute(germs, idx, lambda phi, nodes, w: np.einsum("q,q,qi,qj->ij", w, nodes[:, m], phi, phi))
    assert np.allclose(lin, ref, atol=1e-8)
    name = germs[m].name
    coef = b.coupling_matrix(lambda values: np.exp(0.3 * values[name]) + values[name] ** 2, [m])
    vals = germs[m].to_value
    ref = brute(germs, idx, lambda phi, nodes, w: np.einsum(
        "q,q,qi,qj->ij", w, np.exp(0.3 * vals(nodes[:, m])) + vals(nodes[:, m]) ** 2, phi, phi), n=40)
    assert np.allclose(coef, ref, rtol=1e-7, atol=1e-8)


def test_gaussian_coefficient_matrix_is_tridiagonal_with_gauss_node_eigenvalues():
    g = germ("c", "Normal")
    b = PolynomialBasis([g], multi_indices(1, 5))
    c = b.coupling_matrix(lambda v: v["c"], [0])
    assert np.allclose(np.triu(c, 2), 0) and np.allclose(np.tril(c, -2), 0)
    nodes, _ = g.gauss(6)
    assert np.allclose(np.sort(np.linalg.eigvalsh(c)), np.sort(g.to_value(nodes)))


def test_projection_mean_variance_and_evaluation_roundtrip():
    germs = [germ("a", "Normal"), germ("b", "Uniform")]
    b = PolynomialBasis(germs, multi_indices(2, 4))
    nodes, w = b.tensor_rule([0, 1])
    vals = b.germ_values([0, 1], nodes)
    f = (vals["a"] ** 2 * vals["b"] + 3.0)[None, :]          # a polynomial of degree 3
    coeffs = b.project(f, [0, 1], nodes, w)
    xi = np.array([[0.3, -0.2], [1.5, 0.7]])
    v = b.germ_values([0, 1], xi)
    assert np.allclose(b.evaluate(xi) @ coeffs[0], v["a"] ** 2 * v["b"] + 3.0)
    mean_ref = f[0] @ w
    assert b.mean(coeffs)[0] == pytest.approx(mean_ref)
    assert b.variance(coeffs)[0] == pytest.approx(((f[0] - mean_ref) ** 2) @ w)


def test_unknown_distribution_and_bad_parameters():
    with pytest.raises(SceneError, match="Normal"):
        make_distribution("stochastic.inputs.c", {"dist": "Normall"})
    with pytest.raises(SceneError, match="sigmaa"):
        make_distribution("stochastic.inputs.c", {"dist": "Normal", "sigmaa": 1})


@pytest.mark.parametrize("kind", sorted(DISTS))
def test_uniform_basis_is_the_same_law_on_a_bounded_legendre_germ(kind):
    """``stochastic.basis = "uniform"``: X = F⁻¹((ξ + 1)/2), ξ ~ U(−1, 1).  The mean and variance of the input
    by Gauss–Legendre quadrature in ξ are the distribution's; ``from_value`` inverts ``to_value``; the nodes
    map inside the input's quantiles (no node beyond the 0.5/n-quantile's reach of a Hermite rule)."""
    from ssph_core.stochastic.basis import uniform_germ
    params = DISTS[kind]
    dist = make_distribution("a", {"dist": kind, **params})
    g = uniform_germ("a", dist, params)
    assert g.family.startswith("Legendre")
    nodes, w = g.gauss(60)
    values = g.to_value(nodes)
    mean = float(w @ values)
    var = float(w @ (values - mean) ** 2)
    assert mean == pytest.approx(float(dist.mom(1)), rel=2e-3)
    assert var == pytest.approx(float(dist.mom(2)) - float(dist.mom(1)) ** 2, rel=2e-2)
    probe = np.linspace(-0.9, 0.9, 7)
    np.testing.assert_allclose(g.from_value(g.to_value(probe)), probe, atol=1e-9)
    assert np.all(np.abs(nodes) < 1.0)


def test_uniform_basis_keeps_a_uniform_input_linear():
    from ssph_core.stochastic.basis import uniform_germ
    params = DISTS["Uniform"]
    g = uniform_germ("a", make_distribution("a", {"dist": "Uniform", **params}), params)
    np.testing.assert_allclose(g.to_value(np.array([-1.0, 0.0, 1.0])), [-2.0, 0.5, 3.0])


def test_bounded_kl_germs_project_the_field_and_its_coupling():
    """A KL field on bounded germs (``stochastic.basis = "uniform"``): its initial coefficients are the 1-D
    projections of the standard normal's inverse CDF (mean exact, variance from below towards the field's), its
    coupling ``E[ξ_m Φ_i Φ_j]`` is that of the KL variable (brute force with 3000 Gauss–Legendre points), and Monte
    Carlo draws the same KL variables as with Hermite germs for one seed."""
    import scipy.special as sps
    import ssph_core
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.problem import Problem
    over = {"stochastic.fields.u0.modes": 2, "particles.n": [64], "time.t_end": 0.01, "time.snapshots": 2}
    askey = Problem(ssph_core.load_scene("burgers1d-random-field", over))
    bounded = Problem(ssph_core.load_scene("burgers1d-random-field", dict(over, **{"stochastic.basis": "uniform"})))
    assert [g.family for g in bounded.germs] == ["Legendre (through the Normal inverse CDF)"] * 2
    assert [g.affine for g in askey.germs] == [True, True] and [g.affine for g in bounded.germs] == [False, False]
    exact_var = askey.basis(1).variance(GalerkinAlgebra(askey, askey.basis(1)).initial("u"))
    for q, share in ((1, 3 / np.pi), (5, None)):
        alg = GalerkinAlgebra(bounded, bounded.basis(q))
        u0 = alg.initial("u")
        np.testing.assert_allclose(u0[:, 0], askey.operators.field_mean("u0"), rtol=0, atol=1e-15)
        ratio = bounded.basis(q).variance(u0) / exact_var
        if share is not None:                      # degree 1: corr(ξ, Φ⁻¹(U))² = 3/π of the variance
            np.testing.assert_allclose(ratio, share, rtol=2e-6)    # (1000 Gauss points: 8e-7)
        else:
            assert np.all((ratio > 0.99) & (ratio < 1.0))
    basis = bounded.basis(3)
    x, w = np.polynomial.legendre.leggauss(3000)
    v = sps.ndtri((x + 1) / 2)
    for d in range(2):
        table = bounded.germs[d].evaluate(x, 3)                   # E[v φ_a φ_b] in germ d; δ in the other
        one_d = table.T @ ((0.5 * w * v)[:, None] * table)
        other = [e for e in range(2) if e != d]
        same = np.all(basis.indices[:, None, other] == basis.indices[None, :, other], axis=2)
        brute = np.where(same, one_d[basis.indices[:, None, d], basis.indices[None, :, d]], 0.0)
        np.testing.assert_allclose(basis.kl_coupling(d).toarray(), brute, atol=2e-6)
    a = ssph_core.monte_carlo(ssph_core.load_scene("burgers1d-random-field", over), samples=6, seed=4)
    b = ssph_core.monte_carlo(ssph_core.load_scene("burgers1d-random-field", dict(over, **{"stochastic.basis":
                                                                                        "uniform"})), samples=6, seed=4)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12, atol=1e-15)

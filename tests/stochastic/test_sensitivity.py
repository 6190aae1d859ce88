"""Sobol indices from chaos coefficients: against chaospy's Sens_m / Sens_t, and their sum rules."""
import chaospy
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices, \
    standard_normal_germ
from ssph_core.stochastic.sensitivity import germ_groups, sobol_indices, spatial_summary, term_masks


def chaospy_expansion(basis, coeffs):
    """Σ_α c_α Φ_α as a chaospy polynomial, Φ_α a product of chaospy's own orthonormal 1-D families."""
    variables = chaospy.variable(basis.dim)
    families = [chaospy.expansion.stieltjes(int(basis.degree[d]), g.dist, normed=True)
                for d, g in enumerate(basis.germs)]
    poly = 0
    for c, alpha in zip(coeffs, basis.indices):
        term = 1
        for d, n in enumerate(alpha):
            term = term * families[d][int(n)](variables[d])
        poly = poly + c * term
    return poly


def test_indices_equal_chaospys_sens_m_and_sens_t():
    """On a small expansion (Hermite, Legendre, Hermite germs; total degree 3; random coefficients) the
    first-order and total indices equal chaospy's, computed from the polynomial by its own moments."""
    germs = [askey_germ("a", make_distribution("a", {"dist": "Normal", "mu": 1.0, "sigma": 0.3}),
                        {"mu": 1.0, "sigma": 0.3}),
             askey_germ("b", make_distribution("b", {"dist": "Uniform", "lower": 2.0, "upper": 5.0}),
                        {"lower": 2.0, "upper": 5.0}),
             standard_normal_germ("f[1]")]
    basis = PolynomialBasis(germs, multi_indices(3, 3))
    rng = np.random.default_rng(4)
    coeffs = rng.normal(size=basis.size) / (1 + basis.indices.sum(axis=1))
    poly = chaospy_expansion(basis, coeffs)
    joint = chaospy.J(*[g.dist for g in germs])
    groups = germ_groups([g.name for g in germs], fields=(), group_fields=False)
    first = sobol_indices(coeffs, basis.indices, groups, "first")
    total = sobol_indices(coeffs, basis.indices, groups, "total")
    np.testing.assert_allclose([first[n] for n in groups], chaospy.Sens_m(poly, joint), rtol=0, atol=1e-10)
    np.testing.assert_allclose([total[n] for n in groups], chaospy.Sens_t(poly, joint), rtol=0, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_sum_rules_and_ordering(p, q, seed):
    """S_G ≤ T_G, Σ S ≤ 1 ≤ Σ T, and with all germs in one group both are 1."""
    idx = multi_indices(p, q)
    c = np.random.default_rng(seed).normal(size=(7, idx.shape[0]))
    groups = germ_groups([f"g{d}" for d in range(p)])
    first, total = sobol_indices(c, idx, groups, "first"), sobol_indices(c, idx, groups, "total")
    s, t = sum(first.values()), sum(total.values())
    assert np.all(s <= 1 + 1e-12) and np.all(t >= 1 - 1e-12)
    for n in groups:
        assert np.all(first[n] <= total[n] + 1e-15)
    everything = {"all": tuple(range(p))}
    np.testing.assert_allclose(sobol_indices(c, idx, everything, "first")["all"], 1.0)
    np.testing.assert_allclose(sobol_indices(c, idx, everything, "total")["all"], 1.0)


def test_field_germs_are_grouped_by_field_or_kept_apart():
    names = ["c", "nu[1]", "nu[2]", "w[1]"]
    assert germ_groups(names, fields=["nu", "w"]) == {"c": (0,), "nu": (1, 2), "w": (3,)}
    assert germ_groups(names, fields=["nu", "w"], group_fields=False) == \
        {"c": (0,), "nu[1]": (1,), "nu[2]": (2,), "w[1]": (3,)}
    assert germ_groups(["x[1]"], fields=[]) == {"x[1]": (0,)}     # not a field: a germ of its own name


def test_a_group_owns_the_interactions_inside_it():
    """Grouping germs 1 and 2: the term (0, 1, 1) counts in the group's first-order index, not (1, 1, 0)."""
    idx = np.array([[0, 0, 0], [0, 1, 1], [1, 1, 0]])
    assert term_masks(idx, (1, 2), "first").tolist() == [False, True, False]
    assert term_masks(idx, (1, 2), "total").tolist() == [False, True, True]


def test_zero_variance_gives_nan_and_the_summary_weighs_by_variance():
    idx = multi_indices(2, 1)                                   # 1, ξ0, ξ1
    c = np.array([[[1.0, 0.0, 0.0]], [[0.0, 3.0, 0.0]], [[0.0, 0.0, 1.0]]])   # (N = 3, F = 1, P)
    groups = germ_groups(["a", "b"])
    s = sobol_indices(c, idx, groups)
    assert np.isnan(s["a"][0, 0]) and s["a"][1, 0] == 1.0 and s["b"][2, 0] == 1.0
    summary = spatial_summary(c, idx, groups)                   # variances 0, 9, 1
    assert summary["a"][0] == pytest.approx(0.9) and summary["b"][0] == pytest.approx(0.1)

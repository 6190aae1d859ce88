"""What a saved expansion answers: Sobol indices of real runs, the surrogate, samples, quantiles, densities."""
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import ssph_core
from ssph_core import Solution, SSPHError
from ssph_core.engine.problem import Problem
from ssph_core.methods.solvers import final_states


@pytest.fixture(scope="module")
def random_ic():
    scene = ssph_core.load_scene("advection-random-ic", {"particles.n": [64], "stochastic.order": 4,
                                                         "time.dt": 2e-3})
    return scene, ssph_core.solve(scene)


def test_one_input_owns_all_the_variance(small):
    sol = ssph_core.solve(small("advection-gaussian"))
    for kind in ("first", "total"):
        s = sol.sobol(kind)
        assert list(s) == ["c"] and s["c"].shape == sol.mean.shape
        assert np.all(np.isnan(s["c"][0]))                      # t = 0: u0 is deterministic
        np.testing.assert_allclose(s["c"][1:], 1.0, atol=1e-12)


def test_sobol_indices_agree_with_pick_freeze_monte_carlo(random_ic):
    """The chaos indices of advection-random-ic against Saltelli/Jansen estimates through the same engine."""
    scene, sol = random_ic
    pf = ssph_core.pick_freeze(scene, samples=600, seed=2)
    assert pf.runs == 600 * 5
    for kind in ("first", "total"):
        ours = sol.sobol_summary(kind)
        assert set(ours) == {"c", "alpha", "beta"}
        for name in ours:
            se = pf.summary_se[kind][name][0]
            assert 0 < se < 0.1
            assert abs(ours[name][-1, 0] - pf.summary[kind][name][0]) <= 3 * se, (kind, name)
    # a planted error (the indices of the wrong snapshot) is caught by the same comparison
    early = sol.sobol_summary("first")["c"][1, 0]
    assert abs(early - pf.summary["first"]["c"][0]) > 3 * pf.summary_se["first"]["c"][0]


def test_the_surrogate_reproduces_deterministic_runs(random_ic):
    """u(x, t_end; c, α, β) from the expansion against the same engine run at those input values."""
    scene, sol = random_ic
    c, alpha, beta = np.array([0.0, 0.1, 0.15]), np.array([0.2, 0.3, 0.25]), np.array([6.2, 6.3, 6.35])
    u = sol.surrogate({"c": c, "alpha": alpha, "beta": beta})
    assert u.shape == (3, 64, 1)
    problem = Problem(scene)
    xi = np.stack([(c - 0.06) / 0.1, (alpha - 0.25) / 0.1, (beta - 2 * np.pi) / 0.1], axis=1)
    direct, _ = final_states(problem, xi)
    # relative L2 per sample: the expansion's truncation (slowest at the wrap x = 0 ≡ 1, where u0 jumps)
    rel = np.linalg.norm(u - direct, axis=1).ravel() / np.linalg.norm(direct, axis=1).ravel()
    assert np.all(rel < 1e-2), rel
    assert not np.allclose(u[0], u[1], atol=1e-2)          # the inputs matter
    # and against the closed form of the per-sample solution (SPH's spatial error included)
    x = sol.x[:, 0]
    exact = alpha[:, None] * np.sin(beta[:, None] * ((x[None, :] + c[:, None] * 0.5) % 1.0))
    assert np.max(np.abs(u[..., 0] - exact)) < 0.02


def test_surrogate_refuses_what_it_cannot_evaluate(random_ic):
    _, sol = random_ic
    full = {"c": [0.1], "alpha": [0.2], "beta": [6.3]}
    with pytest.raises(SSPHError, match="no values for beta"):
        sol.surrogate({"c": [0.1], "alpha": [0.2]})
    with pytest.raises(SSPHError, match="'gamma' is not an input"):
        sol.surrogate(dict(full, gamma=[1.0]))
    with pytest.raises(SSPHError, match="different numbers of values"):
        sol.surrogate(dict(full, c=[0.1, 0.2]))
    with pytest.raises(SSPHError, match="finite"):
        sol.surrogate(dict(full, c=[np.nan]))
    with pytest.raises(SSPHError, match="t_index"):
        sol.surrogate(full, t_index=99)


def test_values_outside_the_support_are_refused(small):
    lognormal = ssph_core.solve(small("advection-lognormal", stochastic__order=2))
    assert lognormal.surrogate({"c": [1.0]}).shape == (1, 128, 1)
    with pytest.raises(SSPHError, match="outside the support"):
        lognormal.surrogate({"c": [-0.5]})
    uniform = ssph_core.solve(small("advection-gaussian", stochastic__order=2, **{
        "stochastic.inputs.c": {"dist": "Uniform", "lower": 0.0, "upper": 0.1}}))
    assert uniform.surrogate({"c": [0.0, 0.1]}).shape == (2, 128, 1)
    with pytest.raises(SSPHError, match="outside the support"):
        uniform.surrogate({"c": [0.2]})


def test_samples_quantiles_and_exceedance(random_ic):
    _, sol = random_ic
    draws = sol.sample(4000, seed=5)
    assert draws.shape == (4000, 64, 1)
    np.testing.assert_array_equal(draws, sol.sample(4000, seed=5))
    assert np.max(np.abs(draws.mean(axis=0) - sol.mean[-1])) < 5 * np.max(sol.std[-1]) / np.sqrt(4000)
    q = sol.quantiles([0.05, 0.5, 0.95], samples=4000, seed=5)
    assert q.shape == (3, 64, 1) and np.all(np.diff(q, axis=0) >= 0)
    np.testing.assert_allclose(q, np.quantile(draws, [0.05, 0.5, 0.95], axis=0))
    p = sol.prob_exceeds(0.1, samples=4000, seed=5)
    np.testing.assert_allclose(p, np.mean(draws > 0.1, axis=0))
    median_exceeded = sol.prob_exceeds(0.0, samples=4000, seed=5)
    assert np.all((median_exceeded >= 0) & (median_exceeded <= 1))
    with pytest.raises(SSPHError, match="probabilities"):
        sol.quantiles([1.5])


def test_a_raw_sample_too_large_for_memory_is_refused_before_it_is_drawn(random_ic, monkeypatch):
    from ssph_core import memory
    _, sol = random_ic
    monkeypatch.setattr(memory, "available_memory", lambda: 10 * 2**20)       # 10 MiB: 8 MiB may be used
    with pytest.raises(SSPHError, match=r"sampling the surrogate \(20000 realisations of 64 particles × 1 fields\) "
                                        r"needs about 0\.01 GiB.*lower the number of realisations"):
        sol.sample(20000)                                                    # 20000 · (64 + P) · 8 B ≈ 11 MB
    assert sol.sample(2000).shape == (2000, 64, 1)                           # ≈ 1.1 MB: fits
    assert sol.quantiles([0.5], samples=20000).shape == (1, 64, 1)           # in blocks: not refused


def test_quantiles_are_taken_in_particle_blocks(random_ic, monkeypatch):
    import ssph_core.output.chaos as chaos
    _, sol = random_ic
    whole = sol.quantiles([0.1, 0.9], samples=500, seed=1)
    monkeypatch.setattr(chaos, "BLOCK_BYTES", 8 * 500 * 5)             # five particles a block
    # equal to rounding: a block changes the shape of the matrix product Φ(ξ) · c, and BLAS rounds a
    # product's entries differently for different shapes (AVX-512 OpenBLAS did, by an ulp, in 2 of 128)
    np.testing.assert_allclose(sol.quantiles([0.1, 0.9], samples=500, seed=1), whole, rtol=1e-13, atol=1e-15)


def test_density_at_a_point(random_ic):
    _, sol = random_ic
    est = sol.pdf({"x": 0.25}, samples=3000)
    assert abs(est["x"][0] - 0.25) <= 1 / 64 and est["field"] == "u"
    integral = np.trapezoid(est["density"], est["values"])
    assert integral == pytest.approx(1.0, abs=0.02)
    with pytest.raises(SSPHError, match="coordinates"):
        sol.pdf({"y": 0.3})
    start = sol.pdf({"x": 0.25}, t_index=0, samples=500)          # u0 = α sin βx is random: a density
    assert start["t"] == 0.0


def test_monte_carlo_keeps_samples_and_answers_quantiles_but_not_sobol(small):
    scene = small("advection-gaussian", particles__n=[32])
    mc = ssph_core.monte_carlo(scene, samples=300, seed=3, batch=70, keep_samples=True)
    assert mc.samples.shape == (300, 32, 1)
    np.testing.assert_allclose(mc.samples.mean(axis=0), mc.mean[-1], rtol=0, atol=1e-13)
    np.testing.assert_allclose(mc.samples.std(axis=0, ddof=1), mc.std[-1], rtol=1e-10, atol=1e-14)
    q = mc.quantiles([0.5])
    np.testing.assert_array_equal(q[0], np.quantile(mc.samples, 0.5, axis=0))
    with ThreadPoolExecutor(2) as pool:                         # the worker path keeps the same samples
        other = ssph_core.monte_carlo(scene, samples=300, seed=3, batch=70, keep_samples=True, executor=pool)
    np.testing.assert_array_equal(other.samples, mc.samples)
    with pytest.raises(SSPHError, match="pick-freeze"):
        mc.sobol()
    with pytest.raises(SSPHError, match="kept its samples at t = 0.5"):
        mc.quantiles([0.5], t_index=0)
    plain = ssph_core.monte_carlo(scene, samples=50, seed=3)
    assert plain.samples is None
    with pytest.raises(SSPHError, match="--keep-samples"):
        plain.quantiles([0.5])


def test_collocation_gives_sobol_indices_by_projection(random_ic):
    scene, sol = random_ic
    col = ssph_core.collocation(scene, sparse=True)
    for kind in ("first", "total"):
        ours, theirs = sol.sobol_summary(kind), col.sobol_summary(kind)
        for name in ours:
            assert abs(ours[name][-1, 0] - theirs[name][-1, 0]) < 0.01


def test_random_field_germs_grouped_and_one_by_one(small):
    sol = ssph_core.solve(small("advection-random-field", stochastic__order=2))
    grouped, apart = sol.sobol("total"), sol.sobol("total", group_fields=False)
    assert list(grouped) == ["c", "u0"] and list(apart) == ["c"] + [f"u0[{k}]" for k in range(1, 6)]
    np.testing.assert_array_equal(grouped["c"], apart["c"])
    first_grouped = sol.sobol_summary("first")
    first_apart = sol.sobol_summary("first", group_fields=False)
    assert sum(v[-1, 0] for v in first_apart.values()) <= 1 + 1e-12
    # the field's first-order index holds its modes' own shares and their interactions with each other
    modes = sum(first_apart[f"u0[{k}]"][-1, 0] for k in range(1, 6))
    assert modes <= first_grouped["u0"][-1, 0] + 1e-12
    inputs = {"c": [0.06, 0.06]}
    u = sol.surrogate(dict(inputs, u0=np.zeros((2, 5))))
    np.testing.assert_allclose(u, sol.surrogate(dict(inputs, **{f"u0[{k}]": [0.0, 0.0] for k in range(1, 6)})))


def test_saved_runs_answer_the_same(tmp_path, random_ic, small):
    _, sol = random_ic
    loaded = Solution.load(sol.save(tmp_path / "run"))
    for kind in ("first", "total"):
        for name, v in sol.sobol(kind).items():
            np.testing.assert_array_equal(loaded.sobol(kind)[name], v)
    inputs = {"c": [0.1], "alpha": [0.3], "beta": [6.0]}
    np.testing.assert_array_equal(loaded.surrogate(inputs), sol.surrogate(inputs))
    mc = ssph_core.monte_carlo(small("advection-gaussian", particles__n=[32]), samples=20, keep_samples=True)
    back = Solution.load(mc.save(tmp_path / "mc"))
    np.testing.assert_array_equal(back.samples, mc.samples)
    assert back.meta["samples_t_index"] == len(mc.t) - 1


def test_germ_maps_invert_each_other():
    from ssph_core.stochastic.basis import askey_germ, make_distribution
    tables = [{"dist": "Normal", "mu": 1.0, "sigma": 0.2}, {"dist": "LogNormal", "mu": 0.06, "sigma": 0.1},
              {"dist": "LogNormal", "mu": -1.0, "sigma": 0.5, "shift": 0.5, "scale": 2.0},
              {"dist": "Uniform", "lower": -2.0, "upper": 3.0}, {"dist": "Beta", "alpha": 2.0, "beta": 3.0}]
    for table in tables:
        params = {k: v for k, v in table.items() if k != "dist"}
        germ = askey_germ("a", make_distribution("a", table), params)
        xi = np.asarray(germ.dist.inv(np.linspace(0.01, 0.99, 25))).ravel()
        np.testing.assert_allclose(germ.from_value(germ.to_value(xi)), xi, rtol=1e-12, atol=1e-12)


def test_unbounded_laws_are_not_cut_at_chaospys_numerical_bounds(random_ic):
    _, sol = random_ic
    far = {"c": [0.06 + 0.1 * 8.5], "alpha": [0.25], "beta": [6.28]}         # 8.5 σ: beyond chaospy's ±8.22
    assert np.all(np.isfinite(sol.surrogate(far)))
    with pytest.raises(SSPHError, match="1-D sequence"):
        sol.surrogate({"c": [[0.06, 0.07]], "alpha": [0.25, 0.25], "beta": [6.28, 6.28]})
    with pytest.raises(SSPHError, match="one finite number"):
        sol.prob_exceeds(np.array([0.1]))
    with pytest.raises(SSPHError, match="grid"):
        sol.pdf({"x": 0.25}, grid=0)


def test_pick_freeze_marches_every_matrix_with_one_step(small):
    scene = small("advection-random-ic", particles__n=[32], **{"time.dt": "auto"})
    pf = ssph_core.pick_freeze(scene, samples=50, seed=0)
    assert pf.meta["dt"] > 0 and all(np.all(np.isfinite(v)) for v in pf.summary["total"].values())

import numpy as np
import pytest

import ssph_core
from ssph_core.methods.reference import errors, mc_band


def closed_form(x, t, mu=0.06, sigma=0.1, k=2 * np.pi):
    a = k * sigma * t
    th = x + mu * t
    mean = np.exp(-a * a / 2) * np.sin(k * th)
    var = 0.5 * (1 - np.exp(-2 * a * a) * np.cos(2 * k * th)) - np.exp(-a * a) * np.sin(k * th) ** 2
    return mean, np.sqrt(var)


def test_gaussian_speed_matches_closed_form(small):
    scene = small("advection-gaussian", stochastic__order=4, particles__n=[256], time__dt=1e-3)
    sol = ssph_core.solve(scene)
    mean, std = closed_form(sol.x[:, 0], sol.t[-1])
    assert ssph_core.relative_l2(sol.mean[-1, :, 0], mean) < 2e-4
    assert ssph_core.relative_l2(sol.std[-1, :, 0], std) < 2e-3
    # the quadrature reference agrees with the closed form to round-off
    ref = ssph_core.exact(scene)
    assert ssph_core.relative_l2(ref.mean[-1, :, 0], mean) < 1e-12
    assert ssph_core.relative_l2(ref.std[-1, :, 0], std) < 1e-10
    assert sol.t[0] == 0 and sol.t[-1] == pytest.approx(0.5)


def test_error_falls_with_order(small):
    scene = small("advection-gaussian")
    ref = ssph_core.exact(scene)
    errs = [errors(ssph_core.solve(scene, order=q), ref)["std"] for q in (1, 2, 3)]
    assert errs[0] > errs[1] > errs[2]


def test_gradient_correction_matters(small):
    scene = small("advection-gaussian", particles__n=[256], time__dt=1e-3)
    ref = ssph_core.exact(scene)
    with_c = errors(ssph_core.solve(scene), ref)["mean"]
    without = errors(ssph_core.solve(scene.with_overrides({"particles.correction": False})), ref)["mean"]
    assert without > 20 * with_c


def test_lognormal_speed_against_gauss_hermite(small):
    scene = small("advection-lognormal", stochastic__order=3)
    sol = ssph_core.solve(scene)
    ref = ssph_core.exact(scene)
    e = errors(sol, ref)
    # c ≈ 1.07 carries u0 18× as far as the Gaussian scene's 0.06: at J = 128, dt = 2e-3 the spatial
    # error (2e-3) dominates from q = 2 on; order 1 misses the std
    assert e["mean"] < 5e-3 and e["std"] < 5e-3
    assert errors(ssph_core.solve(scene, order=1), ref)["std"] > 10 * e["std"]


def test_heavy_tailed_lognormal_speed_against_gauss_hermite(small):
    scene = small("advection-lognormal-heavy", stochastic__order=3)
    sol = ssph_core.solve(scene)
    ref = ssph_core.exact(scene)
    e = errors(sol, ref)
    assert e["mean"] < 1e-2 and e["std"] < 0.25     # order 3: the Hermite tail truncation dominates std
    assert errors(ssph_core.solve(scene, order=6), ref)["std"] < e["std"]


def test_random_initial_data_s_sph_mc_and_collocation_agree(small):
    scene = small("advection-random-ic", stochastic__order=3)
    ref = ssph_core.exact(scene)
    sol = ssph_core.solve(scene)
    col = ssph_core.collocation(scene)
    mc = ssph_core.monte_carlo(scene, samples=400, seed=1, batch=150)
    assert errors(sol, ref)["mean"] < 1e-3 and errors(sol, ref)["std"] < 2e-2
    assert errors(col, ref)["mean"] < 1e-3
    band = mc_band(mc, ref)
    e = errors(mc, ref)
    assert e["mean"] < 3 * band["mean"] and e["std"] < 3 * band["std"]


def test_monte_carlo_reproducible_and_independent_of_batch(small):
    scene = small("advection-gaussian", stochastic__order=1)
    a = ssph_core.monte_carlo(scene, samples=60, seed=5, batch=60)
    b = ssph_core.monte_carlo(scene, samples=60, seed=5, batch=25)
    assert np.allclose(a.mean, b.mean, atol=1e-13) and np.allclose(a.std, b.std, atol=1e-13)
    c = ssph_core.monte_carlo(scene, samples=60, seed=6)
    assert not np.allclose(a.mean, c.mean)


def test_random_field_initial_condition(small):
    scene = small("advection-random-field", stochastic__order=2, stochastic__fields__u0__length=0.05)
    sol = ssph_core.solve(scene)
    kl = sol.meta["problem"]["kl"]["u0"]
    assert kl["modes"] == 5 and 0 < kl["captured_energy"] < 1
    mc = ssph_core.monte_carlo(scene, samples=400, seed=0)
    band = mc_band(mc, sol)
    e = errors(sol, mc)
    assert e["mean"] < 3 * band["mean"] and e["std"] < 3 * band["std"]
    ref = ssph_core.exact(scene)            # Nyström-interpolated KL modes: exact for the truncated field
    e = errors(sol, ref)
    assert e["mean"] < 1e-3 and e["std"] < 5e-2      # order 2 in c: the speed truncation dominates std
    # at t = 0 the S-SPH std is the truncated field's std exactly
    p_std = np.sqrt(np.sum(np.asarray(sol.coeffs[0, :, 0, 1:]) ** 2, axis=1))
    assert np.allclose(sol.std[0, :, 0], p_std)


def test_solution_save_load_roundtrip(small, tmp_path):
    sol = ssph_core.solve(small("advection-gaussian", stochastic__order=1))
    sol.save(tmp_path / "out")
    back = ssph_core.Solution.load(tmp_path / "out")
    for key in ("x", "t", "mean", "std", "coeffs"):
        assert np.array_equal(getattr(sol, key), getattr(back, key))
    assert back.fields == ("u",) and back.timings == pytest.approx(sol.timings)
    assert back.meta["scene"]["name"] == "advection-gaussian"
    assert not list((tmp_path / "out").glob(".*tmp"))


def test_unstable_run_stops_with_error_not_nans(small, tmp_path):
    from ssph_core.cli.commands import main
    scene = "advection-lognormal-heavy"
    code = main(["run", scene, "--quiet", "--set", "time.integrator='heun'", "--set", "particles.n=[128]",
                 "--set", "time.dt=0.01", "--out", str(tmp_path / "o")])
    assert code == 1
    assert not (tmp_path / "o" / "solution.npz").exists()


def test_sparse_grid_collocation_agrees_with_tensor_grid(small):
    scene = small("advection-random-ic", stochastic__order=2, particles__n=[64], time__dt=4e-3)
    tensor = ssph_core.collocation(scene, level=3)
    sparse = ssph_core.collocation(scene, level=3, sparse=True)
    assert sparse.meta["sparse"] and sparse.meta["nodes"] != tensor.meta["nodes"]
    e = errors(sparse, tensor)
    assert e["mean"] < 1e-3 and e["std"] < 2e-2


@pytest.mark.parametrize("order", [2, 5, 9])
def test_single_term_right_hand_side_is_the_galerkin_product(small, order):
    """``u_t = c ∂x u`` with random c: the one-kernel path of build_rhs (P ≤ 8 fused, else the
    general path) gives ``(D U) E[c Φ Φ]`` (Eq. 23) with the scene's SPH gradient D."""
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.rhs import build_rhs, warm_up
    from ssph_core.engine.problem import Problem
    from ssph_core.contract.terms import Derivative
    problem = Problem(small("advection-gaussian", particles__n=[128]))
    algebra = GalerkinAlgebra(problem, problem.basis(order))
    warm_up(problem, algebra)
    rhs = build_rhs(problem, algebra)
    U = np.random.default_rng(order).standard_normal((1, 128, problem.basis(order).size))
    coupling = problem.basis(order).coupling_matrix(lambda v: v["c"], (0,))
    d = problem.operators.derivative_matrix(Derivative(("u",), 0))
    ref = (d @ U[0]) @ coupling
    got = rhs(0.0, U)
    assert got.shape == U.shape
    assert np.allclose(got[0], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_compare_cli_reports_matched_order_and_median_times(capsys):
    """``ssph compare --json``: errors against the exact solution, the matched order and its ratio;
    short S-SPH solves are repeated and their median is the reported time."""
    import json
    from ssph_core.cli.commands import main
    assert main(["compare", "advection-gaussian", "--samples", "40", "--json",
                 "--set", "particles.n=[64]", "--set", "stochastic.order=3", "--set", "time.t_end=0.1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == "exact" and out["samples"] == 40
    assert [o["order"] for o in out["orders"]] == [1, 2, 3]
    for o in out["orders"]:
        runs = o["solve_s_runs"]
        assert 1 <= len(runs) <= 5 and o["solve_s"] == pytest.approx(float(np.median(runs)))
        assert o["error_mean"] >= 0 and o["error_std"] >= 0
    mc = out["monte_carlo"]
    matched = out["matched"]
    assert matched is not None              # 40 samples are inaccurate: a low order already matches
    assert matched["error_mean"] <= mc["error_mean"] and matched["error_std"] <= mc["error_std"]
    assert matched["ratio_mc_over_ssph"] == pytest.approx(mc["solve_s"] / matched["solve_s"])
    assert out["ratio_mc_over_ssph"] == pytest.approx(mc["solve_s"] / out["ssph"]["solve_s"])


def test_the_lognormal_scene_meets_1e_3_at_the_paper_discretisation():
    """advection-lognormal reads LN(0.06, 0.1) as chaospy's LogNormal(mu=0.06, sigma=0.1), the
    underlying normal's parameters (c has mean 1.067, std 0.107); the lognormal path (Hermite germ of
    the underlying normal, dense E[c Φ_i Φ_l]) meets 1e-3 in mean and std at the paper's J = 512,
    dt = 1e-3, q = 5 with the scene's RK4."""
    scene = ssph_core.load_scene("advection-lognormal")
    c = scene.data["stochastic"]["inputs"]["c"]
    assert (c["dist"], c["mu"], c["sigma"]) == ("LogNormal", 0.06, 0.1)
    assert scene.data["stochastic"]["order"] == 5 and scene.data["time"]["dt"] == 1e-3
    assert scene.data["particles"]["n"] == [512] and scene.data["time"]["t_end"] == 0.5
    e = errors(ssph_core.solve(scene), ssph_core.exact(scene, last_only=True))
    assert e["mean"] <= 1e-3 and e["std"] <= 1e-3


def test_polynomials_in_the_heavy_tailed_lognormal_itself_stall():
    """Why the lognormal scenes keep the Hermite germ (DESIGN.md §2): the heavy-tailed lognormal of
    advection-lognormal-heavy (underlying σ = 1.153) is moment-indeterminate, and the L2 projection
    of the exact solution onto orthonormal polynomials in c itself stops improving (std error ≈ 0.22
    from q = 3 on), while the Hermite projection in the underlying normal keeps falling (5.6e-2 at
    q = 5, 2.4e-2 at q = 9)."""
    from scipy.special import roots_hermitenorm
    c = ssph_core.load_scene("advection-lognormal-heavy").data["stochastic"]["inputs"]["c"]
    mu, sigma = c["mu"], c["sigma"]
    assert (mu, sigma) == (-3.4779786904000076, 1.152881584240091)
    xi, w = roots_hermitenorm(300)
    w = w / w.sum()
    c = np.exp(mu + sigma * xi)
    x = np.linspace(0, 1, 256, endpoint=False)
    u = np.sin(2 * np.pi * (x[None, :] + 0.5 * c[:, None]))
    mean = w @ u
    std = np.sqrt(w @ u ** 2 - mean ** 2)

    def std_error(vander):
        q, _ = np.linalg.qr(np.sqrt(w)[:, None] * vander)       # orthonormal in the discrete measure
        coef = q.T @ (np.sqrt(w)[:, None] * u)
        return ssph_core.relative_l2(np.sqrt((coef[1:] ** 2).sum(axis=0)), std)
    own = [std_error(np.vander(c / c.mean(), q + 1, increasing=True)) for q in (3, 5, 7)]
    hermite = [std_error(np.polynomial.hermite_e.hermevander(xi, q)) for q in (3, 5, 9)]
    assert min(own) > 0.2 and max(own) - min(own) < 0.02
    assert hermite[0] > hermite[1] > hermite[2] and hermite[1] < 0.06

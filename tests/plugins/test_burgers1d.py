import numpy as np
import pytest

import ssph_core
from ssph_core.particles import sph
from ssph_core.engine.integrate import heun
from ssph_core.particles.kernels import BUILTIN_KERNELS
from ssph_plugins.burgers1d import hopf_lax

DET = {"stochastic.inputs": {}, "particles.n": [128], "time.dt": 2e-3}


def deterministic(amplitude, **over):
    o = dict(DET, **{"initial.u": f"{amplitude} * sin(2*pi*x)"})
    o.update({k.replace("__", "."): v for k, v in over.items()})
    return ssph_core.load_scene("burgers1d-random-ic", overrides=o)


def test_order_zero_is_deterministic_sph_burgers():
    scene = deterministic(0.3, time__t_end=0.2, parameters__nu_linear=1e-4, parameters__nu_quad=2e-3)
    sol = ssph_core.solve(scene)
    p = sph.lattice([128], [0.0], [1.0], [True], 1.2)
    k = BUILTIN_KERNELS["cubic_spline"]
    g = sph.gradient(p, k, correction=True)[0]
    lap = sph.laplacian_brookshaw(p, k)
    u = 0.3 * np.sin(2 * np.pi * p.x[:, 0])

    def rhs(t, u):   # written by hand: −u u_x + ν1 Δu + ½ ν2 (u² Δu + Δu³ − u Δu²)
        return -u * (g @ u) + 1e-4 * (lap @ u) + 0.5 * 2e-3 * (u * u * (lap @ u) + lap @ u ** 3 - u * (lap @ u ** 2))
    for n in range(100):
        u = heun(rhs, n * 2e-3, u, 2e-3)
    assert sol.coeffs.shape[-1] == 1
    assert np.allclose(sol.mean[-1, :, 0], u, atol=1e-13)


def test_hopf_lax_is_characteristics_before_the_shock_and_symmetric_after():
    x = np.linspace(0, 1, 200, endpoint=False)

    def u0(x):
        return np.broadcast_to(0.4 * np.sin(2 * np.pi * np.mod(x, 1.0)), (np.shape(x)[0], 1))
    t = 0.2                                   # shock at 1/(2π 0.4) ≈ 0.40
    u = hopf_lax(u0, x, t)[:, 0]
    assert np.allclose(u, 0.4 * np.sin(2 * np.pi * (x - u * t)), atol=1e-10)
    late = hopf_lax(u0, x, 0.6)[:, 0]          # after the shock: odd symmetry about x = 0.5, mass conserved
    assert abs(np.delete(late, 100).mean()) < 1e-3   # x = 0.5 is the shock itself
    assert np.allclose(late[1:100], -late[199:100:-1], atol=2e-2)
    assert late[99] > 0.2 and late[101] < -0.2   # the jump sits at x = 0.5


def test_stabilised_shock_stays_bounded_and_converges_to_the_entropy_solution():
    errs = []
    for n in (128, 256):
        scene = deterministic(0.6, particles__n=[n], time__dt=1e-3)
        sol = ssph_core.solve(scene)
        ref = ssph_core.exact(scene, last_only=True)
        u = sol.mean[-1, :, 0]
        assert np.all(np.isfinite(u)) and np.abs(u).max() <= 0.6 * 1.03
        errs.append(np.abs(u - ref.mean[-1, :, 0]).mean())
    assert errs[1] < 0.7 * errs[0]


def test_unstabilised_shock_is_stopped_with_the_packages_error():
    scene = deterministic(0.6, parameters__nu_linear=0.0, parameters__nu_quad=0.0, time__dt=1e-3,
                          particles__n=[256])
    with pytest.raises(ssph_core.StabilityError, match="step"):
        ssph_core.solve(scene)


def test_random_scene_before_shocks_matches_exact_and_stays_bounded_through_them():
    over = {"particles.n": [128], "time.dt": 2e-3, "stochastic.order": 2}
    early = ssph_core.load_scene("burgers1d-random-ic", {**over, "time.t_end": 0.2})
    e = ssph_core.errors(ssph_core.solve(early), ssph_core.exact(early, points=8, last_only=True))
    assert e["mean"] < 2e-2 and e["std"] < 4e-2
    late = ssph_core.load_scene("burgers1d-random-ic", over)
    sol = ssph_core.solve(late)
    band = sol.mean[-1] + 3 * sol.std[-1]
    assert np.all(np.isfinite(band)) and band.max() < 1.05 * 0.55


def test_monte_carlo_and_collocation_run_the_same_term_pointwise():
    scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [64], "time.dt": 4e-3, "time.t_end": 0.2,
                                                         "stochastic.order": 2})
    sol = ssph_core.solve(scene)
    col = ssph_core.collocation(scene, level=4)
    mc = ssph_core.monte_carlo(scene, samples=300, seed=0)
    assert ssph_core.errors(col, sol)["mean"] < 1e-3
    band = ssph_core.methods.reference.mc_band(mc, sol)
    e = ssph_core.errors(mc, sol)
    assert e["mean"] < 3 * band["mean"] and e["std"] < 3 * band["std"]


def test_random_field_scene_runs_and_builds_the_triple_tensor():
    scene = ssph_core.load_scene("burgers1d-random-field", {"particles.n": [128], "time.dt": 2e-3,
                                                            "stochastic.fields.u0.length": 0.05})
    sol = ssph_core.solve(scene)
    assert "triple_tensor" in sol.meta["problem"]["built"] and "kl:u0" in sol.meta["problem"]["built"]
    assert sol.meta["basis_size"] == 21 and np.all(np.isfinite(sol.std))


def test_compare_against_a_monte_carlo_reference_of_the_same_discretisation(capsys):
    """compare.reference = "monte-carlo": every error is measured against an independent, larger Monte
    Carlo run (its own band reported), the entropy-solution errors are listed beside."""
    import json
    from ssph_core.cli.commands import main
    from ssph_core.methods.compare import REFERENCE_SEED
    from ssph_core.methods.reference import errors
    overrides = ["--set", "particles.n=[64]", "--set", "stochastic.order=2", "--set", "time.t_end=0.3"]
    assert main(["compare", "burgers1d-random-ic", "--samples", "30", "--reference", "monte-carlo",
                 "--reference-samples", "90", "--json", *overrides]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"].startswith("monte-carlo (90 samples, seed %d)" % REFERENCE_SEED)
    assert 0 < out["reference_band"]["std"] < out["monte_carlo"]["band_std"]     # 3x the samples: a tighter band
    assert set(out["exact_errors"]) == {"monte_carlo", "collocation", "regression", "ssph_order_1", "ssph_order_2"}
    # the errors are against the reference run, recomputed here from the same seeds
    scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [64], "stochastic.order": 2,
                                                         "time.t_end": 0.3})
    ref = ssph_core.monte_carlo(scene, samples=90, seed=REFERENCE_SEED)
    mc = errors(ssph_core.monte_carlo(scene, samples=30, seed=0), ref)
    assert out["monte_carlo"]["error_std"] == pytest.approx(mc["std"], rel=1e-9)
    assert out["monte_carlo"]["error_mean"] == pytest.approx(mc["mean"], rel=1e-9)
    ok = [o["order"] for o in out["orders"] if o["error_mean"] <= mc["mean"] and o["error_std"] <= mc["std"]]
    assert (out["matched"] or {}).get("order") == (min(ok) if ok else None)


def test_compare_refuses_a_bad_reference_setting():
    from ssph_core.methods.compare import compare
    from ssph_core.errors import SceneError, SSPHError
    with pytest.raises(SceneError, match="compare.reference"):
        ssph_core.load_scene("burgers1d-random-ic", {"compare.reference": "entropy"})
    scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [32]})
    with pytest.raises(SSPHError, match="workers"):
        compare(scene, samples=4, workers=0)
    with pytest.raises(SSPHError, match="at least 2 samples"):
        compare(scene, samples=4, reference="monte-carlo", reference_samples=0)
    with pytest.raises(SSPHError, match="apply to a monte-carlo reference"):
        compare(scene, samples=4, reference_samples=100)           # the scene's reference is a quadrature
    with pytest.raises(SceneError, match="compare.reference_level = 1000"):
        compare(scene.with_overrides({"compare.reference_level": 1000}), samples=4)
    with pytest.raises(SSPHError, match="apply to a monte-carlo reference"):
        compare(scene, samples=4, reference="exact", reference_samples=100)


def test_compare_against_the_scenes_quadrature_reference(capsys):
    """burgers1d-random-ic's compare.reference = "quadrature": a tensor Gauss rule on the germs through the
    same solver; no band of its own; the errors are the rule's moments against each run's."""
    import json
    from ssph_core.cli.commands import main
    from ssph_core.methods.reference import errors
    overrides = ["--set", "particles.n=[64]", "--set", "stochastic.order=2", "--set", "time.t_end=0.3"]
    assert main(["compare", "burgers1d-random-ic", "--samples", "30", "--reference-level", "12", "--json",
                 *overrides]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == ("tensor Gauss–Legendre quadrature on bounded germs (level 12, 169 runs) of the same "
                                "discretisation")
    assert "reference_band" not in out and "ssph_order_2" in out["exact_errors"]
    scene = ssph_core.load_scene("burgers1d-random-ic", {"particles.n": [64], "stochastic.order": 2,
                                                         "time.t_end": 0.3})
    ref = ssph_core.collocation(scene, level=12, order=1)
    assert out["ssph"]["error_std"] == pytest.approx(errors(ssph_core.solve(scene), ref)["std"], rel=1e-9)
    # the rule is far closer to the discretisation's statistics than the 30 samples: S-SPH q = 2 beats them
    assert out["ssph"]["error_std"] < out["monte_carlo"]["error_std"]
    # matched against MC's expected errors: its own band alone (the rule has none)
    m = out["matched_expected"]
    assert m["mc_expected_std"] == pytest.approx(out["monte_carlo"]["band_std"], rel=0.05)
    ok = [o["order"] for o in out["orders"]
          if o["error_mean"] <= m["mc_expected_mean"] and o["error_std"] <= m["mc_expected_std"]]
    assert m["order"] == min(ok)


def test_the_quadrature_reference_ignores_the_judged_runs_basis_and_degree_caps():
    """Built on bounded germs without stochastic.max_degree whatever the scene's: Hermite nodes of a high level
    reach ±9σ, where the shock-forming samples blow up, and a cap would thin the rule."""
    from ssph_core.methods.compare import quadrature_reference
    base = {"particles.n": [64], "time.t_end": 0.5, "compare.reference_level": 40}
    a, label = quadrature_reference(ssph_core.load_scene("burgers1d-random-ic", base))
    b, _ = quadrature_reference(ssph_core.load_scene("burgers1d-random-ic", dict(
        base, **{"stochastic.basis": "askey", "stochastic.max_degree": {"alpha": 2}})))
    assert "level 40, 1681 runs" in label and b.meta["nodes"] == 1681
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.std, b.std)


def test_the_compare_table_does_not_change_a_checkpoint_fingerprint():
    from ssph_core.engine.checkpoint import fingerprint
    a = ssph_core.load_scene("burgers1d-random-ic")
    b = ssph_core.load_scene("burgers1d-random-ic", {"compare.reference_samples": 10})
    c = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.order": 4})
    assert fingerprint(a.data, 21) == fingerprint(b.data, 21) != fingerprint(c.data, 21)


def test_bounded_germs_keep_the_galerkin_system_through_the_shocks_finite():
    """Issue 20: at the paper's discretisation order 6 blows up with Hermite germs (the expansion grows without
    bound at the Gauss nodes 5σ out) and runs with ``stochastic.basis = "uniform"`` (the same inputs through
    their inverse CDF of Legendre germs), its statistics close to order 5's."""
    from ssph_core.errors import StabilityError
    with pytest.raises(StabilityError, match="unstable at step"):
        ssph_core.solve(ssph_core.load_scene("burgers1d-random-ic", {"stochastic.basis": "askey"}), order=6)
    bounded = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.basis": "uniform"})
    six, five = ssph_core.solve(bounded, order=6), ssph_core.solve(bounded, order=5)
    assert [g["family"] for g in six.meta["problem"]["germs"]] == ["Legendre (through the Normal inverse CDF)"] * 2
    assert np.isfinite(six.mean).all() and np.isfinite(six.std).all()
    assert ssph_core.relative_l2(six.mean[-1], five.mean[-1]) < 1e-2
    assert ssph_core.relative_l2(six.std[-1], five.std[-1]) < 5e-2


def test_compare_refuses_a_reference_level_without_a_quadrature_reference(capsys):
    from ssph_core.cli.commands import main
    assert main(["compare", "burgers1d-random-ic", "--samples", "4", "--reference", "monte-carlo",
                 "--reference-level", "4", "--set", "particles.n=[32]"]) == 2
    err = capsys.readouterr().err
    assert "--reference-level 4: applies to a quadrature reference" in err and "Traceback" not in err

"""2-D viscous Burgers with walls (paper §4.3) at small resolution: walls, positivity, resume, forcing."""
import numpy as np
import pytest

import ssph_core
from ssph_core.methods import reference
from ssph_core.cli.commands import main
from ssph_core.engine.operators import OperatorCache
from ssph_core.engine.problem import Problem


def small(name, **over):
    base = {"particles.n": [16, 16], "time.t_end": 0.05}
    base.update({k.replace("__", "."): v for k, v in over.items()})
    return ssph_core.load_scene(name, base)


def test_ghosts_mirror_the_lattice_through_the_walls():
    problem = Problem(small("burgers2d-fourier-ic"))
    g = problem.operators.ghosts()
    x = problem.particles.x
    # every ghost is the reflection of its mirror particle through the wall point
    np.testing.assert_allclose(g.x + x[g.mirror], 2 * g.wall, atol=1e-14)
    assert np.all((g.wall >= 0) & (g.wall <= 1)) and np.all(np.any((g.x < 0) | (g.x > 1), axis=1))
    # 3 layers for h = 1.6 dx, support 2h: 4 sides x 16 x 3 plus the corners that some particle sees
    assert 4 * 16 * 3 < g.n <= 4 * 16 * 3 + 4 * 9


def test_ghost_values_extend_bilinear_fields_exactly_edges_and_corners():
    """u_g = sign u_mirror + Σ coef ĝ(points): the odd extension, exact for a + bx + cy + dxy."""
    problem = Problem(small("burgers2d-manufactured", **{"particles.n": [8, 8]}))
    g = problem.operators.ghosts()
    f = lambda p: 0.3 + 1.7 * p[..., 0] - 0.9 * p[..., 1] + 2.3 * p[..., 0] * p[..., 1]
    ghost = g.sign * f(problem.particles.x[g.mirror]) + np.einsum("gs,sg->g", g.coef, f(g.points))
    np.testing.assert_allclose(ghost, f(g.x), atol=1e-12)
    corners = np.all((g.x < 0) | (g.x > 1), axis=1)
    assert corners.any() and np.all(g.sign[corners] == 1) and np.all(g.sign[~corners] == -1)


def test_corners_do_not_spoil_the_laplacian():
    """Brookshaw Laplacian of sin πx sin πy (zero on the walls) with ghosts: corners as good as edges."""
    problem = Problem(small("burgers2d-fourier-ic", **{"particles.n": [32, 32]}))
    from ssph_core.contract.terms import Laplacian
    lap = problem.operators.derivative_matrix(Laplacian(("u",)))
    x = problem.particles.x
    u = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])
    err = np.abs(lap @ u + 2 * np.pi ** 2 * u)
    near_corner = np.all(np.minimum(x, 1 - x) < 0.1, axis=1)
    assert err[near_corner].max() < 3 * err[~near_corner].max()


def test_walls_hold_zero_and_the_flow_decays():
    sol = ssph_core.solve(small("burgers2d-fourier-ic"))
    problem = Problem(small("burgers2d-fourier-ic"))
    g = problem.operators.ghosts()
    kernel, h = problem.kernel, problem.particles.h
    # the SPH interpolant at wall points (real + ghost particles, ghost values 2g - u_mirror = -u_mirror)
    walls = np.array([[0.0, 0.37], [1.0, 0.61], [0.53, 0.0], [0.29, 1.0]])
    pts = np.concatenate([problem.particles.x, g.x])
    w = kernel.W(np.linalg.norm(walls[:, None, :] - pts[None], axis=-1), h, 2) * problem.particles.volume[0]
    for k in (1, -1):
        c = sol.coeffs[k][:, 0, :]                    # every PC coefficient of u, (N, P)
        at_wall = w @ np.concatenate([c, g.sign[:, None] * c[g.mirror]])
        assert np.abs(at_wall).max() < 1e-12 * np.abs(c).max()
    assert np.abs(sol.std[-1]).max() < np.abs(sol.std[0]).max()     # viscous decay, bounded
    # the first particle row, half a spacing from the wall, is small next to the interior
    n = 16
    s0, s1 = sol.std[0][:, 0].reshape(n, n), sol.std[-1][:, 0].reshape(n, n)
    assert np.abs(s0[0]).max() > 0.5 * np.abs(s0[n // 2]).max()      # the initial field ignores the walls
    assert np.abs(s1[0]).max() < 0.55 * np.abs(s1[n // 2]).max()     # the walls pull it towards zero


def test_manufactured_solution_with_wall_data_and_forcing_converges_at_second_order():
    errs = {}
    for n in (16, 32):
        scene = ssph_core.load_scene("burgers2d-manufactured", {"particles.n": [n, n], "time.t_end": 0.1})
        sol = ssph_core.solve(scene)
        errs[n] = reference.errors(sol, reference.exact(scene))
    for stat in ("mean", "std"):
        order = np.log2(errs[16][stat] / errs[32][stat])
        assert errs[32][stat] < 6e-3 and order > 1.6, (stat, errs)


def test_wrong_wall_data_is_seen():
    """Dropping the boundary data (u = 0 instead of the manufactured values) breaks the agreement."""
    scene = ssph_core.load_scene("burgers2d-manufactured", {"particles.n": [16, 16], "time.t_end": 0.1})
    good = reference.errors(ssph_core.solve(scene), reference.exact(scene))
    data = dict(scene.data)
    data["boundary"] = {}
    bad_scene = ssph_core.scene.loading.validate(data, scene.source)
    bad = reference.errors(ssph_core.solve(bad_scene), reference.exact(bad_scene))
    assert bad["mean"] > 10 * good["mean"]


def test_galerkin_and_samples_agree_on_the_manufactured_scene():
    """Collocation (pointwise, same walls/forcing code path) reproduces S-SPH's statistics."""
    scene = ssph_core.load_scene("burgers2d-manufactured", {"particles.n": [12, 12], "time.t_end": 0.05})
    sol = ssph_core.solve(scene)
    col = ssph_core.collocation(scene, level=4)
    assert reference.relative_l2(sol.mean[-1], col.mean[-1]) < 1e-9
    assert reference.relative_l2(sol.std[-1], col.std[-1]) < 1e-6


def test_positivity_check_refuses_an_indefinite_viscosity():
    scene = small("burgers2d-random-viscosity", **{"stochastic.fields.nu.variance": 1e-3})   # sigma = 0.032
    with pytest.raises(ssph_core.SceneError) as info:
        ssph_core.solve(scene)
    msg = str(info.value)
    assert "parameters.nu" in msg and "positive" in msg and "eigenvalue" in msg and "particle" in msg
    # the paper-like field passes and its smallest eigenvalue is the bound nu - 2.33 sigma
    sol = ssph_core.solve(small("burgers2d-random-viscosity"))
    assert "positivity:nu" in sol.meta["problem"]["built"]
    with pytest.raises(ssph_core.SceneError):
        ssph_core.monte_carlo(small("burgers2d-random-viscosity", **{"stochastic.fields.nu.variance": 1e-2}),
                              samples=200)


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    scene = small("burgers2d-fourier-ic", **{"time.t_end": 0.03})
    whole = ssph_core.solve(scene)
    # a run that checkpoints every 7 steps, interrupted after step 17 (the checkpoint at 14 stays)
    from ssph_core.engine import integrate
    original = integrate._march

    def interrupted(*args, **kw):
        checkpoint = args[12]

        def stop_after_17(n, u, out):
            checkpoint(n, u, out)
            if n == 17:
                raise KeyboardInterrupt
        return original(*args[:12], stop_after_17, *args[13:], **kw)

    integrate._march = interrupted
    try:
        with pytest.raises(ssph_core.Interrupted):
            ssph_core.solve(scene, checkpoint_dir=tmp_path, checkpoint_steps=7)
    finally:
        integrate._march = original
    with np.load(tmp_path / "checkpoint.npz") as data:
        assert int(data["step"]) == 17            # written on interruption, not only every 7 steps
    resumed = ssph_core.solve(scene, checkpoint_dir=tmp_path, checkpoint_steps=7, resume=True)
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)
    np.testing.assert_array_equal(resumed.t, whole.t)
    # a checkpoint of another scene is refused
    other = scene.with_overrides({"parameters.nu": 0.06})
    with pytest.raises(ssph_core.SSPHError, match="different scene"):
        ssph_core.solve(other, checkpoint_dir=tmp_path, resume=True)


def test_cli_run_resume_and_peak_memory(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "burgers2d-fourier-ic", "--set", "particles.n=[16,16]", "--set", "time.t_end=0.02",
            "--out", str(out), "--quiet"]
    assert main(args + ["--plot"]) == 0
    text = capsys.readouterr().out
    assert "peak memory" in text and not (out / "checkpoint.npz").exists()
    pngs = sorted((out / "plots").glob("*.png"))
    assert {p.name.split("_t")[0] for p in pngs} == {"u", "v"}             # contour plots of both components
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000 for p in pngs)
    assert main(args + ["--resume"]) == 0        # no checkpoint: starts afresh
    assert main(["run", "burgers2d-fourier-ic", "--resume"]) == 2
    assert "--out" in capsys.readouterr().err


def test_full_fourier_model_is_for_monte_carlo():
    scene = small("burgers2d-fourier-ic-full", **{"time.t_end": 0.01})
    mc = ssph_core.monte_carlo(scene, samples=20, batch=20)
    assert np.all(np.isfinite(mc.mean)) and mc.meta["problem"]["kl"]["w"]["modes"] == 81
    # every sample starts at max |u0| = 2 (Eq. 43)
    from ssph_core.engine.algebra import SampleAlgebra
    problem = Problem(scene)
    xi = np.random.default_rng(0).standard_normal((7, len(problem.germs)))
    u0 = SampleAlgebra(problem, xi).initial("u")
    np.testing.assert_allclose(np.abs(u0).max(axis=0), 2.0, rtol=1e-12)
    with pytest.raises(ssph_core.SSPHError):
        ssph_core.solve(scene)          # 81 inputs at q = 3: the memory guard refuses, with the reason


def test_extreme_runner_reports_a_refused_viscosity_instead_of_running():
    from ssph_core import ExtremeCase as Case
    from ssph_core.cli.extreme import run_case
    r = run_case(Case("indefinite viscosity", "burgers2d-random-viscosity",
                      {"stochastic.fields.nu.variance": 1e-3, "particles.n": [16, 16]}, "test",
                      exact_applies=False))
    assert r["outcome"].startswith("refused before running") and "positive" in r["outcome"]
    assert r["dt_predicted"] is None and "solve_s" not in r


@pytest.mark.slow
@pytest.mark.parametrize("name", ["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
def test_ssph_agrees_with_monte_carlo_at_32(name):
    """32², q = 3, T = 0.5: S-SPH's mean and std against 600 Monte Carlo samples of the same model."""
    scene = ssph_core.load_scene(name, {"particles.n": [32, 32]})
    sol = ssph_core.solve(scene)
    mc = ssph_core.monte_carlo(scene, samples=600, batch=200, seed=3)
    e, band = reference.errors(sol, mc), reference.mc_band(mc)
    assert np.all(np.isfinite(sol.mean)) and np.all(np.isfinite(sol.std))
    for stat in ("mean", "std"):
        assert e[stat] <= max(3 * band[stat], 2e-2), (stat, e, band)


@pytest.mark.parametrize("name,over", [
    ("burgers2d-manufactured", {"particles.n": [12, 12], "time.t_end": 0.02}),            # walls with data
    ("burgers1d-random-ic", {"particles.n": [64], "time.t_end": 0.02, "stochastic.order": 2}),  # laplacian(u*u*u)
])
def test_gradient_twice_in_two_steps_equals_the_product_matrix(name, over, monkeypatch):
    scene = ssph_core.load_scene(name, dict(over, **{"particles.laplacian": "gradient_twice"}))
    two_step = ssph_core.solve(scene)
    monkeypatch.setattr(OperatorCache, "laplacian_parts", lambda self, factor, scale=1.0: None)
    matrix = ssph_core.solve(scene)
    np.testing.assert_allclose(two_step.coeffs, matrix.coeffs, rtol=0, atol=1e-13 * np.abs(matrix.coeffs).max())

"""Strang splitting of the diffusion terms (``time.splitting = "diffusion"``)."""
import numpy as np
import pytest

import ssph_core
from ssph_core.engine.rhs import build_rhs
from ssph_core.engine.algebra import GalerkinAlgebra
from ssph_core.engine.integrate import heun, strang_split
from ssph_core.engine.problem import Problem

STIFF = {"stochastic.order": 1, "parameters.nu_linear": 1.0, "particles.n": [64], "time.t_end": 0.02}


def test_the_two_parts_add_up_to_the_whole_right_hand_side():
    """Diffusion terms + the rest (forcing and wall data included) = all terms, to rounding."""
    scene = ssph_core.load_scene("burgers2d-manufactured", {"particles.n": [12, 12]})
    problem = Problem(scene)
    algebra = GalerkinAlgebra(problem, problem.basis())
    u = np.stack([algebra.initial(f) for f in problem.fields])
    u = u + 0.1 * np.random.default_rng(0).normal(size=u.shape)
    whole = build_rhs(problem, algebra)(0.05, u)
    parts = build_rhs(problem, algebra, "rest")(0.05, u) + build_rhs(problem, algebra, "diffusion")(0.05, u)
    np.testing.assert_allclose(parts, whole, rtol=1e-12, atol=1e-12 * np.abs(whole).max())
    assert np.abs(build_rhs(problem, algebra, "diffusion")(0.05, u)).max() > 0
    with pytest.raises(ValueError, match="allowed"):
        build_rhs(problem, algebra, "viscous")


def test_strang_step_is_second_order_on_a_linear_system():
    """D(h/2) A(h) D(h/2) with non-commuting linear parts: the error against expm falls 4× per halving."""
    from scipy.linalg import expm
    a = np.array([[0.0, 1.0], [-1.0, 0.0]])
    d = np.array([[-3.0, 0.5], [0.0, -1.0]])
    u0 = np.array([[1.0, 0.2]])
    exact = expm(a + d) @ u0[0]
    errors = []
    for n in (20, 40, 80):
        step = strang_split(heun, lambda t, u: u @ a.T, lambda t, u: u @ d.T, 2)
        u = u0
        for i in range(n):
            u = step(None, i / n, u, 1.0 / n)
        errors.append(np.abs(u[0] - exact).max())
    assert errors[0] / errors[1] == pytest.approx(4, rel=0.15) and errors[1] / errors[2] == pytest.approx(4, rel=0.15)


def test_split_diffusion_keeps_a_stiff_case_stable_and_close_to_substepping():
    scene = ssph_core.load_scene("burgers1d-random-ic", STIFF)
    whole = ssph_core.solve(scene)                                      # substeps of the whole right-hand side
    split = ssph_core.solve(scene.with_overrides({"time.splitting": "diffusion"}))
    stepping = split.meta["time_stepping"]
    assert stepping["splitting"] == "strang" and stepping["diffusion_substeps"] > 1
    assert stepping["substeps"] == 1 and "Strang splitting" in stepping["reason"]
    assert whole.meta["time_stepping"]["substeps"] > 1
    assert np.all(np.isfinite(split.mean)) and np.all(np.isfinite(split.std))
    scale = np.abs(whole.mean[-1]).max()
    assert np.abs(split.mean[-1] - whole.mean[-1]).max() <= 2e-3 * scale
    assert np.abs(split.std[-1] - whole.std[-1]).max() <= 2e-3 * max(np.abs(whole.std[-1]).max(), 1e-12)


def test_split_diffusion_with_walls_and_forcing_matches_the_exact_solution():
    scene = ssph_core.load_scene("burgers2d-manufactured", {"particles.n": [16, 16], "time.splitting": "diffusion"})
    sol = ssph_core.solve(scene)
    ref = ssph_core.solve(scene.with_overrides({"time.splitting": "none"}))
    apart = ssph_core.errors(sol, ref)
    assert apart["mean"] < 1e-3 and apart["std"] < 1e-3      # the splitting error is far below the spatial one (1e-2)
    assert sol.meta["time_stepping"]["splitting"] == "strang"


def test_monte_carlo_splits_the_same_way():
    scene = ssph_core.load_scene("burgers1d-random-ic", dict(STIFF, **{"time.splitting": "diffusion"}))
    mc = ssph_core.monte_carlo(scene, samples=8, seed=1, batch=4)
    ssph = ssph_core.solve(scene)
    assert mc.meta["time_stepping"]["diffusion_substeps"] == ssph.meta["time_stepping"]["diffusion_substeps"]
    assert np.all(np.isfinite(mc.mean))


def test_bad_splitting_value_is_refused_with_the_key():
    with pytest.raises(ssph_core.SceneError, match="time.splitting.*allowed: none, diffusion"):
        ssph_core.load_scene("burgers1d-random-ic", {"time.splitting": "strang"})

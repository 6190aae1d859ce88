"""Domains of domain.shapes end to end: the curved-wall verification scenes, the obstacle scene, plots, errors."""
import numpy as np
import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.engine.problem import Problem
from ssph_core.errors import SceneError
from ssph_core.methods.reference import errors, exact_like, mc_band
from ssph_core.particles.interpolate import least_squares_at


def _run(name, **over):
    scene = ssph_core.load_scene(name, {k.replace("__", "."): v for k, v in over.items()})
    sol = ssph_core.solve(scene)
    return sol, errors(sol, exact_like(sol, scene, points=6))


def test_diffusion_in_the_annulus_converges_at_second_order_with_curved_walls():
    coarse, e1 = _run("diffusion-annulus", particles__n=[24, 24], time__t_end=0.5)
    fine, e2 = _run("diffusion-annulus", particles__n=[48, 48], time__t_end=0.5)
    assert "ghosts:shapes" in fine.meta["problem"]["built"]
    r = np.linalg.norm(fine.x, axis=1)
    assert np.all((r > 0.3) & (r < 0.9))
    for stat in ("mean", "std"):
        assert e2[stat] < 1e-2
        assert np.log2(e1[stat] / e2[stat]) >= 1.5, (stat, e1, e2)


def test_the_3d_ball_runs_and_converges():
    _, e1 = _run("diffusion-ball", particles__n=[10, 10, 10])
    sol, e2 = _run("diffusion-ball")
    assert sol.x.shape[1] == 3 and np.all(np.linalg.norm(sol.x, axis=1) < 0.9)
    assert e2["mean"] < 0.06 and e2["std"] < 0.03
    assert e2["mean"] < 0.75 * e1["mean"] and e2["std"] < 0.75 * e1["std"]      # (10/14)² ≈ 0.51 at order 2


def test_the_obstacle_scene_agrees_with_monte_carlo_and_holds_its_walls():
    # at 60 × 30 the sharpest samples (ν = 0.02, A = 1.2) under-resolve the shock in front of the obstacle and
    # blow up; from ν = 0.03 every sample is stable there (the scene's 80 × 40 resolves ν = 0.02)
    scene = ssph_core.load_scene("burgers2d-obstacle", {"particles.n": [60, 30], "time.t_end": 0.3,
                                                        "stochastic.inputs.nu.lower": 0.03})
    sol = ssph_core.solve(scene)
    mc = ssph_core.monte_carlo(scene, samples=400, seed=3)
    e, band = errors(sol, mc), mc_band(mc)
    assert e["mean"] < 3 * band["mean"] and e["std"] < 3 * band["std"] + 0.02, (e, band)
    problem = Problem(scene)
    g = problem.operators.ghosts()
    on_disc = np.isclose(np.linalg.norm(g.wall - [0.5, 0.5], axis=1), 0.15)
    assert on_disc.any()
    # no slip: the mean velocity on the obstacle, reconstructed from the real particles alone, is small next to
    # the inflow's (about 1 at the centre line)
    theta = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    wall = np.stack([0.5 + 0.15 * np.cos(theta), 0.5 + 0.15 * np.sin(theta)], axis=1)
    trace = least_squares_at(sol.x, sol.mean[-1], wall, 3.5 / 30, degree=2)
    assert np.abs(trace).max() < 0.2


def test_a_kernel_that_reaches_past_a_curved_walls_centre_is_refused():
    scene = ssph_core.load_scene("burgers2d-obstacle", {"particles.n": [40, 20]})
    with pytest.raises(SceneError, match="reaches past the centre of curvature of the sphere of radius 0.15"):
        ssph_core.solve(scene)


def test_moving_particles_in_shaped_domains_are_refused():
    with pytest.raises(SceneError, match="domain.shapes are not supported yet"):
        Problem(ssph_core.load_scene("burgers2d-obstacle", {"particles.motion": "mean"}))


def test_a_bad_shape_in_a_scene_file_is_a_scene_error(tmp_path):
    text = (ssph_core.load_scene("diffusion-annulus").source)
    bad = tmp_path / "bad.toml"
    bad.write_text(open(text).read().replace('radius = 0.3', 'radius = "small"'))
    with pytest.raises(SceneError, match=r"domain.shapes\[1\].radius = 'small'"):
        ssph_core.load_scene(bad)
    assert main(["run", str(bad), "--quiet", "--out", str(tmp_path / "o")]) != 0


def test_plots_of_a_shaped_domain_leave_out_the_hole(tmp_path):
    pytest.importorskip("matplotlib")
    from ssph_core.output.plotting import domain_of
    out = tmp_path / "run"
    assert main(["run", "burgers2d-obstacle", "--quiet", "--set", "particles.n=[60,30]", "--set",
                 "time.t_end=0.05", "--out", str(out), "--plot"]) == 0
    assert sorted(p.name for p in (out / "plots").glob("u_*.png"))
    sol = ssph_core.Solution.load(out)
    geo = domain_of(sol)
    from matplotlib.tri import Triangulation
    tri = Triangulation(sol.x[:, 0], sol.x[:, 1])
    outside = ~geo.contains(sol.x[tri.triangles].mean(axis=1))
    assert outside.any()                       # the triangulation spans the obstacle: those triangles are masked

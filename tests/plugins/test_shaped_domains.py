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


@pytest.mark.slow      # an S-SPH run and a Monte Carlo run of the obstacle scene: ~18 s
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
    with pytest.raises(SceneError, match="domain.shapes or particles.file are not supported yet"):
        Problem(ssph_core.load_scene("burgers2d-obstacle", {"particles.motion": "mean"}))


def test_a_bad_shape_in_a_scene_file_is_a_scene_error(tmp_path):
    text = (ssph_core.load_scene("diffusion-annulus").source)
    bad = tmp_path / "bad.toml"
    bad.write_text(open(text).read().replace('radius = 0.3', 'radius = "small"'))
    with pytest.raises(SceneError, match=r"domain.shapes\[1\].radius = 'small'"):
        ssph_core.load_scene(bad)
    assert main(["run", str(bad), "--quiet", "--out", str(tmp_path / "o")]) != 0


def test_plots_of_a_shaped_domain_leave_out_the_hole(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from matplotlib.tri import Triangulation
    masks = []
    original = Triangulation.set_mask
    def record(self, mask):
        if mask is not None:              # matplotlib clears the mask itself on construction
            masks.append(np.asarray(mask))
        return original(self, mask)
    monkeypatch.setattr(Triangulation, "set_mask", record)
    out = tmp_path / "run"
    assert main(["run", "burgers2d-obstacle", "--quiet", "--set", "particles.n=[60,30]", "--set",
                 "time.t_end=0.05", "--out", str(out), "--plot"]) == 0
    assert sorted(p.name for p in (out / "plots").glob("u_*.png"))
    # every contour panel masked the triangles across the obstacle, and only a few of them
    assert masks and all(0 < m.sum() < 0.05 * m.size for m in masks)


def _annulus_cloud(n, walls=2000):
    """The annulus scene's particles and its two circles as wall points with outward normals."""
    problem = Problem(ssph_core.load_scene("diffusion-annulus", {"particles.n": [n, n]}))
    theta = np.linspace(0, 2 * np.pi, walls, endpoint=False)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    wall_x = np.concatenate([0.9 * ring, 0.3 * ring])
    wall_n = np.concatenate([ring, -ring])                 # out of the domain: away from the centre, and into the hole
    return problem.particles, wall_x, wall_n


def test_particles_and_walls_from_a_file_match_the_shapes(tmp_path):
    p, wall_x, wall_n = _annulus_cloud(48)
    np.savez(tmp_path / "annulus.npz", x=p.x, volume=p.volume, wall_x=wall_x, wall_normal=wall_n)
    text = open(ssph_core.load_scene("diffusion-annulus").source).read()
    start, end = text.index("[[domain.shapes]]"), text.index("[particles]")
    scene_file = tmp_path / "cloud.toml"
    scene_file.write_text(text[:start] + text[end:].replace("[particles]", '[particles]\nfile = "annulus.npz"', 1))
    over = {"particles.n": [48, 48], "time.t_end": 0.5}
    from_file = ssph_core.load_scene(scene_file, over)
    assert from_file.data["particles"]["file"] == str(tmp_path / "annulus.npz")
    sol = ssph_core.solve(from_file)
    ref_scene = ssph_core.load_scene("diffusion-annulus", over)
    shapes = ssph_core.solve(ref_scene)
    np.testing.assert_array_equal(sol.x, shapes.x)
    e_file, e_shapes = errors(sol, exact_like(sol, from_file, points=6)), errors(shapes, exact_like(shapes, ref_scene,
                                                                                                 points=6))
    # tangent planes at the nearest of 2,000 wall points per circle instead of the circles themselves: the
    # same particles get ghosts, a little off the circles' mirrors (and without their volume correction)
    g_file, g_shapes = Problem(from_file).operators.ghosts(), Problem(ref_scene).operators.ghosts()
    assert sorted(g_file.mirror.tolist()) == sorted(g_shapes.mirror.tolist())
    for stat in ("mean", "std"):
        assert e_file[stat] < 1.2 * e_shapes[stat], (e_file, e_shapes)


def test_a_meshio_point_cloud_is_read_with_its_wall_normals(tmp_path):
    meshio = pytest.importorskip("meshio")
    from ssph_core.geometry.cloud import read_cloud
    p, wall_x, wall_n = _annulus_cloud(24, walls=100)
    pts = np.concatenate([p.x, wall_x])
    pts3 = np.column_stack([pts, np.zeros(len(pts))])
    normal = np.concatenate([np.zeros_like(p.x), wall_n])
    volume = np.concatenate([p.volume, np.zeros(len(wall_x))])
    mesh = meshio.Mesh(pts3, [("vertex", np.arange(len(pts))[:, None])],
                       point_data={"volume": volume, "normal": np.column_stack([normal, np.zeros(len(pts))])})
    mesh.write(tmp_path / "cloud.vtu")
    cloud = read_cloud(tmp_path / "cloud.vtu", 2)
    np.testing.assert_allclose(cloud.x, p.x)
    np.testing.assert_allclose(cloud.volume, p.volume)
    np.testing.assert_allclose(cloud.wall_x, wall_x)
    np.testing.assert_allclose(cloud.wall_normal, wall_n)


@pytest.mark.parametrize("arrays, match", [
    ({"x": np.zeros((5, 2))}, "the array 'volume' is missing"),
    ({"x": np.zeros((5, 3)), "volume": np.ones(5)}, r"positions of shape \(5, 3\), expected"),
    ({"x": np.zeros((5, 2)), "volume": -np.ones(5)}, "volumes must be 5 finite numbers > 0"),
    ({"x": np.zeros((5, 2)), "volume": np.ones(5), "wall_x": np.zeros((3, 2)), "wall_normal": np.zeros((3, 2))},
     "non-zero outward normal"),
])
def test_a_bad_point_cloud_file_is_a_scene_error(tmp_path, arrays, match):
    from ssph_core.geometry.cloud import read_cloud
    np.savez(tmp_path / "c.npz", **arrays)
    with pytest.raises(SceneError, match=match):
        read_cloud(tmp_path / "c.npz", 2)
    with pytest.raises(SceneError, match="no such file"):
        ssph_core.load_scene("diffusion-annulus", {"particles.file": str(tmp_path / "missing.npz")})


def test_ssph_particles_draws_particles_ghosts_and_boundary(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    png = tmp_path / "p.png"
    assert main(["particles", "diffusion-annulus", "--set", "particles.n=[24,24]", "--out", str(png)]) == 0
    assert png.stat().st_size > 1000
    out = capsys.readouterr().out
    problem = Problem(ssph_core.load_scene("diffusion-annulus", {"particles.n": [24, 24]}))
    assert f"{problem.particles.n} particles, {problem.operators.ghosts().n} ghosts" in out
    assert main(["particles", "diffusion-ball", "--out", str(tmp_path / "b.png")]) != 0
    assert "draws 2-D scenes" in capsys.readouterr().err


def _cloud_scene(tmp_path, **arrays):
    np.savez(tmp_path / "c.npz", **arrays)
    return ssph_core.load_scene("diffusion-annulus", {"particles.file": str(tmp_path / "c.npz"),
                                                      "particles.n": [24, 24]})


def test_point_cloud_particles_that_coincide_or_lie_outside_are_refused(tmp_path):
    p, wall_x, wall_n = _annulus_cloud(24)
    x, v = p.x, p.volume
    with pytest.raises(SceneError, match="are at the same place"):
        Problem(_cloud_scene(tmp_path, x=np.concatenate([x, x[:1]]), volume=np.concatenate([v, v[:1]])))
    with pytest.raises(SceneError, match="lies outside the box"):
        Problem(_cloud_scene(tmp_path, x=np.concatenate([x, [[1.5, 0.0]]]), volume=np.concatenate([v, v[:1]])))
    with pytest.raises(SceneError, match="lies outside the domain"):     # in the annulus' hole
        Problem(_cloud_scene(tmp_path, x=np.concatenate([x, [[0.0, 0.0]]]), volume=np.concatenate([v, v[:1]])))
    text = open(ssph_core.load_scene("diffusion-annulus").source).read()
    start, end = text.index("[[domain.shapes]]"), text.index("[particles]")
    (tmp_path / "s.toml").write_text(text[:start] + text[end:])
    np.savez(tmp_path / "w.npz", x=x, volume=v, wall_x=wall_x, wall_normal=-wall_n)
    with pytest.raises(SceneError, match="wall_normal must point out of the domain"):
        Problem(ssph_core.load_scene(tmp_path / "s.toml", {"particles.file": str(tmp_path / "w.npz"),
                                                           "particles.n": [24, 24]}))


def test_boundary_data_without_walls_is_refused(tmp_path):
    scene = ssph_core.load_scene("burgers1d-random-ic")
    x = scene.data  # a periodic 1-D scene: give it a cloud without walls and wall data
    np.savez(tmp_path / "c.npz", x=(np.arange(64)[:, None] + 0.5) / 64, volume=np.full(64, 1 / 64))
    over = {"particles.file": str(tmp_path / "c.npz"), "particles.n": [64], "domain.walls": "dirichlet",
            "boundary.u": "0"}
    assert x["domain"]["periodic"] == [True]
    with pytest.raises(SceneError, match="has no walls"):
        Problem(ssph_core.load_scene("burgers1d-random-ic", over))


def test_a_relative_particles_file_override_is_taken_from_the_current_directory(tmp_path, monkeypatch):
    p, _, _ = _annulus_cloud(24)
    np.savez(tmp_path / "mine.npz", x=p.x, volume=p.volume)
    monkeypatch.chdir(tmp_path)
    scene = ssph_core.load_scene("diffusion-annulus", {"particles.file": "mine.npz", "particles.n": [24, 24]})
    assert scene.data["particles"]["file"] == str(tmp_path / "mine.npz")
    assert Problem(scene).particles.n == p.n


def test_shapes_past_the_box_or_walls_across_a_periodic_axis_are_refused():
    shapes = [{"kind": "disc", "center": [0.5, 0.0], "radius": 0.9}]
    with pytest.raises(SceneError, match="reach past the box's face"):
        Problem(ssph_core.load_scene("diffusion-annulus", {"domain.shapes": shapes}))
    box = [{"kind": "box", "lower": [0.0, 0.0], "upper": [2.0, 1.0]}]
    with pytest.raises(SceneError, match=r"a wall lies on the periodic face x\[0\] = 0 or 2"):
        Problem(ssph_core.load_scene("burgers2d-obstacle", {"domain.periodic": [True, False], "domain.shapes": box}))
    channel = [{"kind": "halfspace", "normal": [0, -1], "offset": 0.0},
               {"kind": "halfspace", "normal": [0, 1], "offset": 1.0, "op": "intersection"},
               {"kind": "disc", "center": [0.5, 0.5], "radius": 0.15, "op": "difference"}]
    problem = Problem(ssph_core.load_scene("burgers2d-obstacle", {"domain.periodic": [True, False],
                                                                   "domain.shapes": channel}))
    g = problem.operators.ghosts()
    assert np.all((g.x[:, 0] >= 0) & (g.x[:, 0] <= 2))       # walls on the sides and the obstacle only
    square = channel[:2] + [{"kind": "box", "lower": [0.9, 0.4], "upper": [1.1, 0.6], "op": "difference"}]
    assert Problem(ssph_core.load_scene("burgers2d-obstacle", {"domain.periodic": [True, False],
                                                               "domain.shapes": square})).operators.ghosts().n
    crossing = channel[:2] + [{"kind": "disc", "center": [0.05, 0.5], "radius": 0.15, "op": "difference"}]
    with pytest.raises(SceneError, match="cross the periodic face"):
        Problem(ssph_core.load_scene("burgers2d-obstacle", {"domain.periodic": [True, False],
                                                            "domain.shapes": crossing}))


ROD = """
name = "rod"
operator = "diffusion"
[domain]
lower = [-1.0]
upper = [1.0]
periodic = [false]
walls = "dirichlet"
[[domain.shapes]]
kind = "interval"
center = [0.2137]
radius = 0.4871
[particles]
n = [{n}]
h_factor = 1.6
[time]
dt = 2e-4
t_end = 0.2
snapshots = 2
[stochastic]
order = 2
[stochastic.inputs.kappa]
dist = "Uniform"
lower = 0.05
upper = 0.15
[initial]
u = "sin(pi*x) + 0.5*x"
[boundary]
u = "exp(-pi**2*kappa*t) * sin(pi*x) + 0.5*x"
[exact]
u = "exp(-pi**2*kappa*t) * sin(pi*x) + 0.5*x"
"""


def test_a_1d_interval_shape_has_walls_at_its_ends_and_converges(tmp_path):
    errs = []
    for n in (50, 100):
        path = tmp_path / f"rod{n}.toml"
        path.write_text(ROD.format(n=n))
        scene = ssph_core.load_scene(path)
        sol = ssph_core.solve(scene)
        assert np.all((sol.x[:, 0] > -0.2734) & (sol.x[:, 0] < 0.7008))
        errs.append(errors(sol, exact_like(sol, scene, points=6)))
    for stat in ("mean", "std"):
        assert np.log2(errs[0][stat] / errs[1][stat]) >= 1.5, errs


def test_a_conforming_layer_lies_half_a_spacing_inside_the_walls_and_converges():
    _, e1 = _run("diffusion-annulus", particles__n=[24, 24], particles__fill="conforming", time__t_end=0.5)
    sol, e2 = _run("diffusion-annulus", particles__n=[48, 48], particles__fill="conforming", time__t_end=0.5)
    problem = Problem(ssph_core.load_scene("diffusion-annulus", {"particles.n": [48, 48],
                                                                  "particles.fill": "conforming"}))
    depth = -problem.geometry.distance(sol.x)
    dx = 2 / 48
    assert np.all(depth > 0.49 * dx)                                   # nothing closer to a wall than the layer
    assert np.isclose(depth, 0.5 * dx, atol=1e-6 * dx).sum() > 100     # the layer itself
    from scipy.spatial import cKDTree
    assert cKDTree(sol.x).query(sol.x, k=2)[0][:, 1].min() >= 0.6 * dx - 1e-12
    for stat in ("mean", "std"):
        assert np.log2(e1[stat] / e2[stat]) >= 1.5, (e1, e2)
    with pytest.raises(SceneError, match="particles.fill = 'conforming' moves the particles"):
        Problem(ssph_core.load_scene("burgers2d-fourier-ic", {"particles.fill": "conforming"}))

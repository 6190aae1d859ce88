"""Moving particles (particles.motion = "mean", paper Alg. 3 lines 13, 15, 22) in the ALE form."""
import numpy as np
import pytest

from ssph_core import Field, Operator, dx
from ssph_core.errors import PluginError, SceneError, SSPHError, StabilityError
from ssph_core.methods.reference import errors, exact_like
from ssph_core.methods.solvers import final_states, monte_carlo, solve
from ssph_core.output.solution import Solution
from ssph_core.engine.problem import Problem
from ssph_core.scene.loading import load_scene

BURGERS_DETERMINISTIC = {"stochastic.order": 0, "time.t_end": 0.15, "initial.u": "sin(2*pi*x)",
                         "parameters.nu_linear": 0.0, "parameters.nu_quad": 0.0, "time.snapshots": 4}


def test_burgers_particles_keep_their_values_along_the_characteristics():
    """u_t + u u_x = 0 at order 0 before the shock: w·∇u cancels u ∂x u, each particle keeps u0 (≥ 10× better)."""
    errs = {}
    for motion in ("fixed", "mean"):
        scene = load_scene("burgers1d-random-ic", overrides=dict(BURGERS_DETERMINISTIC, **{"particles.motion": motion}))
        sol = solve(scene)
        errs[motion] = errors(sol, exact_like(sol, scene))["mean"]
        if motion == "mean":
            assert sol.positions.shape == (4, 512, 1)
            np.testing.assert_allclose(sol.mean[-1], sol.mean[0], rtol=0, atol=1e-13)
            assert not np.allclose(sol.positions[-1], sol.positions[0])
        else:
            assert sol.positions is None
    assert errs["mean"] * 10 <= errs["fixed"], errs


def test_advection_with_moving_particles_meets_the_closed_form():
    scene = load_scene("advection-gaussian", overrides={"particles.motion": "mean"})
    sol = solve(scene)
    e = errors(sol, exact_like(sol, scene))
    assert e["mean"] <= 1e-4 and e["std"] <= 1e-4, e
    # u_t = c u_x transports with -c: the particles moved left by E[c] t (wrapped into [0, 1))
    shift = (sol.x[:, 0] - sol.positions[-1, :, 0]) % 1.0
    np.testing.assert_allclose(shift, 0.06 * 0.5, atol=1e-12)


def test_zero_mean_velocity_is_the_fixed_scheme():
    """w = −E[c] = 0: the ALE term, the motion and the volume rates vanish; the run equals the fixed one."""
    over = {"stochastic.inputs.c.mu": 0.0, "time.t_end": 0.05, "time.snapshots": 2}
    fixed = solve(load_scene("advection-random-ic", overrides=over))
    moving = solve(load_scene("advection-random-ic", overrides=dict(over, **{"particles.motion": "mean"})))
    np.testing.assert_allclose(moving.coeffs, fixed.coeffs, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(moving.positions[-1], fixed.x)


def test_a_monte_carlo_sample_moves_as_the_deterministic_galerkin_run():
    """Order 0 with deterministic data is plain Lagrangian SPH; so is each Monte Carlo sample (onto the lattice)."""
    scene = load_scene("burgers1d-random-ic", overrides={
        "particles.motion": "mean", "stochastic.order": 0, "time.t_end": 0.05, "time.snapshots": 2,
        "initial.u": "0.25 * sin(2*pi*x) + 0 * alpha"})
    galerkin = solve(scene).on_points(Problem(scene).particles.x)
    mc = monte_carlo(scene, samples=2, batch=2)
    np.testing.assert_allclose(mc.mean[-1], galerkin.mean[-1], rtol=0, atol=1e-13)


def test_monte_carlo_samples_move_with_their_own_velocity():
    scene = load_scene("burgers1d-random-ic", overrides={"particles.motion": "mean", "particles.n": [128],
                                                         "time.t_end": 0.05, "time.snapshots": 2})
    problem = Problem(scene)
    xi = np.array([[-1.5, 0.0], [1.5, 0.0]])
    states, _ = final_states(problem, xi, last_only=True)
    single = [final_states(problem, xi[k:k + 1], last_only=True)[0][0] for k in range(2)]
    np.testing.assert_allclose(states[0], single[0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(states[1], single[1], rtol=0, atol=1e-13)
    assert not np.allclose(states[0], states[1])


def test_a_fixed_scene_builds_nothing_of_the_motion():
    sol = solve(load_scene("advection-gaussian", overrides={"time.t_end": 0.01, "time.snapshots": 2}))
    assert "motion:mean" not in sol.meta["problem"]["built"] and sol.positions is None
    moving = solve(load_scene("advection-gaussian", overrides={"time.t_end": 0.01, "time.snapshots": 2,
                                                               "particles.motion": "mean"}))
    assert "motion:mean" in moving.meta["problem"]["built"]


def test_walls_with_moving_particles_stay_finite_and_inside():
    scene = load_scene("burgers2d-random-viscosity", overrides={
        "particles.motion": "mean", "particles.n": [12, 12], "stochastic.order": 1, "time.t_end": 0.05,
        "time.snapshots": 2})
    sol = solve(scene)
    assert np.isfinite(sol.mean).all() and np.isfinite(sol.std).all()
    x = sol.positions[-1]
    assert (x > 0).all() and (x < 1).all()
    assert not np.allclose(x, sol.x)


def test_positions_round_trip_and_mismatched_positions_are_refused(tmp_path):
    scene = load_scene("burgers1d-random-ic", overrides=dict(BURGERS_DETERMINISTIC, **{"particles.motion": "mean",
                                                                                      "particles.n": [64]}))
    sol = solve(scene)
    back = Solution.load(sol.save(tmp_path / "run"))
    np.testing.assert_array_equal(back.positions, sol.positions)
    np.testing.assert_array_equal(back.x_at(-1), sol.positions[-1])
    fixed = solve(load_scene("burgers1d-random-ic", overrides=dict(BURGERS_DETERMINISTIC, **{"particles.n": [64]})))
    with pytest.raises(SSPHError, match="not at the same particle positions"):
        errors(sol, fixed)
    assert errors(sol.on_points(fixed.x), fixed)["mean"] < 5e-2      # two discretisations of one solution


def test_the_scene_and_the_contract_refuse_what_cannot_move(tmp_path):
    import types
    from ssph_core import hookimpl
    from ssph_core.contract import registry as plugins

    with pytest.raises(SceneError, match="particles.motion"):
        load_scene("burgers1d-random-ic", overrides={"particles.motion": "lagrangian"})
    with pytest.raises(SceneError, match="particles.h = 'adaptive'"):
        Problem(load_scene("burgers1d-random-ic", overrides={"particles.h": "adaptive"}))

    class Still(Operator):
        name = "still"
        fields = ("u",)
        dims = (1,)

        def rhs(self):
            return {"u": -dx(Field("u"))}

    mod = types.ModuleType("still_plugin")
    mod.ssph_operators = hookimpl(lambda: [Still])
    scene = tmp_path / "still.toml"
    scene.write_text('name = "still"\noperator = "still"\n[domain]\nlower = [0.0]\nupper = [1.0]\n'
                     'periodic = [true]\n[particles]\nn = [16]\nmotion = "mean"\n[time]\ndt = 0.01\n'
                     't_end = 0.1\n[stochastic]\norder = 0\n[initial]\nu = "sin(2*pi*x)"\n')
    with plugins.activate(mod):
        with pytest.raises(SceneError, match="declares no transport velocity"):
            Problem(load_scene(str(scene)))
    for bad, match in [(("w",), "neither a declared field"), ("u", "must be a tuple")]:
        with pytest.raises(PluginError, match=match):
            type("Bad", (Still,), {"velocity": bad})().terms("test")
    assert type("Good", (Still,), {"velocity": ("-u",)})().terms("test")
    with pytest.raises(PluginError, match="one per axis"):
        type("TwoD", (Still,), {"velocity": ("u",), "dims": (2,)})().terms("test")


def test_moving_runs_plot_export_and_read_back(tmp_path):
    pytest.importorskip("matplotlib")
    from ssph_core.output.plotting import plot_solution
    from ssph_core.output.vtk import export_vtk
    scene = load_scene("burgers2d-random-viscosity", overrides={
        "particles.motion": "mean", "particles.n": [10, 10], "stochastic.order": 1, "time.t_end": 0.02,
        "time.snapshots": 2})
    sol = solve(scene)
    assert plot_solution(sol, tmp_path / "plots")
    assert len(export_vtk(sol, tmp_path / "vtk")) == len(sol.t) + 1
    meshio = pytest.importorskip("meshio")
    last = meshio.read(tmp_path / "vtk" / f"solution_{len(sol.t) - 1:04d}.vtk")
    np.testing.assert_allclose(last.points[:, :2], sol.positions[-1])
    pytest.importorskip("xarray")
    back = Solution.from_xarray(sol.to_xarray())
    np.testing.assert_array_equal(back.positions, sol.positions)


def resumed_and_whole(scene, tmp_path, monkeypatch):
    """``scene`` interrupted after step 13 (checkpoints every 4 steps) and resumed, and run whole; both equal."""
    from test_checkpoint_validation import interrupted_run
    whole = solve(scene)
    interrupted_run(monkeypatch, scene, tmp_path, stop=13, every=4)
    monkeypatch.undo()
    resumed = solve(scene, checkpoint_dir=tmp_path, resume=True)
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)
    np.testing.assert_array_equal(resumed.positions, whole.positions)
    return resumed, whole


def test_a_moving_run_resumes_from_its_checkpoint_bit_identically(tmp_path, monkeypatch):
    """The positions and volumes are part of the checkpointed state; the partial run carries its positions."""
    resumed_and_whole(load_scene("burgers1d-random-ic", overrides={"particles.motion": "mean", "stochastic.order": 2,
                                                                   "particles.n": [64], "time.t_end": 0.03}),
                      tmp_path, monkeypatch)


def test_a_moving_run_reports_its_particle_spacing():
    scene = load_scene("burgers1d-random-ic", overrides=dict(BURGERS_DETERMINISTIC, **{"particles.motion": "mean",
                                                                                      "particles.n": [64]}))
    motion = solve(scene).meta["motion"]
    assert motion["kind"] == "mean" and motion["velocity"] == ["u"]
    assert motion["spacing_min"][0] == pytest.approx(1 / 64) == motion["spacing_max"][0]
    assert motion["spacing_min"][-1] < 1 / 64 < motion["spacing_max"][-1]     # compressed and expanded


def test_collocation_nodes_move_on_their_own_and_agree_with_galerkin():
    from ssph_core.methods.solvers import collocation
    scene = load_scene("advection-gaussian", overrides={"particles.motion": "mean", "particles.n": [256],
                                                        "time.t_end": 0.1, "time.snapshots": 2, "stochastic.order": 3})
    col = collocation(scene, level=6)
    assert col.positions is None                     # every node's particles went elsewhere: on the lattice
    gal = solve(scene).on_points(col.x)
    e = errors(gal, col)          # both interpolated linearly from their own positions, O(dx²) apart
    assert e["mean"] < 1e-3 and e["std"] < 1e-3, e


def test_the_run_reports_how_close_neighbours_came_to_meeting():
    """Before the shock the closing speed is at most max|u0'| = 2π: neighbours meet no sooner than t = 1/(2π)."""
    scene = load_scene("burgers1d-random-ic", overrides=dict(BURGERS_DETERMINISTIC, **{"particles.motion": "mean"}))
    motion = solve(scene).meta["motion"]
    assert 0.0 < motion["crossing_time_min"] <= 1 / (2 * np.pi) + 1e-9
    # recorded at every step: by t = 0.149 the characteristics are about 1/(2π) − 0.149 from meeting
    assert motion["crossing_time_min"] < 1 / (2 * np.pi) - 0.1
    assert motion["steps_to_crossing_min"] == pytest.approx(motion["crossing_time_min"] / 1e-3)


def test_the_brookshaw_laplacian_of_moved_particles_converges():
    """Without its first moment (OperatorCache on moved particles) it keeps second order on irregular particles."""
    from ssph_core.contract.terms import Laplacian
    errs = []
    for n in (64, 128):
        problem = Problem(load_scene("burgers1d-random-ic", overrides={"particles.n": [n], "particles.motion": "mean"}))
        x0 = problem.particles.x[:, 0]
        x = x0 + 0.05 * np.sin(2 * np.pi * x0) / (2 * np.pi)           # a smooth compression and expansion
        volume = (1 + 0.05 * np.cos(2 * np.pi * x0)) / n
        lap = problem.moved(x[:, None], volume).operators.derivative_matrix(Laplacian(("u",)))
        f = np.sin(2 * np.pi * x)
        errs.append(np.linalg.norm(lap @ f + (2 * np.pi) ** 2 * f) / np.linalg.norm((2 * np.pi) ** 2 * f))
    assert errs[1] < errs[0] / 3.5 and errs[1] < 5e-4, errs


def test_quadrature_products_move_too():
    over = {"particles.n": [64], "time.t_end": 0.05, "time.snapshots": 2, "stochastic.order": 2,
            "stochastic.products": "quadrature"}
    fixed = solve(load_scene("burgers1d-random-ic", overrides=over))
    moving = solve(load_scene("burgers1d-random-ic", overrides=dict(over, **{"particles.motion": "mean"})))
    assert errors(moving.on_points(fixed.x), fixed)["mean"] < 1e-2


def test_a_coefficient_velocity_has_no_divergence_at_walls():
    """u_t = c u_x in a walled box: constant c moves every particle alike and changes no volume."""
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import GalerkinAlgebra
    scene = load_scene("advection-gaussian", overrides={
        "particles.n": [32], "particles.motion": "mean", "stochastic.order": 1, "domain.periodic": [False],
        "domain.walls": "dirichlet", "boundary.u": "sin(2*pi*(x + c*t))", "particles.shifting": 0.5})
    problem = Problem(scene)
    algebra = GalerkinAlgebra(problem, problem.basis(1))
    state = motion.augment(problem, algebra, np.stack([algebra.initial(f) for f in problem.fields]))
    rate = motion.moving_rhs(problem, algebra)(0.0, state)
    assert state.shape == (1 * 32 * 2 + 32 * 2,)    # flat: the fields' coefficients, then x and ln V per particle
    np.testing.assert_allclose(motion.motion_of(problem, rate)[:, 0], -0.06, atol=1e-12)   # no shift on a lattice
    np.testing.assert_allclose(motion.motion_of(problem, rate)[:, 1], 0.0, atol=1e-12)
    rows = motion.as_rows(problem, state)           # as checkpoints keep it: x and ln V in columns 0, 1 of a row
    assert rows.shape == (2, 32, 2) and np.array_equal(rows[1], motion.motion_of(problem, state))
    assert np.array_equal(motion.as_flat(problem, rows, True), state)
    unpacked = np.concatenate([rows[:1], np.zeros((2, 32, 2))])      # the rows of fewer columns than d + 1
    unpacked[1:, :, 0] = rows[1].T
    assert np.array_equal(motion.as_flat(problem, unpacked, True), state)


def test_a_particle_carried_through_a_wall_is_a_stability_error():
    scene = load_scene("burgers2d-manufactured", overrides={"particles.n": [16, 16], "time.t_end": 0.2,
                                                            "time.snapshots": 2, "stochastic.order": 0,
                                                            "particles.motion": "mean"})
    with pytest.raises(StabilityError, match="left the box through a wall"):
        solve(scene)


def test_point_statistics_of_a_moving_run_are_where_the_particles_are():
    from ssph_core.output.chaos import nearest_particle
    scene = load_scene("burgers1d-random-ic", overrides={"particles.motion": "mean", "time.t_end": 0.05,
                                                         "particles.n": [64], "time.snapshots": 2})
    sol = solve(scene)
    j = nearest_particle(sol, {"x": 0.3})
    assert j == int(np.argmin(np.abs(sol.positions[-1, :, 0] - 0.3))) != int(np.argmin(np.abs(sol.x[:, 0] - 0.3)))
    assert nearest_particle(sol, {"x": 0.3}, 0) == int(np.argmin(np.abs(sol.x[:, 0] - 0.3)))
    assert sol.pdf({"x": 0.3}, samples=500)["x"][0] == pytest.approx(sol.positions[-1, j, 0])


def test_compare_measures_a_moving_run_at_its_own_positions():
    from ssph_core.methods.reference import errors_against, exact
    scene = load_scene("advection-gaussian", overrides={"particles.n": [64], "time.t_end": 0.05, "stochastic.order": 2,
                                                        "particles.motion": "mean", "time.snapshots": 2})
    sol = solve(scene)
    own = errors(sol, exact_like(sol, scene))
    assert errors_against(sol, exact(scene, last_only=True), scene) == own
    assert errors(sol, exact(scene, last_only=True), align=True)["mean"] > 100 * own["mean"]    # interpolation floor


def test_adaptive_h_widens_where_particles_spread_and_keeps_the_scene_h_where_they_crowd():
    problem = Problem(load_scene("burgers1d-random-ic", overrides={"particles.motion": "mean", "particles.h": "adaptive"}))
    p = problem.particles
    x0 = p.x[:, 0]
    volume = p.volume * (1 + 0.5 * np.cos(2 * np.pi * x0))
    moved = problem.moved((x0 + 0.5 * np.sin(2 * np.pi * x0) / (2 * np.pi))[:, None], volume)
    h = moved.particles.h_local
    np.testing.assert_allclose(h, 1.2 * np.maximum(volume, p.volume), rtol=1e-12)     # h_factor · V in 1-D
    assert h.min() == pytest.approx(p.h) and moved.particles.h == pytest.approx(h.max())
    assert moved.operators.discretisation_names()["h"] == pytest.approx(p.h)      # expressions keep the scene's h
    assert len(moved.operators.pairs().i) > len(problem.operators.pairs().i)


def test_the_2d_laplacian_of_moved_particles_converges():
    """The per-particle tensor normalisation: near-exact on quadratics and second order on a smoothly deformed
    lattice; on the lattice itself the plain operator."""
    from ssph_core.contract.terms import Laplacian
    errs = []
    for n in (24, 48):
        problem = Problem(load_scene("burgers2d-fourier-ic", overrides={"particles.n": [n, n], "particles.motion": "mean"}))
        x0 = problem.particles.x
        s, c = np.sin(np.pi * x0), np.cos(np.pi * x0)
        x = x0 + 0.04 * np.stack([s[:, 0] * s[:, 1] * c[:, 1], 0.5 * s[:, 0] * c[:, 0] * s[:, 1]], axis=1)
        lap = problem.moved(x, problem.particles.volume).operators.derivative_matrix(Laplacian(("u",)))
        inner = np.all((x > 0.2) & (x < 0.8), axis=1)          # beyond the walls' ghosts (odd extensions)
        quad = 0.5 * x[:, 0] ** 2 + 2.0 * x[:, 0] * x[:, 1] - 1.5 * x[:, 1] ** 2 + x[:, 1]
        # Δ = ∂xx + ∂yy = −2, up to the corrected gradient's own error on quadratics (it is exact on linears)
        np.testing.assert_allclose(lap.apply(quad, None)[inner], 1.0 - 3.0, atol=2e-2 if n == 24 else 2e-3)
        f = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])
        errs.append(np.linalg.norm((lap.apply(f, None) + 2 * np.pi ** 2 * f)[inner]) / np.linalg.norm(2 * np.pi ** 2 * f[inner]))
        if n == 24:      # unmoved, it is the lattice's own operator
            same = problem.moved(x0, problem.particles.volume).operators.derivative_matrix(Laplacian(("u",)))
            plain = problem.operators.derivative_matrix(Laplacian(("u",)))
            np.testing.assert_allclose(same.apply(f, None), plain.apply(f, None), rtol=0, atol=1e-9)
    assert errs[1] < errs[0] / 3.5, errs


def test_the_diffusion_substeps_follow_the_moving_particles():
    """The estimate of ρ(L) at the current particles is ARPACK's (warm power iterations); more stiffness, more
    substeps; a split moving run records the substeps it took."""
    import scipy.sparse.linalg as spla
    from ssph_core.contract.terms import Laplacian
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.run import substeps_for
    from ssph_core.engine.stability import diffusion_limit
    scene = load_scene("burgers2d-random-viscosity", overrides={"particles.n": [24, 24], "particles.motion": "mean",
                                                                "stochastic.order": 1})
    problem = Problem(scene)
    algebra = GalerkinAlgebra(problem, problem.basis(1))
    limit = diffusion_limit(problem, algebra)
    cache = motion.MovedProblems()
    watch = motion.DiffusionSubsteps(problem, algebra, cache, 0.5 * limit["dt_max"], limit, substeps_for)
    watch.RECALIBRATE = 0            # two unrelated arrangements, not steps: ARPACK for each
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    rng = np.random.default_rng(0)
    p = problem.particles
    for jitter in (0.3, 0.35):
        state = motion.augment(problem, algebra, u0)
        x = np.clip(p.x + rng.uniform(-jitter, jitter, p.x.shape) / 24, 1e-4, 1 - 1e-4)
        motion.motion_of(problem, state)[:, :2] = x
        k = watch(0.0, state)
        moved = cache.get(problem, algebra, x, p.volume, None)[0]
        mat = moved.operators.derivative_matrix(Laplacian(("u",))).interior
        rho = abs(spla.eigs(mat, k=1, which="LM", return_eigenvectors=False, tol=1e-6)[0])
        assert watch.history[-1][1] == pytest.approx(rho, rel=0.05)
        assert k == substeps_for(problem, 0.5 * limit["dt_max"], dict(limit, dt_max=limit["dt_max"] * limit["rate"]
                                                                      / (watch.history[-1][1] * watch.diffusivity)))[0]
    stiff = motion.DiffusionSubsteps(problem, algebra, cache, 4.0 * limit["dt_max"], limit, substeps_for)
    assert stiff(0.0, state) > k
    sol = solve(load_scene("burgers2d-random-viscosity", overrides={
        "particles.n": [16, 16], "particles.motion": "mean", "stochastic.order": 1, "time.t_end": 0.02,
        "time.snapshots": 2}))
    stepping = sol.meta["time_stepping"]
    assert stepping["splitting"] == "strang" and 1 <= stepping["diffusion_substeps_min"] <= \
        stepping["diffusion_substeps_max"] and stepping["laplacian_radius_max"] > 0


def test_the_moved_problems_of_past_stages_are_released():
    """Past stages' operators are dropped when the cache evicts them (cycles would keep them alive for long)."""
    from ssph_core.contract.terms import Laplacian
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import GalerkinAlgebra
    scene = load_scene("burgers2d-random-viscosity", overrides={"particles.n": [12, 12], "particles.motion": "mean",
                                                                "stochastic.order": 1})
    problem = Problem(scene)
    algebra = GalerkinAlgebra(problem, problem.basis(1))
    cache = motion.MovedProblems(keep=2)
    got = []
    for shift in (0.0, 1e-3, 2e-3, 3e-3):
        x = np.clip(problem.particles.x + shift, 1e-4, 1 - 1e-4)
        moved, alg = cache.get(problem, algebra, x, problem.particles.volume, None)
        moved.operators.fast_operator(Laplacian(("u",)), 0.5)
        got.append(moved)
    assert all("stencil_build" not in m.operators._cache for m in got[:2])      # evicted: released
    assert all("stencil_build" in m.operators._cache for m in got[2:])          # the two kept
    assert cache.get(problem, algebra, x, problem.particles.volume, None)[0] is got[-1]


def test_sampling_columns_keep_their_neighbour_lists_only_within_the_budget(monkeypatch):
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import SampleAlgebra
    scene = load_scene("burgers1d-random-ic", overrides={"particles.n": [32], "particles.motion": "mean"})
    problem = Problem(scene)
    algebra = SampleAlgebra(problem, np.zeros((3, len(problem.germs))))
    x, volume = problem.particles.x, problem.particles.volume
    assert motion.MovedProblems().get(problem, algebra, x, volume, 1)[0].operators.stencil is not None
    monkeypatch.setattr(motion, "STENCIL_BUDGET", 3 * 32 - 1)
    assert motion.MovedProblems().get(problem, algebra, x, volume, 1)[0].operators.stencil is None


def test_the_stage_check_names_the_first_bad_particle():
    """A non-finite position or volume is reported before a particle outside a wall; periodic axes never count."""
    from ssph_core.engine.motion import _first_bad_particle
    lower, upper, periodic = np.zeros(2), np.ones(2), np.array([True, False])
    x = np.full((5, 2), 0.5)
    volume = np.ones(5)
    assert _first_bad_particle(x, volume, lower, upper, periodic) == (-1, False)
    x[1] = [1.5, 0.5]                       # beyond the periodic axis' bound: fine
    assert _first_bad_particle(x, volume, lower, upper, periodic) == (-1, False)
    x[2] = [0.5, -0.1]                      # through the wall
    assert _first_bad_particle(x, volume, lower, upper, periodic) == (2, True)
    volume[4] = 0.0                         # after it, but not finite-positive: reported first
    assert _first_bad_particle(x, volume, lower, upper, periodic) == (4, False)
    x[3, 0] = np.nan
    assert _first_bad_particle(x, volume, lower, upper, periodic) == (3, False)


def diffusion_watch_setup(name: str, **extra):
    """A 24², order-1 moving problem of scene ``name`` (with ``extra`` overrides), its Galerkin algebra, initial
    diffusion limit and state, and ``watch(half_step)`` making a DiffusionSubsteps with a cache of its own."""
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.run import substeps_for
    from ssph_core.engine.stability import diffusion_limit
    problem = Problem(load_scene(name, overrides=dict({"particles.n": [24, 24], "particles.motion": "mean",
                                                       "stochastic.order": 1}, **extra)))
    algebra = GalerkinAlgebra(problem, problem.basis(1))
    limit = diffusion_limit(problem, algebra)
    state = motion.augment(problem, algebra, np.stack([algebra.initial(f) for f in problem.fields]))
    return problem, limit, state, lambda half_step: motion.DiffusionSubsteps(
        problem, algebra, motion.MovedProblems(), half_step, limit, substeps_for)


def test_the_gershgorin_bound_spares_the_estimate_where_it_asks_no_more_substeps():
    """After the first step's ARPACK estimate, a step whose Gershgorin bound gives no more substeps takes the
    bound's (no estimate); a stiffer step (a longer half step) estimates again.  The bound is ≥ ρ(L)."""
    from ssph_core.contract.terms import Laplacian
    from ssph_core.engine.stability import gershgorin_bound, spectral_radius
    problem, limit, state, make = diffusion_watch_setup("burgers2d-fourier-ic")
    mat = problem.operators.fast_operator(Laplacian(("u",))).interior.matrix
    assert gershgorin_bound(mat.indptr, mat.data) >= spectral_radius(mat)[0]
    watch = make(0.1 * limit["dt_max"])
    assert watch(0.0, state) == 1 and watch(0.001, state) == 1
    assert watch.history[0][1] is not None and watch.history[1][1] is None       # estimated once, then bounded
    assert watch.describe()["laplacian_estimates"] == 1
    watch.half_step = 3.0 * limit["dt_max"]                                      # the bound asks for more
    k = watch(0.002, state)
    assert watch.history[-1][1] is not None and k == watch._substeps(watch.history[-1][1]) > 1


def test_a_scaled_estimate_spares_arpack_where_it_keeps_a_margin_and_only_for_a_while():
    """The one-substep limit at 1.4 ρ(L), between 1.25 ρ (the scaled estimate's margin) and the Gershgorin bound
    (1.68 ρ on the lattice): no estimate for RECALIBRATE − 1 steps, then ARPACK again; crowded particles whose
    bound grows past the margin estimate at once."""
    from ssph_core.engine import motion
    from ssph_core.engine.run import SUBSTEP_SAFETY
    problem, limit, state, make = diffusion_watch_setup("burgers2d-random-viscosity")
    watch = make(SUBSTEP_SAFETY * limit["dt_max"] / 1.4)
    assert watch(0.0, state) == 1 and watch.history[-1][1] is not None
    for n in range(1, watch.RECALIBRATE):
        assert watch(n * 1e-3, state) == 1
        assert watch.history[-1][1] is None                      # neither the bound nor ARPACK: the scaled estimate
    assert watch(watch.RECALIBRATE * 1e-3, state) == 1 and watch.history[-1][1] is not None
    crowded = state.copy()
    rows = motion.motion_of(problem, crowded)
    rows[:, :2] = 0.5 + 0.8 * (rows[:, :2] - 0.5)                # 0.8 of the spacing: the bound grows past the margin
    watch(0.1, crowded)
    assert watch.history[-1][1] is not None and watch.history[-1][1] > watch.history[0][1]
    assert watch.describe()["laplacian_estimates"] == 3


def test_the_step_after_a_remesh_estimates_again():
    """A remesh changes the arrangement at once: the scaled estimate is not trusted on the step after it."""
    from ssph_core.engine.run import SUBSTEP_SAFETY
    problem, limit, state, make = diffusion_watch_setup("burgers2d-random-viscosity", **{"particles.remesh": 3})
    h = SUBSTEP_SAFETY * limit["dt_max"] / 1.4
    watch = make(h)
    for n in range(5):                                   # steps start at t = n · 2h; remeshes after steps 3, 6, ...
        watch(n * 2 * h, state)
    assert [rho is not None for _, rho, _, _ in watch.history] == [True, False, False, True, False]


def test_arpack_runs_with_blas_on_one_thread(monkeypatch):
    """ARPACK's BLAS is held to one thread (OpenBLAS's idle workers spin and slow the numba kernels after it)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from threadpoolctl import threadpool_info
    from ssph_core.engine import stability
    seen = []
    original = spla.eigs

    def eigs(*args, **kwargs):
        seen.append([i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"])
        return original(*args, **kwargs)
    monkeypatch.setattr(stability.spla, "eigs", eigs)
    mat = sp.diags(np.arange(1.0, 501.0)).tocsr()
    assert stability.spectral_radius(mat)[0] == pytest.approx(500.0, rel=1e-3)
    assert seen and all(n == 1 for n in seen[0])


def test_the_diffusion_estimate_goes_with_the_checkpoint(tmp_path, monkeypatch):
    """A restored DiffusionSubsteps decides as the one it was saved from (the bound's substeps after a more
    crowded step, where a cold start would estimate); a split 2-D moving run resumes bit-identically."""
    from ssph_core.engine import motion
    problem, limit, lattice, make = diffusion_watch_setup("burgers2d-random-viscosity")
    crowded = lattice.copy()
    rng = np.random.default_rng(3)
    p = problem.particles
    motion.motion_of(problem, crowded)[:, :2] = np.clip(p.x + rng.uniform(-0.45, 0.45, p.x.shape) / 24, 1e-4, 1 - 1e-4)
    watch, again, cold = make(2.0 * limit["dt_max"]), make(2.0 * limit["dt_max"]), make(2.0 * limit["dt_max"])
    watch(0.0, crowded)
    again.restore(watch.state())
    assert again(0.001, lattice) == watch(0.001, lattice) and again.history == watch.history
    assert watch.history[-1][1] is None                     # the bound sufficed after the crowded step
    cold(0.001, lattice)
    assert cold.history[-1][1] is not None                  # what a resume without the estimate would do
    run = load_scene("burgers2d-random-viscosity", overrides={"particles.n": [16, 16], "particles.motion": "mean",
                                                              "stochastic.order": 1, "time.t_end": 0.02,
                                                              "time.snapshots": 3})
    resumed, whole = resumed_and_whole(run, tmp_path, monkeypatch)
    assert resumed.meta["time_stepping"] == whole.meta["time_stepping"]

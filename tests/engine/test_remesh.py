"""Remeshing moving particles onto the lattice (particles.remesh, engine/remesh.py: M4' over particles and ghosts)."""
import numpy as np
import pytest

from ssph_core.engine.remesh import RemeshOperator, m4prime
from ssph_core.errors import SceneError
from ssph_core.methods.solvers import monte_carlo, solve
from ssph_core.scene.loading import load_scene

MOVING_2D = {"particles.motion": "mean", "particles.n": [16, 16], "stochastic.order": 1, "time.t_end": 0.05,
             "time.snapshots": 2}


def test_m4prime_interpolates_and_is_a_partition_of_unity():
    assert m4prime(np.array([0.0]))[0] == 1.0
    np.testing.assert_array_equal(m4prime(np.array([-2.0, -1.0, 1.0, 2.0, 2.5])), 0.0)
    s = np.linspace(0.0, 1.0, 11)
    total = sum(m4prime(s - k) for k in range(-2, 3))
    np.testing.assert_allclose(total, 1.0, atol=1e-14)
    first = sum(k * m4prime(s - k) for k in range(-2, 3))          # and reproduces linear data
    np.testing.assert_allclose(first, s, atol=1e-14)


def test_particles_on_the_lattice_are_left_as_they_are():
    n = (6, 5)
    i, j = np.meshgrid(np.arange(6), np.arange(5), indexing="ij")
    x = np.stack([(i.ravel() + 0.5) / 6, (j.ravel() + 0.5) / 5], axis=1)
    op = RemeshOperator(x, np.ones(30), n, [0, 0], [1, 1], [False, True])
    np.testing.assert_allclose(op.matrix.toarray(), np.eye(30), atol=1e-15)
    assert all(abs(m).max() < 1e-15 for m in op.moments)


def _displaced(n, eps=0.3):
    """A periodic 1-D lattice moved by the smooth map X + eps dx-scaled sin, the volumes its Jacobian."""
    X = (np.arange(n) + 0.5) / n
    x = X + eps / (2 * np.pi) * 0.2 * np.sin(2 * np.pi * X)
    jac = 1 + eps * 0.2 * np.cos(2 * np.pi * X)
    return np.mod(x, 1.0), jac, X


def test_remeshing_is_exact_for_linear_fields_and_second_order_on_moved_particles():
    """A stretched lattice: the plain M4' sum would keep an error of the stretch squared at every dx."""
    errs = []
    for n in (32, 64, 128):
        x, jac, X = _displaced(n)
        op = RemeshOperator(x[:, None], jac, (n,), [0.0], [1.0], [True])
        u = np.sin(2 * np.pi * x) + 0.5 * np.cos(4 * np.pi * x)
        du = 2 * np.pi * np.cos(2 * np.pi * x) - 2 * np.pi * np.sin(4 * np.pi * x)
        back = op.apply(u[:, None], [du[:, None]])[:, 0]
        errs.append(np.abs(back - (np.sin(2 * np.pi * X) + 0.5 * np.cos(4 * np.pi * X))).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert (rates > 1.8).all(), (errs, rates)
    rng = np.random.default_rng(1)                   # linear data on scattered particles (no periodic wrap)
    x = np.stack(np.meshgrid((np.arange(10) + 0.5) / 10, (np.arange(8) + 0.5) / 8, indexing="ij"), -1).reshape(-1, 2)
    x = x + rng.uniform(-0.03, 0.03, x.shape)
    op = RemeshOperator(x, rng.uniform(0.7, 1.3, len(x)), (10, 8), [0, 0], [1, 1], [False, False])
    lin = 0.3 + 2.0 * x[:, :1] - 1.5 * x[:, 1:]
    nodes = np.stack(np.meshgrid((np.arange(10) + 0.5) / 10, (np.arange(8) + 0.5) / 8, indexing="ij"), -1).reshape(-1, 2)
    back = op.apply(lin, [np.full((len(x), 1), 2.0), np.full((len(x), 1), -1.5)])
    np.testing.assert_allclose(back[:, 0], (0.3 + 2.0 * nodes[:, 0] - 1.5 * nodes[:, 1]), atol=1e-12)


def test_a_node_without_particles_is_a_stability_error():
    from ssph_core.errors import StabilityError
    x = np.array([[0.05], [0.15], [0.85], [0.95]])
    with pytest.raises(StabilityError, match="lattice node .* of a full node's weight"):
        RemeshOperator(x, np.ones(4), (10,), [0.0], [1.0], [False])


def test_a_remeshed_2d_run_ends_on_the_lattice_close_to_the_fixed_run():
    fixed = solve(load_scene("burgers2d-random-viscosity", overrides=dict(MOVING_2D, **{"particles.motion": "fixed"})))
    plain = solve(load_scene("burgers2d-random-viscosity", overrides=MOVING_2D))
    sol = solve(load_scene("burgers2d-random-viscosity", overrides=dict(MOVING_2D, **{"particles.remesh": 5})))
    motion = sol.meta["motion"]
    assert motion["remesh"] == 5 and motion["remeshes"] == 10 and motion["remesh_largest_return"] > 0
    np.testing.assert_array_equal(sol.positions[-1], fixed.x)      # the last step remeshed
    assert not np.allclose(plain.positions[-1], fixed.x)
    assert np.isfinite(sol.coeffs).all()
    diff = np.linalg.norm(sol.mean[-1] - fixed.mean[-1]) / np.linalg.norm(fixed.mean[-1])
    assert 0 < diff < 2e-2
    # odd extension at the walls: the remeshed field is as small next to them as the fixed run's
    edge = (fixed.x.min(axis=1) < 1 / 16) | (fixed.x.max(axis=1) > 15 / 16)
    assert np.abs(sol.mean[-1][edge]).max() < 1.5 * np.abs(fixed.mean[-1][edge]).max() + 1e-3


def test_monte_carlo_samples_remesh_each_on_its_own(monkeypatch):
    """Every sample's particles go back on the lattice (each column of the state), every 4 steps."""
    from ssph_core.engine import motion
    over = {"particles.motion": "mean", "particles.n": [64], "time.t_end": 0.02, "time.snapshots": 2,
            "particles.remesh": 4}
    scene = load_scene("burgers1d-random-ic", overrides=over)
    seen, original = [], motion.Remesher.__call__

    def spy(self, t, state, count):
        new = original(self, t, state, count)
        seen.append((count, state.ndim, new[1].copy(), state[1].copy()))
        return new
    monkeypatch.setattr(motion.Remesher, "__call__", spy)
    mc = monte_carlo(scene, samples=3, batch=3)
    assert np.isfinite(mc.mean).all()
    assert [c for c, *_ in seen] == [1, 2, 3, 4, 5] and all(ndim == 3 for _, ndim, *_ in seen)
    lattice = (np.arange(64) + 0.5) / 64
    for _, _, after, before in seen:         # row 1: the positions, one column per sample
        np.testing.assert_array_equal(after, np.broadcast_to(lattice[:, None], after.shape))
        assert not np.allclose(before[:, 0], before[:, 1])           # the samples had moved apart
    monkeypatch.undo()
    galerkin = solve(load_scene("burgers1d-random-ic", overrides=dict(over, **{"stochastic.order": 2})))
    np.testing.assert_allclose(galerkin.positions[-1], galerkin.x)
    assert galerkin.meta["motion"]["remeshes"] == 5


def test_a_remeshing_run_resumes_bit_identically(tmp_path, monkeypatch):
    import sys, pathlib
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_motion import resumed_and_whole
    # interrupted after step 13, resumed from step 12: between the remeshes after steps 10 and 15
    resumed, whole = resumed_and_whole(load_scene("burgers1d-random-ic", overrides={
        "particles.motion": "mean", "stochastic.order": 2, "particles.n": [64], "time.t_end": 0.03,
        "particles.remesh": 5}), tmp_path, monkeypatch)
    assert resumed.meta["motion"]["remeshes"] == whole.meta["motion"]["remeshes"] == 6


@pytest.mark.parametrize("over, words", [
    ({"particles.remesh": 5}, ["particles.remesh", "particles.motion = 'fixed'"]),
    ({"particles.remesh": -1, "particles.motion": "mean"}, ["particles.remesh", "≥ 0"]),
    ({"particles.remesh": 5, "particles.motion": "mean", "particles.h_factor": 0.9}, ["particles.remesh", "h_factor"]),
])
def test_remeshing_refuses_what_it_cannot_do(over, words):
    with pytest.raises(SceneError) as info:
        solve(load_scene("burgers2d-random-viscosity", overrides=dict(
            {"particles.n": [16, 16], "time.t_end": 0.002, "time.snapshots": 2}, **over)))
    for w in words:
        assert w in str(info.value)


def test_ghost_sources_read_in_place_equal_their_values_written_out():
    """A ghost's value ``sign u_mirror + data`` and reflected gradient, read in the kernel, as if concatenated."""
    rng = np.random.default_rng(3)
    x = np.stack(np.meshgrid((np.arange(8) + 0.5) / 8, (np.arange(5) + 0.5) / 5, indexing="ij"), -1).reshape(-1, 2)
    x = x + rng.uniform(-0.02, 0.02, x.shape)
    mirror = np.arange(0, 40, 3)
    gx = x[mirror] * [1, -1]                                     # mirrored across y = 0
    sign, flip = -np.ones(mirror.size), np.tile([1.0, -1.0], (mirror.size, 1))
    u, gu, gv = (rng.standard_normal((40, 3)) for _ in range(3))
    data = rng.standard_normal((mirror.size, 3))
    src = np.concatenate([x, gx])
    op = RemeshOperator(src, rng.uniform(0.5, 1.5, len(src)), (6, 6), [0, 0], [1, 1], [False, False])
    written = op.apply(np.concatenate([u, sign[:, None] * u[mirror] + data]),
                       [np.concatenate([gu, (sign * flip[:, 0])[:, None] * gu[mirror]]),
                        np.concatenate([gv, (sign * flip[:, 1])[:, None] * gv[mirror]])])
    in_place = op.apply(u, [gu, gv], (mirror, sign, flip), data)
    np.testing.assert_allclose(in_place, written, rtol=1e-13, atol=1e-13)


def test_ssph_run_reports_the_remeshes(capsys):
    from ssph_core.cli.commands import main
    assert main(["run", "burgers2d-random-viscosity", "--quiet", "--set", "particles.motion=mean", "--set",
                 "particles.remesh=5", "--set", "particles.n=[16,16]", "--set", "stochastic.order=1", "--set",
                 "time.t_end=0.02", "--set", "time.snapshots=2"]) == 0
    out = capsys.readouterr().out
    assert "remeshed onto the lattice 4 times (every 5 steps; particles had moved up to" in out, out


def test_the_remesher_is_second_order_at_walls_and_across_a_periodic_face():
    """u = sin(πy) cos(2πx) (odd at the walls y = 0, 1; x periodic) on particles sheared off the lattice (the
    rows next to the walls too, so their ghosts weigh) and shifted across the periodic face (positions
    unwrapped, as the state keeps them): the error falls as fast next to the walls as inside (6.2e-3, 7.5e-4,
    9.3e-5 at 16², 32², 64²; with the gradients not reflected into the ghosts 5.6e-2, 2.8e-2, 1.4e-2)."""
    from ssph_core.engine import motion
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.problem import Problem

    def field(x, y):
        return np.sin(np.pi * y) * np.cos(2 * np.pi * x)

    errs, edges = [], []
    for n in (16, 32, 64):
        problem = Problem(load_scene("burgers2d-random-viscosity", overrides={
            "particles.n": [n, n], "domain.periodic": [True, False], "particles.motion": "mean",
            "particles.remesh": 5, "stochastic.order": 0}))
        algebra = GalerkinAlgebra(problem, problem.basis(0))
        X = problem.particles.x
        # a shear (Jacobian 1) that moves the rows next to the walls off the lattice, and a shift in x
        x = X + np.stack([np.full(len(X), 0.6 / n), 0.3 / n * np.cos(2 * np.pi * X[:, 0])], 1)
        jac = np.ones(len(X))
        u0 = np.stack([algebra.initial(f) for f in problem.fields])
        state = motion.augment(problem, algebra, u0)
        motion.fields_of(problem, state)[:] = field(x[:, 0], x[:, 1])[None, :, None]
        rows = motion.motion_of(problem, state)
        rows[:, :2] = x
        rows[:, 2] = np.log(problem.particles.volume * jac)
        new = motion.Remesher(problem, algebra, motion.MovedProblems())(0.0, state, 1)
        err = np.abs(motion.fields_of(problem, new)[0, :, 0] - field(X[:, 0], X[:, 1]))
        edge = (X[:, 1] < 2.0 / n) | (X[:, 1] > 1 - 2.0 / n)
        errs.append(err.max())
        edges.append(err[edge].max())
        np.testing.assert_array_equal(motion.motion_of(problem, new)[:, :2], X)
    for e in (errs, edges):        # third order here, next to the walls too (1st order without the reflection)
        rates = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert (rates > 2.5).all(), (e, rates)

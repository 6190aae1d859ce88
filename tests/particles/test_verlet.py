"""Moving particles' operators from the kept candidate neighbours (particles/verlet.py) against the from-scratch ones."""
import numpy as np
import pytest
import scipy.sparse as sp

from ssph_core.contract.terms import Derivative, Laplacian
from ssph_core.engine.operators import OperatorCache
from ssph_core.engine.problem import Problem
from ssph_core.errors import SceneError
from ssph_core.methods.solvers import solve
from ssph_core.particles.spmm import SparseOperator
from ssph_core.particles.verlet import SKIN_FRACTION, box_ghost_candidates
from ssph_core.scene.loading import load_scene


def ghost_data(ghosts, f):
    """The ghosts' data terms Σ_s coef_s f(P_s m) of wall data f, shape (G, 1)."""
    values = f(ghosts.points.reshape(-1, ghosts.points.shape[-1])).reshape(ghosts.points.shape[0], ghosts.n)
    return np.einsum("gs,sg->g", ghosts.coef, values)[:, None]


def wall_f(points):
    return 1.0 + points[:, 0] + 2.0 * points[:, -1] ** 2


def moved_problem(name, n, jitter, seed=0, overrides=None):
    scene = load_scene(name, overrides={"particles.motion": "mean", "particles.n": n, "stochastic.order": 1,
                                        **(overrides or {})})
    problem = Problem(scene)
    p = problem.particles
    rng = np.random.default_rng(seed)
    spacing = (p.upper - p.lower) / np.asarray(n, float)
    x = p.x + rng.uniform(-jitter, jitter, p.x.shape) * spacing
    walls = ~p.periodic
    x = np.where(walls, np.clip(x, p.lower + 1e-3 * spacing, p.upper - 1e-3 * spacing), x)
    volume = p.volume * rng.uniform(0.8, 1.2, p.n)
    return problem, x, volume


def assert_same_operator(slow, fast, slow_ghosts, fast_ghosts, u):
    """Equal applied to fields with zero and with non-zero wall data, and on products (raw and ghost parts)."""
    scale = np.abs(slow @ u).max()
    np.testing.assert_allclose(fast @ u, slow @ u, rtol=0, atol=1e-13 * scale)
    if slow_ghosts is None:
        return
    ds = slow.apply(u, ghost_data(slow_ghosts, wall_f) * np.ones((1, u.shape[1])))
    df = fast.apply(u, ghost_data(fast_ghosts, wall_f) * np.ones((1, u.shape[1])))
    np.testing.assert_allclose(df, ds, rtol=0, atol=1e-13 * np.abs(ds).max())
    ps = slow.apply_product(u, wall_f(slow_ghosts.x)[:, None] * np.ones((1, u.shape[1])))
    pf = fast.apply_product(u, wall_f(fast_ghosts.x)[:, None] * np.ones((1, u.shape[1])))
    np.testing.assert_allclose(pf, ps, rtol=0, atol=1e-13 * np.abs(ps).max())


@pytest.mark.parametrize("name, n, extra", [
    ("burgers2d-random-viscosity", [20, 20], {}),                     # walls, corners
    ("burgers1d-random-ic", [64], {}),                                 # periodic
    ("burgers1d-random-ic", [64], {"particles.h": "adaptive"}),        # per-pair h
    ("burgers2d-random-viscosity", [12, 20], {"particles.correction": False}),
])
def test_operators_equal_the_from_scratch_ones_on_moved_particles(name, n, extra):
    problem, x, volume = moved_problem(name, n, jitter=0.35, overrides=extra)
    slow = problem.moved(x, volume).operators               # no track: everything from scratch
    moved = problem.moved(x, volume, track="test")
    fast = moved.operators
    assert fast.stencil is not None and slow.stencil is None
    u = np.random.default_rng(1).standard_normal((problem.particles.n, 3))
    for a in range(problem.scene.dim):
        assert_same_operator(slow.gradient()[a], fast.gradient()[a], slow.ghosts(), fast.ghosts(), u)
        assert_same_operator(slow.gradient()[a], fast.fast_operator(Derivative(("u",), a)), slow.ghosts(),
                             fast.ghosts(), u)
    lap = Laplacian(("u",))
    assert_same_operator(slow.derivative_matrix(lap), fast.derivative_matrix(lap), slow.ghosts(), fast.ghosts(), u)
    assert_same_operator(slow.derivative_matrix(lap), fast.fast_operator(lap, 1.0), slow.ghosts(), fast.ghosts(), u)
    scaled = fast.fast_operator(lap, 0.25)          # with walls: the unscaled one's folded values, scaled
    assert_same_operator(slow.fast_operator(lap, 0.25), scaled, slow.ghosts(), fast.ghosts(), u)
    np.testing.assert_allclose(scaled @ u, 0.25 * (slow.derivative_matrix(lap) @ u), rtol=0,
                               atol=1e-13 * np.abs(slow.derivative_matrix(lap) @ u).max())
    # the shifting's concentration gradient Σ_j ∇_i W_ij (real and ghost neighbours)
    sums = slow.kernel_gradient_sums()
    np.testing.assert_allclose(fast.kernel_gradient_sums(), sums, rtol=0, atol=1e-12 * np.abs(sums).max())
    assert sums.shape == (problem.particles.n, problem.scene.dim) and np.abs(sums).max() > 0
    # the pairs inside the support are the same set
    sp_, fp = slow.pairs(), fast.pairs()
    n_all = slow.all_particles().n
    assert fp.i.size == sp_.i.size and np.all(fp.r < fast.kernel.support * fast.particles.h)
    if slow.ghosts() is None:
        assert set(zip(sp_.i.tolist(), sp_.j.tolist())) == set(zip(fp.i.tolist(), fp.j.tolist()))
    assert n_all >= problem.particles.n


def test_the_candidates_are_kept_while_valid_and_found_again_after():
    problem, x, volume = moved_problem("burgers2d-random-viscosity", [16, 16], jitter=0.0)
    stencil = problem.operators.moving_stencil("keep")
    p = problem.particles
    reach = SKIN_FRACTION * problem.operators.kernel.support * p.h
    u = np.random.default_rng(2).standard_normal((p.n, 2))
    direction = np.random.default_rng(3).standard_normal(p.x.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    for step, size in enumerate([0.0, 0.2, 0.45, 0.6, 0.9]):      # moves in units of the skin
        xs = np.clip(p.x + size * reach * direction, p.lower + 1e-9, p.upper - 1e-9)
        fast = problem.moved(xs, track="keep").operators
        slow = problem.moved(xs).operators
        assert_same_operator(slow.gradient()[0], fast.gradient()[0], slow.ghosts(), fast.ghosts(), u)
        lap = Laplacian(("u",))
        assert_same_operator(slow.derivative_matrix(lap), fast.derivative_matrix(lap), slow.ghosts(),
                             fast.ghosts(), u)
        # half the skin from the reference positions at most (0 → 0.45: kept; 0.6: found again at 0.6, ...)
        assert stencil.rebuilds == {0: 1, 1: 1, 2: 1, 3: 2, 4: 2}[step], (step, stencil.rebuilds)


def test_box_ghost_candidates_cover_faces_edges_and_corners():
    x = np.array([[0.05, 0.5, 0.5], [0.05, 0.05, 0.5], [0.05, 0.05, 0.95], [0.5, 0.5, 0.5]])
    mirror, faces = box_ghost_candidates(x, np.zeros(3), np.ones(3), [True, True, True], 0.1)
    by_particle = {k: sorted(map(tuple, faces[mirror == k].tolist())) for k in range(4)}
    assert by_particle[0] == [(-1, 0, 0)]
    assert len(by_particle[1]) == 3 and (-1, -1, 0) in by_particle[1]
    assert len(by_particle[2]) == 7 and (-1, -1, 1) in by_particle[2]      # 3 faces, 3 edges, the corner
    assert by_particle[3] == []


def test_a_particle_without_enough_neighbours_is_refused_with_the_scene_error():
    problem, x, volume = moved_problem("burgers2d-random-viscosity", [16, 16], jitter=0.0)
    near = np.linalg.norm(x - [0.5, 0.5], axis=1) < 0.3
    x[near, 1] = 0.5                                     # the particles near (0.5, 0.5) all on one line
    with pytest.raises(SceneError, match="particle .* too few neighbours .*particles.h_factor"):
        problem.moved(x, volume).operators.gradient()    # as from scratch
    with pytest.raises(SceneError, match="particle .* too few neighbours .*particles.h_factor"):
        problem.moved(x, volume, track="t").operators.gradient()
    plain, _, _ = moved_problem("burgers2d-random-viscosity", [16, 16], jitter=0.0,
                                overrides={"particles.correction": False})
    for track in (None, "t"):                            # no correction matrix: the Laplacian's normalisation
        with pytest.raises(SceneError, match="Brookshaw Laplacian of moved particles"):
            plain.moved(x, volume, track=track).operators.derivative_matrix(Laplacian(("u",)))


def test_moving_runs_equal_with_and_without_the_kept_candidates(monkeypatch):
    """The whole moving run (walls, random viscosity, Strang splitting) is the from-scratch one to rounding."""
    over = {"particles.motion": "mean", "particles.n": [16, 16], "stochastic.order": 2, "time.t_end": 0.03,
            "time.snapshots": 2}
    fast = solve(load_scene("burgers2d-random-viscosity", overrides=over))
    assert "neighbours:verlet" in fast.meta["problem"]["built"]
    monkeypatch.setattr(OperatorCache, "moving_stencil", lambda self, track: None)
    slow = solve(load_scene("burgers2d-random-viscosity", overrides=over))
    assert "neighbours:verlet" not in slow.meta["problem"]["built"]
    np.testing.assert_allclose(fast.coeffs, slow.coeffs, rtol=0, atol=1e-12 * np.abs(slow.coeffs).max())
    np.testing.assert_allclose(fast.positions, slow.positions, rtol=0, atol=1e-13)


def test_sparse_operator_from_csr_arrays_is_the_matrix():
    mat = sp.random(30, 40, density=0.2, random_state=4, format="csr")
    mat.sort_indices()
    op = SparseOperator.from_csr(mat.indptr.astype(np.int64), mat.indices.astype(np.int32), mat.data.copy(),
                                 mat.shape)
    x = np.random.default_rng(5).standard_normal((40, 7))
    np.testing.assert_allclose(op @ x, mat @ x, rtol=0, atol=1e-13)
    np.testing.assert_allclose(op @ x[:, 0], mat @ x[:, 0], rtol=0, atol=1e-13)
    assert (op.matrix != mat).nnz == 0 and op.nnz == mat.nnz


@pytest.mark.parametrize("name", ["cubic_spline", "quintic", "wendland_c2"])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_ratios_in_numba_are_the_kernels_own(name, dim):
    """W'(r)/r of the built-in kernels as the build evaluates them, against kernels.py (and its r = 0 limit)."""
    from ssph_core.particles.kernels import BUILTIN_KERNELS, normalisation
    from ssph_core.particles.verlet import _KERNEL_KINDS, _ratios
    kernel, h = BUILTIN_KERNELS[name], 0.037
    r = np.concatenate([[0.0], np.linspace(1e-3 * h, 1.2 * kernel.support * h, 997)])
    got = _ratios(r, _KERNEL_KINDS[name], normalisation(kernel.sigma[dim], h, dim + 1), h, dim)
    want = kernel.dW(r, h, dim) / np.where(r > 0, r, 1.0)
    want[0] = kernel.dW(1e-8 * h, h, dim) / (1e-8 * h)
    np.testing.assert_allclose(got[1:], want[1:], rtol=1e-10, atol=1e-12 * np.abs(want).max())
    # at r = 0 (a particle on a wall and its ghost) the quintic's f'(q) cancels to rounding in both
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5)


def test_particles_on_walls_and_corners_get_the_ghosts_of_the_from_scratch_rule():
    """A particle on a face, at a corner, or 1e-12 from one: the face that owns a coincident ghost keeps it."""
    problem, x, volume = moved_problem("burgers2d-random-viscosity", [12, 12], jitter=0.3)
    x[:5, 0] = 0.0
    x[5:10, 1] = 1.0
    x[10], x[11], x[12] = [0.0, 0.0], [1.0, 1.0], [1e-12, 1e-12]
    slow, fast = problem.moved(x, volume).operators, problem.moved(x, volume, track="t").operators
    u = np.random.default_rng(6).standard_normal((problem.particles.n, 2))
    for a in range(2):
        assert_same_operator(slow.gradient()[a], fast.gradient()[a], slow.ghosts(), fast.ghosts(), u)
    lap = Laplacian(("u",))
    assert_same_operator(slow.derivative_matrix(lap), fast.derivative_matrix(lap), slow.ghosts(), fast.ghosts(), u)
    sums = slow.kernel_gradient_sums()  # the shifting's concentration gradient: no zero-volume ghost counted
    np.testing.assert_allclose(fast.kernel_gradient_sums(), sums, rtol=0, atol=1e-12 * np.abs(sums).max())
    ghosts = fast.ghosts()
    for k in (10, 11, 12):              # one coincident ghost made (the others have no volume), as from scratch
        assert np.count_nonzero(ghosts.volume[ghosts.mirror == k]) == np.count_nonzero(slow.ghosts().mirror == k)

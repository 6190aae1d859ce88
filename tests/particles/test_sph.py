import numpy as np
from hypothesis import given, settings, strategies as st

from ssph_core.particles import sph
from ssph_core.particles.kernels import BUILTIN_KERNELS


def jittered(dim, n, jitter, seed, periodic):
    p = sph.lattice([n] * dim, [0.0] * dim, [1.0] * dim, [periodic] * dim, 1.3)
    rng = np.random.default_rng(seed)
    p.x = p.x + jitter * (1.0 / n) * (rng.random(p.x.shape) - 0.5)
    p.x = np.clip(p.x, 1e-9, 1 - 1e-9)
    return p


particle_sets = st.tuples(st.sampled_from([1, 2, 3]), st.floats(0.0, 0.4), st.integers(0, 10**6),
                          st.sampled_from(sorted(BUILTIN_KERNELS)))


@settings(max_examples=25, deadline=None)
@given(case=particle_sets, periodic=st.booleans(), correction=st.booleans())
def test_constants_map_to_zero(case, periodic, correction):
    dim, jitter, seed, kname = case
    n = {1: 40, 2: 12, 3: 6}[dim]
    p = jittered(dim, n, jitter, seed, periodic)
    for g in sph.gradient(p, BUILTIN_KERNELS[kname], correction=correction):
        assert np.abs(g @ np.full(p.n, 3.7)).max() < 1e-10


@settings(max_examples=25, deadline=None)
@given(case=particle_sets, slope=st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_corrected_gradient_is_exact_on_linear_fields(case, slope):
    dim, jitter, seed, kname = case
    n = {1: 40, 2: 12, 3: 6}[dim]
    p = jittered(dim, n, jitter, seed, periodic=False)   # walls: boundary particles included
    g = np.array(slope[:dim])
    u = p.x @ g + 1.0
    for a, mat in enumerate(sph.gradient(p, BUILTIN_KERNELS[kname], correction=True)):
        assert np.allclose(mat @ u, g[a], atol=1e-8 * (1 + abs(g[a])))


def test_uncorrected_gradient_underestimates_near_walls_and_correction_fixes_it():
    p = sph.lattice([64], [0.0], [1.0], [False], 1.2)
    k = BUILTIN_KERNELS["cubic_spline"]
    raw = sph.gradient(p, k, correction=False)[0] @ p.x[:, 0]
    fixed = sph.gradient(p, k, correction=True)[0] @ p.x[:, 0]
    assert abs(raw[0] - 1.0) > 0.2          # one-sided support at the wall
    assert np.allclose(fixed, 1.0)


def test_periodic_gradient_of_sine_converges():
    errs = []
    for n in (64, 128, 256):
        p = sph.lattice([n], [0.0], [1.0], [True], 1.2)
        g = sph.gradient(p, BUILTIN_KERNELS["cubic_spline"], correction=True)[0]
        x = p.x[:, 0]
        errs.append(np.abs(g @ np.sin(2 * np.pi * x) - 2 * np.pi * np.cos(2 * np.pi * x)).max())
    assert errs[0] / errs[2] > 10     # second order: 16x over two doublings


def test_result_independent_of_particle_order():
    p = jittered(2, 10, 0.3, 1, periodic=False)
    k = BUILTIN_KERNELS["wendland_c2"]
    u = np.sin(3 * p.x[:, 0]) * np.cos(2 * p.x[:, 1])
    ref = [g @ u for g in sph.gradient(p, k)]
    perm = np.random.default_rng(0).permutation(p.n)
    q = sph.ParticleSet(p.x[perm], p.volume[perm], p.h, p.lower, p.upper, p.periodic)
    out = [g @ u[perm] for g in sph.gradient(q, k)]
    for a in range(2):
        assert np.allclose(out[a], ref[a][perm])


def test_normalised_brookshaw_laplacian_is_exact_on_quadratics_and_converges():
    k = BUILTIN_KERNELS["cubic_spline"]
    p = jittered(2, 12, 0.0, 0, periodic=True)
    lap = sph.laplacian_brookshaw(p, k)
    assert np.abs(lap @ np.ones(p.n)).max() < 1e-9
    errs = []
    for n in (64, 128, 256):
        q = sph.lattice([n], [0.0], [1.0], [True], 1.2)
        x = q.x[:, 0]
        u = np.sin(2 * np.pi * x)
        errs.append(np.abs(sph.laplacian_brookshaw(q, k) @ u + (2 * np.pi) ** 2 * u).max() / (2 * np.pi) ** 2)
    assert errs[0] / errs[2] > 12 and errs[1] < 1e-3
    raw = sph.laplacian_brookshaw(q, k, normalise=False)
    assert np.abs(raw @ u + (2 * np.pi) ** 2 * u).max() / (2 * np.pi) ** 2 > 1e-2

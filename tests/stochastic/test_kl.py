import numpy as np
import pytest

from ssph_core.particles import sph
from ssph_core.errors import SceneError
from ssph_core.stochastic.kl import COVARIANCES, karhunen_loeve


@pytest.mark.parametrize("cov", sorted(COVARIANCES))
def test_reconstruction_error_falls_with_modes(cov):
    p = sph.lattice([200], [0.0], [1.0], [True], 1.2)
    x = p.x
    d = np.abs(x - x.T)
    full = 0.5 * COVARIANCES[cov](d, 0.1)
    errs, captured = [], []
    for m in (2, 5, 10, 20, 40):
        kl = karhunen_loeve(x, p.volume, 0.5, 0.1, cov, modes=m)
        errs.append(np.linalg.norm(kl.modes @ kl.modes.T - full) / np.linalg.norm(full))
        captured.append(kl.captured)
    assert all(a > b for a, b in zip(errs, errs[1:]))
    assert all(a < b for a, b in zip(captured, captured[1:])) and captured[-1] <= 1.0
    # the eigenfunctions are orthonormal in the volume-weighted inner product
    psi = kl.modes / np.sqrt(kl.eigenvalues)
    assert np.allclose(psi.T @ (p.volume[:, None] * psi), np.eye(psi.shape[1]), atol=1e-8)


def test_energy_threshold_and_paper_claim():
    p = sph.lattice([512], [0.0], [1.0], [True], 1.2)
    five = karhunen_loeve(p.x, p.volume, 1e-3, 0.01, modes=5)
    assert five.captured < 0.2          # the paper's "5 modes ≈ 95 %" does not hold at ℓ = 0.01
    e95 = karhunen_loeve(p.x, p.volume, 1e-3, 0.01, energy=0.95)
    assert e95.captured >= 0.95 and e95.modes.shape[1] > 50
    fewer = karhunen_loeve(p.x, p.volume, 1e-3, 0.01, modes=e95.modes.shape[1] - 1)
    assert fewer.captured < 0.95


def test_bad_requests_are_scene_errors():
    p = sph.lattice([20], [0.0], [1.0], [True], 1.2)
    with pytest.raises(SceneError, match="covariance"):
        karhunen_loeve(p.x, p.volume, 1.0, 0.1, "matern", modes=2)
    with pytest.raises(SceneError, match="modes"):
        karhunen_loeve(p.x, p.volume, 1.0, 0.1, modes=50)


def test_kronecker_path_on_a_2d_lattice_matches_the_dense_solve():
    p = sph.lattice([24, 20], [0.0, 0.0], [1.0, 0.5], [False, False], 1.2)
    dense = karhunen_loeve(p.x, p.volume, 0.3, 0.2, modes=12)
    kron = karhunen_loeve(p.x, p.volume, 0.3, 0.2, modes=12, lattice=(24, 20))
    assert np.allclose(kron.eigenvalues, dense.eigenvalues, rtol=1e-8)
    assert np.allclose(kron.modes @ kron.modes.T, dense.modes @ dense.modes.T, atol=1e-8)
    assert kron.captured == pytest.approx(dense.captured)


def test_large_lattices_use_the_kronecker_path():
    p = sph.lattice([80, 80], [0.0, 0.0], [1.0, 1.0], [False, False], 1.2)     # 6400 > DENSE_LIMIT
    kl = karhunen_loeve(p.x, p.volume, 1.0, 0.3, energy=0.95, lattice=(80, 80))
    assert kl.captured >= 0.95 and kl.modes.shape == (6400, kl.eigenvalues.size)
    with pytest.raises(SceneError, match="sparse"):
        karhunen_loeve(p.x, p.volume, 1.0, 0.3, "exponential", modes=3, lattice=(80, 80))

"""Paper-resolution checks (J = 512, dt = 1e-3, T = 0.5).  Marked slow: `python -m pytest -m slow`."""
import numpy as np
import pytest

import ssph_core
from ssph_core.methods.reference import errors, mc_band

pytestmark = pytest.mark.slow


def test_advection_gaussian_meets_1e_4():
    scene = ssph_core.load_scene("advection-gaussian")
    e = errors(ssph_core.solve(scene), ssph_core.exact(scene, last_only=True))
    assert e["mean"] <= 1e-4 and e["std"] <= 1e-4


def test_advection_lognormal_meets_1e_3():
    """c = exp(0.06 + 0.1 ξ) (chaospy's LogNormal(0.06, 0.1)) at the paper's q = 5, dt = 1e-3, RK4."""
    scene = ssph_core.load_scene("advection-lognormal")
    e = errors(ssph_core.solve(scene), ssph_core.exact(scene, last_only=True))
    assert e["mean"] <= 1e-3 and e["std"] <= 1e-3


def test_heavy_tailed_lognormal_mean_and_the_hermite_truncation_floor():
    scene = ssph_core.load_scene("advection-lognormal-heavy")
    e = errors(ssph_core.solve(scene), ssph_core.exact(scene, last_only=True))
    assert e["mean"] <= 3e-3
    # std is bounded below by the Hermite truncation of the exact solution (5.6e-2 at q = 5)
    assert 0.05 <= e["std"] <= 0.12


@pytest.mark.parametrize("name", ["advection-random-ic", "advection-random-field"])
def test_random_initial_data_within_monte_carlo_band(name):
    scene = ssph_core.load_scene(name)
    sol = ssph_core.solve(scene)
    mc = ssph_core.monte_carlo(scene, samples=5000, seed=0)
    band = mc_band(mc)
    e = errors(sol, mc)
    assert e["mean"] <= 2 * band["mean"] and e["std"] <= 2 * band["std"]
    ref = ssph_core.exact(scene, last_only=True)
    assert errors(sol, ref)["mean"] < 1e-4 and errors(sol, ref)["std"] < 3e-3


def test_burgers_before_shocks_meets_1e_2():
    scene = ssph_core.load_scene("burgers1d-random-ic", {"time.t_end": 0.2})
    e = errors(ssph_core.solve(scene), ssph_core.exact(scene, last_only=True))
    assert e["mean"] <= 1e-2 and e["std"] <= 1e-2


def test_burgers_through_shocks_against_stabilised_monte_carlo():
    scene = ssph_core.load_scene("burgers1d-random-ic")
    sol = ssph_core.solve(scene)
    mc = ssph_core.monte_carlo(scene, samples=5000, seed=0)
    assert np.all(np.isfinite(mc.mean)) and np.all(np.isfinite(sol.std))
    band = mc_band(mc)
    e = errors(sol, mc)
    assert e["mean"] <= max(2 * band["mean"], 2e-2) and e["std"] <= max(2 * band["std"], 2e-2)

"""The example plugin's own tests, written with ssph's testing kit."""
from ssph_core import testing
from ssph_core.contract.registry import registry


def test_registered_through_the_entry_point():
    reg = registry()
    assert "heat" in reg.entries["operators"]
    assert "ssph-heat" in reg.entries["operators"]["heat"].origin
    assert "heat-random-diffusivity" in reg.entries["scenes"]


def test_matches_the_exact_solution():
    e = testing.check_exact("heat-random-diffusivity", mean_tol=2e-3, std_tol=1e-2)
    assert e["mean"] < 2e-3


def test_kit_properties():
    testing.check_deterministic_reduction("heat-random-diffusivity")
    testing.check_galerkin_projection("heat-random-diffusivity")
    testing.check_particle_order("heat-random-diffusivity")

"""The Fisher–KPP example plugin's own tests: ssph's testing kit against an independent solver.

Fisher–KPP with a sine initial condition has no closed form, so ``check_exact``
cannot judge it; ``check_against_reference`` compares S-SPH with the package's
Fourier pseudo-spectral solver (numpy FFT + scipy ``solve_ivp``), integrated over
r by Gauss–Legendre quadrature in the kit.  The tests run whether or not the
package is installed: it is imported from next to this folder and registered
inline with ``activate`` (which drops entry-point plugins, so no duplicate).
"""
import importlib.metadata
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ssph_fisher  # noqa: E402
from ssph_fisher import SCENE  # noqa: E402
from ssph_fisher.planted_bugs import MEAN_TOL, ORDERS, STD_TOL  # noqa: E402
from ssph_fisher.reference import make_solver  # noqa: E402

import ssph_core  # noqa: E402
from ssph_core import testing  # noqa: E402
from ssph_core.contract.registry import activate, registry  # noqa: E402


@pytest.fixture
def fisher():
    """The plugin registered inline (installed or not) and its small scene."""
    with activate(ssph_fisher):
        yield ssph_core.load_scene(str(SCENE))


def _installed() -> bool:
    try:
        importlib.metadata.distribution("ssph-fisher")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


@pytest.mark.skipif(not _installed(), reason="ssph-fisher is not installed (pip install -e docs/examples/ssph-fisher)")
def test_registered_through_the_entry_point():
    reg = registry()
    assert "fisher-kpp" in reg.entries["operators"]
    assert "ssph-fisher" in reg.entries["operators"]["fisher-kpp"].origin
    assert "fisher-kpp-random-rate" in reg.entries["scenes"]


def test_matches_the_independent_reference_at_every_order(fisher):
    e = testing.check_against_reference(fisher, make_solver(), orders=ORDERS, mean_tol=MEAN_TOL, std_tol=STD_TOL,
                                        vectorized=True)
    print(e)
    assert set(e) == set(ORDERS)
    assert e[2]["std"] < e[1]["std"] / 5          # the order-1 truncation error of the std is visible
    assert max(v["mean"] for v in e.values()) < MEAN_TOL


def test_the_reference_itself_is_converged(fisher):
    """Grid, ODE tolerance and Gauss points of the reference are far below the tolerances of the check."""
    base = testing.reference_statistics(fisher, make_solver(), vectorized=True)
    fine = testing.reference_statistics(fisher, make_solver(modes=128), points=20, vectorized=True)
    assert base.meta["quadrature_points"] == 12 and fine.meta["quadrature_points"] == 20
    assert np.abs(base.mean - fine.mean).max() < 1e-10 and np.abs(base.std - fine.std).max() < 1e-10
    assert 0.04 < float(base.std.mean()) < 0.06                  # r's spread reaches the solution


def test_one_sample_per_call_is_the_vectorised_form(fisher):
    solver = make_solver()
    one = testing.reference_statistics(fisher, solver, points=5)
    batch = testing.reference_statistics(fisher, solver, points=5, vectorized=True)
    np.testing.assert_allclose(one.mean, batch.mean, atol=1e-11)
    np.testing.assert_allclose(one.std, batch.std, atol=1e-11)


def test_kit_properties(fisher):
    report = testing.check_galerkin_projection(fisher)
    assert "u: -1 * r * u * u" in report["truncated"] and not report["skipped"]    # degree 3: checked, not skipped
    assert "u: r * u" in report["pointwise"]
    testing.check_deterministic_reduction(fisher)
    testing.check_linear_fields(fisher)
    testing.check_particle_order(fisher)
    testing.check_kernels([fisher.data["particles"]["kernel"]])

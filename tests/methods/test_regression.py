"""Regression chaos (least squares on the S-SPH basis): exact where the response is a polynomial, a peer elsewhere."""
import numpy as np
import pytest

import ssph_core
from ssph_core import SSPHError


def test_a_polynomial_response_is_recovered_to_round_off(small):
    """u = α sin 2π(x + c t) with c fixed is linear in α: order 1 least squares on 2 samples is exact, and the
    coefficients equal S-SPH's (the same discretisation, Galerkin-exact for a linear response)."""
    scene = small("advection-random-ic", stochastic__order=1, **{
        "initial.u": "alpha * sin(2*pi*x)", "parameters.c": 0.06})
    reg = ssph_core.regression(scene)
    ssph = ssph_core.solve(scene)
    assert reg.meta["samples"] == 4 and reg.meta["residual"] < 1e-12     # P = 2 (1, α): 2 × 2 samples
    assert reg.meta["method"] == "regression" and reg.meta["sampling"] == "sobol"
    np.testing.assert_allclose(reg.coeffs, ssph.coeffs, rtol=0, atol=1e-10)
    assert set(reg.sobol_summary("first")) == {"alpha"}


@pytest.mark.parametrize("sampling", ["sobol", "halton", "lhs", "random"])
def test_regression_approximates_the_statistics(small, sampling):
    scene = small("advection-gaussian", stochastic__order=3)
    reg = ssph_core.regression(scene, sampling=sampling, seed=3)
    e = ssph_core.errors(reg, ssph_core.exact(scene, last_only=True))
    assert e["mean"] < 1e-2 and e["std"] < 5e-2, e
    assert reg.coeffs.shape[-1] == 4 and reg.meta["samples"] == 8 and np.isfinite(reg.meta["condition"])
    again = ssph_core.regression(scene, sampling=sampling, seed=3)
    np.testing.assert_array_equal(again.coeffs, reg.coeffs)


def test_more_samples_fit_better(small):
    scene = small("advection-gaussian", stochastic__order=4)
    ref = ssph_core.exact(scene, last_only=True)
    coarse = ssph_core.errors(ssph_core.regression(scene, oversampling=1.0), ref)
    fine = ssph_core.errors(ssph_core.regression(scene, oversampling=8.0), ref)
    assert fine["std"] < coarse["std"]


@pytest.mark.parametrize("kwargs, message", [({"oversampling": 0.5}, "oversampling = 0.5"),
                                             ({"sampling": "grid"}, "sampling = 'grid'"),
                                             ({"seed": -1}, "seed")])
def test_bad_arguments(small, kwargs, message):
    with pytest.raises(SSPHError, match=message):
        ssph_core.regression(small("advection-gaussian"), **kwargs)


def test_compare_lists_regression_beside_collocation(small):
    from ssph_core.methods.compare import compare
    out = compare(small("advection-gaussian", stochastic__order=2), samples=20, orders=[2])
    assert out["regression"]["method"] == "regression" and out["regression"]["samples"] == 6
    assert "error_mean" in out["regression"]


def test_the_memory_estimate_bounds_the_fit_peak():
    """The estimate the run is refused by covers what the fit allocates: every sample's snapshots, lstsq's own
    copy of them and the residual (the estimate before counted them once: 22.9 MB against a 33.9 MB peak here)."""
    import tracemalloc
    from ssph_core.engine.resources import regression_bytes
    scene = ssph_core.load_scene("advection-gaussian", {"stochastic.order": 4, "particles.n": [128],
                                                        "time.snapshots": 50})
    ssph_core.regression(scene)                              # compiled and cached outside the measurement
    tracemalloc.start()
    try:
        reg = ssph_core.regression(scene, oversampling=40.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    estimate = regression_bytes(1, 128, 1000, reg.meta["samples"], reg.coeffs.shape[-1], 50)
    assert reg.meta["samples"] == 200 and 0.5 * estimate < peak <= estimate, (peak, estimate)

"""The time march holds BLAS to one thread (engine/blas.py): its idle workers would spin on the kernels' cores."""
import numpy as np
from threadpoolctl import threadpool_info

from ssph_core.engine.integrate import heun, integrate


def _blas_threads() -> set:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


def test_integrate_runs_its_steps_on_one_blas_thread_and_restores_the_limit_after():
    seen = []

    def rhs(t, u):
        seen.append(_blas_threads())
        return -u

    before = _blas_threads()
    out = integrate(rhs, np.ones((1, 4, 1)), heun, 0.1, 3, np.array([0, 3]), ("u",))
    assert seen and all(s == {1} for s in seen)
    assert _blas_threads() == before
    np.testing.assert_allclose(out[-1], (1 - 0.1 + 0.005) ** 3)

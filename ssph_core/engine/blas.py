"""BLAS held to one thread while numba's parallel kernels run (``one_blas_thread``).

After each multi-threaded BLAS call OpenBLAS's idle workers busy-wait (about
0.1 s) and take the cores from the numba kernels that follow: on 2 cores the
2-D derivative-and-product kernel at 128² ran in 26 ms alone and in 47–57 ms
right after a 300 × 300 matrix product (docs/stability.md#moving-particles).
The time march (:func:`~.integrate.integrate`) and ARPACK's estimates
(:func:`~.stability.spectral_radius`) run inside this context.  The Galerkin
products and SPH operators are numba's; what a step still gives BLAS, the dense
node transforms of ``stochastic.products = "quadrature"``, runs on one thread
then (``burgers2d-fourier-ic`` at 64², q = 2, to t = 0.05: 13.5 and 23.8 s
against 16.1 and 17.1 s before, inside this machine's noise; not measured apart).
"""
from __future__ import annotations

_CONTROLLER = []        # the process's threadpoolctl controller, made on first use (~0.4 ms to find the libraries)


def one_blas_thread():
    """A context manager in which BLAS runs on one thread (threadpoolctl); restores the previous limits on exit."""
    if not _CONTROLLER:
        from threadpoolctl import ThreadpoolController
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")

"""The core's own kernels, stochastic bases and integrators, registered as a plugin."""
from .stochastic.basis import askey_germ, uniform_germ
from .contract.hookspecs import hookimpl
from .engine.integrate import BUILTIN_INTEGRATORS
from .particles.kernels import BUILTIN_KERNELS


@hookimpl
def ssph_kernels():
    """The built-in SPH kernels.

    Returns
    -------
    list of Kernel
        The values of ``BUILTIN_KERNELS`` (cubic spline, Wendland C2, quintic).
    """
    return list(BUILTIN_KERNELS.values())


@hookimpl
def ssph_bases():
    """The germ builders: ``"askey"`` (the default) and ``"uniform"`` (every input through its inverse CDF).

    Returns
    -------
    dict
        ``{"askey": askey_germ, "uniform": uniform_germ}``.
    """
    return {"askey": askey_germ, "uniform": uniform_germ}


@hookimpl
def ssph_integrators():
    """Heun (Alg. 3), SSP-RK3 and RK4.

    Returns
    -------
    dict
        A copy of ``BUILTIN_INTEGRATORS``: name to step function.
    """
    return dict(BUILTIN_INTEGRATORS)

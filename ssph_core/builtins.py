"""The core's own kernels, stochastic bases and integrators, registered as a plugin."""
from .stochastic.basis import askey_germ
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
    """The default germ builder, under the name ``"askey"``.

    Returns
    -------
    dict
        ``{"askey": askey_germ}``.
    """
    return {"askey": askey_germ}


@hookimpl
def ssph_integrators():
    """Heun (Alg. 3), SSP-RK3 and RK4.

    Returns
    -------
    dict
        A copy of ``BUILTIN_INTEGRATORS``: name to step function.
    """
    return dict(BUILTIN_INTEGRATORS)

"""The core's own kernels, stochastic bases and integrators, registered as a plugin."""
from .stochastic.basis import askey_germ
from .contract.hookspecs import hookimpl
from .engine.integrate import BUILTIN_INTEGRATORS
from .particles.kernels import BUILTIN_KERNELS


@hookimpl
def ssph_kernels():
    return list(BUILTIN_KERNELS.values())


@hookimpl
def ssph_bases():
    return {"askey": askey_germ}


@hookimpl
def ssph_integrators():
    return dict(BUILTIN_INTEGRATORS)

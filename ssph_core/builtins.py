"""The core's own kernels, stochastic bases and integrators, registered as a plugin."""
from .basis import askey_germ
from .hookspecs import hookimpl
from .integrate import BUILTIN_INTEGRATORS
from .kernels import BUILTIN_KERNELS


@hookimpl
def ssph_kernels():
    return list(BUILTIN_KERNELS.values())


@hookimpl
def ssph_bases():
    return {"askey": askey_germ}


@hookimpl
def ssph_integrators():
    return dict(BUILTIN_INTEGRATORS)

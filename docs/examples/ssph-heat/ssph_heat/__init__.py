"""ssph-heat: the heat equation ``u_t = κ Δu`` with a random diffusivity κ.

A complete third-party plugin: one operator (declared terms and an exact
solution per sample) and one scene, registered through the ``ssph``
entry-point group (see this package's pyproject.toml).
"""
from pathlib import Path

import numpy as np

from ssph_core import Field, hookimpl, laplacian, Operator, Param


class Heat(Operator):
    """``u_t = κ Δu``; for ``u0 = A sin(kx)`` the exact solution is ``A e^{-κ k² t} sin(kx)``."""

    name = "heat"
    fields = ("u",)
    parameters = {"kappa": None, "k": 2 * np.pi}
    dims = (1,)
    description = "u_t = kappa u_xx (example plugin ssph-heat), periodic; exact for u0 = sin(k x)"

    def rhs(self):
        return {"u": Param("kappa") * laplacian(Field("u"))}

    def exact(self, x, t, values, initial):
        # valid for an initial condition that is a single Fourier mode of wavenumber k
        return {"u": initial["u"](x=x[:, :1]) * np.exp(-values["kappa"] * values["k"] ** 2 * t)}


@hookimpl
def ssph_operators():
    return [Heat]


@hookimpl
def ssph_scenes():
    return {p.stem: str(p) for p in sorted((Path(__file__).parent / "scenes").glob("*.toml"))}

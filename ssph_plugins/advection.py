"""Linear advection ``u_t = c u_x`` (paper Eq. 31) as an ssph plugin.

The speed ``c`` may be a constant, a random input (Gaussian, lognormal, ...)
or an expression of inputs; the core turns it into the Galerkin matrix
``E[c Φ_i Φ_l]`` (tridiagonal for a Gaussian c, dense for a lognormal one).
With this sign u0 is transported to the left: ``u(x, t) = u0(x + c t)``.
"""
from pathlib import Path

from ssph_core import dx, Field, hookimpl, Operator, Param

SCENES = Path(__file__).parent / "scenes"


class Advection(Operator):
    name = "advection"
    fields = ("u",)
    parameters = {"c": None}
    dims = (1,)
    velocity = ("-c",)         # u_t = c u_x transports with -c: particles.motion = "mean" moves them with -E[c]
    description = "u_t = c u_x (Eq. 31), periodic; u(x, t) = u0(x + c t)"

    def rhs(self):
        u, c = Field("u"), Param("c")
        return {"u": c * dx(u)}

    def exact(self, x, t, values, initial):
        return {"u": initial["u"](x=x[:, :1] + values["c"] * t)}


@hookimpl
def ssph_operators():
    return [Advection]


@hookimpl
def ssph_scenes():
    return {p.stem: str(p) for p in sorted(SCENES.glob("advection-*.toml"))}

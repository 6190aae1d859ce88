"""Diffusion ``u_t = κ Δu`` in 1-, 2- and 3-D as an ssph plugin, for domains of any shape.

κ is bound by the scene: a constant, a random input or a KL random field,
declared ``positive`` (the core refuses a field whose projected diffusivity
``E[κ Φ_i Φ_l]`` is not positive definite).  Walls, their Dirichlet data
(``[boundary]``, projected by Eq. 26) and any source term (``[forcing]``) are the
scene's; so is the exact solution (``[exact]``).  Its scenes are the
verification scenes of curved domains (docs/geometry.md): a disc and an annulus
with a closed-form solution, and a small 3-D ball.
"""
from pathlib import Path

from ssph_core import Field, hookimpl, laplacian, Operator, Param

SCENES = Path(__file__).parent / "scenes"


class Diffusion(Operator):
    """``u_t = κ Δu`` (Eq. 1 with a diffusion term only)."""

    name = "diffusion"
    fields = ("u",)
    parameters = {"kappa": 1.0}
    positive = ("kappa",)
    dims = (1, 2, 3)
    description = "u_t = kappa lap u in 1-, 2- or 3-D; kappa constant, random or a KL field; walls of any shape"

    def rhs(self):
        return {"u": Param("kappa") * laplacian(Field("u"))}


@hookimpl
def ssph_operators():
    return [Diffusion]


@hookimpl
def ssph_scenes():
    return {p.stem: str(p) for p in sorted(SCENES.glob("diffusion-*.toml"))}

"""2-D viscous Burgers ``u_t + u·∇u = ν Δu`` (paper Eq. 41–42) as an ssph plugin.

Declared right-hand side, for the velocity (u, v)::

    u_t = −u ∂x u − v ∂y u + ν Δu
    v_t = −u ∂x v − v ∂y v + ν Δv

ν is bound by the scene: a constant (the paper's ν̄ = 0.05), a random input,
or a KL random field ``ν(x, ξ) = ν̄ + Σ √λ_k ψ_k(x) ξ_k`` (Eq. 45).  The four
products are Galerkin-coupled through the triple tensor; the viscosity through
``E[ν Φ_i Φ_l]`` — which must be positive definite at every particle, or the
Galerkin system has growing modes: ν is declared ``positive`` and the core
refuses a field that is not.  Walls (u = 0, Eq. 42) are the scene's: ghost
particles (``domain.walls = "dirichlet"``), with any ``[boundary]`` data and
``[forcing]`` the scene gives (a manufactured solution uses both).
"""
from pathlib import Path

from ssph_core import dx, dy, Field, hookimpl, laplacian, Operator, Param

SCENES = Path(__file__).parent / "scenes"


class Burgers2D(Operator):
    name = "burgers2d"
    fields = ("u", "v")
    parameters = {"nu": 0.05}
    positive = ("nu",)
    dims = (2,)
    velocity = ("u", "v")          # particles.motion = "mean" moves the particles with its mean
    description = "u_t + u.grad u = nu lap u (Eq. 41), vector (u, v); nu constant, random or a KL field"

    def rhs(self):
        u, v, nu = Field("u"), Field("v"), Param("nu")
        return {"u": -u * dx(u) - v * dy(u) + nu * laplacian(u),
                "v": -u * dx(v) - v * dy(v) + nu * laplacian(v)}


@hookimpl
def ssph_operators():
    return [Burgers2D]


@hookimpl
def ssph_scenes():
    return {p.stem: str(p) for p in sorted(SCENES.glob("burgers2d-*.toml"))}

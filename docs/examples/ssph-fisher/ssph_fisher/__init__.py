"""ssph-fisher: Fisher–KPP ``u_t = D u_xx + r u (1 − u)`` with a random growth rate r.

A complete third-party plugin whose operator has no closed-form solution: the
operator declares its terms only (no ``exact``), and the plugin's tests compare
S-SPH against the package's own deterministic solver (:mod:`ssph_fisher.reference`,
Fourier pseudo-spectral, independent of ssph) through
``ssph_core.testing.check_against_reference``.  Registered through the ``ssph``
entry-point group (see this package's pyproject.toml).
"""
from pathlib import Path

from ssph_core import Field, hookimpl, laplacian, Operator, Param

SCENES = Path(__file__).parent / "scenes"
"""The folder of this plugin's scene files."""

SCENE = SCENES / "fisher-kpp-random-rate.toml"
"""The small scene the tests use (64 particles, t_end = 1, Uniform(0.5, 1.5) growth rate)."""


class FisherKPP(Operator):
    """``u_t = D u_xx + r u (1 − u)``: diffusion and logistic growth; no exact solution is declared."""

    name = "fisher-kpp"
    fields = ("u",)
    parameters = {"r": None, "D": 1e-3}
    dims = (1,)
    positive = ("D",)
    description = "u_t = D u_xx + r u (1 - u) (example plugin ssph-fisher), periodic; no closed form"

    def rhs(self):
        u, r, D = Field("u"), Param("r"), Param("D")
        return {"u": D * laplacian(u) + r * u - r * u * u}


@hookimpl
def ssph_operators():
    """The plugin's operators: :class:`FisherKPP`."""
    return [FisherKPP]


@hookimpl
def ssph_scenes():
    """The plugin's scenes, by name: the TOML files of ``scenes/``."""
    return {p.stem: str(p) for p in sorted(SCENES.glob("*.toml"))}

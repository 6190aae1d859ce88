"""1-D inviscid Burgers ``u_t + u u_x = 0`` (paper Eq. 35) as an ssph plugin.

Declared right-hand side::

    u_t = −u ∂u/∂x + ∂x(ν(u) ∂x u),   ν(u) = nu_linear + nu_quad u²

with the viscous term in the Cleary–Monaghan pair form
``Σ_j L_ij (ν_i + ν_j)/2 (u_j − u_i) = ½[ν Lu + L(νu) − u Lν]``, i.e.::

    nu_linear Δu + ½ nu_quad (u² Δu + Δ(u³) − u Δ(u²))

(L the SPH Laplacian).  The built-in scenes take ``ν(u) = C h (u² + a²)/(2a)``,
i.e. ``nu_linear = C h a / 2`` and ``nu_quad = C h / (2a)``.

The quadratic term is Galerkin-coupled through the triple tensor
``E[Φ_i Φ_j Φ_k]`` (paper App. B); Monte Carlo and collocation evaluate it
pointwise.  The second part is the shock stabilisation, a numerical viscosity
scaled with the smoothing length h and the local speed: ``(u² + a²)/(2a)`` is
the tangent parabola above ``|u|`` (equal at ``|u| = a``), so ``ν(u) ≥ C h |u|``
everywhere — the central SPH gradient under Heun stays free of grid-scale
oscillations when ``ν ≳ 0.45 h |u|`` (measured; the cell-Péclet bound
``|u| dx / (2ν) ≤ 1``) — while being a polynomial in u, so the Galerkin form is
exact through the triple tensor and the stabilisation is the same operator for
Galerkin and for every Monte Carlo sample.  The pair form is conservative (it
does not change shock speeds) and uses the pair's mean viscosity, which stays
≥ C h (|u_i| + |u_j|)/2 across a shock where u changes sign (the simpler
``Δ(∫ν du)`` form loses two thirds of it there and oscillates).  It vanishes
as h → 0 (the vanishing-viscosity limit is the entropy solution).
Set both to 0 for the unstabilised scheme.

The exact solution per sample is the entropy solution by the Hopf–Lax
formula; before a sample's first shock it is the method of characteristics,
``u(x, t) = u0(ξ)`` with ``ξ + t u0(ξ) = x``.
"""
from pathlib import Path

import numpy as np

from ssph_core import dx, Field, hookimpl, laplacian, Operator, Param

SCENES = Path(__file__).parent / "scenes"


class Burgers1D(Operator):
    name = "burgers1d"
    fields = ("u",)
    parameters = {"nu_quad": 0.0, "nu_linear": 0.0}
    dims = (1,)
    velocity = ("u",)          # particles.motion = "mean" moves the particles with its mean
    description = ("u_t + u u_x = (nu(u) u_x)_x (Eq. 35 with a numerical viscosity "
                   "nu(u) = nu_linear + nu_quad u^2), periodic")

    def rhs(self):
        u = Field("u")
        viscous = 0.5 * Param("nu_quad") * (u * u * laplacian(u) + laplacian(u * u * u) - u * laplacian(u * u))
        return {"u": -u * dx(u) + Param("nu_linear") * laplacian(u) + viscous}

    exact_points = 24          # Gauss nodes per germ for the reference quadrature
    exact_max_nodes = 5000     # beyond this, no exact reference (use Monte Carlo)

    def exact(self, x, t, values, initial):
        """The entropy solution per sample, by the Hopf–Lax formula (valid through shocks).

        ``u(x, t) = (x − y*) / t`` with ``y*`` the minimiser of
        ``U0(y) + (x − y)² / (2t)`` and ``U0`` a primitive of u0.  The
        minimiser is located on a grid of spacing dx/2 and refined by Newton's
        method on the characteristic equation ``y + t u0(y) = x`` (before a
        shock this is the method of characteristics).
        """
        u0 = initial["u"]
        xs = x[:, :1]
        if t == 0.0:
            return {"u": u0(x=xs)}
        return {"u": hopf_lax(u0, xs[:, 0], t)}


def hopf_lax(u0, xs: np.ndarray, t: float, chunk: int | None = None) -> np.ndarray:
    """Entropy solution of ``u_t + (u²/2)_x = 0`` at points ``xs`` and time ``t``.

    ``u0(x=array (K, 1))`` returns (K, Q): the initial data of Q samples.
    """
    xs = np.asarray(xs, float)
    # half the mean spacing (on a lattice the spacing itself): moving particles crowd at a shock, and a grid
    # as fine as their closest pair would be enormous; Newton's refinement below makes the minimiser exact
    spacing = (xs.max() - xs.min()) / (xs.size - 1) / 2 if xs.size > 1 else 1e-3
    probe = np.linspace(xs.min(), xs.max(), 4 * xs.size)[:, None]
    speed = float(np.max(np.abs(u0(x=probe))))
    pad = t * speed + 4 * spacing
    grid = np.arange(xs.min() - pad, xs.max() + pad + spacing, spacing)
    ug = u0(x=grid[:, None])                                     # (G, Q)
    prim = np.concatenate([np.zeros((1, ug.shape[1])),
                           np.cumsum(0.5 * (ug[1:] + ug[:-1]) * spacing, axis=0)])
    half = int(np.ceil(pad / spacing))
    centre = np.searchsorted(grid, xs)
    window = np.clip(centre[:, None] + np.arange(-half, half + 1)[None, :], 0, grid.size - 1)  # (N, W)
    y = np.empty((xs.size, ug.shape[1]))
    if chunk is None:           # samples per pass: the (points × window × samples) minimisation at most ~50 M values
        chunk = int(np.clip(5e7 // max(xs.size * window.shape[1], 1), 1, 64))
    for start in range(0, ug.shape[1], chunk):
        cols = slice(start, start + chunk)
        phi = prim[window, cols] + ((xs[:, None] - grid[window]) ** 2 / (2 * t))[:, :, None]
        y[:, cols] = grid[window[np.arange(xs.size)[:, None], np.argmin(phi, axis=1)]]
    coarse = y.copy()
    target = xs[:, None]
    eps = 1e-7
    for _ in range(20):
        f = y + t * u0(x=y) - target
        df = 1.0 + t * (u0(x=y + eps) - u0(x=y - eps)) / (2 * eps)
        step = np.where(df > 1e-6, f / np.where(df > 1e-6, df, 1.0), 0.0)
        y = y - step
        if np.max(np.abs(step)) < 1e-14:
            break
    # Newton may only polish the minimiser, never move it to another branch
    y = np.where(np.abs(y - coarse) <= 2 * spacing, y, coarse)
    return (target - y) / t


@hookimpl
def ssph_operators():
    return [Burgers1D]


@hookimpl
def ssph_scenes():
    return {p.stem: str(p) for p in sorted(SCENES.glob("burgers1d-*.toml"))}

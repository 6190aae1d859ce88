"""ssph — Stochastic Smoothed Particle Hydrodynamics.

Intrusive polynomial chaos (Galerkin) on mesh-free SPH operators, with Monte
Carlo and stochastic collocation through the same engine::

    import ssph_core
    scene = ssph_core.load_scene("advection-gaussian", overrides={"stochastic.order": 3})
    sol = ssph_core.solve(scene)
    ref = ssph_core.monte_carlo(scene, samples=5000, seed=0)
"""
__version__ = "0.1.0"

from .errors import Interrupted, PluginError, SceneError, SSPHError, StabilityError  # noqa: E402
from .reference import errors, exact, relative_l2  # noqa: E402
from .scene import Scene, load_scene  # noqa: E402
from .solution import Solution  # noqa: E402
from .solvers import collocation, monte_carlo, solve  # noqa: E402

__all__ = ["load_scene", "solve", "monte_carlo", "collocation", "exact", "errors", "relative_l2",
           "Scene", "Solution", "SSPHError", "SceneError", "PluginError", "StabilityError", "Interrupted"]

"""ssph — Stochastic Smoothed Particle Hydrodynamics.

Intrusive polynomial chaos (Galerkin) on mesh-free SPH operators, with Monte
Carlo and stochastic collocation through the same engine::

    import ssph_core
    scene = ssph_core.load_scene("advection-gaussian", overrides={"stochastic.order": 3})
    sol = ssph_core.solve(scene)
    ref = ssph_core.monte_carlo(scene, samples=5000, seed=0)
"""
__version__ = "0.1.0"

import os as _os

# numba's OpenMP threads spin after each parallel kernel by default; between kernels the
# main thread then competes with them for the cores (measured on 2 cores: a Monte Carlo run
# of 200 samples took 18.4 s instead of 3.0 s).  Passive waiting, unless the user chose.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .errors import Interrupted, PluginError, SceneError, SSPHError, StabilityError  # noqa: E402
from .reference import errors, exact, relative_l2  # noqa: E402
from .scene import Scene, load_scene  # noqa: E402
from .solution import Solution  # noqa: E402
from .solvers import collocation, monte_carlo, solve  # noqa: E402

__all__ = ["load_scene", "solve", "monte_carlo", "collocation", "exact", "errors", "relative_l2",
           "Scene", "Solution", "SSPHError", "SceneError", "PluginError", "StabilityError", "Interrupted"]

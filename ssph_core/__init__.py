"""ssph — Stochastic Smoothed Particle Hydrodynamics.

Intrusive polynomial chaos (Galerkin) on mesh-free SPH operators, with Monte
Carlo and stochastic collocation through the same engine::

    import ssph_core
    scene = ssph_core.load_scene("advection-gaussian", overrides={"stochastic.order": 3})
    sol = ssph_core.solve(scene)
    ref = ssph_core.monte_carlo(scene, samples=5000, seed=0)
    sol.sobol_summary("total")          # which input drives the variance (docs/sensitivity.md)

A PDE plugin imports its whole API from here::

    from ssph_core import Field, Operator, Param, dx, hookimpl, laplacian

The package's layers (see docs/architecture.md), each a subpackage whose
docstring says what it may import: :mod:`.contract` (the plugin contract),
:mod:`.particles` and :mod:`.stochastic` (the two discretisations),
:mod:`.scene` (scene files), :mod:`.engine` (terms → plan → right-hand side →
integrator), :mod:`.methods` (S-SPH, Monte Carlo, collocation, references),
:mod:`.output` (Solution, plots, files) and :mod:`.cli` (the ``ssph`` command).
"""
import os as _os

# numba's OpenMP threads spin after each parallel kernel by default; between kernels the
# main thread then competes with them for the cores (measured on 2 cores: a Monte Carlo run
# of 200 samples took 18.4 s instead of 3.0 s).  Passive waiting, unless the user chose.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .engine.resources import check_environment as _check_environment  # noqa: E402  (imports no numba)

try:                  # before numba is imported: NUMBA_NUM_THREADS=0 would fail inside numba with a traceback
    _check_environment()
except Exception as _exc:
    import sys as _sys
    if _os.path.basename(_sys.argv[0] or "") == "ssph":       # the command line: one line, exit code 2
        print(f"ssph: error: {_exc}", file=_sys.stderr)
        raise SystemExit(2) from None
    raise

from .version import __version__  # noqa: E402
from .errors import Interrupted, PluginError, SceneError, SSPHError, StabilityError  # noqa: E402
from .contract.cases import ExtremeCase  # noqa: E402
from .contract.hookspecs import hookimpl  # noqa: E402
from .contract.terms import Field, Operator, Param, Term, dx, dy, dz, laplacian  # noqa: E402
from .methods.reference import errors, exact, relative_l2  # noqa: E402
from .scene.loading import Scene, load_scene  # noqa: E402
from .output.solution import Solution  # noqa: E402
from .methods.solvers import collocation, monte_carlo, regression, solve  # noqa: E402
from .methods.sensitivity import pick_freeze  # noqa: E402

__all__ = ["load_scene", "solve", "monte_carlo", "collocation", "regression", "pick_freeze", "exact", "errors", "relative_l2",
           "Scene", "Solution", "SSPHError", "SceneError", "PluginError", "StabilityError", "Interrupted",
           # the plugin author's API
           "Operator", "Field", "Param", "Term", "dx", "dy", "dz", "laplacian", "hookimpl", "ExtremeCase"]

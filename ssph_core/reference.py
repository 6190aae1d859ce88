"""Reference statistics and error measures.

:func:`exact` integrates a plugin's exact per-sample solution (``Operator.exact``)
over the germs by tensor Gauss quadrature, giving mean and std at the scene's
snapshot times — e.g. for advection ``u(x, t; ξ) = u0(x + c t)`` with a
Gaussian or lognormal ``c`` (1-D Gauss–Hermite over the underlying normal).
"""
from __future__ import annotations

import numpy as np

from .errors import SSPHError
from .integrate import time_grid
from .problem import Problem
from .scene import Scene
from .solution import Solution


def exact(scene: Scene, points: int = 240, budget: int = 40_000) -> Solution:
    """Exact mean and std of a scene whose operator provides ``exact``.

    Each germ gets ``points`` Gauss nodes (fewer when the tensor grid would
    exceed ``budget`` nodes).  Raises SSPHError when the operator has no exact solution for the scene
    (e.g. an initial condition that is a KL random field known only at the
    particles).
    """
    from .solvers import _scene
    scene = _scene(scene)
    problem = Problem(scene)
    op = problem.operator
    if any(c.kind == "field" for c in problem.coefficients.values()) or \
            any(n in problem.field_names for e in problem.initial_exprs.values() for n in e.names):
        raise SSPHError(f"scene {scene.name!r}: no exact solution (a KL random field enters it)")
    dims = tuple(range(len(problem.germs)))
    n_per = points
    while n_per ** max(1, len(dims)) > budget and n_per > 2:
        n_per -= 1
    import itertools
    rules = [g.gauss(n_per) for g in problem.germs]
    nodes = np.array(list(itertools.product(*[r[0] for r in rules]))).reshape(-1, len(dims))
    weights = np.prod(np.array(list(itertools.product(*[r[1] for r in rules]))), axis=1).reshape(-1)
    values = {}
    for pname, expr in problem.param_exprs.items():
        values[pname] = problem.evaluate(expr, nodes, dims)[:1] if not (expr.names & set(problem.coords)) \
            else problem.evaluate(expr, nodes, dims)
    for name in problem.input_names:
        if name in problem.germ_dims:
            d = problem.germ_dims[name][0]
            values[name] = problem.germs[d].to_value(nodes[:, d])[None, :]

    dom = scene.data["domain"]

    def initial_for(field):
        expr = problem.initial_exprs[field]

        def u0(**coords):
            """u0 at coordinates (arrays broadcastable to (N, Q)), wrapped into periodic axes."""
            env = {}
            for a, c in enumerate(problem.coords):
                xa = np.asarray(coords[c], float)
                if dom["periodic"][a]:
                    lo, length = dom["lower"][a], dom["upper"][a] - dom["lower"][a]
                    xa = lo + np.mod(xa - lo, length)
                env[c] = xa
            env.update({n: values[n] for n in expr.names if n in values})
            return np.broadcast_to(np.asarray(expr(**env), float), (x.shape[0], nodes.shape[0]))
        return u0

    x = problem.particles.x
    initial = {f: initial_for(f) for f in problem.fields}
    tim = scene.data["time"]
    n_steps, dt, snaps = time_grid(tim["dt"], tim["t_end"], tim["snapshots"])
    times = snaps * dt
    means, stds = [], []
    for t in times:
        sol = op.exact(x, float(t), values, initial)
        if sol is None:
            raise SSPHError(f"operator {scene.data['operator']!r} has no exact solution for scene {scene.name!r}")
        m = np.stack([sol[f] @ weights for f in problem.fields], axis=-1)
        v = np.stack([((sol[f] - (sol[f] @ weights)[:, None]) ** 2) @ weights for f in problem.fields], axis=-1)
        means.append(m)
        stds.append(np.sqrt(np.clip(v, 0, None)))
    return Solution(x, times, np.stack(means), np.stack(stds), problem.fields,
                    meta={"method": "exact", "quadrature_points": int(nodes.shape[0])})


def relative_l2(a: np.ndarray, b: np.ndarray) -> float:
    """``‖a − b‖₂ / ‖b‖₂`` over all particles (and fields)."""
    den = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b)) / (den if den > 0 else 1.0)


def errors(sol: Solution, ref: Solution, index: int = -1) -> dict:
    """Relative L2 errors of mean and std at snapshot ``index`` (default: the last)."""
    return {"mean": relative_l2(sol.mean[index], ref.mean[index]),
            "std": relative_l2(sol.std[index], ref.std[index])}


def mc_band(mc: Solution, ref: Solution | None = None, index: int = -1) -> dict:
    """The Monte Carlo standard-error band, relative: ``‖se‖₂ / ‖statistic‖₂``."""
    base = ref if ref is not None else mc
    return {"mean": float(np.linalg.norm(mc.mean_se[index]) / max(np.linalg.norm(base.mean[index]), 1e-300)),
            "std": float(np.linalg.norm(mc.std_se[index]) / max(np.linalg.norm(base.std[index]), 1e-300))}

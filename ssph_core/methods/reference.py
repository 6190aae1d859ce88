"""Reference statistics and error measures.

:func:`exact` integrates a plugin's exact per-sample solution (``Operator.exact``)
over the germs by tensor Gauss quadrature, giving mean and std at the scene's
snapshot times — e.g. for advection ``u(x, t; ξ) = u0(x + c t)`` with a
Gaussian or lognormal ``c`` (1-D Gauss–Hermite over the underlying normal).
"""
from __future__ import annotations

import numpy as np

from ..errors import SSPHError
from ..engine.integrate import time_grid
from ..stochastic.basis import tensor_grid
from ..engine.coefficients import FieldCoefficient
from ..engine.problem import Problem
from ..engine.runtime import keep_large_allocations
from ..scene.loading import Scene, as_scene
from ..output.solution import Solution


DEFAULT_POINTS = 240
"""Most Gauss points per germ of the exact reference when ``points`` is not given (then also capped by
the operator's ``exact_points`` and by the node ``budget``)."""


def exact(scene: Scene, points: int | None = None, budget: int = 40_000, last_only: bool = False,
          times=None, positions=None) -> Solution:
    """Exact mean and std of a scene whose operator provides ``exact``.

    Quadrature: a tensor Gauss rule over the germs (see :func:`_reference_rule`).
    With ``points=None`` (the default) each germ without a degree cap gets at
    most :data:`DEFAULT_POINTS`, at most the operator's ``exact_points``, and
    fewer until the grid holds at most ``budget`` nodes; with ``points = n`` it
    gets exactly n (neither ``exact_points`` nor ``budget`` lower it — e.g.
    ``points=16`` for a smooth solution of one or two inputs, where the default
    would spend up to 40,000 nodes).  A germ with a degree cap
    (``stochastic.max_degree``) gets cap + 1 points, at most ``points``.  The
    operator's ``exact_max_nodes`` still refuses a larger grid.  A KL random field in an initial
    condition is evaluated off the particles by Nyström interpolation of its
    modes, so the reference is exact for the truncated field.  Raises
    SSPHError when the operator has no exact solution for the scene, or a KL
    field is a coefficient.  ``times`` overrides the scene's snapshot times;
    ``last_only`` computes the final one only.

    Parameters
    ----------
    scene : str or Path or Scene
        The scene; its operator's ``exact`` (or the scene's own ``[exact]`` table) gives the solution.
    points : int, optional
        Gauss points per germ without a degree cap (germs with a cap get at most this many).  None: the
        operator's ``exact_points``, at most :data:`DEFAULT_POINTS`, lowered to fit ``budget`` — as
        before this argument was optional.
    budget : int
        Total number of tensor quadrature nodes aimed at when ``points`` is None.
    last_only : bool
        Only the last of the times.
    times : array_like, optional
        Times to evaluate at, instead of the scene's snapshot times.
    positions : array_like, shape (n_times, N, d), optional
        Where the particles are at each time (a moving run's ``Solution.positions``;
        :func:`exact_like` passes them); default the scene's particles.

    Returns
    -------
    Solution
        ``mean`` and ``std`` (n_t, N, F) at those times, without ``coeffs``;
        ``meta`` names the method (``"exact"``) and the ``quadrature_points``.

    Raises
    ------
    SSPHError
        No exact solution for the scene; a KL field as a coefficient; more quadrature nodes
        than the operator's ``exact_max_nodes``; an ``[exact]`` table that misses a field.
    SceneError
        An unknown or invalid scene.
    """
    keep_large_allocations()
    scene = as_scene(scene)
    problem = Problem(scene, include_unused=True)
    op = problem.operator
    if points is not None and (isinstance(points, bool) or not isinstance(points, (int, np.integer))
                               or points < 1):
        raise SSPHError(f"exact(points={points!r}): give a positive whole number of Gauss points per germ, or None")
    if problem.exact_exprs:
        return _scene_exact(problem, points, budget, times, last_only, positions)
    if any(isinstance(c, FieldCoefficient) for c in problem.coefficients.values()):
        raise SSPHError(f"scene {scene.name!r}: no exact solution (a KL random field is a coefficient)")
    if points is None:
        nodes, weights = _reference_rule(problem, min(DEFAULT_POINTS, getattr(op, "exact_points", None)
                                                      or DEFAULT_POINTS), budget)
    else:
        nodes, weights = _reference_rule(problem, int(points), None)
    limit = getattr(op, "exact_max_nodes", None)
    if limit is not None and nodes.shape[0] > limit:
        raise SSPHError(f"scene {scene.name!r}: the exact reference would need {nodes.shape[0]} quadrature nodes "
                        f"(operator {scene.data['operator']!r} allows {limit}); compare against Monte Carlo")
    dims = tuple(range(len(problem.germs)))
    values = {}
    for pname, expr in problem.param_exprs.items():
        value = problem.evaluate(expr, nodes, dims)                     # (N, Q)
        values[pname] = value if expr.names & set(problem.coords) else value[:1]
    for name in problem.input_names:
        if name in problem.germ_dims:
            d = problem.germ_dims[name][0]
            values[name] = problem.germs[d].to_value(nodes[:, d])[None, :]

    dom = scene.data["domain"]
    x = problem.particles.x

    def wrap(coords):
        env = dict(problem.operators.discretisation_names())
        for a, c in enumerate(problem.coords):
            xa = np.asarray(coords[c], float)
            if dom["periodic"][a]:
                lo, length = dom["lower"][a], dom["upper"][a] - dom["lower"][a]
                xa = lo + np.mod(xa - lo, length)
            env[c] = xa
        return env

    def field_at(name, env):
        """A KL field at arbitrary coordinates (Nyström interpolation of its modes)."""
        kl = problem.operators.kl_expansion(name)
        arrs = np.broadcast_arrays(*[np.atleast_2d(env[c]) for c in problem.coords])
        n, qc = arrs[0].shape
        pts = np.stack(arrs, axis=-1)                                  # (N, Qc, d)
        cols = pts.transpose(1, 0, 2).reshape(qc, -1)
        uniq, inv = np.unique(cols, axis=0, return_inverse=True)
        g = kl.modes_at(uniq.reshape(-1, len(problem.coords))).reshape(len(uniq), n, -1)
        mean = np.asarray(problem.operators.field_mean_expr(name)(**env), float)
        val = np.broadcast_to(mean, (n, nodes.shape[0])).copy()
        xi = nodes[:, list(problem.germ_dims[name])]                    # (Q, M)
        inv = np.broadcast_to(inv.reshape(-1), (nodes.shape[0],)) if qc == 1 else inv.reshape(-1)
        for m in range(xi.shape[1]):
            val += g[inv, :, m].T * xi[None, :, m]
        return val

    def initial_for(field):
        expr = problem.initial_exprs[field]

        def u0(**coords):
            """u0 at coordinates (arrays of shape (K, Q) or (K, 1)), wrapped into periodic axes."""
            env = wrap(coords)
            values_here = dict(env)
            for n in expr.names:
                if n in problem.field_names:
                    values_here[n] = field_at(n, env)
                elif n in values:
                    values_here[n] = values[n]
            rows = max(np.shape(env[c])[0] for c in problem.coords)
            return np.broadcast_to(np.asarray(expr(**values_here), float), (rows, nodes.shape[0]))
        return u0

    initial = {f: initial_for(f) for f in problem.fields}
    times = _snapshot_times(scene, times, last_only)
    moved = _positions_for(positions, times, x)
    means, stds = [], []
    for j, t in enumerate(times):
        sol = op.exact(x if moved is None else moved[j], float(t), values, initial)
        if sol is None:
            raise SSPHError(f"operator {scene.data['operator']!r} has no exact solution for scene {scene.name!r}")
        m = np.stack([sol[f] @ weights for f in problem.fields], axis=-1)
        v = np.stack([((sol[f] - (sol[f] @ weights)[:, None]) ** 2) @ weights for f in problem.fields], axis=-1)
        means.append(m)
        stds.append(np.sqrt(np.clip(v, 0, None)))
    return Solution(x, times, np.stack(means), np.stack(stds), problem.fields, positions=moved,
                    meta={"method": "exact", "quadrature_points": int(nodes.shape[0])})


def _positions_for(positions, times, x) -> np.ndarray | None:
    """``positions`` checked against the times and the particles: (n_t, N, d), or None."""
    if positions is None:
        return None
    arr = np.asarray(positions, float)
    if arr.shape != (len(times),) + x.shape:
        raise SSPHError(f"exact(positions=...): shape {arr.shape}, expected (times, particles, dims) = "
                        f"{(len(times),) + x.shape}")
    return arr


def exact_like(sol: Solution, scene, last_only: bool = True, **kwargs) -> Solution:
    """The exact reference at a solution's times and, where its particles move, at its positions.

    Parameters
    ----------
    sol : Solution
    scene : str or Path or Scene
        The scene ``sol`` ran.
    last_only : bool
        Only its last snapshot.
    **kwargs
        Passed to :func:`exact` (``points``, ``budget``).

    Returns
    -------
    Solution
    """
    cut = slice(-1, None) if last_only else slice(None)
    positions = None if sol.positions is None else sol.positions[cut]
    return exact(scene, times=sol.t[cut], positions=positions, **kwargs)


def _snapshot_times(scene: Scene, times, last_only: bool) -> np.ndarray:
    """The given ``times``, else the scene's snapshot times (only the last with ``last_only``)."""
    tim = scene.data["time"]
    if times is not None:
        times = np.asarray(times, float)
    elif tim["dt"] == "auto":
        times = np.linspace(0.0, tim["t_end"], tim["snapshots"])
    else:
        n_steps, dt, snaps = time_grid(tim["dt"], tim["t_end"], tim["snapshots"])
        times = snaps * dt
    return times[-1:] if last_only else times


def _scene_exact(problem: Problem, points: int | None, budget: int, times, last_only: bool,
                 positions=None) -> Solution:
    """Mean and std of the scene's own ``[exact]`` expressions (e.g. a manufactured solution).

    ``points`` None: up to :data:`DEFAULT_POINTS` per germ within ``budget``; else exactly that many.
    """
    scene = problem.scene
    missing = [f for f in problem.fields if f not in problem.exact_exprs]
    if missing:
        raise SSPHError(f"scene {scene.name!r}: [exact] gives no expression for field(s) {missing}")
    nodes, weights = (_reference_rule(problem, DEFAULT_POINTS, budget) if points is None
                      else _reference_rule(problem, int(points), None))
    dims = tuple(range(len(problem.germs)))
    means, stds = [], []
    moved = _positions_for(positions, _snapshot_times(scene, times, last_only), problem.particles.x)
    for j, t in enumerate(_snapshot_times(scene, times, last_only)):
        at = None if moved is None else moved[j]
        vals = [problem.evaluate(problem.exact_exprs[f], nodes, dims, x=at, t=float(t)) for f in problem.fields]
        m = np.stack([v @ weights for v in vals], axis=-1)
        var = np.stack([((v - (v @ weights)[:, None]) ** 2) @ weights for v in vals], axis=-1)
        means.append(m)
        stds.append(np.sqrt(np.clip(var, 0, None)))
    return Solution(problem.particles.x, _snapshot_times(scene, times, last_only), np.stack(means),
                    np.stack(stds), problem.fields, positions=moved,
                    meta={"method": "exact", "source": "scene [exact]", "quadrature_points": int(nodes.shape[0])})


def _reference_rule(problem: Problem, points: int, budget: int | None):
    """Tensor Gauss rule for the exact reference.

    A germ with a declared degree cap (``stochastic.max_degree``) gets cap + 1
    points, which integrates the square of a solution of that degree exactly;
    the other germs share the rest of the ``budget``, up to ``points`` each.
    ``budget`` None: the other germs get exactly ``points`` each, and a capped
    germ at most ``points`` (the caller chose the number).
    """
    from ..engine.problem import UNCAPPED
    fixed = {d: problem.caps[d] + 1 for d in range(len(problem.germs)) if problem.caps[d] < UNCAPPED}
    free = [d for d in range(len(problem.germs)) if d not in fixed]
    if budget is None:
        fixed = {d: min(n, points) for d, n in fixed.items()}
        return tensor_grid([problem.germs[d].gauss(fixed.get(d, points)) for d in range(len(problem.germs))])
    room = budget / max(1, int(np.prod(list(fixed.values()), dtype=float)))
    n_free = points
    while free and n_free > 2 and n_free ** len(free) > room:
        n_free -= 1
    return tensor_grid([problem.germs[d].gauss(fixed.get(d, n_free)) for d in range(len(problem.germs))])


def relative_l2(a: np.ndarray, b: np.ndarray) -> float:
    """``‖a − b‖₂ / ‖b‖₂`` over all particles (and fields).

    Parameters
    ----------
    a : numpy.ndarray
        The approximation.
    b : numpy.ndarray
        The reference, of the same shape.

    Returns
    -------
    float
        The relative error; the absolute ``‖a − b‖₂`` where ``‖b‖₂ = 0``.
    """
    den = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b)) / (den if den > 0 else 1.0)


def errors(sol: Solution, ref: Solution, index: int = -1, align: bool = False) -> dict:
    """Relative L2 errors of mean and std at snapshot ``index`` (default: the last).

    Parameters
    ----------
    sol : Solution
        The run judged.
    ref : Solution
        The reference, on the same particles and fields.
    index : int
        Snapshot of both (their ``t`` axis).
    align : bool
        Where one of them has moving particles (``positions``) and they are not at the same
        points: interpolate it onto the other's points (:meth:`Solution.on_points`) instead of
        refusing; ``ssph compare`` and ``ssph report`` do so (moving Monte Carlo samples are
        reported on the lattice, so runs of every method meet there).

    Returns
    -------
    dict
        ``{"mean": float, "std": float}``, each from :func:`relative_l2`.

    Raises
    ------
    SSPHError
        Without ``align``, for solutions at different positions.
    """
    if (sol.positions is not None or ref.positions is not None) and \
            not np.allclose(sol.x_at(index), ref.x_at(index), rtol=0.0, atol=1e-9):
        if not align:
            raise SSPHError("errors(): the solution and the reference are not at the same particle positions (a "
                            "moving run against a fixed one?); evaluate the reference at the run's positions "
                            "(methods.reference.exact_like), interpolate one onto the other (Solution.on_points), "
                            "or pass align=True")
        box = _box(sol, ref)
        if ref.positions is None:
            sol = sol.on_points(ref.x, box)
        elif sol.positions is None:
            ref = ref.on_points(sol.x, box)
        else:
            sol = sol.on_points(ref.x_at(index), box)
            ref = ref.on_points(ref.x_at(index), box)
    return {"mean": relative_l2(sol.mean[index], ref.mean[index]),
            "std": relative_l2(sol.std[index], ref.std[index])}


def errors_against(sol: Solution, ref: Solution, scene, index: int = -1) -> dict:
    """:func:`errors` of a run against a reference of ``scene``, the way ``ssph compare`` and ``report`` need it.

    A moving run (``sol.positions``) against the exact reference gets the exact solution at
    its own positions (:func:`exact_like`) rather than an interpolation of itself onto the
    lattice, whose O(dx²) floor would hide its accuracy; against anything else (Monte Carlo,
    whose moving samples are reported on the lattice) it is interpolated (``align=True``).

    Parameters
    ----------
    sol, ref : Solution
    scene : str or Path or Scene
        The scene both ran.
    index : int
        The snapshot (of both).

    Returns
    -------
    dict
    """
    if sol.positions is not None and ref.positions is None and ref.meta.get("method") == "exact":
        j = range(len(sol.t))[index]                 # that one snapshot, at the run's own positions
        at = exact(scene, times=sol.t[j:j + 1], positions=sol.positions[j:j + 1])
        return {"mean": relative_l2(sol.mean[j], at.mean[0]), "std": relative_l2(sol.std[j], at.std[0])}
    return errors(sol, ref, index, align=True)


def _box(*sols: Solution) -> tuple:
    """The domain box ``(lower, upper, periodic)`` from the first solution whose metadata has the scene."""
    for s in sols:
        dom = s.meta.get("scene", {}).get("domain")
        if dom:
            return dom["lower"], dom["upper"], dom["periodic"]
    raise SSPHError("errors(align=True): neither solution's metadata has its scene's domain")


def mc_band(mc: Solution, ref: Solution | None = None, index: int = -1) -> dict:
    """The Monte Carlo standard-error band, relative: ``‖se‖₂ / ‖statistic‖₂``.

    Parameters
    ----------
    mc : Solution
        A Monte Carlo run (with ``mean_se`` and ``std_se``).
    ref : Solution, optional
        Whose mean and std normalise the band; default ``mc``'s own.
    index : int
        The snapshot.

    Returns
    -------
    dict
        ``{"mean": float, "std": float}``: the band of each statistic.
    """
    base = ref if ref is not None else mc
    return {"mean": float(np.linalg.norm(mc.mean_se[index]) / max(np.linalg.norm(base.mean[index]), 1e-300)),
            "std": float(np.linalg.norm(mc.std_se[index]) / max(np.linalg.norm(base.std[index]), 1e-300))}

"""The three stochastic methods, through one engine.

* :func:`solve` — intrusive S-SPH: Galerkin-coupled coefficient ODEs (Eq. 23)
  integrated by the scene's integrator (Heun = Alg. 3 by default); mean and
  variance analytically from the coefficients.
* :func:`monte_carlo` — seeded samples of the germs in batches, each batch a
  state of shape (fields, particles, samples) run through the same
  right-hand side with pointwise products; standard errors of mean and std.
* :func:`collocation` — the same pointwise run on Gauss nodes (tensor, or
  Smolyak via chaospy), then pseudo-spectral projection onto the basis.
"""
from __future__ import annotations

import platform
import time

import numpy as np

from ..engine.algebra import GalerkinAlgebra, SampleAlgebra
from ..engine.problem import Problem
from ..engine.resources import check_memory, state_bytes
from ..engine.rhs import warm_up
from ..engine.run import RunState, diffusion_step, grid, march, resolve_dt, substeps_for
from ..engine.runtime import keep_large_allocations
from ..errors import Interrupted, SSPHError
from ..output.solution import Solution
from ..scene.loading import as_scene
from ..stochastic.basis import tensor_grid


def _versions() -> dict:
    """Versions of ssph, its numerical dependencies, Python and the platform (for ``meta``)."""
    import chaospy
    import numba
    import scipy
    from ..version import __version__
    return {"ssph": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "chaospy": chaospy.__version__, "numba": numba.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def _meta(problem: Problem, run: RunState, method: str, **extra) -> dict:
    """The ``meta`` every method's Solution carries: method, scene, problem, versions, stability."""
    out = {"method": method, "scene": problem.scene.data, "scene_source": problem.scene.source,
           "problem": problem.describe(), "versions": _versions(), **extra}
    if run.stability is not None:
        out["stability"] = run.stability
    return out


def solve(scene, order: int | None = None, progress: bool = False, checkpoint_dir=None,
          checkpoint_every: float = 30.0, checkpoint_steps: int | None = None, resume: bool = False) -> Solution:
    """Intrusive S-SPH of a scene (name, path or :class:`Scene`) at ``order``.

    The Galerkin-coupled coefficient ODEs (Eq. 23) are marched by the scene's
    integrator (Heun = Alg. 3 by default); mean and variance follow from the coefficients.
    ``checkpoint_dir``: write ``checkpoint.npz`` there during the run, every
    ``checkpoint_every`` seconds (or every ``checkpoint_steps`` steps); with
    ``resume``, continue from it.  The result equals an uninterrupted run's.

    Parameters
    ----------
    scene : str or Path or Scene
        A built-in scene name, a scene file or a loaded scene.
    order : int, optional
        Total degree of the PC basis; default ``stochastic.order``.
    progress : bool
        Show a progress bar on stderr.
    checkpoint_dir : str or Path, optional
        Folder of ``checkpoint.npz``; None writes no checkpoint.
    checkpoint_every : float
        Seconds of wall time between checkpoints.
    checkpoint_steps : int, optional
        Write every this many steps instead of by wall time.
    resume : bool
        Continue from the checkpoint in ``checkpoint_dir`` where there is one.

    Returns
    -------
    Solution
        ``mean`` and ``std`` (n_t, N, F) and the PC ``coeffs`` (n_t, N, F, P) at the
        snapshot times ``t``; ``timings`` (setup_s, compile_s, stability_s, solve_s,
        total_s); ``meta`` with the order, ``basis_size``, ``multi_indices``, ``dt``,
        ``time_stepping`` and ``checkpoints_written``.

    Raises
    ------
    SceneError
        For an unknown or invalid scene, or a positive parameter whose Galerkin matrix is not positive definite.
    SSPHError
        When the state would not fit in memory; for ``resume`` without ``checkpoint_dir``,
        or with a checkpoint that is unreadable or belongs to another run.
    StabilityError
        When ``time.dt = "auto"`` finds no stable step, or the march blows up.
    Interrupted
        On Ctrl-C or SIGTERM; its ``partial`` is the Solution of the completed snapshots, if any.
    """
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem, run = Problem(scene), RunState()
    n_snap = problem.scene.data["time"]["snapshots"]
    q = int(scene.data["stochastic"]["order"] if order is None else order)
    if not any(c < q for c in problem.caps):      # without caps P is known before the basis is built
        import math
        p_full = math.comb(len(problem.germs) + q, q)
        check_memory(state_bytes(len(problem.fields), problem.particles.n, p_full, n_snap)
                     + (8 * p_full ** 2 * (len(problem.germs) + 3) if problem.needs_product() else 0),
                     f"S-SPH of {scene.name!r} with {len(problem.germs)} random inputs at order {q} "
                     f"(P = {p_full} basis functions)",
                     "stochastic.order, the number of random inputs (KL modes) or particles.n — or use Monte Carlo")
    basis = problem.basis(order)
    check_memory(state_bytes(len(problem.fields), problem.particles.n, basis.size, n_snap)
                 + (8 * basis.size ** 2 * (basis.dim + 3) if problem.needs_product() else 0),
                 f"S-SPH of {scene.name!r} with P = {basis.size} basis functions",
                 "stochastic.order (or stochastic.max_degree), time.snapshots or particles.n")
    algebra = GalerkinAlgebra(problem, basis)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    t_setup = time.perf_counter()
    warm_up(problem, algebra)        # the numba kernels' first calls (compiled, or loaded from the cache)
    t_compile = time.perf_counter()
    resolve_dt(problem, algebra, u0, run)
    t_stability = time.perf_counter()
    meta = _meta(problem, run, "s-sph", order=int(basis.indices.sum(axis=1).max()) if basis.size else 0,
                 basis_size=basis.size, multi_indices=basis.indices)

    def finish(states, times, solve_s, partial=None):
        coeffs = np.stack(states).transpose(0, 2, 1, 3)            # (n_t, N, F, P)
        timings = {"setup_s": t_setup - t_start, "compile_s": t_compile - t_setup,
                   "stability_s": t_stability - t_compile, "solve_s": solve_s,
                   "total_s": time.perf_counter() - t_start}
        return Solution(problem.particles.x, times, basis.mean(coeffs), np.sqrt(basis.variance(coeffs)),
                        problem.fields, coeffs=coeffs, timings=timings,
                        meta=dict(meta, problem=problem.describe(), **({"partial": partial} if partial else {})))

    ckpt = None
    if checkpoint_dir is not None:
        from ..engine.checkpoint import Checkpoint
        ckpt = Checkpoint(checkpoint_dir, scene.data, basis.size, checkpoint_every, checkpoint_steps)
    elif resume:
        raise SSPHError("resume = True needs a checkpoint directory (ssph run ... --out DIR --resume)")
    try:
        states, times, dt, solve_s = march(problem, algebra, u0, run, progress, f"{scene.name} S-SPH", ckpt, resume)
    except Interrupted as exc:
        if exc.states:
            _, dt, snaps = grid(problem, run)
            exc.partial = finish(exc.states, snaps[:len(exc.states)] * dt, time.perf_counter() - t_stability,
                                 partial={"reason": str(exc), "snapshots_completed": len(exc.states),
                                          "last_step": exc.step})
        raise
    meta["dt"] = dt
    meta["time_stepping"] = run.stepping or {"substeps": 1}
    if ckpt is not None:
        meta["checkpoints_written"] = ckpt.written
    return finish(states, times, solve_s)


def monte_carlo(scene, samples: int = 1000, seed: int = 0, batch: int = 1000,
                progress: bool = False, executor=None) -> Solution:
    """Monte Carlo through the same engine: ``samples`` seeded draws in batches.

    The germ samples are drawn at once from ``numpy.random.default_rng(seed)``
    (inverse CDF of each germ's law), so results do not depend on ``batch``'s
    scheduling.  The first batch runs in this process; the others run here
    too, or on ``executor`` (any ``concurrent.futures.Executor``, e.g. a
    ``ProcessPoolExecutor`` — ``ssph mc --workers N``).  Each batch returns
    power sums about the first batch's mean, added in batch order, so the
    result is bit-identical for any number of workers.
    Returns mean, std (unbiased) and their standard errors
    ``se(mean) = s/√n`` and ``se(std) ≈ √((m4 − s⁴)/n) / (2s)``.

    Parameters
    ----------
    scene : str or Path or Scene
        As for :func:`solve`.
    samples : int
        Number of draws (at least 2).
    seed : int
        Seed of the generator the germ samples come from.
    batch : int
        Samples marched together as one state.
    progress : bool
        Show a progress bar for each batch run in this process.
    executor : concurrent.futures.Executor, optional
        Runs the batches after the first; None runs them here.

    Returns
    -------
    Solution
        ``mean``, ``std`` and their standard errors ``mean_se``, ``std_se`` (n_t, N, F);
        no ``coeffs``.  ``meta`` holds samples, seed, batch, workers, dt and time_stepping.

    Raises
    ------
    SSPHError
        For ``samples < 2``, or a batch that would not fit in memory.
    SceneError
        For a bad scene, or a positive parameter that is not positive in some sample.
    StabilityError
        When no automatic step is stable, or a batch blows up.
    Interrupted
        On Ctrl-C or SIGTERM, also while waiting for workers; once the completed batches
        hold 2 samples or more, ``partial`` is the Solution of their statistics.
    """
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem, run = Problem(scene), RunState()
    if samples < 2:
        raise SSPHError(f"monte_carlo: samples = {samples}; need at least 2 samples for a standard deviation")
    n_snap = problem.scene.data["time"]["snapshots"]
    f, n = len(problem.fields), problem.particles.n
    check_memory(state_bytes(f, n, min(batch, samples), n_snap) + 8 * 4 * f * n * n_snap
                 + 16 * samples * len(problem.germs),
                 f"Monte Carlo of {scene.name!r} in batches of {min(batch, samples)}",
                 "the batch size (--batch), time.snapshots or particles.n")
    rng = np.random.default_rng(seed)
    u = rng.random((samples, len(problem.germs)))
    xi = np.empty_like(u)
    for d, g in enumerate(problem.germs):
        xi[:, d] = np.asarray(g.dist.inv(u[:, d])).ravel()
    if scene.data["time"]["dt"] == "auto":          # the step from the first batch's spectrum
        first_batch = SampleAlgebra(problem, xi[:batch])
        resolve_dt(problem, first_batch, np.stack([first_batch.initial(f) for f in problem.fields]), run)
    _, dt, snaps = grid(problem, run)
    run.fixed_substeps = _sample_substeps(problem, xi, batch, diffusion_step(problem, dt))
    t_setup = time.perf_counter()
    meta = _meta(problem, run, "monte-carlo", samples=samples, seed=seed, batch=batch, dt=dt,
                 workers=getattr(executor, "_max_workers", 1) if executor is not None else 1)
    state = {"sums": None, "done": 0, "solve_s": 0.0, "compile_s": 0.0}

    def finish(partial=None):
        stats = _sample_statistics(state["sums"], shift, state["done"])
        timings = {"setup_s": t_setup - t_start, "compile_s": state["compile_s"], "solve_s": state["solve_s"],
                   "total_s": time.perf_counter() - t_start}
        extra = {"partial": partial, "samples_completed": state["done"]} if partial else {}
        return Solution(problem.particles.x, snaps * dt, *stats[:2], problem.fields, mean_se=stats[2],
                        std_se=stats[3], timings=timings,
                        meta=dict(meta, problem=problem.describe(), time_stepping=run.stepping or {"substeps": 1},
                                  **extra))

    def add(sums, seconds, count):
        state["sums"] = sums if state["sums"] is None else [a + b for a, b in zip(state["sums"], sums)]
        state["solve_s"] += seconds[0]          # (solve, kernel warm-up) seconds of the batch
        state["compile_s"] += seconds[1]
        state["done"] += count

    starts = list(range(0, samples, batch))
    shift = None
    try:
        first, seconds = _sample_batch(problem, run, xi[:batch], progress, f"{scene.name} MC {min(batch, samples)}/{samples}")
        shift = first.mean(axis=-1, keepdims=True)
        add(_power_sums(first, shift), seconds, first.shape[-1])
        if executor is None:
            for start in starts[1:]:
                arr, seconds = _sample_batch(problem, run, xi[start:start + batch], progress,
                                             f"{scene.name} MC {min(start + batch, samples)}/{samples}")
                add(_power_sums(arr, shift), seconds, arr.shape[-1])
        else:
            futures = [executor.submit(_remote_batch, scene.data, scene.source, xi[start:start + batch], shift,
                                       run.resolved_dt, run.fixed_substeps)
                       for start in starts[1:]]
            for fut in futures:
                sums, seconds, count = fut.result()
                add(sums, seconds, count)
    except Interrupted as exc:
        if state["done"] >= 2:
            exc.partial = finish({"reason": f"{exc}; statistics over the {state['done']} samples of the "
                                            f"completed batches"})
        raise
    except KeyboardInterrupt:
        exc = Interrupted("interrupted while waiting for Monte Carlo batches")
        if state["done"] >= 2:
            exc.partial = finish({"reason": f"{exc}; statistics over the {state['done']} samples of the "
                                            f"completed batches"})
        raise exc from None
    return finish()


def _sample_batch(problem: Problem, run: RunState, xi: np.ndarray, progress: bool, label: str):
    """One batch of samples through the pointwise engine: (n_t, N, F, S) and (solve, compile) seconds.

    "Compile" is the kernel warm-up (:func:`~ssph_core.engine.rhs.warm_up`): numba
    compiling or loading each signature, and one right-hand side evaluation.
    """
    algebra = SampleAlgebra(problem, xi)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    t_compile = time.perf_counter()
    warm_up(problem, algebra)
    compile_s = time.perf_counter() - t_compile
    states, _, _, seconds = march(problem, algebra, u0, run, progress, label)
    return np.stack(states).transpose(0, 2, 1, 3), (seconds, compile_s)


def _power_sums(arr: np.ndarray, shift: np.ndarray) -> list[np.ndarray]:
    """Sums over the samples (last axis) of the first four powers of ``arr − shift``."""
    d = arr - shift
    d2 = d * d
    return [p.sum(axis=-1) for p in (d, d2, d2 * d, d2 * d2)]


_WORKER_PROBLEMS: dict = {}


def _sample_substeps(problem: Problem, xi: np.ndarray, batch: int, dt: float):
    """Substeps for every batch of a Monte Carlo run, decided before the first one runs.

    Every sample's coefficients are checked up front (a positive parameter
    that is not positive in some sample is refused now, not after hours), and
    the diffusion limit is taken over all samples, so all batches — in this
    process or on workers — run the same time discretisation.
    """
    from ..engine.stability import diffusion_limit
    positive = [p for p in problem.operator.positive if p in problem.coefficients]
    worst = None
    for start in range(0, xi.shape[0], batch):
        algebra = SampleAlgebra(problem, xi[start:start + batch])
        for name in positive:
            algebra.coefficient_fn(name)
        if problem.scene.data["time"]["substeps"] == "auto":
            limit = diffusion_limit(problem, algebra)
            if limit is not None and (worst is None or limit["dt_max"] < worst["dt_max"]):
                worst = limit
    if problem.scene.data["time"]["substeps"] != "auto":
        return int(problem.scene.data["time"]["substeps"]), None
    return substeps_for(problem, dt, worst)


def _remote_batch(data: dict, source: str, xi: np.ndarray, shift: np.ndarray, dt=None, substeps=None):
    """A batch on an executor worker (the problem is rebuilt once per worker process)."""
    import json
    from ..scene.loading import validate
    key = (source, json.dumps(data, sort_keys=True, default=str))
    if key not in _WORKER_PROBLEMS:
        keep_large_allocations()
        _WORKER_PROBLEMS.clear()
        _WORKER_PROBLEMS[key] = Problem(validate(data, source))
    run = RunState(resolved_dt=dt, fixed_substeps=substeps)
    arr, seconds = _sample_batch(_WORKER_PROBLEMS[key], run, xi, False, "")
    return _power_sums(arr, shift), seconds, arr.shape[-1]


def _sample_statistics(sums, shift, n_samples: int):
    """Mean, unbiased std and their standard errors from shifted power sums."""
    n = float(n_samples)
    m1, m2r, m3r, m4r = (s / n for s in sums)
    mean = shift[..., 0] + m1
    m2 = np.clip(m2r - m1 ** 2, 0.0, None)
    m4 = m4r - 4 * m3r * m1 + 6 * m2r * m1 ** 2 - 3 * m1 ** 4
    var = m2 * n / (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        std_se = np.where(m2 > 0, np.sqrt(np.clip(m4 - m2 ** 2, 0, None) / n) / (2 * np.sqrt(m2)), 0.0)
    return mean, np.sqrt(var), np.sqrt(var / n), std_se


def collocation_nodes(problem: Problem, level: int, sparse: bool = False):
    """Gauss nodes (Q, p) and weights for collocation at ``level``.

    Tensor grid with ``min(level, cap_d) + 1`` points per germ, or a Smolyak
    sparse grid of the same Gauss rules (chaospy) when ``sparse``.

    Parameters
    ----------
    problem : Problem
        Supplies the germs and their degree caps.
    level : int
        Quadrature level.
    sparse : bool
        Smolyak sparse grid instead of the tensor grid.

    Returns
    -------
    nodes : numpy.ndarray
        (Q, p) germ values; one empty node without germs.
    weights : numpy.ndarray
        (Q,) quadrature weights.
    """
    if not problem.germs:
        return np.zeros((1, 0)), np.ones(1)
    if sparse:
        import chaospy
        joint = chaospy.J(*[g.dist for g in problem.germs])
        nodes, weights = chaospy.generate_quadrature(level, joint, rule="gaussian", sparse=True)
        return np.asarray(nodes).T.reshape(-1, len(problem.germs)), np.asarray(weights)
    return tensor_grid([g.gauss(min(level, cap) + 1) for g, cap in zip(problem.germs, problem.caps)])


def collocation(scene, level: int | None = None, order: int | None = None, sparse: bool = False,
                batch: int = 2000, progress: bool = False) -> Solution:
    """Non-intrusive stochastic collocation with pseudo-spectral projection.

    Runs the deterministic discretisation at Gauss nodes of the germs (level
    defaults to the basis order).  ``mean`` and ``std`` are the quadrature
    moments ``Σ_q w_q u_q`` and ``(Σ_q w_q u_q² − mean²)^½``; ``coeffs`` is the
    pseudo-spectral projection onto the same PC basis as :func:`solve`,
    ``û_l = Σ_q w_q u(ξ_q) Φ_l(ξ_q)``.

    Parameters
    ----------
    scene : str or Path or Scene
        As for :func:`solve`.
    level : int, optional
        Quadrature level (see :func:`collocation_nodes`); default ``order``, else ``stochastic.order``.
    order : int, optional
        Total degree of the basis ``coeffs`` is projected onto; default ``stochastic.order``.
    sparse : bool
        Use a Smolyak sparse grid instead of the tensor grid.
    batch : int
        Nodes marched together as one state.
    progress : bool
        Progress bar of each batch.

    Returns
    -------
    Solution
        The quadrature ``mean`` and ``std`` (n_t, N, F) and the projection ``coeffs``
        (n_t, N, F, P); ``meta`` lists level, nodes, sparse, basis_size and dt.

    Raises
    ------
    SceneError
        An unknown or invalid scene.
    SSPHError
        The runs would need more memory than is available.
    StabilityError
        No stable automatic step, or a blow-up at some node.
    Interrupted
        Ctrl-C or SIGTERM during a batch (no partial result).
    """
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem, run = Problem(scene), RunState()
    basis = problem.basis(order)
    level = int(scene.data["stochastic"]["order"] if order is None else order) if level is None else int(level)
    nodes, weights = collocation_nodes(problem, level, sparse)
    n_snap = problem.scene.data["time"]["snapshots"]
    check_memory(state_bytes(len(problem.fields), problem.particles.n, min(batch, nodes.shape[0]), n_snap)
                 + 8 * len(problem.fields) * problem.particles.n * n_snap * (basis.size + 2),
                 f"collocation of {scene.name!r} on {nodes.shape[0]} nodes",
                 "the level, stochastic.order, time.snapshots or particles.n")
    t_setup = time.perf_counter()
    coeffs, first, second, solve_s, times, dt = None, 0.0, 0.0, 0.0, None, None
    compile_s = 0.0
    for start in range(0, nodes.shape[0], batch):
        part = slice(start, start + batch)
        algebra = SampleAlgebra(problem, nodes[part])
        u0 = np.stack([algebra.initial(f) for f in problem.fields])
        t_compile = time.perf_counter()
        warm_up(problem, algebra)
        compile_s += time.perf_counter() - t_compile
        resolve_dt(problem, algebra, u0, run)
        states, times, dt, s = march(problem, algebra, u0, run, progress, f"{scene.name} collocation")
        solve_s += s
        arr = np.stack(states).transpose(0, 2, 1, 3)                          # (n_t, N, F, Q_b)
        proj = weights[part][:, None] * basis.evaluate(nodes[part])          # (Q_b, P)
        c = arr @ proj                                                        # (n_t, N, F, P)
        coeffs = c if coeffs is None else coeffs + c
        first = first + arr @ weights[part]
        second = second + (arr * arr) @ weights[part]
    timings = {"setup_s": t_setup - t_start, "compile_s": compile_s, "solve_s": solve_s,
               "total_s": time.perf_counter() - t_start}
    meta = _meta(problem, run, "collocation", level=level, nodes=int(nodes.shape[0]), sparse=sparse,  # after the runs
                 basis_size=basis.size, dt=dt, moments="quadrature",
                 time_stepping=run.stepping or {"substeps": 1})
    # mean and std are the quadrature moments (not truncated to the basis); coeffs is the PC projection
    std = np.sqrt(np.clip(second - first * first, 0.0, None))
    return Solution(problem.particles.x, times, first, std, problem.fields, coeffs=coeffs,
                    timings=timings, meta=meta)

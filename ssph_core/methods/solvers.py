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
from ..engine.rhs import build_rhs, splits
from ..stochastic.basis import tensor_grid
from ..engine.integrate import Progress, integrate, strang_split, time_grid
from ..errors import Interrupted, SSPHError, StabilityError
from ..engine.problem import Problem
from ..engine.resources import check_memory, state_bytes
from ..engine.runtime import keep_large_allocations
from ..scene.loading import Scene, load_scene
from ..output.solution import Solution


def _scene(scene) -> Scene:
    keep_large_allocations()
    return scene if isinstance(scene, Scene) else load_scene(scene)


def _versions() -> dict:
    import chaospy
    import numba
    import scipy
    from .. import __version__
    return {"ssph": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "chaospy": chaospy.__version__, "numba": numba.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def _grid(problem: Problem):
    tim = problem.scene.data["time"]
    dt = problem.resolved_dt if problem.resolved_dt is not None else tim["dt"]
    if dt == "auto":
        raise SSPHError("time.dt = 'auto' is resolved only once the initial state exists")
    return time_grid(dt, tim["t_end"], tim["snapshots"])


AUTO_SAFETY = 0.8


def _resolve_dt(problem: Problem, algebra, u0: np.ndarray) -> None:
    """``time.dt = "auto"``: 0.8 × the largest stable step from the operator's spectrum."""
    if problem.scene.data["time"]["dt"] != "auto" or problem.resolved_dt is not None:
        return
    from ..engine.stability import estimate
    est = estimate(problem, algebra, u0)
    if est["dt_max"] <= 0:
        raise StabilityError(f"time.dt = 'auto': no stable step exists for the {est['integrator']} integrator "
                             f"(largest Re λ = {est['max_real_part']:.3g}: the semi-discrete operator itself "
                             f"has growing modes)")
    problem.resolved_dt = AUTO_SAFETY * est["dt_max"]
    problem.stability = dict(est, dt_used=problem.resolved_dt, safety=AUTO_SAFETY)


def _substeps(problem: Problem, algebra, dt: float) -> tuple[int, dict | None]:
    """Steps per dt: ``time.substeps``, or for "auto" as many as the diffusion terms need."""
    setting = problem.scene.data["time"]["substeps"]
    if setting != "auto":
        return int(setting), None
    if problem.fixed_substeps is not None:          # decided once for all of a Monte Carlo run's batches
        return problem.fixed_substeps
    from ..engine.stability import diffusion_limit
    return _substeps_for(problem, dt, diffusion_limit(problem, algebra))


def _substeps_for(problem: Problem, dt: float, limit: dict | None) -> tuple[int, dict | None]:
    if limit is None or dt <= SUBSTEP_SAFETY * limit["dt_max"]:
        return 1, None
    k = int(np.ceil(dt / (SUBSTEP_SAFETY * limit["dt_max"])))
    return k, dict(limit, substeps=k, dt_step=dt / k,
                   reason=f"time.dt = {dt:g} exceeds the diffusion limit {limit['dt_max']:.3g} of the "
                          f"{problem.scene.data['time']['integrator']} integrator (|λ| ≤ {limit['rate']:.3g}); "
                          f"{k} substeps of {dt / k:.3g}")


SUBSTEP_SAFETY = 0.9


def _diffusion_step(problem: Problem, dt: float) -> float:
    """The step the diffusion terms take before substepping: dt, or dt/2 in a Strang-split step."""
    return 0.5 * dt if splits(problem) else dt


def _run(problem: Problem, algebra, u0: np.ndarray, progress: bool, label: str, checkpoint=None,
         resume: bool = False):
    """Integrate one state; returns (snapshot states, times, dt used, solve seconds).

    The state is marched in ``substeps`` steps per dt where stability needs it
    (``problem.stepping`` records it); ``checkpoint`` (a
    :class:`~ssph_core.engine.checkpoint.Checkpoint`) is written during the run and,
    with ``resume``, read first.
    """
    tim = problem.scene.data["time"]
    n_steps, dt, snaps = _grid(problem)
    split = splits(problem)
    k, info = _substeps(problem, algebra, 0.5 * dt if split else dt)
    if split:
        problem.stepping = dict(info or {}, substeps=1, splitting="strang", diffusion_substeps=k,
                                reason=f"Strang splitting: the diffusion terms in {k} substep{'s' * (k > 1)} of "
                                       f"{dt / (2 * k):.3g} per half step, the rest once per dt = {dt:g}"
                                       + (f" (diffusion limit {info['dt_max']:.3g} of the {tim['integrator']} "
                                          f"integrator)" if info else ""))
        rhs = build_rhs(problem, algebra, "rest")
        step = strang_split(problem.integrator, rhs, build_rhs(problem, algebra, "diffusion"), k)
        k_march = 1
    else:
        problem.stepping = info
        rhs, step, k_march = build_rhs(problem, algebra), problem.integrator, k
    start, state, stored = 0, u0, None
    if checkpoint is not None:
        checkpoint.bind(dt, n_steps, k)
        found = checkpoint.load(k) if resume else None
        if found is not None:
            start, state, stored = found
    bar = Progress(label, n_steps * k_march, enabled=progress, first=start)
    t0 = time.perf_counter()
    try:
        states = integrate(rhs, state, step, dt / k_march, n_steps * k_march, snaps * k_march, problem.fields,
                           tim["integrator"], progress=bar, start_step=start, stored=stored,
                           checkpoint=checkpoint, scale=float(np.abs(u0).max()) if u0.size else 1.0,
                           substeps=k_march)
    except StabilityError as exc:
        raise _with_prediction(exc, problem, algebra, u0, dt / k_march) from None
    finally:
        bar.close()
    return states, snaps * dt, dt, time.perf_counter() - t0


def _with_prediction(exc: StabilityError, problem: Problem, algebra, u0, dt) -> StabilityError:
    """Add the spectrum's verdict to a blow-up: the predicted limit and what kind of mode is fastest."""
    from ..engine.stability import estimate
    try:
        est = estimate(problem, algebra, u0)
    except Exception:        # the estimate is advice; the blow-up itself is the error
        return exc
    lam = complex(*est["largest_eigenvalue"])
    kind = "oscillatory (advective terms)" if abs(lam.imag) >= abs(lam.real) else "damped (diffusive terms)"
    grew = _largest_term(problem, algebra, exc.last_state)
    message = (f"{exc}. {grew}The spectrum predicts a stable limit dt ≤ {est['dt_max']:.3g} for the "
               f"{est['integrator']} integrator (the fastest mode is {kind}, |λ| = {abs(lam):.3g}); "
               f"set time.dt = {0.8 * est['dt_max']:.3g} or time.dt = 'auto'")
    return StabilityError(message, step=exc.step, time=exc.time, last_state=exc.last_state)


def _largest_term(problem: Problem, algebra, state) -> str:
    """Which declared term dominated the right-hand side at the last finite state (a sentence, or '')."""
    if state is None or not np.all(np.isfinite(state)):
        return ""
    all_terms = problem.terms
    best, size = None, -1.0
    try:
        for f, terms in all_terms.items():
            for term in terms:
                problem.terms = {g: ([term] if g == f else []) for g in all_terms}
                value = float(np.abs(build_rhs(problem, algebra)(0.0, state)).max())
                if value > size:
                    best, size = f"{f}: {term}", value
    finally:
        problem.terms = all_terms
    return f"The largest term at the last finite step was {best} (max {size:.3g}). " if best else ""


def _meta(problem: Problem, method: str, **extra) -> dict:
    out = {"method": method, "scene": problem.scene.data, "scene_source": problem.scene.source,
           "problem": problem.describe(), "versions": _versions(), **extra}
    if problem.stability is not None:
        out["stability"] = problem.stability
    return out


def solve(scene, order: int | None = None, progress: bool = False, checkpoint_dir=None,
          checkpoint_every: float = 30.0, checkpoint_steps: int | None = None, resume: bool = False) -> Solution:
    """Intrusive S-SPH of a scene (name, path or :class:`Scene`) at ``order``.

    ``checkpoint_dir``: write ``checkpoint.npz`` there during the run, every
    ``checkpoint_every`` seconds (or every ``checkpoint_steps`` steps); with
    ``resume``, continue from it.  The result equals an uninterrupted run's.
    """
    t_start = time.perf_counter()
    scene = _scene(scene)
    problem = Problem(scene)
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
    algebra.compile()                # the numba kernel's first call (compiled, or loaded from the cache)
    t_compile = time.perf_counter()
    _resolve_dt(problem, algebra, u0)
    t_stability = time.perf_counter()
    meta = _meta(problem, "s-sph", order=int(basis.indices.sum(axis=1).max()) if basis.size else 0,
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
        states, times, dt, solve_s = _run(problem, algebra, u0, progress, f"{scene.name} S-SPH", ckpt, resume)
    except Interrupted as exc:
        if exc.states:
            _, dt, snaps = _grid(problem)
            exc.partial = finish(exc.states, snaps[:len(exc.states)] * dt, time.perf_counter() - t_stability,
                                 partial={"reason": str(exc), "snapshots_completed": len(exc.states),
                                          "last_step": exc.step})
        raise
    meta["dt"] = dt
    meta["time_stepping"] = problem.stepping or {"substeps": 1}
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
    """
    t_start = time.perf_counter()
    scene = _scene(scene)
    problem = Problem(scene)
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
        _resolve_dt(problem, first_batch, np.stack([first_batch.initial(f) for f in problem.fields]))
    _, dt, snaps = _grid(problem)
    problem.fixed_substeps = _sample_substeps(problem, xi, batch, _diffusion_step(problem, dt))
    t_setup = time.perf_counter()
    meta = _meta(problem, "monte-carlo", samples=samples, seed=seed, batch=batch, dt=dt,
                 workers=getattr(executor, "_max_workers", 1) if executor is not None else 1)
    state = {"sums": None, "done": 0, "solve_s": 0.0, "compile_s": 0.0}

    def finish(partial=None):
        stats = _sample_statistics(state["sums"], shift, state["done"])
        timings = {"setup_s": t_setup - t_start, "compile_s": state["compile_s"], "solve_s": state["solve_s"],
                   "total_s": time.perf_counter() - t_start}
        extra = {"partial": partial, "samples_completed": state["done"]} if partial else {}
        return Solution(problem.particles.x, snaps * dt, *stats[:2], problem.fields, mean_se=stats[2],
                        std_se=stats[3], timings=timings,
                        meta=dict(meta, problem=problem.describe(), time_stepping=problem.stepping or {"substeps": 1},
                                  **extra))

    def add(sums, seconds, count):
        state["sums"] = sums if state["sums"] is None else [a + b for a, b in zip(state["sums"], sums)]
        state["solve_s"] += seconds[0]          # (solve, kernel warm-up) seconds of the batch
        state["compile_s"] += seconds[1]
        state["done"] += count

    starts = list(range(0, samples, batch))
    shift = None
    try:
        first, seconds = _sample_batch(problem, xi[:batch], progress, f"{scene.name} MC {min(batch, samples)}/{samples}")
        shift = first.mean(axis=-1, keepdims=True)
        add(_power_sums(first, shift), seconds, first.shape[-1])
        if executor is None:
            for start in starts[1:]:
                arr, seconds = _sample_batch(problem, xi[start:start + batch], progress,
                                             f"{scene.name} MC {min(start + batch, samples)}/{samples}")
                add(_power_sums(arr, shift), seconds, arr.shape[-1])
        else:
            futures = [executor.submit(_remote_batch, scene.data, scene.source, xi[start:start + batch], shift,
                                       problem.resolved_dt, problem.fixed_substeps)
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


def _sample_batch(problem: Problem, xi: np.ndarray, progress: bool, label: str):
    """One batch of samples through the pointwise engine: (n_t, N, F, S) and (solve, compile) seconds.

    "Compile" is the kernel warm-up (:func:`~ssph_core.engine.rhs.warm_up`): numba
    compiling or loading each signature, and one right-hand side evaluation.
    """
    algebra = SampleAlgebra(problem, xi)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    t_compile = time.perf_counter()
    algebra.compile()
    compile_s = time.perf_counter() - t_compile
    states, _, _, seconds = _run(problem, algebra, u0, progress, label)
    return np.stack(states).transpose(0, 2, 1, 3), (seconds, compile_s)


def _power_sums(arr: np.ndarray, shift: np.ndarray) -> list[np.ndarray]:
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
    return _substeps_for(problem, dt, worst)


def _remote_batch(data: dict, source: str, xi: np.ndarray, shift: np.ndarray, dt=None, substeps=None):
    """A batch on an executor worker (the problem is rebuilt once per worker process)."""
    import json
    from ..scene.loading import validate
    key = (source, json.dumps(data, sort_keys=True, default=str))
    if key not in _WORKER_PROBLEMS:
        keep_large_allocations()
        _WORKER_PROBLEMS.clear()
        _WORKER_PROBLEMS[key] = Problem(validate(data, source))
    _WORKER_PROBLEMS[key].resolved_dt = dt
    _WORKER_PROBLEMS[key].fixed_substeps = substeps
    arr, seconds = _sample_batch(_WORKER_PROBLEMS[key], xi, False, "")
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
    """
    t_start = time.perf_counter()
    scene = _scene(scene)
    problem = Problem(scene)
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
        algebra.compile()
        compile_s += time.perf_counter() - t_compile
        _resolve_dt(problem, algebra, u0)
        states, times, dt, s = _run(problem, algebra, u0, progress, f"{scene.name} collocation")
        solve_s += s
        arr = np.stack(states).transpose(0, 2, 1, 3)                          # (n_t, N, F, Q_b)
        proj = weights[part][:, None] * basis.evaluate(nodes[part])          # (Q_b, P)
        c = arr @ proj                                                        # (n_t, N, F, P)
        coeffs = c if coeffs is None else coeffs + c
        first = first + arr @ weights[part]
        second = second + (arr * arr) @ weights[part]
    timings = {"setup_s": t_setup - t_start, "compile_s": compile_s, "solve_s": solve_s,
               "total_s": time.perf_counter() - t_start}
    meta = _meta(problem, "collocation", level=level, nodes=int(nodes.shape[0]), sparse=sparse,  # after the runs
                 basis_size=basis.size, dt=dt, moments="quadrature",
                 time_stepping=problem.stepping or {"substeps": 1})
    # mean and std are the quadrature moments (not truncated to the basis); coeffs is the PC projection
    std = np.sqrt(np.clip(second - first * first, 0.0, None))
    return Solution(problem.particles.x, times, first, std, problem.fields, coeffs=coeffs,
                    timings=timings, meta=meta)

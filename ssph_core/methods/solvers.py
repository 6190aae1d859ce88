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
from ..engine.checkpoint import FILE as CHECKPOINT_FILE, fingerprint
from ..engine.problem import Problem
from ..engine.resources import (check_collocation, check_galerkin, check_memory, check_triple, regression_bytes,
                               state_bytes)
from ..engine.rhs import warm_up
from ..engine.run import RunState, diffusion_step, grid, march, resolve_dt, substeps_for
from ..engine.runtime import keep_large_allocations
from ..errors import Interrupted, SSPHError, StabilityError
from ..output.solution import Solution
from ..scene.loading import as_scene, q_norm
from ..stochastic import index_sets
from ..stochastic.basis import germs_from_uniforms, multi_indices, tensor_grid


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
    problem = Problem(scene)
    n_snap = problem.scene.data["time"]["snapshots"]
    q = int(scene.data["stochastic"]["order"] if order is None else order)
    check_galerkin(problem, q, n_snap)        # the order, P, the state, matrices, projections: before the basis
    if scene.data["stochastic"]["index_set"] != "adaptive":
        return _galerkin_run(problem, problem.basis(order), t_start, progress, checkpoint_dir, checkpoint_every,
                             checkpoint_steps, resume)
    return _adaptive_run(problem, q, t_start, progress, checkpoint_dir, checkpoint_every, checkpoint_steps, resume)


#: Where an adaptive run with checkpoints keeps its passes: ``DIR/adaptive/passes.json`` (the passes done and
#: their sets) and ``DIR/adaptive/pass-K/`` (pass K's checkpoint while it runs, its solution once done).
ADAPTIVE_FOLDER = "adaptive"


def _adaptive_state(folder, problem: Problem, q: int, resume: bool) -> dict:
    """The record of an adaptive run's finished passes in ``folder``: the saved one when resuming (checked
    against the scene: another scene's or maximum degree's is refused), else a fresh one (``"passes": []``)."""
    import json
    from pathlib import Path
    key = fingerprint(problem.scene.data, q)
    path = Path(folder) / ADAPTIVE_FOLDER / "passes.json"
    if not (resume and path.is_file()):
        return {"fingerprint": key, "passes": []}
    state = json.loads(path.read_text())
    if state.get("fingerprint") != key:
        raise SSPHError(f"{path}: the adaptive passes of a different scene (or stochastic.order); remove "
                        f"{path.parent} or run without --resume")
    return state


def _save_adaptive_state(folder, state: dict) -> None:
    """Write ``DIR/adaptive/passes.json`` atomically."""
    import json
    from pathlib import Path
    from ..files import atomic_write
    path = Path(folder) / ADAPTIVE_FOLDER / "passes.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: json.dump(state, f, indent=1))


def _adaptive_run(problem: Problem, q: int, t_start: float, progress: bool, checkpoint_dir, checkpoint_every,
                  checkpoint_steps, resume) -> Solution:
    """``stochastic.index_set = "adaptive"``: enrichment passes; the last one's run is the result when it adds nothing.

    With ``stochastic.adaptive.method = "prune"`` there is one pass, of total degree ``q`` on the pilot
    lattice, and the set that runs at the scene's particles is its terms holding at least the tolerance of the
    variance with their backward neighbours (:func:`~ssph_core.stochastic.index_sets.prune`).

    With ``stochastic.adaptive.pilot`` the passes run at those particles (a coarser lattice: the variance
    shares that choose the set are statistics of the solution, which a coarse lattice already has), and
    the chosen set then runs once at the scene's particles; that run is the result.

    With ``checkpoint_dir`` each pass checkpoints in its own folder and a finished pass's solution and set are
    kept (:data:`ADAPTIVE_FOLDER`), so ``resume`` continues with the pass that was running, from its checkpoint;
    the passes already done are not run again (the result is the uninterrupted run's, bit for bit).
    """
    from pathlib import Path
    scene = problem.scene
    cfg = scene.data["stochastic"]["adaptive"]
    final_problem = problem
    if cfg["pilot"] is not None:
        problem = Problem(scene.with_overrides({"particles.n": list(cfg["pilot"])}))
    caps = [min(c, q) for c in problem.caps]
    pruning = cfg["method"] == "prune"      # one pass of the whole set on the pilot, then the terms that hold
    if pruning and final_problem is problem:
        raise SSPHError("stochastic.adaptive.method = 'prune' needs stochastic.adaptive.pilot")
    indices = multi_indices(len(problem.germs), q if pruning else min(cfg["start"], q), caps)
    last_pass = 0 if pruning else cfg["passes"]
    history, sol, first, decided = [], None, 0, False
    if checkpoint_dir is not None:
        saved = _adaptive_state(checkpoint_dir, final_problem, q, resume)
        if saved["passes"]:                     # resumed: the finished passes are not run again
            done = saved["passes"][-1]
            first, decided = done["pass"], True
            sol = Solution.load(Path(checkpoint_dir) / ADAPTIVE_FOLDER / f"pass-{first}")
            history = [p["history"] for p in saved["passes"]]
            indices = np.asarray(done["indices"], dtype=np.int64)
    elif resume:
        raise SSPHError("resume = True needs a checkpoint directory (ssph run ... --out DIR --resume)")

    def run_set(on: Problem, chosen: np.ndarray, name: str):
        """One Galerkin run of ``chosen`` on ``on``, checkpointed in ``DIR/adaptive/name`` (resumed where it stopped)."""
        folder = None if checkpoint_dir is None else Path(checkpoint_dir) / ADAPTIVE_FOLDER / name
        resumable = bool(resume and folder is not None and (folder / CHECKPOINT_FILE).is_file())
        return _galerkin_run(on, on.basis(indices=chosen), time.perf_counter(), progress, folder, checkpoint_every,
                             checkpoint_steps, resumable), folder

    reason = None
    for n_pass in range(first, last_pass + 1):          # the first pass, then at most `passes` enrichments
        ran = not decided                       # else: the last finished pass, its decision made again from its run
        decided = False
        if ran:
            try:
                sol, folder = run_set(problem, indices, f"pass-{n_pass}")
            except StabilityError as exc:
                if sol is None:
                    raise StabilityError(f"adaptive index set, first pass (P = {indices.shape[0]}): {exc}") from None
                reason = (f"pass {n_pass} (P = {indices.shape[0]}) blew up ({str(exc).split(';')[0]}); the result "
                          f"is pass {n_pass - 1}'s")
                history.append({"pass": n_pass, "basis_size": int(indices.shape[0]), "blew_up": str(exc)})
                break
        shares = index_sets.variance_shares(np.moveaxis(sol.coeffs, 1, -2))    # (n_t, F, N, P) → (P,)
        if pruning:
            grown, dropped = index_sets.prune(indices, shares, cfg["tolerance"])
            added = []
        else:
            grown, added = index_sets.enrich(indices, shares, cfg["tolerance"], q, caps)
        if ran:
            at_tolerance = float(max([s for s in shares if s >= cfg["tolerance"]], default=0.0))
            entry = {"pass": n_pass, "basis_size": int(indices.shape[0]), "solve_s": sol.timings["solve_s"],
                     "terms_at_tolerance": int(np.sum(shares >= cfg["tolerance"])),
                     "germ_total_share": _germ_shares(problem, indices, sol.coeffs)}
            if pruning:
                gone = set(dropped)
                entry.update(kept=int(grown.shape[0]), largest_share_kept=at_tolerance,
                             largest_share_dropped=float(max(
                                 [s for r, s in zip(indices.tolist(), shares) if tuple(r) in gone], default=0.0)))
            else:
                entry.update(largest_share_refined=at_tolerance, would_add=len(added))
            history.append(entry)
            if folder is not None:
                sol.save(folder)
                (folder / CHECKPOINT_FILE).unlink(missing_ok=True)
                saved["passes"].append({"pass": n_pass, "indices": indices.tolist(), "history": entry})
                _save_adaptive_state(checkpoint_dir, saved)
        if pruning:
            reason = (f"pruned: kept the {grown.shape[0]} of the {indices.shape[0]} terms of total degree {q} "
                      f"that hold ≥ {cfg['tolerance']:g} of the variance on the pilot, with their backward "
                      f"neighbours ({len(dropped)} dropped)")
            break
        if not added:
            reason = (f"converged: every term holding ≥ {cfg['tolerance']:g} of the variance has its forward "
                      f"neighbours in the set (or at total degree {q} / the caps)")
            break
        if n_pass == cfg["passes"]:
            reason = (f"stopped after {cfg['passes']} enrichment passes (stochastic.adaptive.passes) with "
                      f"{len(added)} terms still worth adding")
            break
        indices = grown
    passes_s = float(sum(h.get("solve_s", 0.0) for h in history))
    final = None
    if final_problem is not problem:          # the pilot passes chose the set: it runs once at the scene's particles
        chosen = grown if pruning else np.asarray(sol.meta["multi_indices"], dtype=np.int64)
        sol, _ = run_set(final_problem, chosen, "final")
        final = {"particles": list(final_problem.scene.data["particles"]["n"]), "basis_size": int(chosen.shape[0]),
                 "solve_s": sol.timings["solve_s"], "pilot_passes_s": passes_s}
    sol.meta["index_set"] = {"kind": "adaptive", "method": cfg["method"], "tolerance": cfg["tolerance"], "max_order": q,
                             "pilot": None if final is None else list(cfg["pilot"]), "final": final,
                             "passes": history, "why": reason, "basis_size": int(sol.coeffs.shape[-1]),
                             "checkpoints": ("none: each pass runs from t = 0" if checkpoint_dir is None else
                                             f"each pass in {ADAPTIVE_FOLDER}/pass-K; --resume continues the "
                                             f"running pass and does not repeat the finished ones")}
    sol.timings["adaptive_passes_s"] = passes_s
    # the result's cost is every solve it needed (the passes, and with a pilot the run of the chosen set), so that
    # comparisons (ssph compare, report) charge the adaptive set for its passes; the result run's own is kept
    sol.meta["index_set"]["result_solve_s"] = sol.timings["solve_s"]
    sol.timings["solve_s"] = passes_s + (0.0 if final is None else final["solve_s"])
    sol.timings["total_s"] = time.perf_counter() - t_start
    return sol


def _germ_shares(problem: Problem, indices: np.ndarray, coeffs: np.ndarray) -> dict:
    """Each germ's total share of the variance at t_end (variance-weighted over particles, largest field)."""
    from ..stochastic.sensitivity import germ_groups, spatial_summary
    groups = germ_groups([g.name for g in problem.germs], (), group_fields=False)
    summary = spatial_summary(coeffs[-1], indices, groups, "total", axis=0)   # (F,) each
    return {k: float(np.nanmax(v)) if np.any(np.isfinite(v)) else 0.0 for k, v in summary.items()}


def _galerkin_run(problem: Problem, basis, t_start: float, progress: bool, checkpoint_dir, checkpoint_every,
                  checkpoint_steps, resume) -> Solution:
    """One S-SPH run of ``problem`` on ``basis`` (see :func:`solve`)."""
    scene, run = problem.scene, RunState()
    n_snap = scene.data["time"]["snapshots"]
    check_triple(problem, basis, n_snap)      # the triple tensor's non-zeros (estimated) and the run's work
    algebra = GalerkinAlgebra(problem, basis)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    t_setup = time.perf_counter()
    warm_up(problem, algebra)        # the numba kernels' first calls (compiled, or loaded from the cache)
    t_compile = time.perf_counter()
    resolve_dt(problem, algebra, u0, run)
    t_stability = time.perf_counter()
    meta = _meta(problem, run, "s-sph", order=int(basis.indices.sum(axis=1).max()) if basis.size else 0,
                 basis_size=basis.size, multi_indices=basis.indices,
                 index_set=_index_set_meta(problem))

    def finish(states, times, solve_s, partial=None):
        coeffs = np.stack(states).transpose(0, 2, 1, 3)            # (n_t, N, F, P)
        timings = {"setup_s": t_setup - t_start, "compile_s": t_compile - t_setup,
                   "stability_s": t_stability - t_compile, "solve_s": solve_s,
                   "total_s": time.perf_counter() - t_start}
        return Solution(problem.particles.x, times, basis.mean(coeffs), np.sqrt(basis.variance(coeffs)),
                        problem.fields, coeffs=coeffs, timings=timings, positions=moved_positions(run, len(states)),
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
    if run.positions is not None:
        from ..engine import motion
        meta["motion"] = dict(motion.describe(problem, run.positions, run.crossing, dt), **(run.remesh or {}))
    if ckpt is not None:
        meta["checkpoints_written"] = ckpt.written
    return finish(states, times, solve_s)


def moved_positions(run: RunState, count: int) -> np.ndarray | None:
    """The (n_t, N, d) positions of a moving Galerkin run's first ``count`` snapshots, or None when fixed."""
    if run.positions is None:
        return None
    return np.stack([x[:, :, 0] for x in run.positions[:count]])


def _index_set_meta(problem: Problem) -> dict:
    """What the scene's index set is, for ``meta["index_set"]`` (the adaptive loop adds its passes)."""
    sto = problem.scene.data["stochastic"]
    out = {"kind": sto["index_set"]}
    if sto["index_set"] == "anisotropic":
        out["weights"] = dict(zip([g.name for g in problem.germs],
                                  index_sets.normalised_weights(problem.germ_weights()).tolist()))
    elif sto["index_set"] == "hyperbolic":
        out["q_norm"] = q_norm(sto)
    return out


#: Monte Carlo sums its samples in chunks of this many, aligned to the global sample index: each
#: chunk's power sums run sample by sample, the chunks are added in order, and the shift is the mean of
#: the first ``min(samples, CHUNK)`` samples, so the float result is the same for any batch schedule and
#: any number of workers.
CHUNK = 64
#: What Monte Carlo decides before its batches run uses groups of this many samples, whatever the batch:
#: ``time.dt = "auto"`` takes the spectrum of the first ``min(samples, DECISION_SAMPLES)`` samples, the
#: substeps bound the diffusion over all samples this many at a time (the default batch, so runs with the
#: default batch decide as before).
DECISION_SAMPLES = 1000


def check_count(method: str, name: str, value, least: int, why: str) -> int:
    """``value`` as an int when it is an integer ≥ ``least``; else an SSPHError naming ``name`` and the value."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < least:
        raise SSPHError(f"{method}: {name} = {value!r}, but {name} must be an integer ≥ {least} ({why}); "
                        f"pass {name}={least} or more")
    return int(value)


def monte_carlo(scene, samples: int = 1000, seed: int = 0, batch: int = 1000,
                progress: bool = False, executor=None, keep_samples: bool = False) -> Solution:
    """Monte Carlo through the same engine: ``samples`` seeded draws in batches.

    The germ samples are drawn at once from ``numpy.random.default_rng(seed)``
    (inverse CDF of each germ's law).  The batches up to the first
    :data:`CHUNK` samples run in this process; the others run here too, or on
    ``executor`` (any ``concurrent.futures.Executor``, e.g. a
    ``ProcessPoolExecutor`` — ``ssph mc --workers N``).  The result is
    bit-identical for any ``batch`` and any number of workers: every sample
    is marched with the same arithmetic whatever batch it is in (a one-sample
    batch is marched as two copies, see :func:`_sample_batch`), the power sums
    about the mean of the first ``min(samples, CHUNK)`` samples run sample by
    sample within chunks of :data:`CHUNK` samples aligned to the global sample
    index, and the chunks are added in order; the step of ``time.dt = "auto"``
    and the substeps are decided on groups of :data:`DECISION_SAMPLES`
    samples, not on batches.
    Returns mean, std (unbiased) and their standard errors
    ``se(mean) = s/√n`` and ``se(std) ≈ √((m4 − s⁴)/n) / (2s)``.

    Parameters
    ----------
    scene : str or Path or Scene
        As for :func:`solve`.
    samples : int
        Number of draws (at least 2).
    seed : int
        Seed of the generator the germ samples come from (at least 0).
    batch : int
        Samples marched together as one state (at least 1); it sets the memory a batch needs, not the result.
    progress : bool
        Show a progress bar for each batch run in this process.
    executor : concurrent.futures.Executor, optional
        Runs the batches after the first :data:`CHUNK` samples; None runs them here.
    keep_samples : bool
        Keep every sample's solution at the last snapshot as ``Solution.samples``
        (S, N, F), for quantiles, exceedance probabilities and densities.

    Returns
    -------
    Solution
        ``mean``, ``std`` and their standard errors ``mean_se``, ``std_se`` (n_t, N, F);
        no ``coeffs``; ``samples`` when kept.  ``meta`` holds samples, seed, batch, workers, dt,
        time_stepping (and ``samples_t_index`` when samples are kept).  ``timings["solve_s"]`` is the
        batches' solve seconds summed, on an executor over all its workers (so it can exceed
        ``total_s``, the wall time): the one-process cost that speed-ups are measured against.

    Raises
    ------
    SSPHError
        For ``samples`` not an integer ≥ 2, ``batch`` not an integer ≥ 1, ``seed`` not an integer ≥ 0,
        or a batch that would not fit in memory.
    SceneError
        For a bad scene, or a positive parameter that is not positive in some sample.
    StabilityError
        When no automatic step is stable, or a batch blows up.
    Interrupted
        On Ctrl-C or SIGTERM, also while waiting for workers; once the completed batches
        hold 2 samples or more, ``partial`` is the Solution of their statistics.
    """
    samples = check_count("monte_carlo", "samples", samples, 2, "at least 2 samples are needed for a standard "
                                                                 "deviation")
    batch = check_count("monte_carlo", "batch", batch, 1, "the samples marched together as one state")
    seed = check_count("monte_carlo", "seed", seed, 0, "the seed of numpy.random.default_rng")
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem = Problem(scene)
    n_snap = problem.scene.data["time"]["snapshots"]
    f, n = len(problem.fields), problem.particles.n
    auto = scene.data["time"]["dt"] == "auto"
    spectrum = state_bytes(f, n, min(samples, DECISION_SAMPLES), 0, temporaries=24) if auto else 0   # ARPACK's
    check_memory(max(state_bytes(f, n, min(max(batch, 2), samples), n_snap), spectrum)
                 + 8 * f * n * n_snap * (4 + 5 * min(samples, CHUNK)) + 16 * samples * len(problem.germs)
                 + (8 * f * n * samples if keep_samples else 0),
                 f"Monte Carlo of {scene.name!r} in batches of {min(batch, samples)}",
                 "the batch size (--batch), time.snapshots or particles.n")
    xi = germs_from_uniforms(problem.germs, np.random.default_rng(seed).random((samples, len(problem.germs))))
    run = sample_run_state(problem, xi)      # dt and substeps decided on DECISION_SAMPLES groups, whatever the batch
    _, dt, snaps = grid(problem, run)
    t_setup = time.perf_counter()
    meta = _meta(problem, run, "monte-carlo", samples=samples, seed=seed, batch=batch, dt=dt,
                 workers=getattr(executor, "_max_workers", 1) if executor is not None else 1)
    state = {"sums": None, "held": [], "solve_s": 0.0, "compile_s": 0.0,
             "kept": np.empty((samples, n, f)) if keep_samples else None}
    if keep_samples:
        meta["samples_t_index"] = n_snap - 1

    def finish(partial=None):
        sums, done = state["sums"].result()
        stats = _sample_statistics(sums, state["sums"].shift, done)
        timings = {"setup_s": t_setup - t_start, "compile_s": state["compile_s"], "solve_s": state["solve_s"],
                   "total_s": time.perf_counter() - t_start}
        extra = {"partial": partial, "samples_completed": done} if partial else {}
        kept = state["kept"][:done] if keep_samples else None
        return Solution(problem.particles.x, snaps * dt, *stats[:2], problem.fields, mean_se=stats[2],
                        std_se=stats[3], samples=kept, timings=timings,
                        meta=dict(meta, problem=problem.describe(), time_stepping=run.stepping or {"substeps": 1},
                                  **extra))

    def keep(start, arr):
        if keep_samples:                                           # (S_b, N, F) at the last snapshot, copied
            state["kept"][start:start + arr.shape[-1]] = np.moveaxis(arr[-1], -1, 0)

    def timed(seconds):
        state["solve_s"] += seconds[0]          # (solve, kernel warm-up) seconds of the batch
        state["compile_s"] += seconds[1]

    def settle():
        """Fix the shift from the batches held so far and sum them (once; a no-op after)."""
        held = state["held"]
        if state["sums"] is None and held:
            first = np.concatenate([arr[..., :CHUNK] for _, arr in held], axis=-1)[..., :CHUNK]
            state["sums"] = _ChunkSums(_sequential_mean(first))
            for start, arr in held:
                state["sums"].add(_batch_pieces(arr, start, state["sums"].shift))
            held.clear()

    def interrupted(exc):
        settle()
        done = state["sums"].done if state["sums"] is not None else 0
        if done >= 2:
            exc.partial = finish({"reason": f"{exc}; statistics over the {done} samples of the completed batches"})
        return exc

    def label(start):
        return f"{scene.name} MC {min(start + batch, samples)}/{samples}"

    starts = list(range(0, samples, batch))
    try:
        i = 0
        while state["sums"] is None:        # here, until the first CHUNK samples have fixed the shift
            arr, seconds = _sample_batch(problem, run, xi[starts[i]:starts[i] + batch], progress, label(starts[i]))
            timed(seconds)
            keep(starts[i], arr)
            state["held"].append((starts[i], arr))
            i += 1
            if starts[i - 1] + arr.shape[-1] >= min(samples, CHUNK):
                settle()
        shift = state["sums"].shift
        if executor is None:
            for start in starts[i:]:
                arr, seconds = _sample_batch(problem, run, xi[start:start + batch], progress, label(start))
                timed(seconds)
                keep(start, arr)
                state["sums"].add(_batch_pieces(arr, start, shift))
        else:
            futures = [executor.submit(_remote_batch, scene.data, scene.source, xi[start:start + batch], start,
                                       shift, run.resolved_dt, run.fixed_substeps, keep_samples)
                       for start in starts[i:]]
            for start, fut in zip(starts[i:], futures):
                pieces, seconds, last = fut.result()
                timed(seconds)
                if keep_samples:
                    state["kept"][start:start + last.shape[0]] = last
                state["sums"].add(pieces)
    except Interrupted as exc:
        raise interrupted(exc)
    except KeyboardInterrupt:
        raise interrupted(Interrupted("interrupted while waiting for Monte Carlo batches")) from None
    return finish()


def sample_run_state(problem: Problem, xi: np.ndarray) -> RunState:
    """The time discretisation Monte Carlo would choose for the samples ``xi`` (see :func:`final_states`).

    ``time.dt = "auto"`` from the first :data:`DECISION_SAMPLES` samples, the
    substeps over all of them; pass it to several :func:`final_states` calls
    so that they all march with the same steps.

    Parameters
    ----------
    problem : Problem
    xi : numpy.ndarray
        (S, p) germ values: every sample the runs will take.

    Returns
    -------
    RunState
    """
    run = RunState()
    if problem.scene.data["time"]["dt"] == "auto":
        first = SampleAlgebra(problem, xi[:DECISION_SAMPLES])
        resolve_dt(problem, first, np.stack([first.initial(f) for f in problem.fields]), run)
    _, dt, _ = grid(problem, run)
    run.fixed_substeps = _sample_substeps(problem, xi, diffusion_step(problem, dt))
    return run


def final_states(problem: Problem, xi: np.ndarray, batch: int = 1000, progress: bool = False,
                 label: str = "samples", last_only: bool = True, run: RunState | None = None) -> tuple[np.ndarray, dict]:
    """The deterministic solution at given germ values, at t_end: (S, N, F), through the pointwise engine.

    With ``last_only=False`` every snapshot: (n_t, N, F, S).

    The time step and substeps are decided as :func:`monte_carlo` decides
    them (``time.dt = "auto"`` from the first :data:`DECISION_SAMPLES`
    samples, substeps over all of them), so every row is the run Monte Carlo
    would make for that sample.

    Parameters
    ----------
    problem : Problem
        The scene's problem (its germs give the columns of ``xi``).
    xi : numpy.ndarray
        (S, p) germ values.
    batch : int
        Samples marched together.
    progress : bool
        Progress bar per batch.
    label : str
        The progress bar's label.
    last_only : bool
        Keep only the last snapshot (default), else all of them.
    run : RunState, optional
        The time discretisation from :func:`sample_run_state` (default: decided for ``xi``).

    Returns
    -------
    states : numpy.ndarray
        (S, N, F) at the last snapshot, or (n_t, N, F, S) at every snapshot.
    info : dict
        ``dt``, ``time_stepping``, ``solve_s``, ``compile_s`` and the snapshot times ``times``.
    """
    batch = check_count("final_states", "batch", batch, 1, "the samples marched together as one state")
    run = sample_run_state(problem, xi) if run is None else run
    _, dt, snaps = grid(problem, run)
    n, f, m = problem.particles.n, len(problem.fields), xi.shape[0]
    out = np.empty((m, n, f)) if last_only else np.empty((len(snaps), n, f, m))
    solve_s = compile_s = 0.0
    for start in range(0, m, batch):
        arr, (s, c) = _sample_batch(problem, run, xi[start:start + batch], progress,
                                    f"{label} {min(start + batch, m)}/{m}")
        if last_only:
            out[start:start + arr.shape[-1]] = np.moveaxis(arr[-1], -1, 0)
        else:
            out[..., start:start + arr.shape[-1]] = arr
        solve_s, compile_s = solve_s + s, compile_s + c
    return out, {"dt": dt, "time_stepping": run.stepping or {"substeps": 1}, "solve_s": solve_s,
                 "compile_s": compile_s, "times": snaps * dt}


def _sample_batch(problem: Problem, run: RunState, xi: np.ndarray, progress: bool, label: str):
    """One batch of samples through the pointwise engine: (n_t, N, F, S) and (solve, compile) seconds.

    "Compile" is the kernel warm-up (:func:`~ssph_core.engine.rhs.warm_up`): numba
    compiling or loading each signature, and one right-hand side evaluation.
    A single sample is marched as two copies of it: the one-column sparse
    kernel sums without FMA contraction, every wider one with it, so only
    thus does a sample get the same arithmetic in whatever batch it lands.
    """
    single = xi.shape[0] == 1
    if single:
        xi = np.repeat(xi, 2, axis=0)
    algebra = SampleAlgebra(problem, xi)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    t_compile = time.perf_counter()
    warm_up(problem, algebra)
    compile_s = time.perf_counter() - t_compile
    states, _, _, seconds = march(problem, algebra, u0, run, progress, label)
    arr = np.stack(states).transpose(0, 2, 1, 3)
    if run.positions is not None:        # moving particles: each sample onto the lattice (particles.interpolate)
        arr = _onto_lattice(problem, arr, run.positions)
    return (arr[..., :1] if single else arr), (seconds, compile_s)


def _onto_lattice(problem: Problem, arr: np.ndarray, positions: list) -> np.ndarray:
    """Samples (n_t, N, F, S) at their own moved positions (N, d, S) per snapshot, interpolated to the lattice."""
    from ..particles.interpolate import onto
    p = problem.particles
    out = np.empty_like(arr)
    for j, x in enumerate(positions):
        for s in range(arr.shape[-1]):
            out[j, :, :, s] = onto(x[:, :, s], arr[j, :, :, s], p.x, p.lower, p.upper, p.periodic)
    return out


def _sequential_mean(arr: np.ndarray) -> np.ndarray:
    """The mean over the samples (last axis, kept), summed one sample after another in order."""
    total = np.zeros(arr.shape[:-1])
    for j in range(arr.shape[-1]):
        total += arr[..., j]
    return (total / arr.shape[-1])[..., None]


def _power_sums(arr: np.ndarray, shift: np.ndarray, acc: np.ndarray | None = None) -> np.ndarray:
    """Sums over the samples (last axis) of the first four powers of ``arr − shift``, stacked: (4, ...).

    The samples are added one after another in order, continuing ``acc``
    (the sums of the chunk's earlier samples) where it is given, so the sums
    of a chunk do not depend on how its samples were split between batches.
    """
    d = np.moveaxis(arr - shift, -1, 0)                 # (samples, ...)
    d2 = d * d
    out = np.zeros((4,) + d.shape[1:]) if acc is None else acc.copy()
    for p in range(4):                                  # one power at a time: three piece-sized temporaries
        term = (d, d2)[p] if p < 2 else d2 * d if p == 2 else d2 * d2
        for sample in term:
            out[p] += sample
    return out


def _batch_pieces(arr: np.ndarray, start: int, shift: np.ndarray) -> list:
    """A batch's samples (``arr``, from global sample ``start``) cut at the :data:`CHUNK` boundaries.

    A piece that begins a chunk becomes ``(first, "sums", (power sums, count))``;
    one that continues a chunk begun in an earlier batch stays
    ``(first, "samples", its samples)``, to be summed on where that chunk's
    first samples were (:class:`_ChunkSums`).
    """
    pieces, j, k = [], 0, arr.shape[-1]
    while j < k:
        first = start + j
        end = min(k, j + CHUNK - first % CHUNK)
        if first % CHUNK:
            pieces.append((first, "samples", arr[..., j:end].copy()))
        else:
            pieces.append((first, "sums", (_power_sums(arr[..., j:end], shift), end - j)))
        j = end
    return pieces


class _ChunkSums:
    """The power sums of a Monte Carlo run, chunk by chunk in sample order (see :data:`CHUNK`).

    Pieces (:func:`_batch_pieces`) arrive in sample order; a chunk's sums run
    sample by sample, and each completed chunk is added to the total in
    order: the same float operations whatever the batches were.
    """

    def __init__(self, shift: np.ndarray):
        self.shift = shift
        self.total = None           # the completed chunks
        self.open = None            # the sums of the chunk being filled
        self.done = 0               # samples added

    def add(self, pieces: list) -> None:
        """Add a batch's pieces, the next ones in sample order."""
        for first, kind, value in pieces:
            if first != self.done:
                raise RuntimeError(f"Monte Carlo sums: samples from {first} arrived after {self.done}")
            if kind == "sums":
                self.open, count = value
            else:
                self.open = _power_sums(value, self.shift, self.open)
                count = value.shape[-1]
            self.done += count
            if self.done % CHUNK == 0:
                self.total = self.open if self.total is None else self.total + self.open
                self.open = None

    def result(self):
        """The power sums (4, ...) over all samples added, and their number."""
        if self.open is None:
            return self.total, self.done
        return (self.open if self.total is None else self.total + self.open), self.done


_WORKER_PROBLEMS: dict = {}


def _sample_substeps(problem: Problem, xi: np.ndarray, dt: float):
    """Substeps for every batch of a Monte Carlo run, decided before the first one runs.

    Every sample's coefficients are checked up front (a positive parameter
    that is not positive in some sample is refused now, not after hours), and
    the diffusion limit is taken over all samples, :data:`DECISION_SAMPLES`
    at a time whatever the batch, so all batches — in this process or on
    workers — run the same time discretisation for any batch schedule.
    """
    from ..engine.stability import diffusion_limit
    positive = [p for p in problem.operator.positive if p in problem.coefficients]
    worst = None
    for start in range(0, xi.shape[0], DECISION_SAMPLES):
        algebra = SampleAlgebra(problem, xi[start:start + DECISION_SAMPLES])
        for name in positive:
            algebra.coefficient_fn(name)
        if problem.scene.data["time"]["substeps"] == "auto":
            limit = diffusion_limit(problem, algebra)
            if limit is not None and (worst is None or limit["dt_max"] < worst["dt_max"]):
                worst = limit
    if problem.scene.data["time"]["substeps"] != "auto":
        return int(problem.scene.data["time"]["substeps"]), None
    return substeps_for(problem, dt, worst)


def _remote_batch(data: dict, source: str, xi: np.ndarray, start: int, shift: np.ndarray, dt=None,
                  substeps=None, keep_samples: bool = False):
    """A batch (global samples from ``start``) on an executor worker: its pieces, seconds and kept samples.

    The problem is rebuilt once per worker process.
    """
    import json
    from ..scene.loading import validate
    key = (source, json.dumps(data, sort_keys=True, default=str))
    if key not in _WORKER_PROBLEMS:
        keep_large_allocations()
        _WORKER_PROBLEMS.clear()
        _WORKER_PROBLEMS[key] = Problem(validate(data, source))
    run = RunState(resolved_dt=dt, fixed_substeps=substeps)
    arr, seconds = _sample_batch(_WORKER_PROBLEMS[key], run, xi, False, "")
    last = np.moveaxis(arr[-1], -1, 0).copy() if keep_samples else None
    return _batch_pieces(arr, start, shift), seconds, last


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
        Nodes marched together as one state (at least 1).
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
        ``batch`` is not an integer ≥ 1, or the runs would need more memory than is available.
    StabilityError
        No stable automatic step, or a blow-up at some node.
    Interrupted
        Ctrl-C or SIGTERM during a batch (no partial result).
    """
    batch = check_count("collocation", "batch", batch, 1, "the nodes marched together as one state")
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem, run = Problem(scene), RunState()
    q = int(scene.data["stochastic"]["order"] if order is None else order)
    level = q if level is None else int(level)
    n_snap = problem.scene.data["time"]["snapshots"]
    check_collocation(problem, level, q, sparse, batch, n_snap)     # the grid and P: before they are built
    basis = problem.basis(order)
    nodes, weights = collocation_nodes(problem, level, sparse)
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
        if run.positions is not None:     # moving particles: each node onto the lattice (particles.interpolate)
            arr = _onto_lattice(problem, arr, run.positions)
        proj = weights[part][:, None] * basis.evaluate(nodes[part])          # (Q_b, P)
        c = arr @ proj                                                        # (n_t, N, F, P)
        coeffs = c if coeffs is None else coeffs + c
        first = first + arr @ weights[part]
        second = second + (arr * arr) @ weights[part]
    timings = {"setup_s": t_setup - t_start, "compile_s": compile_s, "solve_s": solve_s,
               "total_s": time.perf_counter() - t_start}
    meta = _meta(problem, run, "collocation", level=level, nodes=int(nodes.shape[0]), sparse=sparse,  # after the runs
                 basis_size=basis.size, multi_indices=basis.indices, order=q, dt=dt, moments="quadrature",
                 time_stepping=run.stepping or {"substeps": 1})
    # mean and std are the quadrature moments (not truncated to the basis); coeffs is the PC projection
    std = np.sqrt(np.clip(second - first * first, 0.0, None))
    return Solution(problem.particles.x, times, first, std, problem.fields, coeffs=coeffs,
                    timings=timings, meta=meta)


#: Sample designs of :func:`regression`: scipy.stats.qmc's scrambled Sobol and Halton sequences, Latin
#: hypercube, or plain random numbers; all seeded, mapped to the germs by their inverse CDFs.
REGRESSION_SAMPLING = ("sobol", "halton", "lhs", "random")


def _design_uniforms(kind: str, samples: int, dim: int, seed: int) -> np.ndarray:
    """``samples`` points in [0, 1)^dim of the design ``kind`` (see :data:`REGRESSION_SAMPLING`)."""
    if dim == 0:
        return np.zeros((samples, 0))
    if kind == "random":
        return np.random.default_rng(seed).random((samples, dim))
    from scipy.stats import qmc
    import warnings
    engine = {"sobol": qmc.Sobol, "halton": qmc.Halton, "lhs": qmc.LatinHypercube}[kind](d=dim, seed=seed)
    with warnings.catch_warnings():            # Sobol's balance warning for sample counts not a power of 2
        warnings.simplefilter("ignore", UserWarning)
        return np.clip(engine.random(samples), 1e-12, 1 - 1e-12)


def regression(scene, order: int | None = None, oversampling: float = 2.0, seed: int = 0, batch: int = 1000,
               progress: bool = False, sampling: str = "sobol") -> Solution:
    """Non-intrusive regression chaos: least squares on the S-SPH basis over a seeded sample design.

    ``S = ceil(oversampling · P)`` germ samples of the design ``sampling``
    (default a scrambled Sobol sequence; see :data:`REGRESSION_SAMPLING`),
    mapped by each germ's inverse CDF; the deterministic discretisation is run at
    each (the same pointwise engine), and the coefficients minimise
    ``Σ_s |u(ξ_s) − Σ_α û_α Φ_α(ξ_s)|²`` for every particle, field and
    snapshot at once (``numpy.linalg.lstsq`` on the S × P design matrix);
    mean and std follow from the coefficients as for S-SPH (Eq. 20).

    Parameters
    ----------
    scene : str or Path or Scene
        As for :func:`solve`.
    order : int, optional
        Total degree (of the scene's index set); default ``stochastic.order``.
    oversampling : float
        Samples per basis function (at least 1; 2 by default).
    seed : int
        Seed of the samples.
    batch : int
        Samples marched together.
    progress : bool
        Progress bars.
    sampling : str
        The sample design, one of :data:`REGRESSION_SAMPLING`.

    Returns
    -------
    Solution
        ``mean``, ``std`` and ``coeffs`` (n_t, N, F, P); ``meta`` with ``samples``, ``sampling``, ``oversampling``, ``seed``,
        the design matrix's ``condition`` number and the relative ``residual`` of the fit.

    Raises
    ------
    SSPHError
        For ``oversampling`` below 1, an unknown ``sampling``, or runs that would not fit in memory.
    """
    if sampling not in REGRESSION_SAMPLING:
        raise SSPHError(f"regression: sampling = {sampling!r}; allowed: {', '.join(REGRESSION_SAMPLING)}")
    if isinstance(oversampling, bool) or not isinstance(oversampling, (int, float)) or not oversampling >= 1:
        raise SSPHError(f"regression: oversampling = {oversampling!r}, but it must be a number ≥ 1 (samples per "
                        f"basis function; 2 is the usual choice)")
    seed = check_count("regression", "seed", seed, 0, "the seed of numpy.random.default_rng")
    t_start = time.perf_counter()
    keep_large_allocations()
    scene = as_scene(scene)
    problem = Problem(scene)
    q = int(scene.data["stochastic"]["order"] if order is None else order)
    n_snap = scene.data["time"]["snapshots"]
    check_galerkin(problem, q, n_snap)
    basis = problem.basis(q)
    samples = int(np.ceil(oversampling * basis.size))
    f, n = len(problem.fields), problem.particles.n
    check_memory(regression_bytes(f, n, batch, samples, basis.size, n_snap),
                 f"regression chaos of {scene.name!r} with {samples} samples (P = {basis.size})",
                 "stochastic.order, the oversampling, time.snapshots or particles.n")
    xi = germs_from_uniforms(problem.germs, _design_uniforms(sampling, samples, len(problem.germs), seed))
    t_setup = time.perf_counter()
    states, info = final_states(problem, xi, batch, progress, f"{scene.name} regression", last_only=False)
    t_fit = time.perf_counter()
    design = basis.evaluate(xi)                                           # (S, P)
    values = states.reshape(-1, samples).T                                # (S, n_t N F)
    coef, *_ = np.linalg.lstsq(design, values, rcond=None)               # (P, n_t N F)
    residual = float(np.linalg.norm(design @ coef - values) / max(np.linalg.norm(values), 1e-300))
    coeffs = np.moveaxis(coef.reshape(basis.size, *states.shape[:-1]), 0, -1)   # (n_t, N, F, P)
    fit_s = time.perf_counter() - t_fit
    timings = {"setup_s": t_setup - t_start, "compile_s": info["compile_s"], "solve_s": info["solve_s"] + fit_s,
               "fit_s": fit_s, "total_s": time.perf_counter() - t_start}
    index_set = _index_set_meta(problem)
    if index_set["kind"] == "adaptive":          # regression fits the largest set the enrichment may reach
        index_set = {"kind": "total", "note": "stochastic.index_set = 'adaptive' applies to S-SPH only"}
    meta = _meta(problem, RunState(), "regression", order=q, basis_size=basis.size, multi_indices=basis.indices,
                 index_set=index_set, samples=samples, sampling=sampling,
                 oversampling=float(oversampling), seed=seed,
                 condition=float(np.linalg.cond(design)), residual=residual, dt=info["dt"],
                 time_stepping=info["time_stepping"])
    return Solution(problem.particles.x, info["times"], basis.mean(coeffs), np.sqrt(basis.variance(coeffs)),
                    problem.fields, coeffs=coeffs, timings=timings, meta=meta)

"""The ``ssph`` command: list, run, mc, compare, stability, report, plot, export, bench.

Errors the user can cause are printed as one line, ``ssph: error: ...``,
without a traceback, and the exit code is 2 (1 for an unstable run).  Every
numeric option is checked as it is parsed (``--batch -1: must be a positive
integer``), and every output directory is created and proved writable before
the work for it starts.  Ctrl-C or SIGTERM gives 130: a finished solve is
written before the exact reference and the plots, which never cost it; an
interrupted run's completed part goes to ``--out``, or beside it to
``OUT.partial`` when ``--out`` holds a complete run.

Each ``cmd_NAME(args)`` runs ``ssph NAME``: it takes the parsed arguments (an
``argparse.Namespace`` from :func:`build_parser`) and returns the exit code.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys

from ..errors import Interrupted, SSPHError, StabilityError


def _overrides(pairs) -> dict:
    """``--set KEY=VALUE`` items as ``{key: value}``; an SSPHError for an item without ``=``."""
    from ..scene.loading import parse_value
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise SSPHError(f"--set {item!r}: expected KEY=VALUE, e.g. --set stochastic.order=3")
        key, value = item.split("=", 1)
        out[key.strip()] = parse_value(value.strip())
    return out


def _load(args):
    """The scene of ``args.scene`` with the ``--set`` overrides applied."""
    from ..scene.loading import load_scene
    return load_scene(args.scene, _overrides(args.set))


def _kl_lines(sol) -> list[str]:
    """One line per KL field: its mode count and the variance it captures."""
    return [f"KL field {name}: {info['modes']} modes capture {100 * info['captured_energy']:.2f} % of the variance"
            for name, info in sol.meta.get("problem", {}).get("kl", {}).items()]


def cmd_list(args) -> int:
    """``ssph list``: every registered operator, basis, kernel, integrator, scene and extreme case, with its origin.

    An operator's line gives the equation generated from its terms (``Operator.equation``), then its
    hand-written ``description`` where it has one, or why it breaks the plugin contract.
    """
    from ..contract.registry import registry
    from ..errors import PluginError
    reg = registry()
    for kind in reg.KINDS:
        print(f"{kind}:")
        for name, entry in sorted(reg.entries[kind].items()):
            desc = ""
            if kind == "operators":
                try:
                    desc = entry.obj.equation(entry.plugin)
                except PluginError as exc:
                    desc = f"BROKEN: {exc}"
                hand = getattr(entry.obj, "description", "")
                desc += f"  ({hand})" if hand and isinstance(hand, str) else ""
            print(f"  {name:<28} {entry.origin}" + (f"  — {desc}" if desc else ""))
    return 0


def cmd_run(args) -> int:
    """``ssph run SCENE``: an S-SPH run, its timings and its error against the exact solution where known.

    With ``--out`` the solution is written as soon as the solve is done; the
    exact reference (which may take longer than the solve) and the plots come
    after, so an interruption then keeps the solution (exit 130) and
    ``meta.json`` says the reference was not computed.

    Raises
    ------
    SSPHError
        If ``--plot`` or ``--resume`` is given without ``--out``, or ``--out`` is not a writable directory.
    """
    from ..methods.solvers import solve
    if args.plot:
        if not args.out:
            raise SSPHError("--plot writes the pictures to OUT/plots: give --out OUT as well")
        from ..output.plotting import require_matplotlib
        require_matplotlib()                       # fail now, not after the run
    scene = _load(args)
    if args.resume and not args.out:
        raise SSPHError("--resume continues from OUT/checkpoint.npz: give --out OUT as well")
    if args.out:
        _prepare_out(args, args.out)               # fail now, not after the run
    kept = _Kept(args)
    try:
        kept.sol = sol = solve(scene, progress=not args.quiet, checkpoint_dir=args.out,
                               checkpoint_every=args.checkpoint_every, resume=args.resume)
        if args.out:
            sol.meta["reference"] = {"status": "not computed",
                                     "reason": "pending: computed after the solution is written"}
            kept.save()
        t = sol.timings
        print(f"{scene.name}: S-SPH, order {sol.meta['order']}, P = {sol.meta['basis_size']} basis functions, "
              f"{sol.x.shape[0]} particles, t_end = {sol.t[-1]:g}")
        print(f"time: setup {t['setup_s']:.3f} s, compile {t['compile_s']:.3f} s, solve {t['solve_s']:.3f} s, "
              f"total {t['total_s']:.3f} s; peak memory {_peak_memory_mib():.0f} MiB")
        stepping = sol.meta.get("time_stepping", {})
        if stepping.get("substeps", 1) > 1 or stepping.get("splitting"):
            print(f"time stepping: {stepping['reason']}")
        if "stability" in sol.meta:
            st_ = sol.meta["stability"]
            print(f"time.dt = auto: predicted stable limit {st_['dt_max']:.4g}, used {st_['dt_used']:.4g} "
                  f"({st_['integrator']})")
        if "motion" in sol.meta:
            mo = sol.meta["motion"]
            print(f"particles moved with the mean of {', '.join(mo['velocity'])} (ALE form): spacing at t_end "
                  f"{mo['spacing_min'][-1]:.3g} … {mo['spacing_max'][-1]:.3g} (at t = 0: {mo['spacing_min'][0]:.3g})"
                  + (f"; neighbours came within {mo['steps_to_crossing_min']:.3g} steps of meeting"
                     if "steps_to_crossing_min" in mo else "")
                  + (f"; remeshed onto the lattice {mo['remeshes']} times (every {mo['remesh']} steps; particles "
                     f"had moved up to {mo['remesh_largest_return']:.3g} from it)" if mo.get("remesh") else ""))
        for line in _kl_lines(sol):
            print(line)
        if kept.written:
            print(f"wrote {kept.written}/solution.npz and {kept.written}/meta.json")
        kept.stage = "computing the exact reference"
        e = kept.reference(scene)
        if e is not None:
            print(f"relative L2 error vs exact at t = {sol.t[-1]:g}: mean {e['mean']:.3e}, std {e['std']:.3e} "
                  f"(reference {sol.timings['reference_s']:.3f} s, not in total)")
        if args.plot:
            kept.stage = "drawing the plots"
            from pathlib import Path
            from ..output.plotting import plot_solution
            for path in plot_solution(sol, Path(kept.written) / "plots"):
                print(f"wrote {path}")
        elif kept.written:
            _note_stale(kept.written)
    except KeyboardInterrupt:
        if kept.sol is None:                       # before the solve had begun: nothing to keep
            raise
        return kept.interrupted()
    return 0


class _Kept:
    """What ``ssph run`` has kept of a finished solve: the directory written, the stage reached.

    Every write happens with SIGINT and SIGTERM held back (:func:`_signals_held`),
    so a signal during one lets it finish and then interrupts what follows.
    """

    def __init__(self, args):
        self.args = args
        self.sol = None                # the finished solve's Solution
        self.written = None            # the directory holding it, once saved
        self.stage = "writing the solution"
        self.reference_start = None

    def save(self) -> None:
        """Write the solution to ``--out``; the run is complete, so its checkpoint is spent."""
        import shutil
        from pathlib import Path
        from ..engine.checkpoint import FILE
        from ..methods.solvers import ADAPTIVE_FOLDER
        from ..output.solution import partial_dir
        with _signals_held():
            self.written = _save(self.sol, self.args.out)
            (Path(self.args.out) / FILE).unlink(missing_ok=True)
            shutil.rmtree(Path(self.args.out) / ADAPTIVE_FOLDER, ignore_errors=True)    # an adaptive run's passes
            _remove_stale_partial(partial_dir(self.args.out))

    def reference(self, scene):
        """The exact reference at t_end and the errors against it (None where the scene has none).

        ``timings["reference_s"]`` gets its time and ``meta["reference"]`` its outcome;
        ``meta.json`` is rewritten when the solution was saved.
        """
        import time
        from ..methods.reference import errors, exact_like
        self.reference_start = start = time.perf_counter()
        try:
            ref = exact_like(self.sol, scene, last_only=True)
        except SSPHError as exc:
            e, outcome = None, {"status": "none", "reason": str(exc)}
        else:
            e = errors(self.sol, ref)
            outcome = {"status": "computed", "kind": "exact", "t": float(self.sol.t[-1]),
                       "error_mean": e["mean"], "error_std": e["std"],
                       "quadrature_points": ref.meta.get("quadrature_points")}
        self.sol.timings["reference_s"] = time.perf_counter() - start
        self.sol.meta["reference"] = outcome
        if self.written:
            with _signals_held():
                self.sol.save_meta(self.written)
        return e

    def interrupted(self) -> int:
        """Say what was kept after Ctrl-C / SIGTERM past the solve, and give 130."""
        import time
        where = f"ssph: interrupted after the solve, while {self.stage}"
        reference = self.sol.meta.get("reference", {})
        unfinished = reference.get("status") not in ("computed", "none")
        if self.stage == "computing the exact reference" and unfinished and self.reference_start is not None:
            spent = time.perf_counter() - self.reference_start
            self.sol.timings["reference_s"] = spent
            self.sol.meta["reference"] = {"status": "not computed", "reason": f"interrupted after {spent:.1f} s"}
            if self.written:
                try:
                    with _signals_held():
                        self.sol.save_meta(self.written)
                except OSError:
                    pass
        if self.written:
            rest = {"computing the exact reference": "; meta.json: reference not computed" if unfinished else "",
                    "drawing the plots": f"; draw them with `ssph plot {self.written}`"}.get(self.stage, "")
            print(f"{where}; the solution is complete and written to {self.written}/solution.npz and "
                  f"{self.written}/meta.json{rest}", file=sys.stderr)
        else:
            print(f"{where}; the solve had finished but, without --out, nothing was written", file=sys.stderr)
        return 130


def _save(sol, out):
    """``sol.save(out)`` (a partial run goes beside a complete one); an SSPHError if the disk refuses."""
    try:
        return sol.save(out)
    except OSError as exc:
        raise SSPHError(f"--out {out}: could not write the run ({exc.strerror or exc}); "
                        f"check the disk and the directory's permissions") from None


def _remove_stale_partial(folder) -> None:
    """Remove ``folder`` (DIR.partial) if it holds only an interrupted run's files: the run is now complete."""
    from ..output.solution import holds_complete_run
    if not (folder / "solution.npz").is_file() or holds_complete_run(folder):
        return
    for name in ("solution.npz", "meta.json"):
        (folder / name).unlink(missing_ok=True)
    try:
        folder.rmdir()
        print(f"removed {folder} (an interrupted run's part; the complete run replaces it)")
    except OSError:
        pass


def _note_stale(folder) -> None:
    """Say so when ``folder`` keeps plots or VTK files that may belong to the run just replaced."""
    from pathlib import Path
    old = [Path(folder) / d for d in ("plots", "vtk") if (Path(folder) / d).is_dir()]
    if old:
        print(f"note: {' and '.join(map(str, old))} may hold files of an earlier run; redraw with "
              f"`ssph plot {folder}` / `ssph export {folder}`")


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM back while a file is written; a signal that came is raised after, as Ctrl-C.

    The Python-level handlers are swapped for one that only records the
    signal (a thread's signal mask would not do: a signal sent to the process
    may land on one of the BLAS or numba threads).  Outside the main thread,
    where handlers cannot be set, nothing is held.
    """
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if caught:
        raise KeyboardInterrupt(signal.Signals(caught[0]).name)


def _prepare_out(args, path, label: str = "--out") -> None:
    """Create ``path`` and prove it writable (an SSPHError naming ``label`` if not), before any work.

    Directories created here are recorded in ``args`` so that a run that ends
    without writing anything leaves none behind (see :func:`_main`).
    """
    from ..files import prepare_dir
    created = prepare_dir(path, label)
    args.created_dirs = getattr(args, "created_dirs", []) + created


def _peak_memory_mib() -> float:
    """Peak resident memory of this process (ru_maxrss, KiB on Linux)."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _executor(workers: int, scheduler: str | None = None):
    """The executor for Monte Carlo batches.

    ``--scheduler ADDRESS`` (a running dask.distributed scheduler, the
    ``dask`` extra) gives that cluster's ``concurrent.futures`` executor;
    ``--workers N`` (N > 1) a local process pool; otherwise None (in-process).
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise SSPHError("--scheduler needs dask.distributed: pip install 'ssph[dask]'") from None
        return Client(scheduler).get_executor()
    if workers is None or workers <= 1:
        return None
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def _shutdown(pool) -> None:
    """Shut down a pool made by :func:`_executor` (a dask client executor is left to its cluster)."""
    if pool is not None and hasattr(pool, "_max_workers"):
        pool.shutdown(cancel_futures=True)


def cmd_mc(args) -> int:
    """``ssph mc SCENE``: a Monte Carlo run, locally or on a dask cluster."""
    from ..methods.solvers import monte_carlo
    scene = _load(args)
    if args.out:
        _prepare_out(args, args.out)               # fail now, not after the run
    pool = _executor(args.workers, args.scheduler)
    try:
        sol = monte_carlo(scene, samples=args.samples, seed=args.seed, batch=args.batch,
                          progress=not args.quiet, executor=pool, keep_samples=args.keep_samples)
    finally:
        _shutdown(pool)
    t = sol.timings
    workers = sol.meta.get("workers", 1)
    summed = f" (the batches' solve times summed; pool of {workers} workers)" if workers > 1 else ""
    print(f"{scene.name}: Monte Carlo, {args.samples} samples, seed {args.seed}; solve {t['solve_s']:.3f} s{summed}, "
          f"total {t['total_s']:.3f} s")
    for line in _kl_lines(sol):
        print(line)
    print(f"max standard error at t = {sol.t[-1]:g}: mean {sol.mean_se[-1].max():.3e}, std {sol.std_se[-1].max():.3e}")
    if args.out:
        from ..output.solution import partial_dir
        written = None
        try:
            with _signals_held():
                written = _save(sol, args.out)
                _remove_stale_partial(partial_dir(args.out))
        except KeyboardInterrupt:                  # held until the write was done
            if written is None:
                raise
            print(f"ssph: interrupted after the Monte Carlo run, while writing it; the result is complete and "
                  f"written to {written}/solution.npz and {written}/meta.json", file=sys.stderr)
            return 130
        print(f"wrote {written}/solution.npz and {written}/meta.json")
        _note_stale(written)
    return 0


def cmd_compare(args) -> int:
    """``ssph compare SCENE``: errors and solve times of S-SPH, Monte Carlo, collocation and regression chaos."""
    from ..methods.compare import compare
    scene = _load(args)
    if args.reference_level is not None:
        kind = args.reference or scene.data["compare"]["reference"]
        if kind != "quadrature":
            raise SSPHError(f"--reference-level {args.reference_level}: applies to a quadrature reference, and this "
                            f"comparison's is {kind!r}; add --reference quadrature or drop --reference-level")
        scene = scene.with_overrides({"compare.reference_level": args.reference_level})
    out = compare(scene, args.samples, args.seed, reference=args.reference,
                  reference_samples=args.reference_samples, workers=args.workers)
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return 0
    print(f"{out['scene']}: reference = {out['reference']}")
    if "reference_band" in out:
        print(f"  reference's own standard-error band: mean {out['reference_band']['mean']:.3e}, "
              f"std {out['reference_band']['std']:.3e}")
    for key in ("ssph", "monte_carlo", "collocation", "regression"):
        d = out[key]
        errs = f"mean {d['error_mean']:.3e}, std {d['error_std']:.3e}" if "error_mean" in d else "(reference)"
        print(f"  {key:<12} solve {d['solve_s']:9.4f} s   error {errs}")
    print(f"  MC standard-error band: mean {out['monte_carlo']['band_mean']:.3e}, std {out['monte_carlo']['band_std']:.3e}")
    v = out["ssph_vs_mc"]
    print(f"  S-SPH vs MC: mean {v['mean']:.3e} (band {v['band_mean']:.3e}), std {v['std']:.3e} (band {v['band_std']:.3e})")
    print(f"  solve-time ratio MC / S-SPH (order {out['ssph']['order']}): {out['ratio_mc_over_ssph']:.1f}x")
    if "exact_errors" in out:
        e = out["exact_errors"]
        rows = [f"MC {e['monte_carlo']['mean']:.3e}/{e['monte_carlo']['std']:.3e}"] + \
            [f"order {k.rsplit('_', 1)[1]} {v['mean']:.3e}/{v['std']:.3e}" for k, v in e.items()
             if k.startswith("ssph_order_")]
        print(f"  against the exact solution too (mean/std): {', '.join(rows)}")
    if out.get("matched"):
        m = out["matched"]
        print(f"  matched accuracy: order {m['order']} (mean {m['error_mean']:.3e}, std {m['error_std']:.3e}), "
              f"ratio {m['ratio_mc_over_ssph']:.1f}x")
    elif "matched" in out:
        print("  matched accuracy: no order of the sweep is no worse than Monte Carlo in both mean and std")
    if out.get("matched_expected"):
        m = out["matched_expected"]
        print(f"  matched against Monte Carlo's expected errors (mean {m['mc_expected_mean']:.3e}, std "
              f"{m['mc_expected_std']:.3e}): order {m['order']} (mean {m['error_mean']:.3e}, "
              f"std {m['error_std']:.3e}), ratio {m['ratio_mc_over_ssph']:.1f}x")
    elif "matched_expected" in out:
        print("  matched against Monte Carlo's expected errors: no order of the sweep is no worse in both")
    return 0


def cmd_stability(args) -> int:
    """``ssph stability SCENE``: the predicted largest stable dt against the scene's.

    Where no step is stable — a diffusion term whose diffusivity can be
    negative (the run refuses the scene; its error is quoted), or a linearised
    operator with growing modes — it says so instead of advising a smaller step.
    """
    from ..engine.stability import stability_report
    scene = _load(args)
    r = stability_report(scene, refuse=False)
    if args.json:
        print(json.dumps(r, indent=2, default=float))
        return 0
    lam = complex(*r["largest_eigenvalue"])
    refused, growing = r["refused"], r["dt_max"] <= 0
    which = (" (adaptive index set: the total-degree set of stochastic.order, the largest its passes can reach; "
             "each pass runs a subset of it)" if r["index_set"] == "adaptive" else "")
    print(f"{r['scene']}: {r['integrator']} integrator, P = {r['basis_size']}{which}")
    for name, v in r["coupling_speeds"].items():
        negative = name in r["diffusivities"] and v["min"] < 0
        bad = " (negative: the diffusion term has growing modes)" if negative else ""
        print(f"  coupling E[{name} Φ_i Φ_l]: eigenvalues in [{v['min']:.4g}, {v['max']:.4g}]{bad}")
    print(f"  largest Jacobian eigenvalue |λ| = {abs(lam):.4g} ({lam.real:.4g} {lam.imag:+.4g}i)")
    why = (f"none: the operator itself has growing modes (largest Re λ = {r['max_real_part']:.4g})"
           if refused or growing else f"{r['dt_max']:.4g}")
    print(f"  predicted largest stable dt (growth ≤ {r['growth_allowed']:g} over the run): {why}")
    auto = r["stable_at_scene_dt"] is None
    if refused:
        verdict = (f"UNSTABLE at any step: a diffusion term's diffusivity is negative in some modes, so the operator "
                   f"itself has growing modes; a smaller time.dt (or time.dt = 'auto') does not help, and ssph run "
                   f"refuses the scene: {refused}")
    elif growing:
        verdict = (f"UNSTABLE at any step: the linearised operator at t = 0 has growing modes, so neither a smaller "
                   f"time.dt nor time.dt = 'auto' helps; try {r['remedies']}")
    elif auto:
        verdict = f"{0.8 * r['dt_max']:.4g}"
    else:
        verdict = "stable" if r["stable_at_scene_dt"] else "UNSTABLE: lower time.dt or use time.dt = 'auto'"
    print(f"  time.dt = auto → {verdict}" if auto else f"  scene dt = {r['dt_scene']:g}: {verdict}")
    if scene.data["particles"]["motion"] != "fixed":
        print("  particles.motion = 'mean': this is the spectrum of the initial particles; a run records how soon "
              "neighbours came to meeting at its step (meta.json → motion.steps_to_crossing_min, below 1: they "
              "pass each other within a step)")
    return 0


def cmd_report(args) -> int:
    """``ssph report SCENE...``: the error-against-time sweep of every scene, written to ``args.out``."""
    from pathlib import Path
    from ..methods.report import sweep, write
    _prepare_out(args, args.out)                   # fail now, not after the sweep
    pool = _executor(args.workers, args.scheduler)
    results = {}
    if args.particles:                             # every scene's refusals before any run
        from ..methods.report import check_resolutions
        for name in args.scenes:
            check_resolutions(name, _overrides(args.set), args.particles)
    try:
        for name in args.scenes:
            plan = {k: getattr(args, k) for k in ("orders", "levels", "samples", "seeds") if getattr(args, k)}
            rows, ref = sweep(name, quick=args.quick, overrides=_overrides(args.set), executor=pool,
                              particles=args.particles, plan=plan)
            results[rows[0].scene if rows else name] = (rows, ref)
            print(f"{name}: {len(rows)} runs, reference = {ref}")
    finally:
        _shutdown(pool)
    for path in write(Path(args.out), results):
        print(f"wrote {path}")
    return 0


def _load_run(path: str):
    """The Solution saved in a run directory (``--out`` of run / mc), or an SSPHError saying what is missing."""
    import zipfile
    from pathlib import Path
    from ..output.solution import Solution
    p = Path(path)
    npz = p if p.is_file() else p / "solution.npz"
    if not npz.is_file():
        raise SSPHError(f"{path}: no run here (no solution.npz); write one with `ssph run SCENE --out DIR`")
    try:
        return Solution.load(p)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise SSPHError(f"{npz}: cannot read the saved run ({exc})") from None


def cmd_plot(args) -> int:
    """``ssph plot RUN_DIR``: PNG plots of a saved run (see :func:`~ssph_core.output.plotting.plot_solution`).

    With ``--sobol``, the Sobol index figures; with ``--pdf POINT``, the density at a point
    (:mod:`ssph_core.output.uq_plots`), a Monte Carlo histogram over it from ``--mc RUN_DIR``.
    """
    from pathlib import Path
    from ..output.plotting import plot_solution
    from ..output.uq_plots import plot_pdf, plot_sobol
    import numpy as np
    from .stats import parse_point
    if args.mc and not args.pdf:
        raise SSPHError("--mc RUN_DIR draws a Monte Carlo histogram under --pdf POINT; give --pdf too")
    sol = _load_run(args.run_dir)
    ref = _load_run(args.reference) if args.reference else None
    mc = _load_run(args.mc) if args.mc else None
    points = [parse_point(p) for p in args.pdf or []]
    out = Path(args.out) if args.out else Path(args.run_dir) / "plots"
    _prepare_out(args, out, "--out" if args.out else "--out (default RUN_DIR/plots)")
    written = []
    if args.reference and (args.sobol or points):
        raise SSPHError("--reference draws a second run beside the mean and std plots, not with --sobol or --pdf")
    t_index = -1 if not args.times else int(np.argmin(np.abs(sol.t - args.times[-1])))
    if args.sobol:
        written += plot_sobol(sol, out, t_index=t_index, fields=args.field)
    for point in points:
        for name in (args.field or [None]):
            written.append(plot_pdf(sol, point, out, field=name, mc=mc, t_index=t_index))
    if not args.sobol and not points:
        written = plot_solution(sol, out, times=args.times, fields=args.field, reference=ref)
    for path in written:
        print(f"wrote {path}")
    return 0


def cmd_particles(args) -> int:
    """``ssph particles SCENE``: a PNG of a 2-D scene's particles, its ghost particles and its boundary."""
    from pathlib import Path
    from ..engine.problem import Problem
    from ..output.plotting import plot_particles
    scene = _load(args)
    problem = Problem(scene)
    ghosts = problem.operators.ghosts()
    out = Path(args.out) if args.out else Path(f"{scene.name}-particles.png")
    gx = ghosts.x if ghosts is not None else problem.particles.x[:0]
    path = plot_particles(problem.particles.x, gx, out, f"{scene.name}: particles (blue) and ghosts (red)",
                          problem.geometry, problem.particles.lower, problem.particles.upper)
    print(f"{scene.name}: {problem.particles.n} particles, {len(gx)} ghosts; wrote {path}")
    return 0


def cmd_stats(args) -> int:
    """``ssph stats RUN_DIR``: Sobol table and quantiles at points (see :mod:`ssph_core.cli.stats`)."""
    from .stats import main as stats
    return stats(args, _load_run)


def cmd_export(args) -> int:
    """``ssph export RUN_DIR``: legacy VTK files and a ``.vtk.series`` for ParaView, or one netCDF file."""
    from pathlib import Path
    sol = _load_run(args.run_dir)
    if args.format == "netcdf":
        from ..output.netcdf import save_netcdf, xarray_module
        xarray_module()                                   # a missing extra is said before anything is made
        out = Path(args.out) if args.out else Path(args.run_dir)
        _prepare_out(args, out, "--out" if args.out else "--out (default RUN_DIR)")
        print(f"wrote {save_netcdf(sol, out)} (xarray.open_dataset reads it)")
        return 0
    from ..output.vtk import export_vtk
    out = Path(args.out) if args.out else Path(args.run_dir) / "vtk"
    _prepare_out(args, out, "--out" if args.out else "--out (default RUN_DIR/vtk)")
    written = export_vtk(sol, out)
    print(f"wrote {len(written) - 1} VTK files and {written[-1]} (open it in ParaView)")
    return 0


def cmd_extreme(args) -> int:
    """``ssph extreme``: the extreme-case suite (see :mod:`ssph_core.cli.extreme`)."""
    from .extreme import main as extreme
    return extreme(bisect=not args.no_bisect)


def cmd_bench(args) -> int:
    """``ssph bench``: kernel throughput next to numpy's dgemm rate."""
    from .bench import main as bench
    return bench()


#: Seeds are drawn into numpy's 64-bit generators and offset (the reference run's seed): below 2**63.
SEED_LIMIT = 2 ** 63


def _shown(text: str) -> str:
    """An option's value as typed, quoted where it would be invisible (empty, blanks)."""
    return text if text and not any(c.isspace() for c in text) else repr(text)


def _integer(minimum: int, what: str, limit: int | None = None):
    """An argparse ``type=``: an integer ≥ ``minimum`` (and < ``limit``), else the message ``VALUE: must be WHAT``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (limit is not None and value >= limit):
            raise argparse.ArgumentTypeError(f"{_shown(text)}: must be {what}")
        return value
    parse.__name__ = "integer"
    return parse


def _integers(minimum: int, what: str, limit: int | None = None):
    """An argparse ``type=``: comma-separated integers ≥ ``minimum`` (``512,1024``), else ``VALUE: must be WHAT``."""
    def parse(text: str) -> tuple:
        try:
            values = tuple(int(v) for v in text.split(","))
        except ValueError:
            values = ()
        if not values or min(values) < minimum or len(set(values)) != len(values) or \
                (limit is not None and max(values) >= limit):
            raise argparse.ArgumentTypeError(f"{_shown(text)}: must be {what}")
        return values
    parse.__name__ = "integers"
    return parse


def _number(what: str, positive: bool):
    """An argparse ``type=``: a finite float (> 0 with ``positive``, else ≥ 0)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            raise argparse.ArgumentTypeError(f"{_shown(text)}: must be {what}")
        return value
    parse.__name__ = "number"
    return parse


def _directory(text: str) -> str:
    """An argparse ``type=`` for ``--out``: any non-empty path (writability is checked before the run)."""
    if text == "":
        raise argparse.ArgumentTypeError("'': must be a directory path, e.g. --out results (an empty one writes "
                                         "nowhere)")
    return text


SAMPLES = _integer(2, "an integer of at least 2 (a standard error needs two samples)")
REFERENCE_SAMPLES = _integer(2, "an integer of at least 2 (a Monte Carlo reference needs two samples)")
REFERENCE_LEVEL = _integer(1, "an integer of at least 1 (a quadrature reference's level: L + 1 Gauss points a germ)")
BATCH = _integer(1, "a positive integer")
WORKERS = _integer(1, "a positive integer (1 runs in this process)")
SEED = _integer(0, "an integer from 0 to 2**63 - 1", SEED_LIMIT)
SECONDS = _number("a finite number of seconds greater than 0", positive=True)
TIME = _number("a finite time of at least 0", positive=False)
PARTICLE_COUNTS = _integers(2, "particle counts of at least 2, separated by commas and each once, e.g. 512,1024")
SWEEP_COUNTS = _integers(0, "integers of at least 0, separated by commas and each once, e.g. 1,2,3")
SWEEP_SEEDS = _integers(0, "seeds from 0 to 2**63 - 1, separated by commas and each once, e.g. 0,1,2", SEED_LIMIT)
SAMPLE_COUNTS = _integers(2, "sample counts of at least 2, separated by commas and each once, e.g. 100,1000")

#: An argparse error from one of the validators above: ``argument --batch: -1: must be ...``.
_VALUE_ERROR = re.compile(r"argument (?P<option>[^:]+): (?P<message>.*: must be .*)", re.S)


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose bad-value errors are one line: ``ssph: error: --batch -1: must be ...``.

    Other errors (a missing argument, an unknown option) keep argparse's usage
    line.  Either way the exit code is 2.
    """

    def error(self, message):
        """Print ``message`` (one line for a bad option value) to stderr and exit with 2.

        Parameters
        ----------
        message : str
            argparse's message.
        """
        m = _VALUE_ERROR.fullmatch(message)
        if m is None:
            super().error(message)
        option = m["option"].split("/")[-1]
        self.exit(2, f"ssph: error: {option} {m['message']}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``ssph`` argument parser with one subcommand per ``cmd_*`` function.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = Parser(prog="ssph", description="Stochastic SPH: intrusive polynomial chaos on SPH operators")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="registered operators, bases, kernels, integrators and scenes, with origins")
    sub.add_parser("bench", help="Galerkin product kernel throughput next to numpy's dgemm rate")
    ex = sub.add_parser("extreme", help="the extreme-case suite: predicted vs observed stable dt, outcome, error")
    ex.add_argument("--no-bisect", action="store_true", help="skip the observed-dt bisection (faster)")
    rp = sub.add_parser("report", help="error against run time: S-SPH orders, MC sample counts, collocation levels, "
                                               "regression orders")
    rp.add_argument("scenes", nargs="+", metavar="SCENE")
    rp.add_argument("--out", required=True, type=_directory, metavar="DIR",
                    help="write DIR/report.csv, report.md, error_vs_time.png")
    rp.add_argument("--quick", action="store_true", help="a reduced sweep (about a minute for the 1-D scenes)")
    rp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override scene keys (all scenes)")
    rp.add_argument("--workers", type=WORKERS, default=1, help="local worker processes for Monte Carlo batches")
    rp.add_argument("--scheduler", metavar="ADDRESS", help="run Monte Carlo batches on a dask.distributed cluster")
    rp.add_argument("--particles", type=PARTICLE_COUNTS, metavar="N,N,...",
                    help="sweep these particle counts per axis too (time.dt scaled by the spacing), every run "
                         "against the exact solution")
    rp.add_argument("--orders", type=SWEEP_COUNTS, metavar="Q,Q,...", help="S-SPH and regression orders to sweep")
    rp.add_argument("--levels", type=SWEEP_COUNTS, metavar="L,L,...", help="collocation levels to sweep")
    rp.add_argument("--samples", type=SAMPLE_COUNTS, metavar="N,N,...", help="Monte Carlo sample counts to sweep")
    rp.add_argument("--seeds", type=SWEEP_SEEDS, metavar="S,S,...", help="Monte Carlo seeds per sample count")

    pl = sub.add_parser("plot", help="PNG plots of a saved run: 1-D profiles, 2-D mean/std contours")
    pl.add_argument("run_dir", metavar="RUN_DIR", help="a directory written by `ssph run/mc --out`")
    pl.add_argument("--times", nargs="+", action="extend", type=TIME, metavar="T",
                    help="snapshot times to draw (nearest stored snapshot; default first, middle, last)")
    pl.add_argument("--field", nargs="+", action="extend", metavar="F", help="fields to draw (default all)")
    pl.add_argument("--reference", metavar="RUN_DIR2", help="a second saved run (e.g. Monte Carlo) drawn alongside")
    pl.add_argument("--out", type=_directory, metavar="DIR", help="where the PNGs go (default RUN_DIR/plots)")
    pl.add_argument("--sobol", action="store_true",
                    help="Sobol index curves (1-D) or maps (2-D) at the last --times (default t_end)")
    pl.add_argument("--pdf", action="append", metavar="POINT",
                    help="the surrogate's density at a point, e.g. x=0.25 (or x=0.25,y=0.5); repeatable")
    pl.add_argument("--mc", metavar="RUN_DIR2", help="a Monte Carlo run with kept samples: its histogram under --pdf")
    st = sub.add_parser("stats", help="Sobol indices (inputs × fields) and quantiles at points of a saved run")
    st.add_argument("run_dir", metavar="RUN_DIR", help="a directory written by `ssph run/mc --out`")
    st.add_argument("--at", action="append", metavar="POINT", help="a point, e.g. x=0.25 (or x=0.25,y=0.5); "
                                                                   "repeatable")
    st.add_argument("--q", nargs="+", type=float, metavar="P", help="quantile probabilities (default 0.05 0.5 0.95)")
    st.add_argument("--exceeds", nargs="+", type=float, metavar="V", help="also print P(u > V) at the points")
    st.add_argument("--time", type=TIME, metavar="T", help="the snapshot nearest to T (default t_end)")
    st.add_argument("--germs", action="store_true", help="a random field's KL germs one by one")
    st.add_argument("--samples", type=SAMPLES, default=20_000, metavar="N",
                    help="surrogate samples for the quantiles (default 20000)")
    st.add_argument("--seed", type=SEED, default=0, help="seed of the surrogate samples (default 0)")
    st.add_argument("--json", action="store_true", help="print the figures as JSON")
    xp = sub.add_parser("export", help="export a saved run: ParaView (legacy VTK + .vtk.series) or netCDF")
    xp.add_argument("run_dir", metavar="RUN_DIR", help="a directory written by `ssph run/mc --out`")
    xp.add_argument("--format", choices=["vtk", "netcdf"], default="vtk",
                    help="vtk (default) or netcdf (RUN_DIR/solution.nc through xarray, an optional extra)")
    xp.add_argument("--out", type=_directory, metavar="DIR",
                    help="where the files go (default RUN_DIR/vtk, or RUN_DIR for netcdf)")

    def scene_cmd(name, help):
        """A subcommand taking a SCENE and ``--set`` overrides."""
        c = sub.add_parser(name, help=help)
        c.add_argument("scene", help="a built-in scene name or a path to a TOML scene file")
        c.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a dotted scene key, e.g. --set stochastic.order=3 (repeatable)")
        return c

    r = scene_cmd("run", "intrusive S-SPH run")
    r.add_argument("--out", type=_directory, metavar="DIR", help="write DIR/solution.npz and DIR/meta.json")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--plot", action="store_true", help="after saving, write PNG plots to OUT/plots (needs --out)")
    r.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.npz (written during runs with --out) where it exists")
    r.add_argument("--checkpoint-every", type=SECONDS, default=30.0, metavar="SECONDS",
                   help="with --out, write OUT/checkpoint.npz atomically this often (default 30 s)")
    pa = scene_cmd("particles", "a PNG of a 2-D scene's particles, ghost particles and boundary")
    pa.add_argument("--out", metavar="PNG", help="the picture (default SCENE-particles.png)")
    m = scene_cmd("mc", "Monte Carlo run through the same engine")
    m.add_argument("--samples", type=SAMPLES, required=True, metavar="N", help="samples (at least 2)")
    m.add_argument("--seed", type=SEED, default=0, help="seed of the draws, 0 to 2**63 - 1 (default 0)")
    m.add_argument("--batch", type=BATCH, default=1000, help="samples per batch (default 1000)")
    m.add_argument("--workers", type=WORKERS, default=1, help="local worker processes for the batches")
    m.add_argument("--scheduler", metavar="ADDRESS", help="run the batches on a dask.distributed cluster")
    m.add_argument("--out", type=_directory, metavar="DIR", help="write DIR/solution.npz and DIR/meta.json")
    m.add_argument("--quiet", action="store_true")
    m.add_argument("--keep-samples", action="store_true",
                   help="keep every sample's solution at t_end (quantiles and densities by `ssph stats`)")
    st_ = scene_cmd("stability", "predicted largest stable time step vs the scene's")
    st_.add_argument("--json", action="store_true")
    c = scene_cmd("compare", "S-SPH vs Monte Carlo, collocation and regression chaos: errors and time ratios")
    c.add_argument("--samples", type=SAMPLES, required=True, metavar="N",
                   help="Monte Carlo samples (at least 2)")
    c.add_argument("--seed", type=SEED, default=0, help="seed of the draws, 0 to 2**63 - 1 (default 0)")
    c.add_argument("--reference", choices=("exact", "monte-carlo", "quadrature"), default=None,
                   help="what errors are measured against (default: the scene's compare.reference)")
    c.add_argument("--reference-samples", type=REFERENCE_SAMPLES, default=None, metavar="N",
                   help="samples of a monte-carlo reference (default: the scene's compare.reference_samples)")
    c.add_argument("--reference-level", type=REFERENCE_LEVEL, default=None, metavar="L",
                   help="level of a quadrature reference: L + 1 Gauss points a germ (default: the scene's "
                        "compare.reference_level)")
    c.add_argument("--workers", type=WORKERS, default=1, metavar="N",
                   help="processes for the reference Monte Carlo run (the timed runs stay in this process)")
    c.add_argument("--json", action="store_true", help="print the figures as JSON")
    return p


def _on_sigterm(signum, frame):
    """Turn SIGTERM into a KeyboardInterrupt, so it ends a run like Ctrl-C."""
    raise KeyboardInterrupt("SIGTERM")


def main(argv=None) -> int:
    """Run the ``ssph`` command line, with SIGTERM handled like Ctrl-C.

    Parameters
    ----------
    argv : list of str, optional
        Arguments after the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 1 for an unstable run, 2 for another SSPHError, 130 when interrupted, 141 when
        the reader of its output left (a closed pipe).
    """
    import signal
    import warnings
    warnings.formatwarning = lambda message, *a, **k: f"{message}\n"
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        code = _main(argv)
        sys.stdout.flush()                         # here, not at exit: a closed pipe is then caught below
        return code
    except BrokenPipeError:                        # e.g. ``ssph list | head``: the reader left; no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())      # (Python's own exit flush would fail again)
        os.close(devnull)
        return 141                                 # 128 + SIGPIPE, as a shell reports it
    finally:
        signal.signal(signal.SIGTERM, previous)


def _main(argv=None) -> int:
    """Parse ``argv``, run the subcommand and turn ssph errors into a message and an exit code."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:                      # --help (0) or a bad argument (2, already printed)
        return exc.code if isinstance(exc.code, int) else 2
    handler = {"list": cmd_list, "run": cmd_run, "mc": cmd_mc, "compare": cmd_compare,
               "bench": cmd_bench, "stability": cmd_stability, "report": cmd_report,
               "extreme": cmd_extreme, "plot": cmd_plot, "export": cmd_export,
               "stats": cmd_stats, "particles": cmd_particles}[args.command]
    try:
        return handler(args)
    except Interrupted as exc:
        return _interrupted(args, exc)
    except StabilityError as exc:
        print(f"ssph: error: {exc}", file=sys.stderr)
        return 1
    except SSPHError as exc:
        print(f"ssph: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ssph: interrupted before ssph {args.command} had a result; nothing written", file=sys.stderr)
        return 130
    finally:
        from ..files import remove_empty_dirs
        remove_empty_dirs(getattr(args, "created_dirs", []))     # an --out made for a run that wrote nothing


def _interrupted(args, exc: Interrupted) -> int:
    """Write an interrupted run's completed part to ``--out`` (beside a complete run there), say where; 130."""
    out = getattr(args, "out", None)
    if exc.partial is None or not out:
        print(f"ssph: {exc}; nothing complete to write", file=sys.stderr)
        return 130
    written = None
    try:
        with _signals_held():
            written = exc.partial.save(out)
    except KeyboardInterrupt:                      # a second signal, held until the write was done
        pass
    except (OSError, SSPHError) as exc_:
        why = exc_.strerror if isinstance(exc_, OSError) and exc_.strerror else exc_
        resume = f"; {out}/checkpoint.npz, where written, continues it with --resume" if args.command == "run" else ""
        print(f"ssph: {exc}; could not write the completed part for --out {out} ({why}){resume}", file=sys.stderr)
        return 130
    if written is None:
        print(f"ssph: {exc}; interrupted again while writing the completed part; nothing written", file=sys.stderr)
        return 130
    from pathlib import Path
    beside = f" ({out} holds a complete run, left as it was)" if Path(written) != Path(out) else ""
    resume = " (continue with the same command and --resume)" if args.command == "run" else ""
    print(f"ssph: {exc}; wrote the completed part to {written} (meta.json: partial){beside}{resume}",
          file=sys.stderr)
    return 130


if __name__ == "__main__":
    sys.exit(main())

"""Error against run time: ``ssph report SCENE... --out DIR``.

For each scene, S-SPH is swept over orders, Monte Carlo over sample counts
(several seeds, so its error has a band), stochastic collocation over
levels and regression chaos (least squares, oversampled 2× on a scrambled
Sobol design) over orders.  Every run's error is measured against the best reference the scene
has — the scene's ``compare.reference`` (an independent Monte Carlo run of
``compare.reference_samples`` where it says ``"monte-carlo"``, a tensor Gauss
rule of ``compare.reference_level`` where it says ``"quadrature"``, as for
``ssph compare``), else the exact solution where the operator provides one,
else the highest-fidelity run of the sweep (named in the output) — and its wall time
is split into set-up, compilation and solve.  Written: ``report.csv`` (one
row per run), ``report.md`` (tables and the speed-ups at matched accuracy) and
``error_vs_time.png`` (log-log, one line per method, mean and std errors;
needs matplotlib, the ``plot`` extra).

Speed-up at matched accuracy: for each Monte Carlo sample count (median error
over the seeds) the cheapest S-SPH run (resp. collocation run) whose mean and
std errors are both no worse (likewise collocation and regression runs), and
the ratio of solve times.

Over resolutions (``ssph report SCENE --particles 512,1024,2048``, issue 20):
every method runs at each particle count along the first axis (the other
axes refined alike), with ``time.dt`` scaled by the spacing (``dt · n₀ / n``,
n₀ the scene's count along the first axis, at most ``t_end``: the advective
limit and that of a viscosity ∝ h keep their ratio to the step; a constant
diffusivity's limit ∝ h² is left to ``time.substeps = "auto"``),
and every run is measured against the exact solution at its own particles
(the scene's ``compare.reference`` of the same discretisation has no meaning
across discretisations).  Each Monte Carlo group is then one (sample count,
particle count), and its match is the cheapest run of each method at any
resolution whose errors are no worse.  A run that blows up is a row with
infinite errors and the reason, not the end of the sweep.
"""
from __future__ import annotations

import csv
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SSPHError
from ..files import atomic_write
from .reference import errors_against, exact
from ..scene.loading import Scene, load_scene
from .solvers import collocation, monte_carlo, regression, solve

FULL = {"orders": (1, 2, 3, 4, 5), "samples": (10, 50, 200, 1000, 5000), "seeds": (0, 1, 2),
        "levels": (1, 2, 3, 4, 5)}
QUICK = {"orders": (1, 2, 3), "samples": (10, 100), "seeds": (0, 1), "levels": (1, 2, 3)}


@dataclass
class Row:
    """One run of a sweep: its errors against the reference and its timings.

    Parameters
    ----------
    scene, method, setting : str
        Scene name, method (``"s-sph"``, ``"collocation"``, ``"regression"``, ``"monte-carlo"``) and its setting,
        e.g. ``"order 2"`` or ``"200 samples, seed 1"``.
    error_mean, error_std : float
        Relative L2 errors of mean and std at t_end.
    setup_s, compile_s, solve_s, total_s : float
        The run's wall times in seconds.
    extra : dict
        Anything else to keep with the row.
    """

    scene: str
    method: str
    setting: str
    error_mean: float
    error_std: float
    setup_s: float
    compile_s: float
    solve_s: float
    total_s: float
    extra: dict = field(default_factory=dict)


def _row(scene, method, setting, sol, ref, particles=None) -> Row:
    """The :class:`Row` of one run ``sol`` of ``scene`` (a Scene) measured against ``ref``.

    ``sol`` may be a :class:`~ssph_core.errors.StabilityError`: the run blew up (infinite errors, the reason kept).
    """
    extra = {} if particles is None else {"particles": int(particles)}
    if isinstance(sol, Exception):
        reason = str(sol).split(". ")[0].split("; ")[0]             # the first sentence: where and what grew
        return Row(scene.name, method, setting, float("inf"), float("inf"), 0.0, 0.0, float("inf"), float("inf"),
                   dict(extra, failed=reason))
    e = errors_against(sol, ref, scene)
    t = sol.timings
    return Row(scene.name, method, setting, e["mean"], e["std"], t.get("setup_s", 0.0), t.get("compile_s", 0.0),
               t["solve_s"], t["total_s"], extra)


def at_resolution(name, overrides: dict | None, n: int) -> Scene:
    """The scene ``name`` with ``n`` particles along each lattice axis and ``time.dt`` scaled by the spacing.

    Parameters
    ----------
    name : str or Path
        A scene name or file.
    overrides : dict, optional
        Dotted keys applied first (``particles.n`` and ``time.dt`` among them are then rescaled).
    n : int
        Particles along the first axis (≥ 2); the other axes keep their ratio to it.

    Returns
    -------
    Scene

    Raises
    ------
    SSPHError
        ``n`` below 2, a scene whose ``time.dt`` is ``"auto"`` (there is no step to scale), or one whose
        particles come from ``particles.file``.
    """
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise SSPHError(f"--particles {n!r}: each particle count must be an integer ≥ 2")
    base = load_scene(name, overrides)
    if base.data["particles"].get("file"):
        raise SSPHError(f"--particles with particles.file = {base.data['particles']['file']!r}: the particles "
                        f"come from the file, so there is no lattice to refine; sweep files of your own instead")
    counts = [int(c) for c in base.data["particles"]["n"]]
    dt = base.data["time"]["dt"]
    if not isinstance(dt, (int, float)):
        raise SSPHError(f"--particles with time.dt = {dt!r}: give the scene a number for time.dt (it is scaled "
                        f"by the spacing at each particle count)")
    factor = int(n) / counts[0]
    scaled = [max(2, round(c * factor)) for c in counts]       # every axis refined alike: dx/dy kept
    step = min(float(dt) / factor, float(base.data["time"]["t_end"]))
    return load_scene(name, dict(overrides or {}, **{"particles.n": scaled, "time.dt": step}))


def sweep(name_or_scene, quick: bool = False, overrides: dict | None = None, executor=None,
          particles=None, plan: dict | None = None) -> tuple[list[Row], str]:
    """Run the sweep for one scene; returns its rows and the name of the reference used.

    Parameters
    ----------
    name_or_scene : str or Path or Scene
        A scene name or file (loaded with ``overrides``), or a loaded scene.
    quick : bool
        Sweep the ``QUICK`` plan instead of ``FULL``.
    overrides : dict, optional
        Dotted scene keys and values applied when loading by name.
    executor : concurrent.futures.Executor, optional
        Runs the Monte Carlo batches (the sweep's and a Monte Carlo reference's).
    particles : sequence of int, optional
        Sweep these particle counts per axis (:func:`at_resolution`), every run against the exact
        solution; needs a scene name or file and an operator with an exact solution.
    plan : dict, optional
        Entries that replace the plan's (``orders``, ``samples``, ``seeds``, ``levels``).

    Returns
    -------
    rows : list of Row
        One per run: S-SPH orders, collocation levels, regression orders, Monte Carlo sample counts × seeds.
    reference : str
        The reference the errors were measured against.

    Raises
    ------
    SceneError
        An unknown scene name or a bad scene file or override.
    SSPHError
        What the solvers raise on purpose (StabilityError, Interrupted, memory).
    """
    plan = dict(QUICK if quick else FULL, **(plan or {}))
    if particles:
        return _resolution_sweep(name_or_scene, overrides, executor, [int(n) for n in particles], plan)
    scene = load_scene(name_or_scene, overrides) if not hasattr(name_or_scene, "data") else name_or_scene
    if scene.data["compare"]["reference"] == "monte-carlo":
        from .compare import REFERENCE_SEED
        if REFERENCE_SEED in plan["seeds"]:
            raise SSPHError(f"--seeds {REFERENCE_SEED}: that is the seed of the scene's Monte Carlo reference "
                            f"(compare.reference = 'monte-carlo'), so those runs would be the reference's own "
                            f"samples; choose other seeds")
    runs = _plan_runs(scene, plan, executor)
    ref = None
    if scene.data["compare"]["reference"] == "monte-carlo":      # as ``ssph compare``
        from .compare import monte_carlo_reference
        ref, ref_name = monte_carlo_reference(scene, scene.data["compare"]["reference_samples"], executor=executor)
    elif scene.data["compare"]["reference"] == "quadrature":
        from .compare import quadrature_reference
        ref, ref_name = quadrature_reference(scene)
    if ref is None:
        try:
            ref, ref_name = exact(scene, times=next(iter(runs.values())).t[-1:]), "exact"
        except SSPHError:
            key = ("s-sph", f"order {max(plan['orders'])}")
            ref, ref_name = runs[key], f"S-SPH {key[1]} (highest-fidelity run of the sweep)"
    rows = [_row(scene, m, s, sol, ref) for (m, s), sol in runs.items()]
    return rows, ref_name


def _plan_runs(scene, plan: dict, executor, call=None, suffix: str = "") -> dict:
    """Every run of ``plan`` on ``scene``: ``{(method, setting): Solution}``, after one warm-up solve.

    ``call(run, *args, **kwargs)`` runs each (default: directly; the resolution sweep's keeps a blow-up as
    the run's result); ``suffix`` ends every setting (the resolution's particle count and step).
    """
    call = call or (lambda run, *args, **kwargs: run(*args, **kwargs))
    runs = {}
    call(solve, scene, order=min(plan["orders"]))      # warm-up: first-call costs stay out of the timings
    for q in plan["orders"]:
        runs[("s-sph", f"order {q}{suffix}")] = call(solve, scene, order=q)
    for level in plan["levels"]:
        runs[("collocation", f"level {level}{suffix}")] = call(collocation, scene, level=level)
    for q in plan["orders"]:
        reg = call(regression, scene, order=q)
        samples = f", {reg.meta['samples']} samples" if not isinstance(reg, Exception) else ""
        runs[("regression", f"order {q}{samples}{suffix}")] = reg
    for n in plan["samples"]:
        for seed in plan["seeds"]:
            runs[("monte-carlo", f"{n} samples, seed {seed}{suffix}")] = call(
                monte_carlo, scene, samples=n, seed=seed, executor=executor)
    return runs


def check_resolutions(name, overrides, counts) -> None:
    """Refuse a sweep over particle counts before any run: each count's scene, and an exact solution.

    Raises
    ------
    SSPHError
        What :func:`at_resolution` refuses, or an operator without an exact solution (the sweep's reference).
    """
    scenes = [at_resolution(name, overrides, n) for n in counts]
    try:
        exact(scenes[0], times=[0.0])
    except SSPHError as exc:
        raise SSPHError(f"--particles measures every run against the exact solution: {exc}") from None


def _resolution_sweep(name, overrides, executor, counts: list[int], plan: dict) -> tuple[list[Row], str]:
    """:func:`sweep` over particle counts, every run against the exact solution at its particles."""
    from ..errors import StabilityError
    if hasattr(name, "data"):
        raise SSPHError("a sweep over particle counts needs the scene's name or file, not a loaded scene")

    def attempt(run, *args, **kwargs):
        try:
            return run(*args, **kwargs)
        except StabilityError as exc:
            return exc

    check_resolutions(name, overrides, counts)
    rows = []
    for n in counts:
        scene = at_resolution(name, overrides, n)
        runs = _plan_runs(scene, plan, executor, attempt,
                          f", {n} particles, dt {scene.data['time']['dt']:.3g}")
        done = next((s for s in runs.values() if not isinstance(s, Exception)), None)
        ref = exact(scene, times=done.t[-1:]) if done is not None else None
        rows += [_row(scene, m, s, sol, ref, particles=n) for (m, s), sol in runs.items()]
    return rows, "exact (at each particle count)"


def matched_speedups(rows: list[Row]) -> list[dict]:
    """For each MC sample count: the cheapest S-SPH / collocation run at least as accurate, and the ratio.

    Parameters
    ----------
    rows : list of Row
        One scene's sweep.

    Returns
    -------
    list of dict
        Per sample count: ``samples``, the medians ``mc_error_mean``, ``mc_error_std`` and
        ``mc_solve_s``, and under ``"s-sph"``, ``"collocation"`` and ``"regression"`` the match
        ``{"setting", "solve_s", "speedup"}``, or None where no run is as accurate; with a sweep over
        particle counts one entry per (sample count, particle count), with ``particles``.  Failed runs
        are never a match; a group with a failed seed is ``{"samples", "failed"}`` (and ``particles``).
    """
    out = []
    mc = {}
    for r in rows:
        if r.method == "monte-carlo":
            mc.setdefault((int(r.setting.split()[0]), r.extra.get("particles")), []).append(r)
    for (n, particles), group in sorted(mc.items(), key=lambda kv: (kv[0][1] or 0, kv[0][0])):
        if any("failed" in r.extra for r in group):
            out.append({"samples": n, **({"particles": particles} if particles is not None else {}),
                        "failed": next(r.extra["failed"] for r in group if "failed" in r.extra)})
            continue
        em = statistics.median(r.error_mean for r in group)
        es = statistics.median(r.error_std for r in group)
        ts = statistics.median(r.solve_s for r in group)
        entry = {"samples": n, "mc_error_mean": em, "mc_error_std": es, "mc_solve_s": ts}
        if particles is not None:
            entry["particles"] = particles
        for method in ("s-sph", "collocation", "regression"):
            ok = [r for r in rows if r.method == method and "failed" not in r.extra
                  and r.error_mean <= em and r.error_std <= es]
            if ok:
                best = min(ok, key=lambda r: r.solve_s)
                entry[method] = {"setting": best.setting, "solve_s": best.solve_s,
                                 "speedup": ts / best.solve_s if best.solve_s > 0 else float("inf")}
            else:
                entry[method] = None
        out.append(entry)
    return out


def write(out: Path, results: dict) -> list[Path]:
    """Write report.csv, report.md and (with matplotlib) error_vs_time.png.

    Parameters
    ----------
    out : Path
        The folder; created if missing.
    results : dict
        Scene name to ``(rows, reference)`` as :func:`sweep` returns them.

    Returns
    -------
    list of Path
        The files written.
    """
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def write_csv(f):
        w = csv.writer(f)
        w.writerow(["scene", "reference", "method", "setting", "error_mean", "error_std", "setup_s", "compile_s",
                    "solve_s", "total_s", "particles", "failed"])
        for name, (rows, ref) in results.items():
            for r in rows:
                w.writerow([r.scene, ref, r.method, r.setting, f"{r.error_mean:.6e}", f"{r.error_std:.6e}",
                            f"{r.setup_s:.6f}", f"{r.compile_s:.6f}", f"{r.solve_s:.6f}", f"{r.total_s:.6f}",
                            r.extra.get("particles", ""), r.extra.get("failed", "")])
    written.append(atomic_write(out / "report.csv", write_csv))
    lines = ["# ssph report: error against run time", ""]
    for name, (rows, ref) in results.items():
        lines += [f"## {name}", "", f"Reference: {ref}.  Errors: relative L2 at t_end.", "",
                  "| method | setting | mean error | std error | set-up s | compile s | solve s |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            if "failed" in r.extra:
                lines.append(f"| {r.method} | {r.setting} | failed: {_cell(r.extra['failed'])} | | | | |")
                continue
            lines.append(f"| {r.method} | {r.setting} | {r.error_mean:.3e} | {r.error_std:.3e} | {r.setup_s:.4f} | "
                         f"{r.compile_s:.4f} | {r.solve_s:.4f} |")
        lines += ["", "Speed-up at matched accuracy (median over the Monte Carlo seeds):", "",
                  "| MC samples | MC mean / std error | MC solve s | S-SPH match | S-SPH speed-up | "
                  "collocation match | collocation speed-up | regression match | regression speed-up |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for m in matched_speedups(rows):
            where = f" ({m['particles']} particles)" if "particles" in m else ""
            if "failed" in m:
                lines.append(f"| {m['samples']}{where} | failed: {_cell(m['failed'])} | | | | | | | |")
                continue

            def cell(x):
                return ("—", "not reached") if x is None else (f"{x['setting']} ({x['solve_s']:.4f} s)",
                                                               f"{x['speedup']:.1f}×")
            s, c, g = cell(m["s-sph"]), cell(m["collocation"]), cell(m["regression"])
            lines.append(f"| {m['samples']}{where} | {m['mc_error_mean']:.2e} / {m['mc_error_std']:.2e} | "
                         f"{m['mc_solve_s']:.3f} | {s[0]} | {s[1]} | {c[0]} | {c[1]} | {g[0]} | {g[1]} |")
        lines.append("")
    written.append(atomic_write(out / "report.md", lambda f: f.write("\n".join(lines))))
    png = _plot(out / "error_vs_time.png", results)
    if png:
        written.append(png)
    return written


def _cell(text: str) -> str:
    """``text`` inside a markdown table cell (its pipes escaped: a failure names ``max |u|``)."""
    return text.replace("|", "\\|")


def _plot(path: Path, results: dict) -> Path | None:
    """Plot error against solve time to ``path``; None without matplotlib."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    n = len(results)
    fig, axes = plt.subplots(n, 2, figsize=(10, 3.6 * n), squeeze=False)
    style = {"s-sph": ("o-", "C0"), "collocation": ("s--", "C2"), "regression": ("d-.", "C1"),
             "monte-carlo": ("^:", "C3")}
    for row_axes, (name, (rows, ref)) in zip(axes, results.items()):
        counts = sorted({r.extra.get("particles") or 0 for r in rows})
        for ax, stat in zip(row_axes, ("mean", "std")):
            drawn = False
            for method, (marker, colour) in style.items():
                for c, count in enumerate(counts):
                    mine = [r for r in rows if r.method == method and (r.extra.get("particles") or 0) == count]
                    pts = [(r.solve_s, getattr(r, f"error_{stat}")) for r in mine]
                    if method == "monte-carlo":
                        by_n = {}
                        for r in mine:
                            by_n.setdefault(int(r.setting.split()[0]), []).append(r)
                        pts = [(statistics.median(x.solve_s for x in g),
                                statistics.median(getattr(x, f"error_{stat}") for x in g))
                               for _, g in sorted(by_n.items())]
                        ax.scatter([r.solve_s for r in mine], [getattr(r, f"error_{stat}") for r in mine],
                                   color=colour, alpha=0.35, s=12)
                    pts = [(t, e) for t, e in pts if 0 < t < float("inf") and 0 < e < float("inf")]
                    if pts:                                   # in sweep order: order, level, samples
                        label = method + (f" ({count})" if count else "")
                        fade = 0.7 * c / max(len(counts) - 1, 1)         # finer counts paler
                        ax.plot(*zip(*pts), marker, color=colour, label=label, alpha=1.0 - fade)
                        drawn = True
            if not drawn:                                     # every run of the scene failed
                ax.set_title(f"{name}: {stat}: no run finished", fontsize=9)
                continue
            ax.set_xscale("log")
            ax.set_yscale("log")
            from matplotlib.ticker import NullFormatter
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("solve time [s]")
            ax.set_ylabel(f"relative L2 error of the {stat}")
            ax.set_title(f"{name}: {stat} (vs {ref.split(' (')[0]})", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
    plt.close(fig)
    return path

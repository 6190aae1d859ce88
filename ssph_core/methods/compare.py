"""S-SPH against Monte Carlo, collocation and regression chaos in one process (``ssph compare``)."""
from __future__ import annotations

import time

import numpy as np

from ..engine.problem import Problem
from ..errors import SceneError, SSPHError, StabilityError
from .reference import errors, errors_against, exact, mc_band
from .solvers import collocation, monte_carlo, regression, solve


def _no_worse(e: dict, than: dict) -> bool:
    """Whether both errors of ``e`` are at most those of ``than``."""
    return e["mean"] <= than["mean"] and e["std"] <= than["std"]


def try_exact(scene):
    """The exact reference at t_end where the scene has one, else None (its error is not raised).

    Parameters
    ----------
    scene : Scene
        The scene.

    Returns
    -------
    Solution or None
        The exact mean and std at t_end, or None where :func:`exact` raises an SSPHError.
    """
    try:
        return exact(scene, last_only=True)
    except SSPHError:
        return None


#: S-SPH solves shorter than this are repeated and their median solve time is reported.
REPEAT_BELOW_S = 1.0


def _timed_solve(scene, order: int):
    """``solve(scene, order)``; a short solve is repeated (up to 5 runs in all, for at most ~2 s of
    wall time including their set-up) and ``timings["solve_s"]`` becomes the median solve time,
    ``timings["solve_s_runs"]`` lists every run's; the other timings are the first run's.

    A 10 ms solve on a shared machine is easily doubled by one scheduler hiccup,
    while the Monte Carlo run it is set against lasts seconds and averages
    such noise out; the median of a few repeats is the fair figure.  (Monte
    Carlo and collocation are timed once.)
    """
    sol = solve(scene, order=order)
    runs = [sol.timings["solve_s"]]
    if runs[0] < REPEAT_BELOW_S:
        start = time.perf_counter()
        while len(runs) < 5 and time.perf_counter() - start < 2 * REPEAT_BELOW_S:
            runs.append(solve(scene, order=order).timings["solve_s"])
    sol.timings["solve_s_runs"] = runs
    sol.timings["solve_s"] = float(np.median(runs))
    return sol


#: The reference Monte Carlo run draws from seed ``REFERENCE_SEED + seed``: independent of the run it judges.
REFERENCE_SEED = 1_000_000


def _reference(scene, samples: int, seed: int, kind: str | None, reference_samples: int | None, workers: int):
    """(the kind used, the reference solution or None, its label, its own standard-error band or None)."""
    if workers < 1:
        raise SSPHError(f"workers = {workers}: need at least 1 process for the reference Monte Carlo run")
    cmp_ = scene.data["compare"]
    kind = kind or cmp_["reference"]
    if kind not in ("exact", "monte-carlo", "quadrature"):
        raise SSPHError(f"reference = {kind!r}: allowed: exact, monte-carlo, quadrature")
    if kind == "quadrature":
        if reference_samples is not None or workers > 1:
            raise SSPHError(f"reference_samples ({reference_samples}) and workers ({workers}) apply to a monte-carlo "
                            f"reference, and this comparison's reference is a quadrature: pass "
                            f"reference='monte-carlo' (--reference monte-carlo) or drop --reference-samples and "
                            f"--workers")
        ref, label = quadrature_reference(scene)
        return kind, ref, label, None
    if kind == "exact":
        if reference_samples is not None or workers > 1:
            raise SSPHError("reference_samples and workers apply to a monte-carlo reference, and this comparison's "
                            "reference is exact: pass reference='monte-carlo' (--reference monte-carlo) or drop them")
        ref = try_exact(scene)
        return kind, ref, ("exact" if ref is not None else f"monte-carlo ({samples} samples)"), None
    n = int(cmp_["reference_samples"] if reference_samples is None else reference_samples)
    if n < 2:
        raise SSPHError(f"reference_samples = {n}: a Monte Carlo reference needs at least 2 samples")
    executor = None
    if workers > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        # fresh interpreters: this process may already run OpenMP threads, which fork() cannot copy
        executor = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        ref, label = monte_carlo_reference(scene, n, seed, executor)
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)      # an error or Ctrl-C does not wait for queued batches
    return kind, ref, label, mc_band(ref)


def monte_carlo_reference(scene, samples: int, seed: int = 0, executor=None):
    """An independent Monte Carlo run of the scene's own discretisation, and its label.

    Seed ``REFERENCE_SEED + seed``: the ``compare.reference = "monte-carlo"`` of
    ``ssph compare`` and ``ssph report``.

    Parameters
    ----------
    scene : str or Path or Scene
        The scene.
    samples : int
        Number of samples.
    seed : int
        Offset added to ``REFERENCE_SEED``.
    executor : concurrent.futures.Executor, optional
        Passed to :func:`monte_carlo` for its batches.

    Returns
    -------
    ref : Solution
        The Monte Carlo run.
    label : str
        Samples and seed, for the report.

    Raises
    ------
    SSPHError
        Whatever :func:`monte_carlo` raises (SceneError, StabilityError, Interrupted included).
    """
    ref = monte_carlo(scene, samples=samples, seed=REFERENCE_SEED + seed, executor=executor)
    return ref, f"monte-carlo ({samples} samples, seed {REFERENCE_SEED + seed}) of the same discretisation"


#: The most runs a quadrature reference may take ((level + 1)^p): beyond, Monte Carlo is the reference to use.
QUADRATURE_MAX_NODES = 200_000


def quadrature_reference(scene, level: int | None = None):
    """A tensor Gauss rule on bounded germs through the scene's deterministic solver, and its label.

    ``level + 1`` Gauss points a germ (default ``compare.reference_level``), so
    ``(level + 1)^p`` runs of the same discretisation as every Monte Carlo
    sample; the mean and std are the rule's moments (:func:`~.solvers.collocation`).
    The rule is built on the bounded germs of ``stochastic.basis = "uniform"``
    (each input through its inverse CDF, Gauss–Legendre nodes) and without the
    scene's ``stochastic.max_degree`` caps, whatever basis the judged run uses:
    Gauss–Hermite nodes of a high level reach ±9σ, where shock-forming samples
    blow up, and a cap would thin the rule.  For a few inputs its error is the
    rule's, far below a sampling run's: on ``burgers1d-random-ic`` level 40 and
    80 agree to 6e-5 (mean) and 6e-4 (std) at T, where a 40,000-sample run is
    ±3.6e-3 in the std (docs/stability.md).

    Parameters
    ----------
    scene : Scene
        A loaded scene.
    level : int, optional
        Default ``compare.reference_level``.

    Returns
    -------
    ref : Solution
    label : str

    Raises
    ------
    SceneError
        A rule of more than :data:`QUADRATURE_MAX_NODES` nodes (too many inputs for a tensor rule).
    StabilityError
        A node's deterministic run blew up (the message names the reference).
    """
    level = int(scene.data["compare"]["reference_level"] if level is None else level)
    rule_scene = scene.with_overrides({"stochastic.basis": "uniform", "stochastic.max_degree": {}})
    p = len(Problem(rule_scene).germs)
    nodes = (level + 1) ** p
    if nodes > QUADRATURE_MAX_NODES:
        largest = int(round(QUADRATURE_MAX_NODES ** (1 / p))) if p else level
        while largest ** p > QUADRATURE_MAX_NODES:
            largest -= 1
        raise SceneError(f"compare.reference_level = {level}: a tensor rule on the scene's {p} germs would take "
                         f"{nodes:,} deterministic runs (at most {QUADRATURE_MAX_NODES:,}); use a level of at most "
                         f"{largest - 1} (--set compare.reference_level={largest - 1}) or a Monte Carlo reference "
                         f"(--reference monte-carlo, or compare.reference = 'monte-carlo' in the scene)")
    try:
        ref = collocation(rule_scene, level=level, order=1)
    except StabilityError as exc:
        raise StabilityError(f"the quadrature reference (compare.reference = 'quadrature', level {level}): a node's "
                             f"run blew up: {exc}. Use a lower compare.reference_level or a Monte Carlo reference "
                             f"(--reference monte-carlo)", step=exc.step, time=exc.time) from None
    return ref, (f"tensor Gauss–Legendre quadrature on bounded germs (level {level}, {ref.meta['nodes']} runs) "
                 f"of the same discretisation")


def compare(scene, samples: int, seed: int = 0, orders=None, reference: str | None = None,
            reference_samples: int | None = None, workers: int = 1) -> dict:
    """S-SPH vs Monte Carlo (and collocation, regression chaos) in one process; errors and time ratios.

    The reference every error is measured against (``reference``, else the
    scene's ``compare.reference``):

    * ``"exact"`` — the operator's exact solution; without one, the Monte
      Carlo run itself (then S-SPH's difference is set against the MC
      standard-error band);
    * ``"monte-carlo"`` — an independent Monte Carlo run of the same
      discretisation with ``reference_samples`` samples (seed
      ``REFERENCE_SEED + seed``, on ``workers`` processes; not timed against
      anything).  Through shocks the exact entropy solution differs from
      every method's discretisation by the shock smearing they share, so
      errors against it mostly measure that; the statistics of the
      discretisation itself are what the stochastic methods approximate.
      Where an exact solution exists too, the errors against it are listed
      under ``exact_errors``;
    * ``"quadrature"`` — a tensor Gauss–Legendre rule on bounded germs through the same
      deterministic solver (:func:`quadrature_reference`, level
      ``compare.reference_level``): for two or three inputs closer to the
      discretisation's statistics than any affordable sampling run; errors
      against an exact solution listed too, as for ``"monte-carlo"``.

    ``matched`` is the lowest order whose mean and std errors are both no
    worse than Monte Carlo's realised ones (one seed's luck included);
    ``matched_expected`` the lowest no worse than the errors Monte Carlo is
    expected to have, its standard-error band combined with a Monte Carlo
    reference's (``√(b_MC² + b_ref²)``; an exact or quadrature reference has
    none).  Solve times of S-SPH runs under
    ``REPEAT_BELOW_S`` are medians of repeats (see :func:`_timed_solve`);
    the Monte Carlo, collocation and regression runs are timed once (regression: at the scene's order,
    oversampled 2× on a scrambled Sobol design, :func:`~.solvers.regression`).

    Parameters
    ----------
    scene : Scene
        A loaded scene.
    samples : int
        Samples of the Monte Carlo run that is compared (and timed).
    seed : int
        Its seed; a Monte Carlo reference uses ``REFERENCE_SEED + seed``.
    orders : iterable of int, optional
        S-SPH orders swept; default 1 to ``stochastic.order``.
    reference : str, optional
        ``"exact"``, ``"monte-carlo"`` or ``"quadrature"``; default ``compare.reference``.
    reference_samples : int, optional
        Samples of a Monte Carlo reference; default ``compare.reference_samples``.
    workers : int
        Processes that run a Monte Carlo reference.

    Returns
    -------
    dict
        ``scene``, ``reference`` (its label), ``samples``, ``seed``, ``kl``; one entry each for
        ``ssph``, ``monte_carlo``, ``collocation`` and ``regression`` (method, solve_s, total_s, error_mean,
        error_std where measured), the S-SPH ``orders``, ``ratio_mc_over_ssph`` and
        ``ssph_vs_mc``; ``reference_band``, ``exact_errors``, ``matched`` and ``matched_expected`` where they
        apply.

    Raises
    ------
    SSPHError
        For ``workers < 1``, an unknown ``reference``, ``reference_samples`` or ``workers`` with
        an exact or quadrature reference, or fewer than 2 reference samples; a quadrature reference
        of too many nodes (SceneError, :func:`quadrature_reference`); and whatever the solvers raise.
    """
    q = scene.data["stochastic"]["order"]
    kind, ref, label, ref_band = _reference(scene, samples, seed, reference, reference_samples, workers)
    exact_too = try_exact(scene) if kind in ("monte-carlo", "quadrature") else None
    mc = monte_carlo(scene, samples=samples, seed=seed)
    sweep = {}
    for order in (orders or range(1, q + 1)):
        sweep[order] = _timed_solve(scene, order)
    main = sweep.get(q) or _timed_solve(scene, q)
    col = collocation(scene)
    reg = regression(scene)
    out = {"scene": scene.name, "reference": label, "samples": samples, "seed": seed,
           "kl": main.meta["problem"]["kl"]}
    if ref_band is not None:
        out["reference_band"] = ref_band
    base = ref if ref is not None else mc
    band = mc_band(mc, base)

    def entry(sol, method):
        e = errors_against(sol, base, scene) if sol is not mc or ref is not None else None
        d = {"method": method, "solve_s": sol.timings["solve_s"], "total_s": sol.timings["total_s"]}
        if "solve_s_runs" in sol.timings:
            d["solve_s_runs"] = sol.timings["solve_s_runs"]
        if e is not None:
            d["error_mean"], d["error_std"] = e["mean"], e["std"]
        return d

    out["ssph"] = dict(entry(main, "s-sph"), order=q, basis_size=main.meta["basis_size"])
    out["monte_carlo"] = dict(entry(mc, "monte-carlo"), band_mean=band["mean"], band_std=band["std"])
    out["collocation"] = dict(entry(col, "collocation"), nodes=col.meta["nodes"])
    out["regression"] = dict(entry(reg, "regression"), samples=reg.meta["samples"], sampling=reg.meta["sampling"])
    out["ratio_mc_over_ssph"] = mc.timings["solve_s"] / main.timings["solve_s"]
    out["orders"] = [dict(entry(s, "s-sph"), order=o) for o, s in sweep.items()]
    if exact_too is not None:
        out["exact_errors"] = {name: errors_against(sol, exact_too, scene) for name, sol in
                               [("monte_carlo", mc), ("collocation", col), ("regression", reg)] +
                               [(f"ssph_order_{o}", s) for o, s in sweep.items()]}
    if ref is not None:                   # (base is ref: out["orders"] holds each order's errors against it)
        by_order = {d["order"]: d for d in out["orders"]}

        def lowest_no_worse(than: dict, **extra):
            ok = [o for o, d in by_order.items() if _no_worse({"mean": d["error_mean"], "std": d["error_std"]}, than)]
            if not ok:
                return None
            return dict(by_order[min(ok)], **extra,
                        ratio_mc_over_ssph=mc.timings["solve_s"] / sweep[min(ok)].timings["solve_s"])

        out["matched"] = lowest_no_worse(errors(mc, ref, align=True))
        expected = {k: float(np.hypot(band[k], (ref_band or {}).get(k, 0.0))) for k in ("mean", "std")}
        out["matched_expected"] = lowest_no_worse(expected, mc_expected_mean=expected["mean"],
                                                  mc_expected_std=expected["std"])
    vs_mc = errors(main, mc, align=True)
    mc_band_own = mc_band(mc)
    out["ssph_vs_mc"] = {"mean": vs_mc["mean"], "std": vs_mc["std"],
                         "band_mean": mc_band_own["mean"], "band_std": mc_band_own["std"],
                         "within_band": {"mean": vs_mc["mean"] <= mc_band_own["mean"],
                                         "std": vs_mc["std"] <= mc_band_own["std"]},
                         "within_2x_band": {"mean": vs_mc["mean"] <= 2 * mc_band_own["mean"],
                                            "std": vs_mc["std"] <= 2 * mc_band_own["std"]}}
    return out

"""The extreme-case runner: stiff, long, wide and high-order variants of scenes.

The runner is generic; the cases come from plugins through the
``ssph_extreme_cases`` hook (the built-in suite, variants of the paper's
scenes, is registered by ``ssph_plugins/extreme_cases.py``).

``ssph extreme`` runs each case and prints, per case: the step the stability
estimate predicts, the largest step observed to run (a geometric bisection of
time.dt over actual runs), whether the scene's own step is stable, the error
against the exact reference where there is one, and the solve time.  A case
the method cannot handle is reported with the reason, never as NaN output.
"""
from __future__ import annotations

import math
import time
import numpy as np

from ..contract.cases import ExtremeCase
from ..contract.registry import registry
from ..errors import SceneError, SSPHError, StabilityError
from ..methods.reference import errors, exact_like
from ..scene.loading import load_scene
from ..methods.solvers import solve
from ..engine.stability import stability_report


MAX_LADDER_STEPS = 20_000     # the bisection does not try steps that need more time steps than this


def observed_max_dt(scene, start: float, factor: float = 1.5, tries: int = 12, growth: float = 10.0) -> float | None:
    """Largest dt on a geometric ladder (from ``start``) whose run stays within ``growth``.

    The same criterion as the prediction: the run completes and its largest
    coefficient at t_end is at most ``growth`` times the largest at t = 0.
    Steps that would need more than ``MAX_LADDER_STEPS`` time steps are not
    run (None: no runnable step found on the ladder).

    Parameters
    ----------
    scene : Scene
        The scene; each try overrides ``time.dt`` and sets ``time.substeps = 1``.
    start : float
        First step tried; the ladder goes up from it if it runs, else down.
    factor : float
        Ratio of neighbouring steps on the ladder.
    tries : int
        Most steps tried in either direction.
    growth : float
        Allowed ratio of the largest coefficient at t_end to that at t = 0.

    Returns
    -------
    float or None
        The largest step that ran within ``growth``.
    """
    t_end = scene.data["time"]["t_end"]

    def runs(dt):
        """Whether a run with step ``dt`` completes within ``growth``."""
        if dt > t_end or t_end / dt > MAX_LADDER_STEPS:
            return False
        try:
            sol = solve(scene.with_overrides({"time.dt": dt, "time.substeps": 1}))
        except StabilityError:
            return False
        return float(np.abs(sol.coeffs[-1]).max()) <= growth * float(np.abs(sol.coeffs[0]).max())
    dt = start
    if runs(dt):
        for _ in range(tries):
            if not runs(dt * factor):
                return dt
            dt *= factor
        return dt
    for _ in range(tries):
        dt /= factor
        if t_end / dt > MAX_LADDER_STEPS:
            break
        if runs(dt):
            return dt
    return None


def run_case(case: ExtremeCase, bisect: bool = True) -> dict:
    """Predict, bisect and run one case: first with one step per dt (the bare integrator), and
    where that blows up, with the remedies — ``time.dt = "auto"`` and ``time.substeps = "auto"``.

    Parameters
    ----------
    case : ExtremeCase
        The scene and overrides to run.
    bisect : bool
        Also search for the largest observed stable step (:func:`observed_max_dt`).

    Returns
    -------
    dict
        ``case``, ``note``, ``dt_scene``, ``dt_predicted``, ``dt_observed``, ``outcome`` and, where they apply,
        ``solve_s``, ``solve_s_auto``, ``error_mean``, ``error_std``, ``error_note`` and ``note_prediction``.

    Raises
    ------
    SceneError
        If the case's scene or overrides are invalid (a refused stability estimate is reported instead).
    """
    chosen = load_scene(case.scene, case.overrides)
    scene = chosen.with_overrides({"time.substeps": 1, "time.splitting": "none"})
    out = {"case": case.name, "note": case.note, "dt_scene": scene.data["time"]["dt"]}
    try:
        est = stability_report(scene)
        out["dt_predicted"] = est["dt_max"]
    except SceneError as exc:      # e.g. a viscosity whose Galerkin matrix is not positive definite
        out["dt_predicted"] = None
        out["outcome"] = f"refused before running: {str(exc).split(': ', 1)[-1]}"
        return out
    except SSPHError as exc:
        out["dt_predicted"] = None
        out["outcome"] = f"no estimate: {exc}"
        return out
    growing = est["dt_max"] < 1e-6 * out["dt_scene"]
    if growing:      # the linearised operator itself has growing modes: no step meets the growth criterion
        out["note_prediction"] = (f"the linearised operator at t = 0 has growing modes (largest Re λ = "
                                  f"{est.get('max_real_part', float('nan')):.3g}): no step is stable by the "
                                  f"growth criterion")
    start = out["dt_scene"] if growing else est["dt_max"]
    out["dt_observed"] = observed_max_dt(scene, start) if bisect else None
    t0 = time.perf_counter()
    try:
        sol = solve(scene)
        out["outcome"] = "stable at the scene's dt"
        if growing:
            out["outcome"] += f" ({out['note_prediction']}, but the growth stayed within the bound)"
        out["solve_s"] = sol.timings["solve_s"]
        if case.exact_applies:
            try:
                e = errors(sol, exact_like(sol, scene))
                out["error_mean"], out["error_std"] = e["mean"], e["std"]
            except SSPHError as exc:
                out["error_note"] = str(exc)
    except StabilityError as exc:
        out["outcome"] = f"unstable at the scene's dt: {str(exc).split(':')[0]}"
        out["solve_s"] = time.perf_counter() - t0
        if growing:
            out["outcome"] += f"; {out['note_prediction']}, so time.dt = auto does not apply"
        elif out["dt_predicted"]:
            auto = scene.with_overrides({"time.dt": "auto"})
            steps = scene.data["time"]["t_end"] / (0.8 * out["dt_predicted"])
            if steps <= 2e5:
                try:
                    sol = solve(auto)
                except StabilityError as again:
                    sol = None
                    out["outcome"] += (f"; with time.dt = auto ({0.8 * out['dt_predicted']:.3g}) it fails too: "
                                       f"{str(again).split(':')[0]}")
            else:
                sol = None
                out["outcome"] += f"; time.dt = auto would need {steps:.3g} steps (not run)"
            if sol is not None:
                out["outcome"] += f"; with time.dt = auto ({0.8 * out['dt_predicted']:.3g}) it runs"
                out["solve_s_auto"] = sol.timings["solve_s"]
                if case.exact_applies:
                    try:
                        e = errors(sol, exact_like(sol, auto))
                        out["error_mean"], out["error_std"] = e["mean"], e["std"]
                    except SSPHError as exc:
                        out["error_note"] = str(exc)
        if chosen.data["time"]["substeps"] == "auto":
            try:
                sol = solve(chosen)
                stepping = sol.meta["time_stepping"]
                k = stepping.get("diffusion_substeps", stepping["substeps"])
                how = (f"the diffusion split off, {k} substep{'s' * (k > 1)} per half step"
                       if stepping.get("splitting") else f"{k} substeps")
                out["outcome"] += (f"; with time.substeps = auto it runs ({how})"
                                   if k > 1 or stepping.get("splitting") else
                                   "; time.substeps = auto sees no diffusion limit and does not help")
            except StabilityError:
                out["outcome"] += "; time.substeps = auto does not help (the limit is not diffusive)"
    return out


def table(rows: list[dict]) -> str:
    """A Markdown table of :func:`run_case` results, one row per case.

    Parameters
    ----------
    rows : list of dict
        What :func:`run_case` returned.

    Returns
    -------
    str
        The table; missing or NaN figures are shown as ``—``.
    """
    def f(x, fmt="{:.3g}"):
        """``x`` formatted, or ``—`` where it is missing or NaN."""
        return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)
    lines = ["| case | scene dt | predicted stable dt | observed largest dt | outcome | mean error | std error | solve s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        predicted = "none (growing modes)" if r.get("note_prediction") else f(r.get("dt_predicted"))
        lines.append(f"| {r['case']} ({r['note']}) | {f(r['dt_scene'])} | {predicted} | "
                     f"{f(r.get('dt_observed'))} | {r.get('outcome', '')} | {f(r.get('error_mean'))} | "
                     f"{f(r.get('error_std'))} | {f(r.get('solve_s_auto', r.get('solve_s')), '{:.3f}')} |")
    return "\n".join(lines)


def main(bisect: bool = True, cases=None) -> int:
    """Run ``cases`` (default: every case the plugins register through ``ssph_extreme_cases``).

    Prints each outcome as it comes, then the :func:`table` of all.

    Parameters
    ----------
    bisect : bool
        Bisect for the observed largest stable step of each case.
    cases : list of ExtremeCase, optional
        The cases to run.

    Returns
    -------
    int
        0; a case that fails is reported in the table, not as an error.
    """
    if cases is None:
        cases = [entry.obj for entry in registry().entries["extreme_cases"].values()]
    rows = []
    for case in cases:
        r = run_case(case, bisect=bisect)
        rows.append(r)
        print(f"{r['case']}: {r.get('outcome')}", flush=True)
    print()
    print(table(rows))
    return 0

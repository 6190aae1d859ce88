"""Sobol indices by pick-freeze Monte Carlo through the same engine: an independent check of the chaos ones.

Two independent sample matrices ``A`` and ``B`` (n × p germ values, drawn
as :func:`~.solvers.monte_carlo` draws them) and, for each input group
``G``, the matrix ``A_B^G``: ``A`` with the columns of ``G`` taken from
``B`` (a random field's KL germs together with ``group_fields``).  With
``y_A = u(A)``, ``y_B = u(B)``, ``y_G = u(A_B^G)`` at t_end and ``f0`` the
mean of ``y_A`` and ``y_B``:

* first order (Saltelli et al. 2010, centred): ``V_G = mean[(y_B − f0)(y_G − y_A)]``;
* total (Jansen 1999): ``VT_G = mean[(y_A − y_G)²] / 2``;
* variance: ``V = mean[((y_A − f0)² + (y_B − f0)²) / 2]``;

``S_G = V_G / V`` and ``T_G = VT_G / V``, each with the delta-method
standard error of a ratio of means, ``sd(a − R b) / (√n · mean b)``.  The
spatial summary sums numerator and denominator over the particles before
the ratio (variance-weighted, as
:func:`~ssph_core.stochastic.sensitivity.spatial_summary`).  The cost is
``n (2 + number of groups)`` deterministic runs, all with one time
discretisation (an automatic step or substep count is decided over every
row of every matrix).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..engine.problem import Problem
from ..engine.resources import check_memory
from ..scene.loading import as_scene
from ..stochastic.basis import germs_from_uniforms
from ..stochastic.sensitivity import germ_groups
from .solvers import check_count, final_states, sample_run_state


@dataclass
class PickFreeze:
    """Pick-freeze Sobol estimates at t_end.

    Attributes
    ----------
    first, total : dict of str to ndarray
        (N, F) indices per input group.
    first_se, total_se : dict of str to ndarray
        (N, F) their standard errors.
    summary : dict of str to dict
        ``summary[kind][name]`` (F,): the variance-weighted spatial summary; ``summary_se`` the same for its
        standard errors.
    samples : int
        n, the rows of A and B.
    runs : int
        Deterministic runs made.
    seconds : float
        Wall time.
    meta : dict
        Scene name, seed, groups and their germs, dt.
    """

    first: dict
    total: dict
    first_se: dict
    total_se: dict
    summary: dict
    summary_se: dict
    samples: int
    runs: int
    seconds: float
    meta: dict = field(default_factory=dict)


def _ratio(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ratio of sample means ``mean(a)/mean(b)`` over axis 0 and its delta-method standard error."""
    n = a.shape[0]
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(mb > 0, ma / mb, np.nan)
        se = np.where(mb > 0, np.std(a - np.nan_to_num(r) * b, axis=0, ddof=1) / (np.sqrt(n) * mb), np.nan)
    return r, se


def pick_freeze(scene, samples: int = 1000, seed: int = 0, batch: int = 1000, group_fields: bool = True,
                progress: bool = False) -> PickFreeze:
    """First-order and total Sobol indices at t_end by pick-freeze Monte Carlo (module docstring).

    Parameters
    ----------
    scene : str or Path or Scene
        As for :func:`~.solvers.solve`.
    samples : int
        Rows n of each sample matrix (at least 2).
    seed : int
        Seed of ``numpy.random.default_rng`` (A and B from one generator).
    batch : int
        Samples marched together.
    group_fields : bool
        A random field's KL germs as one group (else one group per germ).
    progress : bool
        Progress bars.

    Returns
    -------
    PickFreeze

    Raises
    ------
    SSPHError
        For ``samples`` < 2 or runs that would not fit in memory.
    """
    samples = check_count("pick_freeze", "samples", samples, 2, "the estimators need at least 2 rows")
    seed = check_count("pick_freeze", "seed", seed, 0, "the seed of numpy.random.default_rng")
    t0 = time.perf_counter()
    scene = as_scene(scene)
    problem = Problem(scene)
    n, f, p = problem.particles.n, len(problem.fields), len(problem.germs)
    groups = germ_groups([g.name for g in problem.germs], problem.field_names, group_fields)
    n_snap = scene.data["time"]["snapshots"]
    check_memory(8 * n * f * samples * 5 + 8 * (3 + len(groups)) * samples * p
                 + 8 * n * f * min(batch, samples) * (n_snap + 8),
                 f"pick-freeze Sobol estimates of {scene.name!r} with {samples} samples",
                 "the number of samples or particles.n")
    a_mat, b_mat = germs_from_uniforms(problem.germs, np.random.default_rng(seed).random((2, samples, p)))
    mixed = {}
    for name, cols in groups.items():
        mixed[name] = a_mat.copy()
        mixed[name][:, list(cols)] = b_mat[:, list(cols)]
    # one time discretisation for every matrix (an automatic dt or substep count decided over all rows)
    run = sample_run_state(problem, np.concatenate([a_mat, b_mat, *mixed.values()]))
    y_a, info = final_states(problem, a_mat, batch, progress, f"{scene.name} pick-freeze A", run=run)
    y_b, _ = final_states(problem, b_mat, batch, progress, f"{scene.name} pick-freeze B", run=run)
    f0 = 0.5 * (y_a.mean(axis=0) + y_b.mean(axis=0))
    var_terms = 0.5 * ((y_a - f0) ** 2 + (y_b - f0) ** 2)                 # (n, N, F)
    out = {k: {} for k in ("first", "total", "first_se", "total_se")}
    summary = {"first": {}, "total": {}}
    summary_se = {"first": {}, "total": {}}
    runs = 2 * samples
    for name in groups:
        y_g, _ = final_states(problem, mixed[name], batch, progress, f"{scene.name} pick-freeze {name}", run=run)
        runs += samples
        terms = {"first": (y_b - f0) * (y_g - y_a), "total": 0.5 * (y_a - y_g) ** 2}
        for kind, a in terms.items():
            out[kind][name], out[f"{kind}_se"][name] = _ratio(a, var_terms)
            summary[kind][name], summary_se[kind][name] = _ratio(a.sum(axis=1), var_terms.sum(axis=1))
    meta = {"scene": scene.name, "seed": seed, "groups": {k: [problem.germs[c].name for c in v]
                                                          for k, v in groups.items()},
            "dt": info["dt"], "t": float(scene.data["time"]["t_end"]), "fields": list(problem.fields)}
    return PickFreeze(out["first"], out["total"], out["first_se"], out["total_se"], summary, summary_se,
                      samples, runs, time.perf_counter() - t0, meta)

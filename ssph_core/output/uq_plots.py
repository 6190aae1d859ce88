"""PNG plots of what the expansion answers: ``ssph plot RUN_DIR --sobol`` and ``--pdf x=0.25``.

* Sobol indices (:func:`plot_sobol`): in 1-D, first-order (solid) and total
  (dashed) index curves of every input along x at one snapshot, with the
  variance profile beneath; in 2-D, one map per input, first-order above
  total.  With random fields, a second figure shows each KL germ on its
  own (``*_germs.png``).
* The law at a point (:func:`plot_pdf`): the surrogate's kernel density
  estimate, with a Monte Carlo run's histogram of its kept samples over it.

Uses matplotlib (optional: ``pip install "ssph[plot]"``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import prepare_dir
from .chaos import groups_of, nearest_particle, time_index
from .plotting import contour_panel, domain_of, require_matplotlib, safe_name, save_png, scene_name


def plot_sobol(sol, out_dir, t_index: int = -1, fields=None) -> list[Path]:
    """Sobol index figures of a saved expansion (module docstring); returns the PNGs written.

    Parameters
    ----------
    sol : Solution
        An S-SPH or collocation run (1-D or 2-D).
    out_dir : str or Path
        Where the PNGs go (created if missing).
    t_index : int
        Snapshot (default the last).
    fields : sequence of str, optional
        Fields (default all).

    Returns
    -------
    list of Path

    Raises
    ------
    SSPHError
        Without matplotlib, without an expansion, or for a 3-D run.
    """
    Figure, Canvas = require_matplotlib()
    k = time_index(sol, t_index)
    dim = sol.x.shape[1]
    if dim not in (1, 2):
        raise SSPHError(f"Sobol plots are drawn for 1-D and 2-D runs; this one is {dim}-D")
    names = list(fields or sol.fields)
    for f in names:
        if f not in sol.fields:
            raise SSPHError(f"no field {f!r} in this solution (it has {', '.join(sol.fields)})")
    variants = [True]
    if any(len(c) > 1 for c in groups_of(sol, True).values()):
        variants.append(False)
    out = Path(out_dir)
    indices = {g: {kind: sol.sobol(kind, group_fields=g) for kind in ("first", "total")} for g in variants}
    prepare_dir(out, "out_dir")
    written = []
    for name in names:
        fi = sol.field_index(name)
        for grouped in variants:
            idx = indices[grouped]
            suffix = "" if grouped else "_germs"
            path = out / f"sobol_{safe_name(name)}{suffix}.png"
            draw = _sobol_curves if dim == 1 else _sobol_maps
            fig = draw(Figure, sol, idx, k, fi)
            title = f"{scene_name(sol)}: Sobol indices of {name} at t = {sol.t[k]:.3f}"
            fig.suptitle(title + ("" if grouped else " (each KL germ on its own)"))
            written.append(save_png(fig, Canvas, path))
    return written


def _sobol_curves(Figure, sol, idx, k, fi):
    """1-D: first (solid) and total (dashed) index of each input along x; the variance below."""
    order = np.argsort(sol.x_at(k)[:, 0], kind="stable")     # moving particles: at snapshot k
    x = sol.x_at(k)[order, 0]
    fig = Figure(figsize=(8, 6.4), layout="constrained")
    ax, ax_v = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    for j, name in enumerate(idx["first"]):
        c = f"C{j % 10}"
        ax.plot(x, idx["first"][name][k, order, fi], color=c, lw=1.6, label=f"{name}: first order")
        ax.plot(x, idx["total"][name][k, order, fi], color=c, lw=1.2, ls="--", label=f"{name}: total")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("Sobol index")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", ncol=2, loc="best")
    ax_v.plot(x, sol.std[k, order, fi] ** 2, color="k", lw=1.2)
    ax_v.set_ylabel("variance")
    ax_v.set_xlabel("x")
    ax_v.grid(True, alpha=0.3)
    return fig


def _sobol_maps(Figure, sol, idx, k, fi):
    """2-D: one column per input, first-order map above total, on a shared 0–1 scale."""
    names = list(idx["first"])
    cols = max(1, len(names))
    fig = Figure(figsize=(max(3.4 * cols + 1, 7.5), 6.6), layout="constrained")     # room for the title
    axes = fig.subplots(2, cols, squeeze=False)
    levels = np.linspace(0.0, 1.0, 11)
    for j, name in enumerate(names):
        for row, kind in enumerate(("first", "total")):
            values = np.nan_to_num(np.clip(idx[kind][name][k, :, fi], 0.0, 1.0))
            contour_panel(fig, axes[row, j], sol.x_at(k), values, levels, "viridis", f"{name}: {kind}",
                          domain_of(sol))
    return fig


def plot_pdf(sol, point, out_dir, field: str | None = None, mc=None,
             t_index: int = -1, samples: int = 20_000, seed: int = 0) -> Path:
    """The surrogate's density at the particle nearest to ``point``, a Monte Carlo histogram over it.

    Parameters
    ----------
    sol : Solution
        A run with an expansion (or a Monte Carlo run with kept samples).
    point : mapping
        ``{"x": 0.25}`` (``{"x": .., "y": ..}`` in 2-D).
    out_dir : str or Path
        Where the PNG goes.
    field : str, optional
        Default the first field.
    mc : Solution, optional
        A Monte Carlo run of the same scene with kept samples (``ssph mc --keep-samples``).
    t_index, samples, seed
        As for :meth:`~.solution.Solution.pdf`.

    Returns
    -------
    Path
        The PNG written.
    """
    Figure, Canvas = require_matplotlib()
    est = sol.pdf(point, field=field, samples=samples, seed=seed, t_index=t_index)
    hist = None
    if mc is not None:
        if mc.meta.get("method") != "monte-carlo":
            raise SSPHError(f"--mc: that run is {mc.meta.get('method', 'not a Monte Carlo run')!r}, not a Monte "
                            f"Carlo run; give one made by `ssph mc --keep-samples`")
        if mc.samples is None:
            raise SSPHError("--mc: that Monte Carlo run kept no samples; run it with `ssph mc --keep-samples`")
        kept = int(mc.meta.get("samples_t_index", len(mc.t) - 1))
        if not np.isclose(float(mc.t[kept]), est["t"], rtol=1e-9, atol=1e-12):
            raise SSPHError(f"--mc: its samples are at t = {float(mc.t[kept]):g}, the density at t = {est['t']:g}; "
                            f"give --times {float(mc.t[kept]):g} (or a Monte Carlo run to the same time)")
        j = nearest_particle(mc, point, kept)
        if not np.allclose(mc.x_at(kept)[j], est["x"]):
            raise SSPHError(f"--mc: its particle nearest to the point is at {mc.x_at(kept)[j].tolist()}, the run's at "
                            f"{est['x'].tolist()}: not the same particles")
        hist = mc.samples[:, j, mc.field_index(est["field"])]
    out = Path(out_dir)
    prepare_dir(out, "out_dir")
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    if hist is not None:
        ax.hist(hist, bins=60, density=True, color="0.75", label=f"Monte Carlo, {hist.size} samples")
    ax.plot(est["values"], est["density"], color="C0", lw=2,
            label=f"surrogate ({sol.meta.get('method', '')}), KDE of {est['samples'].size} samples")
    where = ", ".join(f"{a} = {v:.4g}" for a, v in zip("xyz", est["x"]))
    ax.set_xlabel(f"{est['field']} at {where}, t = {est['t']:.3f}")
    ax.set_ylabel("probability density")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.suptitle(f"{scene_name(sol)}: the law of {est['field']} at a point")
    tag = "_".join(f"{a}{v:.4g}" for a, v in zip("xyz", est["x"]))
    return save_png(fig, Canvas, out / f"pdf_{safe_name(est['field'])}_{safe_name(tag)}.png")

"""Pictures of a solution: ``ssph plot RUN_DIR`` and ``ssph run --plot``.

1-D scenes give one PNG per field, ``{field}_profiles.png``: the mean with a
shaded ± std band (top) and the std (bottom) at a few snapshot times, like the
paper's Figs. 4–5.  2-D scenes give one PNG per field and time,
``{field}_t{t:.3f}.png``: filled contours of the mean and of the std, like
Figs. 10–11.  A ``reference`` solution (Monte Carlo, collocation, the exact
statistics) is drawn dashed over the 1-D profiles, or as a second row of
contours on the same colour scales in 2-D.

Requested times are matched to the nearest stored snapshot; the title says
which snapshot was drawn when it differs from the request.  2-D particles on
a tensor lattice (any order) are put back on their grid from the unique
coordinates; scattered particles are drawn with ``tricontourf``.

Needs matplotlib (the ``plot`` extra); it is imported on first use and only
its Agg canvas is used, so no interactive backend is touched.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import atomic_write, prepare_dir
from .solution import Solution

N_LEVELS = 21


def require_matplotlib():
    """Import matplotlib's Figure and Agg canvas, or say how to install it.

    Returns
    -------
    tuple of type
        ``(Figure, FigureCanvasAgg)``.

    Raises
    ------
    SSPHError
        If matplotlib is not installed.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise SSPHError('plots need matplotlib: pip install "ssph[plot]"') from None
    return Figure, FigureCanvasAgg


def plot_solution(sol: Solution, out_dir, times=None, fields=None, reference: Solution | None = None) -> list[Path]:
    """Write PNG plots of ``sol``'s mean and std into ``out_dir``; returns the paths written.

    Parameters
    ----------
    sol : Solution
        A 1-D or 2-D solution.
    out_dir : str or Path
        Where the PNGs go; created if missing (an SSPHError if it cannot be, or is not writable).
    times : sequence of float, optional
        Snapshot times to draw (each matched to the nearest snapshot; default: first, middle and last).
    fields : sequence of str, optional
        Field names (default all).
    reference : Solution, optional
        Another solution of the same scene drawn for comparison.

    Returns
    -------
    list of Path
        The PNG files written.

    Raises
    ------
    SSPHError
        If matplotlib is missing, the scene is not 1-D or 2-D, a requested field or time is not in it, or
        ``reference`` has another dimension or lacks a field.
    """
    Figure, Canvas = require_matplotlib()
    dim = sol.x.shape[1]
    if dim not in (1, 2):
        raise SSPHError(f"plots are drawn for 1-D and 2-D scenes; this one is {dim}-D "
                        "(use `ssph export RUN_DIR` and ParaView)")
    names = _fields(sol, fields)
    picks = _pick_times(sol.t, times)
    if reference is not None:
        if reference.x.shape[1] != dim:
            raise SSPHError(f"the reference is {reference.x.shape[1]}-D, the solution {dim}-D")
        missing = [f for f in names if f not in reference.fields]
        if missing:
            raise SSPHError(f"the reference has no field {missing[0]!r} (it has {', '.join(reference.fields)})")
    out = Path(out_dir)
    prepare_dir(out, "out_dir")                  # created, and proved writable, before any drawing
    draw = _profiles if dim == 1 else _contours
    written = []
    for name in names:
        written += draw(Figure, Canvas, sol, name, picks, reference, out)
    return written


def _fields(sol: Solution, fields) -> list[str]:
    """The requested field names without repeats (default all), each checked against ``sol``."""
    if not fields:
        return list(sol.fields)
    names = list(dict.fromkeys(fields))
    for f in names:
        if f not in sol.fields:
            raise SSPHError(f"no field {f!r} in this solution (it has {', '.join(sol.fields)})")
    return names


def _pick_times(t: np.ndarray, times) -> list[tuple[int, float | None]]:
    """(snapshot index, requested time or None) for each time to draw, without repeats."""
    t = np.asarray(t, float)
    if len(t) == 0:
        raise SSPHError("the solution has no snapshots")
    if times is None or len(times) == 0:
        idx = sorted({0, (len(t) - 1) // 2, len(t) - 1})
        return [(int(i), None) for i in idx]
    tol = 1e-9 * max(1.0, float(np.abs(t).max()))
    if len(t) > 1:
        tol = max(tol, 0.5 * float(np.min(np.diff(t))))
    picks, seen = [], set()
    for req in times:
        req = float(req)
        if not (t[0] - tol <= req <= t[-1] + tol):
            raise SSPHError(f"time {req:g} is outside the stored snapshots, t = {t[0]:g} … {t[-1]:g}")
        i = int(np.argmin(np.abs(t - req)))
        if i not in seen:
            seen.add(i)
            picks.append((i, req))
    return picks


def _nearest(t: np.ndarray, value: float) -> int:
    """Index of the snapshot time closest to ``value``."""
    return int(np.argmin(np.abs(np.asarray(t, float) - value)))


def _time_label(t: float, req: float | None) -> str:
    """``t = ...``, plus the requested time where the nearest snapshot differs from it."""
    label = f"t = {t:.3f}"
    if req is not None and not np.isclose(req, t, rtol=1e-9, atol=1e-12):
        label += f" (nearest snapshot to {req:g})"
    return label


def scene_name(sol: Solution) -> str:
    """The scene's name from the metadata (``solution`` if unknown)."""
    return str(sol.meta.get("scene", {}).get("name", "solution"))


def _ref_label(ref: Solution) -> str:
    """Legend label of the reference, with its method where known."""
    method = ref.meta.get("method")
    return f"reference ({method})" if method else "reference"


def safe_name(name: str) -> str:
    """``name`` with characters unsafe in a file name replaced by ``_``."""
    return re.sub(r"[^\w.-]", "_", str(name))


def save_png(fig, canvas_cls, path: Path) -> Path:
    """Render ``fig`` on an Agg canvas and write it to ``path`` as a PNG."""
    canvas_cls(fig)
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=120), binary=True)


# 1-D: profiles ------------------------------------------------------------------------------

def _profiles(Figure, Canvas, sol, name, picks, ref, out) -> list[Path]:
    """The 1-D figure of one field: mean ± std and std at the picked times."""
    k = sol.field_index(name)
    fig = Figure(figsize=(8, 6.4), layout="constrained")
    ax_m, ax_s = fig.subplots(2, 1, sharex=True)
    colours = [f"C{j % 10}" for j in range(len(picks))]
    if ref is not None:
        kr = ref.field_index(name)
    for (i, req), c in zip(picks, colours):
        order = np.argsort(sol.x_at(i)[:, 0], kind="stable")     # moving particles: this snapshot's positions
        x = sol.x_at(i)[order, 0]
        m, s = sol.mean[i, order, k], sol.std[i, order, k]
        label = _time_label(sol.t[i], req)
        ax_m.fill_between(x, m - s, m + s, color=c, alpha=0.2, linewidth=0)
        ax_m.plot(x, m, color=c, lw=1.6, label=label)
        ax_s.plot(x, s, color=c, lw=1.6, label=label)
        if ref is not None:
            j = _nearest(ref.t, sol.t[i])
            ro = np.argsort(ref.x_at(j)[:, 0], kind="stable")
            xr = ref.x_at(j)[ro, 0]
            ax_m.plot(xr, ref.mean[j, ro, kr], color="k", lw=1.0, ls="--", alpha=0.8)
            ax_s.plot(xr, ref.std[j, ro, kr], color="k", lw=1.0, ls="--", alpha=0.8)
    if ref is not None:
        ax_m.plot([], [], color="k", ls="--", lw=1.0, alpha=0.8, label=_ref_label(ref))
    ax_m.set_ylabel(f"mean of {name}  (band: ± std)")
    ax_s.set_ylabel(f"std of {name}")
    ax_s.set_xlabel("x")
    ax_m.legend(fontsize="small", loc="best")
    for ax in (ax_m, ax_s):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{scene_name(sol)}: {name}, mean and standard deviation")
    path = out / f"{safe_name(name)}_profiles.png"
    return [save_png(fig, Canvas, path)]


# 2-D: contours ------------------------------------------------------------------------------

def lattice_of(x: np.ndarray):
    """(axes, index) if the points form a full tensor lattice, else None.

    ``axes``: the sorted unique coordinates per axis; ``index``: (N, d)
    integer position of each point on them.  The particles' order does not
    matter.

    Parameters
    ----------
    x : numpy.ndarray
        (N, d) particle positions.

    Returns
    -------
    tuple of (list of numpy.ndarray, numpy.ndarray) or None
        ``(axes, index)``, or None if some lattice point is missing or doubled.
    """
    axes = [np.unique(x[:, a]) for a in range(x.shape[1])]
    shape = tuple(len(u) for u in axes)
    if int(np.prod(shape)) != x.shape[0]:
        return None
    index = np.stack([np.searchsorted(u, x[:, a]) for a, u in enumerate(axes)], axis=1)
    flat = np.ravel_multi_index(tuple(index.T), shape)
    if len(np.unique(flat)) != x.shape[0]:
        return None
    return axes, index


def colour_range(*arrays) -> tuple[float, float]:
    """A finite, non-empty colour range covering all ``arrays``."""
    lo = min(float(np.nanmin(a)) for a in arrays)
    hi = max(float(np.nanmax(a)) for a in arrays)
    if not np.isfinite(lo) or not np.isfinite(hi):
        lo, hi = 0.0, 1.0
    if hi - lo <= 1e-12 * max(1.0, abs(lo), abs(hi)):
        if lo == 0:                               # e.g. the std at t = 0: a scale from 0, not ± something
            return 0.0, 1.0
        pad = 0.5 * abs(lo)
        lo, hi = lo - pad, hi + pad
    return lo, hi


def domain_of(sol: Solution):
    """The solution's geometry (``domain.shapes`` of its scene), or None for a box domain."""
    dom = sol.meta.get("scene", {}).get("domain", {})
    if not dom.get("shapes"):
        return None
    from ..geometry import geometry
    return geometry(dom, len(dom["lower"]))


def contour_panel(fig, ax, x, values, levels, cmap, title, geometry=None):
    """Filled contours of ``values`` on ``ax`` (on the lattice if there is one) with a colorbar.

    Scattered particles are triangulated; with a ``geometry`` (:func:`domain_of`) the triangles
    whose centroid lies outside it (across a hole or a concave wall) are left out.
    """
    grid = lattice_of(x)
    if grid is not None and all(len(u) > 1 for u in grid[0]):
        (ux, uy), index = grid
        g = np.full((len(ux), len(uy)), np.nan)
        g[index[:, 0], index[:, 1]] = values
        X, Y = np.meshgrid(ux, uy, indexing="ij")
        cs = ax.contourf(X, Y, g, levels=levels, cmap=cmap, extend="neither")
    else:
        from matplotlib.tri import Triangulation
        tri = Triangulation(x[:, 0], x[:, 1])
        if geometry is not None:
            tri.set_mask(~geometry.contains(x[tri.triangles].mean(axis=1)))
        cs = ax.tricontourf(tri, values, levels=levels, cmap=cmap)
    fig.colorbar(cs, ax=ax, shrink=0.9)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title)


def _figsize(x: np.ndarray, rows: int) -> tuple[float, float]:
    """Two equal-aspect panels (plus colorbars) per row, sized to the domain's shape."""
    width = np.ptp(x[:, 0]) or 1.0
    height = np.ptp(x[:, 1]) or 1.0
    ratio = float(np.clip(height / width, 0.25, 4.0))
    panel = 4.6 if ratio <= 1 else 4.6 / ratio
    return 2 * (panel + 1.3), rows * (panel * ratio + 0.9) + 0.4


def _contours(Figure, Canvas, sol, name, picks, ref, out) -> list[Path]:
    """The 2-D figures of one field, one per picked time: mean and std contours (reference below)."""
    k = sol.field_index(name)
    used = set()
    kr = ref.field_index(name) if ref is not None else None
    from matplotlib.ticker import MaxNLocator
    nice = MaxNLocator(N_LEVELS).tick_values         # round contour levels shared by both rows
    shape = domain_of(sol)
    written = []
    for i, req in picks:
        m, s = sol.mean[i, :, k], sol.std[i, :, k]
        rows = [(sol.x_at(i), m, s, "")]
        if ref is not None:
            j = _nearest(ref.t, sol.t[i])
            rows.append((ref.x_at(j), ref.mean[j, :, kr], ref.std[j, :, kr], "reference "))
            note = "" if np.isclose(ref.t[j], sol.t[i]) else f" at t = {ref.t[j]:.3f}"
        m_levels = nice(*colour_range(*(r[1] for r in rows)))
        s_levels = nice(*colour_range(*(r[2] for r in rows)))
        fig = Figure(figsize=_figsize(sol.x, len(rows)), layout="constrained")
        axes = fig.subplots(len(rows), 2, squeeze=False)
        for (x, mv, sv, prefix), (ax_m, ax_s) in zip(rows, axes):
            contour_panel(fig, ax_m, x, mv, m_levels, "viridis", f"{prefix}mean of {name}", shape)
            contour_panel(fig, ax_s, x, sv, s_levels, "magma", f"{prefix}std of {name}", shape)
        title = f"{scene_name(sol)}: {name}, {_time_label(sol.t[i], req)}"
        if ref is not None:
            title += f"\nbottom row: {_ref_label(ref)}{note}, same colour scales"
        fig.suptitle(title)
        fname = f"{safe_name(name)}_t{sol.t[i]:.3f}.png"
        if fname in used:
            fname = f"{safe_name(name)}_t{sol.t[i]:.3f}_s{i}.png"
        used.add(fname)
        written.append(save_png(fig, Canvas, out / fname))
    return written


def plot_particles(x: np.ndarray, ghosts: np.ndarray, path, title: str, geometry=None,
                   lower=None, upper=None) -> Path:
    """A 2-D scene's particles (blue) and ghost particles (red), the domain's boundary drawn over them.

    Parameters
    ----------
    x : ndarray, shape (N, 2)
        The real particles.
    ghosts : ndarray, shape (G, 2)
        The ghosts (G may be 0).
    path : str or Path
        The PNG to write.
    title : str
    geometry : Geometry, optional
        Its zero level set is drawn (from a fine grid of its signed distance); without it the box.
    lower, upper : array_like, optional
        The box.

    Returns
    -------
    Path

    Raises
    ------
    SSPHError
        For particles that are not 2-D.
    """
    Figure, Canvas = require_matplotlib()
    if x.shape[1] != 2:
        raise SSPHError(f"ssph particles draws 2-D scenes; this one is {x.shape[1]}-D")
    every = np.concatenate([x, ghosts]) if len(ghosts) else x
    lo, hi = every.min(axis=0), every.max(axis=0)
    fig = Figure(figsize=_figsize(every, 1), layout="constrained")
    ax = fig.subplots()
    size = float(np.clip(2e4 / max(len(every), 1), 0.2, 12))
    ax.scatter(x[:, 0], x[:, 1], s=size, c="tab:blue", label=f"{len(x)} particles", linewidths=0)
    if len(ghosts):
        ax.scatter(ghosts[:, 0], ghosts[:, 1], s=size, c="tab:red", label=f"{len(ghosts)} ghosts", linewidths=0)
    if geometry is not None:
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 600), np.linspace(lo[1], hi[1], 600), indexing="ij")
        phi = geometry.distance(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gx.shape)
        ax.contour(gx, gy, phi, levels=[0.0], colors="k", linewidths=0.8)
    elif lower is not None:
        (a, b), (c, d) = lower, upper
        ax.plot([a, c, c, a, a], [b, b, d, d, b], "k-", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(title)
    return save_png(fig, Canvas, Path(path))

"""Solution: positions, snapshot times, mean and std fields, coefficients, metadata.

``save(dir)`` writes ``dir/solution.npz`` (keys ``x``, ``t``, ``mean``, ``std``,
plus ``coeffs`` / ``mean_se`` / ``std_se`` / ``samples`` where they exist) and
``dir/meta.json``; both are written to a temporary name first and renamed, so
a reader never sees a half-written file.

What the expansion answers (Sobol indices, the surrogate, samples,
quantiles, exceedance probabilities, densities) is computed by
:mod:`.chaos`; the labelled-array view and netCDF files by :mod:`.netcdf`.  A partial solution (an interrupted
run, ``meta["partial"]``) never replaces a complete one: saved to a directory
that holds a complete run, it goes beside it, to ``dir.partial``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic_write, jsonable, prepare_dir

ARRAYS = ("x", "t", "mean", "std", "coeffs", "mean_se", "std_se", "samples", "positions")


@dataclass
class Solution:
    """Statistics of a run.

    Parameters
    ----------
    x : numpy.ndarray
        (N, d) particle positions: the initial ones where the particles move
        (``positions`` holds them per snapshot).
    t : numpy.ndarray
        (n_t,) snapshot times, first 0, last t_end.
    mean, std : numpy.ndarray
        (n_t, N, n_fields).
    fields : tuple of str
        Field names.
    coeffs : numpy.ndarray, optional
        (n_t, N, n_fields, P) PC coefficients (S-SPH and collocation).
    mean_se, std_se : numpy.ndarray, optional
        (n_t, N, n_fields) standard errors (Monte Carlo).
    samples : numpy.ndarray, optional
        (S, N, n_fields) Monte Carlo realisations at one snapshot
        (``meta["samples_t_index"]``, the last), kept when asked.
    positions : numpy.ndarray, optional
        (n_t, N, d) the particles' positions at each snapshot, for a run whose particles
        move (``particles.motion = "mean"``); None where they stay at ``x``.  Use
        :meth:`x_at` for the positions of one snapshot either way.
    timings : dict
        setup_s, compile_s, solve_s, total_s.
    meta : dict
        Resolved scene, method, basis, KL energy, what was built, versions.

    Each is kept as the attribute of the same name.
    """

    x: np.ndarray
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    fields: tuple = ("u",)
    coeffs: np.ndarray | None = None
    mean_se: np.ndarray | None = None
    std_se: np.ndarray | None = None
    samples: np.ndarray | None = None
    timings: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    positions: np.ndarray | None = None

    def x_at(self, t_index: int = -1) -> np.ndarray:
        """The particle positions (N, d) at snapshot ``t_index``: ``positions[t_index]``, or ``x`` when fixed.

        Parameters
        ----------
        t_index : int

        Returns
        -------
        numpy.ndarray
        """
        return self.x if self.positions is None else self.positions[t_index]

    def field_index(self, name: str) -> int:
        """Position of a field in the last axis of ``mean``, ``std`` and ``coeffs``.

        Parameters
        ----------
        name : str
            One of ``fields``.

        Returns
        -------
        int
            Its index.
        """
        return list(self.fields).index(name)

    def on_points(self, points: np.ndarray, box=None) -> "Solution":
        """This solution's mean, std (and coefficients) interpolated linearly to fixed ``points`` at every snapshot.

        For comparing a moving run with a fixed one (or with Monte Carlo, whose moving samples are
        reported on the scene's lattice): :func:`ssph_core.particles.interpolate.onto`.

        Parameters
        ----------
        points : ndarray, shape (M, d)
        box : tuple, optional
            ``(lower, upper, periodic)``; default from ``meta["scene"]["domain"]``.

        Returns
        -------
        Solution
            At ``points``, ``positions`` None; Monte Carlo standard errors and kept samples are dropped.
        """
        from dataclasses import replace
        from ..particles.interpolate import onto
        if box is None:
            dom = self.meta["scene"]["domain"]
            box = (dom["lower"], dom["upper"], dom["periodic"])
        points = np.asarray(points, float)

        def carry(arr):
            if arr is None:
                return None
            return np.stack([onto(self.x_at(j), arr[j], points, *box) for j in range(len(self.t))])
        return replace(self, x=points, mean=carry(self.mean), std=carry(self.std), coeffs=carry(self.coeffs),
                       mean_se=None, std_se=None, samples=None, positions=None,
                       meta=dict(self.meta, interpolated="linear, from the moving particles (Solution.on_points)"))

    # ------------------------------------------------------------ what the expansion answers
    def sobol(self, kind: str = "first", group_fields: bool = True) -> dict[str, np.ndarray]:
        """Sobol indices of each input from the chaos coefficients (Sudret 2008).

        Parameters
        ----------
        kind : {"first", "total"}
            First-order (the input alone) or total (with every interaction).
        group_fields : bool
            A random field's KL germs as one input (its name), else each germ (``nu[1]``, ...).

        Returns
        -------
        dict of str to ndarray, shape (n_t, N, n_fields)
            Per input; NaN where the variance is 0.

        Raises
        ------
        SSPHError
            For a Monte Carlo run (no expansion; see :func:`ssph_core.pick_freeze`) or a bad ``kind``.
        """
        from .chaos import sobol
        return sobol(self, kind, group_fields)

    def sobol_summary(self, kind: str = "first", group_fields: bool = True) -> dict[str, np.ndarray]:
        """Sobol indices over the whole domain, each particle weighted by its variance.

        ``Σ_j V_G(x_j) / Σ_j Var u(x_j)``, per snapshot and field.

        Parameters
        ----------
        kind : {"first", "total"}
            As for :meth:`sobol`.
        group_fields : bool
            As for :meth:`sobol`.

        Returns
        -------
        dict of str to ndarray, shape (n_t, n_fields)
        """
        from .chaos import sobol_summary
        return sobol_summary(self, kind, group_fields)

    def surrogate(self, inputs, t_index: int = -1) -> np.ndarray:
        """The expansion evaluated at given input values: u(x_j, t, inputs).

        Parameters
        ----------
        inputs : mapping of str to array_like
            S values of every input the run depends on, in the scene's units
            (``{"c": [0.05, 0.1]}``); a random field by its KL germs
            (``"nu[1]": ...``) or by its name with an (S, M) array.
        t_index : int
            Snapshot (default the last).

        Returns
        -------
        ndarray, shape (S, N, n_fields)

        Raises
        ------
        SSPHError
            For a run without an expansion, a missing or unknown input, or a value outside an input's support.
        """
        from .chaos import surrogate
        return surrogate(self, inputs, t_index)

    def sample(self, n: int, seed: int = 0, t_index: int = -1) -> np.ndarray:
        """``n`` realisations from the surrogate (germs drawn as Monte Carlo draws them).

        Parameters
        ----------
        n : int
            Number of realisations.
        seed : int
            Seed of ``numpy.random.default_rng``.
        t_index : int
            Snapshot (default the last).

        Returns
        -------
        ndarray, shape (n, N, n_fields)

        Raises
        ------
        SSPHError
            Before drawing, where the n realisations would not fit in memory (the estimate, the limit,
            and what to lower; :meth:`quantiles` and :meth:`prob_exceeds` work in particle blocks).
        """
        from .chaos import sample
        return sample(self, n, seed, t_index)

    def quantiles(self, q, samples: int = 20_000, seed: int = 0, t_index: int = -1) -> np.ndarray:
        """Quantiles at every particle, from surrogate samples (or a Monte Carlo run's kept samples).

        Parameters
        ----------
        q : float or sequence of float
            Probabilities in [0, 1].
        samples : int
            Surrogate samples (ignored for kept Monte Carlo samples).
        seed : int
            Seed of the draws.
        t_index : int
            Snapshot (default the last).

        Returns
        -------
        ndarray, shape (len(q), N, n_fields)
        """
        from .chaos import quantiles
        return quantiles(self, q, samples, seed, t_index)

    def prob_exceeds(self, threshold: float, samples: int = 20_000, seed: int = 0,
                     t_index: int = -1) -> np.ndarray:
        """P(u > threshold) at every particle, from surrogate samples (or kept Monte Carlo samples).

        Parameters
        ----------
        threshold : float
            The level.
        samples, seed, t_index
            As for :meth:`quantiles`.

        Returns
        -------
        ndarray, shape (N, n_fields)
        """
        from .chaos import prob_exceeds
        return prob_exceeds(self, threshold, samples, seed, t_index)

    def pdf(self, point, field: str | None = None, samples: int = 20_000, seed: int = 0,
            t_index: int = -1, grid: int = 200) -> dict:
        """Kernel density estimate (scipy's ``gaussian_kde``) of u at the particle nearest to ``point``.

        Parameters
        ----------
        point : mapping or sequence
            ``{"x": 0.25}`` or coordinates.
        field : str, optional
            Default the first field.
        samples, seed, t_index
            As for :meth:`quantiles`.
        grid : int
            Points the density is evaluated at.

        Returns
        -------
        dict
            ``values`` and ``density`` (grid,), ``samples``, ``particle``, ``x``, ``field``, ``t``.
        """
        from .chaos import density
        return density(self, point, field, samples, seed, t_index, grid)

    @classmethod
    def from_xarray(cls, ds) -> "Solution":
        """The Solution a Dataset made by :meth:`to_xarray` (or read from its netCDF file) holds.

        Parameters
        ----------
        ds : xarray.Dataset
            With the variables, coordinates and ``ssph_meta`` attribute that :meth:`to_xarray` writes.

        Returns
        -------
        Solution
        """
        from .netcdf import solution_arguments
        return cls(**solution_arguments(ds))

    def to_xarray(self):
        """The solution as an ``xarray.Dataset`` (needs the optional xarray).

        Dimensions time, particle, field (and term for coefficients, sample for kept
        samples); coordinates t, x, y, z; the metadata as attributes. See :mod:`.netcdf`.

        Returns
        -------
        xarray.Dataset
        """
        from .netcdf import to_xarray
        return to_xarray(self)

    @property
    def partial(self) -> bool:
        """Whether this is the completed part of an interrupted run (``meta["partial"]`` is set).

        Returns
        -------
        bool
        """
        return bool(self.meta.get("partial"))

    def save(self, path: str | Path) -> Path:
        """Write ``path/solution.npz`` and ``path/meta.json`` atomically.

        A partial solution is written to ``path.partial`` instead when ``path``
        holds a complete run (see :func:`holds_complete_run`), so an interrupted
        run never replaces a finished one.

        Parameters
        ----------
        path : str or Path
            The run directory; created if missing.

        Returns
        -------
        Path
            The directory written: ``path``, or ``path.partial`` (see above).

        Raises
        ------
        SSPHError
            If the directory is not one, cannot be created or is not writable.
        """
        out = Path(path)
        if self.partial and holds_complete_run(out):
            out = partial_dir(out)
        prepare_dir(out, "run directory")
        arrays = {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}
        arrays["fields"] = np.array(self.fields)
        atomic_write(out / "solution.npz", lambda f: np.savez_compressed(f, **arrays), binary=True)
        self.save_meta(out)
        return out

    def save_meta(self, path: str | Path) -> Path:
        """Rewrite only ``path/meta.json`` (metadata and timings), atomically.

        For what is learnt after :meth:`save` (e.g. the error against a
        reference computed later) without writing the arrays again.

        Parameters
        ----------
        path : str or Path
            The run directory, as returned by :meth:`save`.

        Returns
        -------
        Path
            The file written.
        """
        meta = dict(self.meta, timings=self.timings, fields=list(self.fields))
        return atomic_write(Path(path) / "meta.json",
                            lambda f: json.dump(jsonable(meta), f, indent=2, sort_keys=True))

    @classmethod
    def load(cls, path: str | Path) -> "Solution":
        """Read a solution written by :meth:`save` (a directory or its solution.npz).

        Parameters
        ----------
        path : str or Path
            The run directory, or the ``solution.npz`` inside it; ``meta.json`` beside it is optional.

        Returns
        -------
        Solution
            Arrays, fields, timings and metadata as saved.
        """
        path = Path(path)
        folder = path if path.is_dir() else path.parent
        with np.load(folder / "solution.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in ARRAYS if k in data}
            fields = tuple(str(f) for f in data["fields"])
        meta = {}
        if (folder / "meta.json").exists():
            meta = json.loads((folder / "meta.json").read_text())
        timings = meta.pop("timings", {})
        meta.pop("fields", None)
        return cls(fields=fields, timings=timings, meta=meta, **arrays)


def partial_dir(path: str | Path) -> Path:
    """Where a partial run goes when ``path`` holds a complete one: ``path.partial`` beside it.

    Parameters
    ----------
    path : str or Path
        The run directory asked for.

    Returns
    -------
    Path
        The sibling directory ``<path>.partial``.
    """
    p = Path(path).resolve()                 # "." and ".." have no name of their own
    return p.parent / f"{p.name or 'root'}.partial"


def holds_complete_run(path: str | Path) -> bool:
    """Whether ``path`` holds a saved run that is not marked partial.

    A ``solution.npz`` whose ``meta.json`` is missing or unreadable counts
    as complete (it is never replaced by a partial run).

    Parameters
    ----------
    path : str or Path
        A directory.

    Returns
    -------
    bool
    """
    folder = Path(path)
    if not (folder / "solution.npz").is_file():
        return False
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError):
        return True
    return not (isinstance(meta, dict) and meta.get("partial"))

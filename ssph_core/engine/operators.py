"""The operators a scene's particles need, built on first use and recorded: only what is used.

:class:`OperatorCache` holds what is built from a :class:`~.problem.Problem`'s
particles and scene — ghost layers, neighbour pairs, SPH derivative matrices
(Eq. 14, 27–28, 47; App. B), Karhunen–Loève expansions (Eq. 29–30) and any
derived quantity a module memoises (:meth:`OperatorCache.memo`) — and records
each thing it builds in :attr:`OperatorCache.built`, so a test can check that
a pure advection scene builds no Laplacian, no triple tensor and no KL solve.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp

from ..contract.terms import Derivative, Laplacian
from ..particles import sph
from ..particles.spmm import SparseOperator
from ..particles.verlet import MovingStencil
from ..particles.walls import (GhostLayer, WallOperator, check_wall_layers, mirror_ghosts, piece_ghosts,
                                with_ghosts)
from ..scene.expressions import Expression, parse
from ..scene.loading import COORDS, Scene
from ..stochastic.kl import KLExpansion, fourier_field, karhunen_loeve


class OperatorCache:
    """Lazily built operators and data of one scene's particles.

    Parameters
    ----------
    scene : Scene
        The validated scene (particle, domain and random-field keys are read).
    particles : ParticleSet
        The real particles.
    kernel : Kernel
        The SPH kernel.
    wall_axes : list of bool
        Per axis, whether it has Dirichlet walls (ghost particles).
    kl : dict, optional
        Precomputed KL expansions by field name (e.g. permuted with the particles).
    lattice : bool
        Whether the particles are the scene's cell-centred lattice (its ghost layer is
        built from the lattice indices); False for moved particles (ghosts mirrored from
        the positions, :func:`~ssph_core.particles.walls.mirror_ghosts`) and for a lattice
        clipped to ``domain.shapes``.
    geometry : Geometry, optional
        The domain's geometry when its walls are Dirichlet walls: ghosts are mirrored across its
        pieces (:func:`~ssph_core.particles.walls.piece_ghosts`) instead of the box's faces.
    """

    #: Memo keys whose values do not depend on the particles (shared by :meth:`moved` caches).
    PARTICLE_FREE = ("basis",)

    def __init__(self, scene: Scene, particles, kernel, wall_axes, kl: dict | None = None, lattice: bool = True,
                 geometry=None):
        self.scene, self.particles, self.kernel, self.wall_axes = scene, particles, kernel, list(wall_axes)
        self.geometry = geometry
        self.coords = COORDS[: scene.dim]
        self.kl: dict[str, KLExpansion] = dict(kl or {})
        self.built: list[str] = []
        self._cache: dict = {}
        self.lattice = lattice
        self.stencil: MovingStencil | None = None      # moved particles: the neighbour list kept over stages
        self._kl_at: Callable[[str], KLExpansion] | None = None     # moved particles: a field's modes on request

    def moved(self, particles, kl: dict | Callable[[str], KLExpansion], track=None) -> "OperatorCache":
        """A cache for the same scene on moved particles: nothing particle-dependent is kept.

        The PC bases (and their tensors) are shared, and so is :attr:`built` (what a
        moving run builds is recorded with the rest).

        Parameters
        ----------
        particles : ParticleSet
            The moved particles (same count and order).
        kl : dict or callable
            The random fields' expansions at the moved particles, or ``kl(name)`` making one on
            first request (:meth:`kl_expansion`): a field that only the initial data use is not
            carried to every stage.
        track : hashable, optional
            Names one motion (e.g. the shared one of a Galerkin run, or one sample's) whose
            successive positions these are: its candidate neighbours are kept across the stages
            (:meth:`moving_stencil`), and the gradient and Laplacian built from them in numba.
            None: everything from scratch.

        Returns
        -------
        OperatorCache
        """
        new = OperatorCache(self.scene, particles, self.kernel, self.wall_axes, None if callable(kl) else kl,
                            lattice=False, geometry=self.geometry)
        new._kl_at = kl if callable(kl) else None
        new.built = self.built
        new._cache = self._particle_free()
        if track is not None:
            new.stencil = self.moving_stencil(track)
        return new

    def release(self) -> None:
        """Forget everything built on these particles (a moved cache whose stage is over; the shared entries stay)."""
        self._cache = self._particle_free()
        self.kl, self._kl_at = {}, None

    def _particle_free(self) -> dict:
        """The memo entries that do not depend on the particles (:attr:`PARTICLE_FREE`)."""
        return {k: v for k, v in self._cache.items() if isinstance(k, tuple) and k and k[0] in self.PARTICLE_FREE}

    def moving_stencil(self, track) -> MovingStencil | None:
        """The candidate neighbours kept for the motion ``track`` (:mod:`~ssph_core.particles.verlet`), one per track.

        None where that path does not apply, and every stage builds from scratch: walls that are
        not the box's faces (``domain.shapes``), or ``particles.laplacian = "gradient_twice"``.
        """
        part = self.scene.data["particles"]
        if self.geometry is not None or part["laplacian"] != "brookshaw":
            return None
        p = self.particles
        home = bool(part["remesh"]) and track == ("motion", None)      # the shared motion comes back to the lattice
        return self.memo(("stencil", track), lambda: MovingStencil(self.kernel, p.lower, p.upper, p.periodic,
                                                                   self.wall_axes, part["correction"], home),
                         tag="neighbours:verlet")

    def _stencil_build(self):
        """This stage's neighbours, ghosts and operators from the kept candidates (built once per cache)."""
        return self.memo("stencil_build", lambda: self.stencil.build(self.particles))

    def record(self, tag: str) -> None:
        """Note that ``tag`` (e.g. ``"gradient"``, ``"coupling:nu"``) was built; each tag is kept once.

        Parameters
        ----------
        tag : str
        """
        if tag not in self.built:
            self.built.append(tag)

    def memo(self, key, build: Callable[[], object], tag: str | None = None):
        """``build()``, computed once per ``key`` and kept with the operators (e.g. a spectral radius).

        Parameters
        ----------
        key : hashable
        build : callable
            Called without arguments on the first request.
        tag : str, optional
            Recorded (:meth:`record`) when ``build`` runs.

        Returns
        -------
        object
            What ``build()`` returned for ``key``.
        """
        if key not in self._cache:
            self._cache[key] = build()
            if tag is not None:
                self.record(tag)
        return self._cache[key]

    def kl_expansion(self, name: str) -> KLExpansion:
        """The KL (or Fourier) expansion of random field ``name`` (Eq. 29–30), solved once.

        Parameters
        ----------
        name : str
            A key of the scene's ``[stochastic.fields]``.

        Returns
        -------
        KLExpansion
            ``modes`` (N, M) are ``√λ_m ψ_m(x_n)``; ``captured`` the variance fraction kept.

        Raises
        ------
        SceneError
            From the expansion, naming ``stochastic.fields.<name>``.
        """
        if name not in self.kl and self._kl_at is not None:
            self.kl[name] = self._kl_at(name)
        if name not in self.kl:
            f = self.scene.data["stochastic"]["fields"][name]
            p = self.particles
            if f["covariance"] == "fourier":
                self.kl[name] = fourier_field(p.x, p.volume, f["variance"], f["wavenumbers"], modes=f["modes"],
                                              energy=f["energy"], key=f"stochastic.fields.{name}")
                self.record(f"fourier:{name}")
                return self.kl[name]
            self.kl[name] = karhunen_loeve(p.x, p.volume, f["variance"], f["length"], f["covariance"],
                                           modes=f["modes"], energy=f["energy"], key=f"stochastic.fields.{name}",
                                           lattice=tuple(self.scene.data["particles"]["n"]) if self.lattice
                                           else None)
            self.record(f"kl:{name}")
        return self.kl[name]

    def field_mean_expr(self, name: str) -> Expression:
        """The mean of random field ``name`` (as in :meth:`kl_expansion`): an :class:`Expression` of x, y, z."""
        mean = self.scene.data["stochastic"]["fields"][name]["mean"]
        return self.memo(("mean_expr", name), lambda: parse(mean, f"stochastic.fields.{name}.mean", self.coords))

    def field_mean(self, name: str) -> np.ndarray:
        """The mean of random field ``name`` (as in :meth:`kl_expansion`) at the particles, an (N,) array."""
        def build():
            value = np.asarray(self.field_mean_expr(name)(**self.coordinates()), float)
            return np.broadcast_to(value, (self.particles.n, 1))[:, 0].copy()
        return self.memo(("mean", name), build)

    def coordinates(self) -> dict:
        """Names an expression may use besides inputs and fields: coordinates, h, dx.

        Returns
        -------
        dict
            ``{"x": (N, 1) array, ..., "h": float, "dx": float}``.
        """
        out = {c: self.particles.x[:, a][:, None] for a, c in enumerate(self.coords)}
        out.update(self.discretisation_names())
        return out

    def discretisation_names(self) -> dict:
        """The smoothing length ``h`` and the particle spacing ``dx`` along the first axis.

        Returns
        -------
        dict
        """
        p = self.particles
        dx = float((p.upper[0] - p.lower[0]) / self.scene.data["particles"]["n"][0])
        # the scene's h (h_factor · dx), also for moved particles whose own h adapts (particles.h = "adaptive")
        h = p.h if self.lattice else float(self.scene.data["particles"]["h_factor"] * dx)
        return {"h": h, "dx": dx}

    def ghosts(self) -> GhostLayer | None:
        """The ghost particles of the Dirichlet walls (built once).

        Returns
        -------
        GhostLayer or None
            None without walls.
        """
        if self.stencil is not None:
            return self.memo("ghosts", lambda: self._stencil_build().ghosts, tag="ghosts")
        radius = self.kernel.support * self.particles.h
        if self.geometry is not None:
            return self.memo("ghosts", lambda: piece_ghosts(self.particles, self.geometry.pieces(),
                                                            self.geometry.distance, radius), tag="ghosts:shapes")
        if not any(self.wall_axes):
            return None
        if self.lattice:
            check_wall_layers(self.particles, self.scene.data["particles"]["n"], self.wall_axes, radius)
        return self.memo("ghosts", lambda: mirror_ghosts(self.particles, self.wall_axes, radius), tag="ghosts")

    def pairs(self):
        """Neighbour pairs of the real particles with real and ghost particles (built once).

        Returns
        -------
        Pairs
        """
        if self.stencil is not None:
            return self.memo("pairs", lambda: self._stencil_build().pairs, tag="neighbours")
        rows = None if self.ghosts() is None else self.particles.n
        return self.memo("pairs", lambda: sph.rows_of(sph.pairs_for(self.all_particles(), self.kernel), rows),
                         tag="neighbours")

    def _walled(self, full):
        """Split an operator over real + ghost particles into a :class:`WallOperator`."""
        ghosts = self.ghosts()
        return full if ghosts is None else WallOperator.split(full, self.particles.n, ghosts.mirror, ghosts.sign)

    def kernel_gradient_sums(self) -> np.ndarray:
        """``Σ_j ∇_i W_ij`` over each real particle's real and ghost neighbours, shape (N, d) (built once).

        The particle-shifting velocity's concentration gradient (:func:`~.motion.shift_velocity`).
        """
        if self.stencil is not None:
            return self.memo("kernel_gradient_sums", lambda: self._stencil_build().kernel_gradient_sums())

        def sums():
            pairs = self.pairs()
            gradw = sph.kernel_gradients(self.all_particles(), self.kernel, pairs)
            return np.stack([np.bincount(pairs.i, gradw[:, a], minlength=self.particles.n)
                             for a in range(self.particles.dim)], axis=1)
        return self.memo("kernel_gradient_sums", sums)

    def all_particles(self):
        """The real particles followed by the ghosts (the real ones alone without walls)."""
        ghosts = self.ghosts()
        return self.particles if ghosts is None else with_ghosts(self.particles, ghosts)

    def _full_gradient(self) -> list[sp.csr_matrix]:
        """Gradient rows of the real particles over real + ghost particles."""
        corr = self.scene.data["particles"]["correction"]
        return self.memo("grad_full", lambda: sph.gradient(self.all_particles(), self.kernel, corr, self.pairs(),
                                                           n_rows=self.particles.n), tag="gradient")

    def gradient(self) -> list:
        """Per-axis SPH gradient operators (Eq. 47; corrected by Eq. 27–28 where the scene says so).

        Returns
        -------
        list
            CSR matrices, or :class:`~ssph_core.particles.walls.WallOperator` with walls.
        """
        if self.stencil is not None:
            return self.memo("grad", lambda: self._stencil_build().gradient(), tag="gradient")
        return self.memo("grad", lambda: [self._walled(g) for g in self._full_gradient()])

    def derivative_matrix(self, factor):
        """The sparse operator of a derivative factor (built on first use).

        Parameters
        ----------
        factor : Derivative or Laplacian

        Returns
        -------
        scipy.sparse.csr_matrix or WallOperator

        Raises
        ------
        TypeError
            For a factor that is not a derivative.
        """
        if isinstance(factor, Derivative):
            return self.gradient()[factor.axis]
        if isinstance(factor, Laplacian):
            if "laplacian" not in self._cache:
                kind = self.scene.data["particles"]["laplacian"]
                if self.stencil is not None:           # brookshaw, on moved particles (moving_stencil)
                    self._cache["laplacian"] = self._stencil_build().laplacian()
                    self.record(f"laplacian:{kind}")
                    return self._cache["laplacian"]
                if kind == "brookshaw":
                    # moved particles: without its first moment (exact on linear fields on any particles)
                    full = sph.laplacian_brookshaw(self.all_particles(), self.kernel, self.pairs(),
                                                   n_rows=self.particles.n,
                                                   gradient=None if self.lattice else self._full_gradient())
                elif self.ghosts() is None:
                    full = sph.laplacian_gradient_twice(self._full_gradient())
                else:
                    # inner gradient through the ghosts, outer one corrected over the real particles (App. B)
                    outer = self._outer_gradient()
                    full = sum((o @ g for o, g in zip(outer[1:], self._full_gradient()[1:])),
                               outer[0] @ self._full_gradient()[0]).tocsr()
                self._cache["laplacian"] = self._walled(full)
                self.record(f"laplacian:{kind}")
            return self._cache["laplacian"]
        raise TypeError(factor)

    def _outer_gradient(self) -> list[sp.csr_matrix]:
        """The outer gradient of the gradient-twice Laplacian: over the real particles only where there are walls."""
        if self.ghosts() is None:
            return self._full_gradient()
        if "grad_outer" not in self._cache:
            corr = self.scene.data["particles"]["correction"]
            self._cache["grad_outer"] = sph.gradient(self.particles, self.kernel, corr)
            self.record("gradient:outer")
        return self._cache["grad_outer"]

    def laplacian_parts(self, factor: Laplacian, scale: float = 1.0):
        """The gradient-twice Laplacian as ``Σ_a scale·G_a^outer (∂_a f)``, or None for a direct Laplacian.

        Applied in two steps it reuses the first derivatives that advective
        terms compute anyway (``∂x u``, ``∂y u``), and each step has the
        gradient's stencil instead of the ~3.5× wider stencil of the
        precomputed product matrix.  Returns [(Derivative, outer operator)].
        """
        if self.scene.data["particles"]["laplacian"] != "gradient_twice":
            return None
        self.record("laplacian:gradient_twice")   # no product matrix: two steps (and stability.py)
        key = ("outer_operators", float(scale))  # shared by Δu, Δv, ...
        if key not in self._cache:
            self._cache[key] = [SparseOperator((scale * g).tocsr()) for g in self._outer_gradient()]
        return [(Derivative(factor.fields, a), op) for a, op in enumerate(self._cache[key])]

    def fast_operator(self, factor, scale: float = 1.0):
        """``scale ×`` the derivative operator of a factor, wrapped for the numba SpMM kernels (cached).

        Parameters
        ----------
        factor : Derivative or Laplacian
        scale : float

        Returns
        -------
        SparseOperator or WallOperator
            A wall operator's parts are each a :class:`~ssph_core.particles.spmm.SparseOperator`.
        """
        # one operator per kind and axis: ∂x u, ∂x v and ∂x(u²) apply the same matrix
        kind = ("d", factor.axis) if isinstance(factor, Derivative) else ("laplacian",)
        key = ("fast", kind, float(scale))
        if self.stencil is not None:                # (its Laplacian is the Brookshaw one: moving_stencil)
            return self.memo(key, lambda: self._stencil_build().operator(kind, scale, fast=True))
        if key not in self._cache:
            mat = self.derivative_matrix(factor)
            if scale != 1.0:
                mat = mat.scaled(scale) if isinstance(mat, WallOperator) else (scale * mat).tocsr()
            copy = self.lattice          # moved particles' matrices are rebuilt every stage and held here only
            if isinstance(mat, WallOperator):
                mat = WallOperator(SparseOperator(mat.interior, copy=copy), SparseOperator(mat.raw, copy=copy),
                                   SparseOperator(mat.ghost, copy=copy), mat.rows, mat.mirror)
            else:
                mat = SparseOperator(mat, copy=copy)
            self._cache[key] = mat
        return self._cache[key]

"""What a scene defines, resolved once: operator, terms, particles, germs, coefficients.

:class:`Problem` reads a validated :class:`~ssph_core.scene.loading.Scene`,
instantiates the operator plugin, lays out the particles and collects the
random germs that the declared terms and initial conditions actually
reference.  It is immutable once built.  Everything expensive — SPH
derivative matrices, KL eigenproblems, Galerkin couplings, the triple tensor —
is built on first request by its :class:`~.operators.OperatorCache`
(``problem.operators``) and recorded in :attr:`Problem.built`.  What changes
during a run (a resolved ``time.dt = "auto"``, substeps) is the solver's
:class:`~.run.RunState`, not the problem's.
"""
from __future__ import annotations

import functools

from types import MappingProxyType

import numpy as np

from ..contract.registry import registry
from ..contract.terms import Derivative
from ..errors import SceneError
from ..geometry import PointCloudPiece, WallCloud, clipped_lattice
from ..geometry import geometry as domain_geometry
from ..geometry.cloud import check_cloud, read_cloud
from ..geometry.fill import check_periodic, conforming_layer
from ..particles import sph
from ..particles.neighbors import wrap_into_box
from ..scene.expressions import Expression, parse
from ..scene.loading import COORDS, DISCRETISATION, Scene, q_norm
from ..stochastic import index_sets
from ..stochastic.basis import PolynomialBasis, input_germ, kl_germ, multi_indices
from .coefficients import (Coefficient, ConstantCoefficient, FieldCoefficient, RandomCoefficient,
                           SpatialCoefficient, kl_values)
from .operators import OperatorCache
from .remesh import check_remesh
from .resources import check_lattice


UNCAPPED = 10**6


class Problem:
    """Operator, terms, particles, germs and coefficients of a scene (immutable), and its operator cache.

    Germs are made only for the inputs and fields that the used parameters and
    the initial conditions reference (all bound parameters with
    ``include_unused``, as the exact reference needs).

    Parameters
    ----------
    scene : Scene
        A validated scene.
    include_unused : bool
        Make germs for every bound parameter and exact-solution expression too.
    particles : ParticleSet, optional
        Particles to use instead of the scene's lattice (e.g. reordered).
    kl_expansions : dict, optional
        KL expansions to use instead of solving them (by field name; they must
        match ``particles``).

    Raises
    ------
    PluginError
        For an operator that breaks the plugin contract (see
        :meth:`~ssph_core.contract.terms.Operator.terms`): a right-hand-side
        key that is not a declared field, a term that uses an undeclared field
        or parameter, a derivative along an axis beyond the operator's dims.
    SceneError
        For a term along an axis the scene lacks, a parameter binding that is
        not allowed, or a constant or spatial parameter that is not finite.
    """

    def __init__(self, scene: Scene, include_unused: bool = False, particles=None, kl_expansions=None):
        self.scene = scene
        reg = registry()
        data = scene.data
        # the plugin's declaration, checked against the contract (Operator.terms): a term naming an
        # undeclared field or parameter, or an axis beyond the operator's dims, is a PluginError
        op_cls = reg.get("operators", data["operator"], "operator")
        self.operator = op_cls()
        self.fields = tuple(self.operator.fields)
        plugin = reg.entries["operators"][data["operator"]].plugin
        self.terms = MappingProxyType({f: tuple(ts) for f, ts in self.operator.terms(plugin).items()})
        for f, terms in self.terms.items():
            for term in terms:
                for factor in term.factors:
                    if isinstance(factor, Derivative) and factor.axis >= scene.dim:
                        raise SceneError(f"operator {data['operator']!r}: term {term} differentiates along axis "
                                         f"{factor.axis} in a {scene.dim}-D scene")
        dom, part = data["domain"], data["particles"]
        self.kernel = reg.get("kernels", part["kernel"], "particles.kernel")
        check_lattice(scene, self.kernel.support)     # before the particles are laid out
        # domain.shapes: the box's lattice clipped to the geometry, ghosts mirrored across its pieces
        # particles.file: a point cloud's particles, and its wall points as the walls where no shapes are given
        self.geometry = domain_geometry(dom, scene.dim)
        if particles is None:
            particles = sph.lattice(part["n"], dom["lower"], dom["upper"], dom["periodic"], part["h_factor"])
            x = volume = None
            if part["file"]:
                cloud = read_cloud(part["file"], scene.dim)
                x, volume = wrap_into_box(cloud.x, particles.lower, particles.upper, particles.periodic), cloud.volume
                if self.geometry is None and cloud.wall_x.size:
                    self.geometry = WallCloud(PointCloudPiece(cloud.wall_x, cloud.wall_normal))
                check_cloud(x, particles.lower, particles.upper, particles.periodic, self.geometry, part["file"])
            elif self.geometry is not None:
                x, volume = clipped_lattice(self.geometry, part["n"], dom["lower"], dom["upper"], dom["periodic"])
                if part["fill"] == "conforming":
                    dx = float((particles.upper[0] - particles.lower[0]) / part["n"][0])
                    x, volume = conforming_layer(self.geometry, x, volume, dx)
            if part["fill"] != "lattice" and (self.geometry is None or part["file"]):
                raise SceneError(f"particles.fill = {part['fill']!r} moves the particles next to the walls of "
                                 f"domain.shapes; this scene has none (or reads its particles from particles.file); "
                                 f"use particles.fill = 'lattice'")
            if x is not None:
                particles = sph.ParticleSet(x, volume, particles.h, particles.lower, particles.upper,
                                            particles.periodic)
            self.on_lattice = x is None   # the scene's own lattice (moved fields interpolate on it)
        else:
            self.on_lattice = False
        self.particles = particles
        self.integrator = reg.get("integrators", data["time"]["integrator"], "time.integrator")
        sto = data["stochastic"]
        self.coords = COORDS[: scene.dim]
        self.input_names = list(sto["inputs"])
        self.field_names = list(sto["fields"])
        names = self.coords + DISCRETISATION + tuple(self.input_names) + tuple(self.field_names)
        # parameters: scene binding, else an input/field of the same name, else the default
        self.param_exprs: dict[str, Expression] = {}
        for pname, default in self.operator.parameters.items():
            if pname in data["parameters"]:
                value = data["parameters"][pname]
            elif pname in sto["inputs"] or pname in sto["fields"]:
                value = pname
            else:
                value = default
            self.param_exprs[pname] = parse(value, f"parameters.{pname}", names)
        self.initial_exprs = {f: parse(data["initial"][f], f"initial.{f}", names) for f in self.fields}
        timed = names + ("t",)
        self.boundary_exprs = {f: parse(v, f"boundary.{f}", timed) for f, v in data["boundary"].items()}
        self.forcing_exprs = {f: parse(v, f"forcing.{f}", timed) for f, v in data["forcing"].items()}
        self.exact_exprs = {f: parse(v, f"exact.{f}", timed) for f, v in data["exact"].items()}
        walled = dom["walls"] == "dirichlet"
        self.wall_axes = tuple(not per and walled and self.geometry is None for per in dom["periodic"])
        if walled and self.geometry is not None:
            check_periodic(self.geometry, part["n"], dom["lower"], dom["upper"], dom["periodic"])
        if data["boundary"] and not (any(self.wall_axes) or (walled and self.geometry is not None)):
            raise SceneError(f"boundary: Dirichlet data for {', '.join(sorted(data['boundary']))}, but this domain "
                             f"has no walls (particles.file without wall points, and every axis periodic); remove "
                             f"[boundary] or give the file wall_x and wall_normal")
        self.moves = part["motion"] != "fixed"
        if part["h"] == "adaptive" and not self.moves:
            raise SceneError("particles.h = 'adaptive' follows the volumes of moving particles; with "
                             "particles.motion = 'fixed' they never change (use particles.h = 'fixed', or "
                             "particles.motion = 'mean')")
        if self.moves and not self.operator.velocity:
            raise SceneError(f"particles.motion = {part['motion']!r}: operator {data['operator']!r} declares no "
                             f"transport velocity (Operator.velocity), so its particles cannot move; use "
                             f"particles.motion = 'fixed'")
        if self.moves and (self.geometry is not None or part["file"]):
            raise SceneError(f"particles.motion = {part['motion']!r}: moving particles in a domain of "
                             f"domain.shapes or particles.file are not supported yet (their walls mirror vectors across the box's "
                             f"faces only); use particles.motion = 'fixed'")
        check_remesh(scene, self.particles, self.kernel.support, self.on_lattice, self.moves, any(self.wall_axes))
        self.operators = OperatorCache(scene, self.particles, self.kernel, self.wall_axes, kl_expansions,
                                       lattice=self.on_lattice, geometry=self.geometry if walled else None)
        used_params = {p for terms in self.terms.values() for t in terms for p in t.params}
        used = set()
        for p in used_params:
            used |= self.param_exprs[p].names
        for e in [*self.initial_exprs.values(), *self.boundary_exprs.values(), *self.forcing_exprs.values()]:
            used |= e.names
        if include_unused:      # references evaluate every parameter, used by the terms or not
            for e in [*self.param_exprs.values(), *self.exact_exprs.values()]:
                used |= e.names
        # germs: one per used input, M per used KL field, in scene order
        basis_builder = reg.get("bases", sto["basis"], "stochastic.basis")
        self.germs, self.germ_dims = [], {}
        for name, table in sto["inputs"].items():
            if name in used:
                self.germ_dims[name] = (len(self.germs),)
                self.germs.append(input_germ(basis_builder, name, table))
        self.unused_inputs = [n for n in self.input_names + self.field_names if n not in used]
        for name in self.field_names:
            if name in used:
                kl = self.operators.kl_expansion(name)
                start = len(self.germs)
                self.germs += [kl_germ(basis_builder, f"{name}[{k + 1}]") for k in range(kl.modes.shape[1])]
                self.germ_dims[name] = tuple(range(start, len(self.germs)))
        self.caps = [UNCAPPED] * len(self.germs)   # per-germ degree caps (stochastic.max_degree)
        for name, cap in sto["max_degree"].items():
            for d in self.germ_dims.get(name, ()):
                self.caps[d] = min(self.caps[d], int(cap))
        self.coefficients = MappingProxyType({p: self._coefficient(p) for p in sorted(used_params)})
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"Problem is immutable (setting {name!r}); run state belongs to the solver's "
                                 f"RunState, built operators to problem.operators")
        super().__setattr__(name, value)

    def moved(self, x: np.ndarray, volume: np.ndarray | None = None, track=None) -> "Problem":
        """The same problem on moved particles (paper Alg. 3, line 15: the operators at new positions).

        Everything that depends on the positions is rebuilt on request by a new
        operator cache (:meth:`~.operators.OperatorCache.moved`): neighbours, ghosts,
        SPH operators, spatial coefficients; the random fields' modes are
        interpolated to the new positions (:meth:`field_modes_at`) where a stage uses them.  Germs, terms,
        bases and their tensors are shared.

        Parameters
        ----------
        x : ndarray, shape (N, d)
            Positions, in particle order; periodic axes are wrapped into the box.
        volume : ndarray, shape (N,), optional
            Particle volumes (default: unchanged).  With ``particles.h = "adaptive"`` each
            particle's smoothing length follows its volume where the flow spreads the particles,
            ``h_i = h_factor · max(V_i, V⁰_i)^(1/d)`` (V⁰ the initial volume): an expansion keeps its
            neighbours, a compression keeps the scene's h (and with it the diffusion terms' step limit).
        track : hashable, optional
            Names the motion these positions belong to (a moving run's successive stages): its
            candidate neighbours are kept from stage to stage (:meth:`~.operators.OperatorCache.moved`).
            None: every operator from scratch.

        Returns
        -------
        Problem
        """
        p = self.particles
        x = wrap_into_box(np.asarray(x, float).reshape(p.x.shape), p.lower, p.upper, p.periodic)
        volume = p.volume if volume is None else np.asarray(volume, float)
        h, h_local = p.h, None
        if self.scene.data["particles"]["h"] == "adaptive":       # h_i = h_factor · max(V_i, V⁰_i)^(1/d)
            h_local = self.scene.data["particles"]["h_factor"] * np.maximum(volume, p.volume) ** (1.0 / p.dim)
            h = float(h_local.max())
        particles = sph.ParticleSet(x, volume, h, p.lower, p.upper, p.periodic, h_local)
        kl = functools.partial(self.field_modes_at, x=x)       # a field's modes at x where a stage asks for them
        new = object.__new__(Problem)
        state = {k: v for k, v in self.__dict__.items() if k != "_frozen"}
        state.update(particles=particles, operators=self.operators.moved(particles, kl, track))
        new.__dict__.update(state)
        new.__dict__["coefficients"] = MappingProxyType({n: new._coefficient(n) for n in self.coefficients})
        new.__dict__["_frozen"] = True
        return new

    def field_modes_at(self, name: str, x: np.ndarray):
        """Random field ``name``'s expansion at points ``x`` (N, d), for moved particles.

        Fourier fields are evaluated exactly; KL modes are interpolated linearly on
        the scene's lattice where the problem's particles are that lattice (cheap,
        and exact to O(dx²) for modes as smooth as their correlation length; between
        the outermost cell centres and a wall the edge value is kept, so that every
        value is a convex combination of values the positivity check saw), else
        by Nyström interpolation (:meth:`~ssph_core.stochastic.kl.KLExpansion.modes_at`).

        Returns
        -------
        KLExpansion
            With ``modes`` at ``x`` (its ``x`` the new points; no Nyström weights).
        """
        import dataclasses
        kl = self.operators.kl_expansion(name)
        if kl.series is None and self.on_lattice:
            from scipy.interpolate import RegularGridInterpolator
            p, n = self.particles, [int(k) for k in self.scene.data["particles"]["n"]]
            axes = [p.lower[a] + (np.arange(m) + 0.5) * (p.upper[a] - p.lower[a]) / m for a, m in enumerate(n)]
            grid = kl.modes.reshape(*n, kl.modes.shape[1])
            # clamped to the lattice's hull: every value a convex combination of the checked ones
            inside = np.stack([np.clip(x[:, a], axes[a][0], axes[a][-1]) for a in range(len(n))], axis=1)
            modes = RegularGridInterpolator(axes, grid, method="linear")(inside)
        else:
            modes = kl.modes_at(x)
        return dataclasses.replace(kl, modes=np.ascontiguousarray(modes), x=np.asarray(x, float), weights=None)

    @property
    def built(self) -> list[str]:
        """What the operator cache and the algebras built so far, in order.

        Returns
        -------
        list of str
            A copy (e.g. ``["gradient", "coupling:c"]``).
        """
        return list(self.operators.built)

    def dims_of(self, names) -> tuple:
        """Germ indices that a set of names (inputs, fields) depends on.

        Parameters
        ----------
        names : iterable of str

        Returns
        -------
        tuple of int
            Sorted.
        """
        return tuple(sorted({d for n in names for d in self.germ_dims.get(n, ())}))

    def evaluate(self, expr: Expression, xi: np.ndarray, dims, x: np.ndarray | None = None,
                 t: float | None = None) -> np.ndarray:
        """Evaluate an expression at germ samples.

        Parameters
        ----------
        expr : Expression
        xi : ndarray, shape (Q, len(dims))
            Samples (or nodes) of the germs ``dims``.
        dims : sequence of int
            Which germs the columns of ``xi`` are.
        x : ndarray, shape (K, d), optional
            Other points than the particles (random fields are known at the particles only).
        t : float, optional
            The time, for boundary data and forcing.

        Returns
        -------
        ndarray, shape (N, Q), or (K, Q) with ``x``

        Raises
        ------
        SceneError
            For a random field asked for away from the particles, or where
            initial, boundary or forcing data is not finite (naming the key,
            the point, the germ values and the time).
        """
        col = {d: c for c, d in enumerate(dims)}
        values = self.operators.coordinates() if expr.names & (set(self.coords) | set(DISCRETISATION)) else {}
        rows = self.particles.n
        if x is not None:
            values.update({c: x[:, a][:, None] for a, c in enumerate(self.coords)})
            rows = x.shape[0]
            if expr.names & set(self.field_names):
                raise SceneError(f"expression {expr.text!r}: a random field is known at the particles only")
        if "t" in expr.names:
            values["t"] = float(t if t is not None else 0.0)
        for name in expr.names:
            if name in self.input_names:
                d = self.germ_dims[name][0]
                values[name] = self.germs[d].to_value(xi[:, col[d]])[None, :]
            elif name in self.field_names:
                kl = self.operators.kl_expansion(name)
                values[name] = self.operators.field_mean(name)[:, None] + kl.modes @ kl_values(self, name, xi, col).T
        out = np.asarray(expr(**values), float)
        if not expr.key.startswith("exact.") and not np.isfinite(out).all():
            self._not_finite(expr, out, xi, col, x, t)
        if out.shape == (rows, xi.shape[0]) and out.flags.writeable and out.base is None:
            return out
        return np.broadcast_to(out, (rows, xi.shape[0])).copy()

    def _not_finite(self, expr: Expression, out: np.ndarray, xi: np.ndarray, col: dict, x, t) -> None:
        """Raise the SceneError for data ``out`` of ``expr`` that is not finite somewhere: where, and at what."""
        for name in sorted(expr.names & set(self.field_names)):      # a random field's mean, if that is why
            mean = self.operators.field_mean(name)
            bad = np.flatnonzero(~np.isfinite(mean))
            if bad.size:
                k, text = int(bad[0]), self.scene.data["stochastic"]["fields"][name]["mean"]
                raise SceneError(f"stochastic.fields.{name}.mean = {text!r} is not finite ({mean[k]}) at particle {k} "
                                 f"(x = {self.particles.x[k].round(4).tolist()}); change it so that it is finite "
                                 f"everywhere")
        full = np.broadcast_to(out, (self.particles.n if x is None else x.shape[0], xi.shape[0]))
        n, q = (int(i) for i in np.argwhere(~np.isfinite(full))[0])
        point = self.particles.x[n] if x is None else x[n]
        where = f"at {'particle' if x is None else 'point'} {n} (x = {np.asarray(point).round(4).tolist()})"
        germs = [f"{self.germs[d].name} = {float(self.germs[d].to_value(xi[q:q + 1, c])[0]):.4g}"
                 for d, c in col.items() if any(d in self.germ_dims.get(m, ()) for m in expr.names)]
        if germs:
            where += ", " + ", ".join(germs[:4]) + (", ..." if len(germs) > 4 else "")
        if "t" in expr.names:
            where += f", t = {float(t if t is not None else 0.0):g}"
        raise SceneError(f"{expr.key or 'expression'} = {expr.text!r} is not finite ({full[n, q]}) {where}; "
                         f"change it so that it is finite everywhere")

    def _coefficient(self, pname: str) -> Coefficient:
        expr = self.param_exprs[pname]
        names = expr.names
        fields = names & set(self.field_names)
        space = names & set(self.coords)
        names = names - set(DISCRETISATION)
        if fields:
            if expr.text.strip() not in self.field_names:
                raise SceneError(f"parameters.{pname} = {expr.text!r}: a random field can be used as a "
                                 f"coefficient only on its own (name just the field)")
            return FieldCoefficient(expr.text.strip(), dims=self.germ_dims[expr.text.strip()])
        if not names - set(self.coords):
            value = np.asarray(expr(**self.operators.coordinates()), float)
            if space:
                value = np.broadcast_to(value, (self.particles.n, 1))[:, 0].copy()
                bad = np.flatnonzero(~np.isfinite(value))
                if bad.size:
                    k = int(bad[0])
                    raise SceneError(f"parameters.{pname} = {expr.text!r} is not finite ({value[k]}) at particle {k} "
                                     f"(x = {self.particles.x[k].round(4).tolist()}); change it so that it is "
                                     f"finite everywhere")
                return SpatialCoefficient(pname, value)
            if not np.isfinite(value).all():
                raise SceneError(f"parameters.{pname} = {expr.text!r} is not finite ({float(value.flat[0])}); "
                                 f"give it a finite value")
            return ConstantCoefficient(pname, float(value))
        if space:
            raise SceneError(f"parameters.{pname} = {expr.text!r}: a coefficient may depend on x or on random "
                             f"inputs, not on both (declare a random field instead)")
        return RandomCoefficient(pname, expr, self.dims_of(names))

    def product_degree(self) -> int:
        """The largest degree of a term in the fields and random coefficients (1 for u_t = D u).

        Each field factor counts 1 and each random coefficient 1 (exact for a coefficient linear in
        its germs: a normal input, a KL field); the quadrature products need it.

        Returns
        -------
        int
        """
        return max([sum(len(f.fields) for f in t.factors)
                    + sum(1 for p in t.params if self.coefficients[p].random)
                    for terms in self.terms.values() for t in terms] or [1])

    def quadrature_points(self, degrees) -> list[int]:
        """Gauss points per germ that project this problem's terms exactly (``stochastic.products =
        "quadrature"``): ``⌊(m + 1) q_d / 2⌋ + 1`` for a basis of degree q_d in germ d, m = :meth:`product_degree`.

        Parameters
        ----------
        degrees : sequence of int
            The basis' highest degree in each germ.

        Returns
        -------
        list of int
        """
        m = self.product_degree()
        return [int((m + 1) * int(d)) // 2 + 1 for d in degrees]

    def needs_product(self) -> bool:
        """Whether any term multiplies two field factors (needs the triple tensor).

        Returns
        -------
        bool
        """
        return any(sum(len(f.fields) for f in t.factors) >= 2 for terms in self.terms.values() for t in terms)

    def basis(self, order: int | None = None, indices: np.ndarray | None = None) -> PolynomialBasis:
        """The PC basis at ``order`` (default: the scene's) over the scene's index set, capped per germ.

        ``stochastic.index_set``: total degree (Eq. 11), anisotropic total
        degree (:meth:`germ_weights`) or hyperbolic cross; for ``"adaptive"``
        the total-degree set of ``order`` (the largest the enrichment may
        reach; the solver passes each pass's set as ``indices``).

        Parameters
        ----------
        order : int, optional
        indices : ndarray, optional
            An explicit downward-closed set (P, p) instead of the scene's.

        Returns
        -------
        PolynomialBasis
            Cached per order (per set for explicit ``indices``).
        """
        if indices is not None:
            indices = np.asarray(indices, dtype=np.int64)
            return self.operators.memo(("basis", "explicit", indices.shape, indices.tobytes()),
                                       lambda: PolynomialBasis(self.germs, indices))
        order = self.scene.data["stochastic"]["order"] if order is None else int(order)
        return self.operators.memo(("basis", order), lambda: PolynomialBasis(self.germs, self.index_set(order)))

    def index_set(self, order: int | None = None) -> np.ndarray:
        """The multi-indices of the scene's ``stochastic.index_set`` up to ``order`` (see :meth:`basis`).

        Parameters
        ----------
        order : int, optional

        Returns
        -------
        ndarray of int64, shape (P, p)
        """
        sto = self.scene.data["stochastic"]
        order = sto["order"] if order is None else int(order)
        caps = [min(c, order) for c in self.caps]
        kind, p = sto["index_set"], len(self.germs)
        if kind == "anisotropic":
            return index_sets.anisotropic(p, order, self.germ_weights(), caps)
        if kind == "hyperbolic":
            return index_sets.hyperbolic(p, order, q_norm(sto), caps)
        return multi_indices(p, order, caps)

    def germ_weights(self) -> np.ndarray:
        """Anisotropy weights per germ (``stochastic.weights``), before normalisation to a smallest of 1.

        An input's weight is its entry in ``stochastic.weights`` (default 1).
        A field's KL germ m gets ``w · √(λ_1 / λ_m)``: the field's entry ``w``
        (default 1) scaled by how much less variance the mode carries than
        the first; a list gives each mode's weight instead.

        Returns
        -------
        ndarray, shape (p,)
        """
        given = self.scene.data["stochastic"]["weights"]
        out = np.ones(len(self.germs))
        for name, dims in self.germ_dims.items():
            value = given.get(name, 1.0)
            if name in self.field_names:
                lam = np.asarray(self.operators.kl_expansion(name).eigenvalues, float)
                if isinstance(value, list):
                    if len(value) != len(dims):
                        raise SceneError(f"stochastic.weights.{name}: {len(value)} weights for the field's "
                                         f"{len(dims)} KL modes; give one per mode or a single number")
                    out[list(dims)] = value
                else:
                    out[list(dims)] = float(value) * np.sqrt(lam[0] / np.maximum(lam, lam[0] * 1e-300))
            else:
                out[dims[0]] = float(value)
        return out

    def describe(self) -> dict:
        """What the scene resolved to, for metadata.

        Returns
        -------
        dict
            Particles, h, germs and their families, unused inputs, KL modes and captured energy, what was built.
        """
        return {
            "particles": self.particles.n,
            "h": self.particles.h,
            "germs": [{"name": g.name, "family": g.family} for g in self.germs],
            "unused_inputs": self.unused_inputs,
            "kl": {n: {"modes": int(k.modes.shape[1]), "captured_energy": k.captured}
                   for n, k in self.operators.kl.items()},
            "built": self.built,
        }

"""A scene turned into what the solvers need, built lazily: only what is used.

:class:`Problem` reads a validated :class:`~ssph_core.scene.loading.Scene`, instantiates
the operator plugin, lays out the particles and collects the random germs that
the declared terms and initial conditions actually reference.  Everything
expensive — SPH derivative matrices, KL eigenproblems, Galerkin couplings, the
triple tensor — is built on first request and recorded in :attr:`built`, so a
test can check that a pure advection scene builds no Laplacian, no triple
tensor and no KL solve.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..particles import sph
from ..stochastic.basis import PolynomialBasis, make_distribution, multi_indices, standard_normal_germ
from ..errors import SceneError
from ..scene.expressions import Expression, parse
from ..stochastic.kl import KLExpansion, fourier_field, karhunen_loeve
from ..contract.registry import registry
from ..scene.loading import COORDS, DISCRETISATION, Scene
from ..contract.terms import Derivative, Laplacian
from ..particles.walls import GhostLayer, WallOperator, ghost_layer, with_ghosts


UNCAPPED = 10**6


@dataclass(frozen=True)
class Coefficient:
    """How a bound parameter enters a term.

    kind : "constant" (``value`` a float), "random" (``expr`` of inputs, over
    germs ``dims``), "spatial" (``value`` an (N,) array), or "field" (a KL
    random field ``name``: ``mean + modes @ ξ[dims]``).
    """
    kind: str
    name: str
    value: object = None
    expr: Expression | None = None
    dims: tuple = ()


class Problem:
    """Operator, particles, germs and lazily built discrete operators of a scene.

    Germs are made only for the inputs and fields that the used parameters and
    the initial conditions reference (all bound parameters with
    ``include_unused``, as the exact reference needs).
    """

    def __init__(self, scene: Scene, include_unused: bool = False):
        self.scene = scene
        self.resolved_dt: float | None = None     # time.dt = "auto", once resolved
        self.stability: dict | None = None
        self.stepping: dict | None = None         # substeps chosen for stability, by the last run
        self.fixed_substeps: tuple | None = None  # (k, info) decided once for all batches of a Monte Carlo run
        self.built: list[str] = []
        self._cache: dict = {}
        reg = registry()
        data = scene.data
        self.operator = reg.get("operators", data["operator"], "operator")()
        self.fields = tuple(self.operator.fields)
        self.terms = self.operator.terms()
        for f, terms in self.terms.items():
            for term in terms:
                for factor in term.factors:
                    for name in factor.fields:
                        if name not in self.fields:
                            raise SceneError(f"operator {data['operator']!r}: term {term} of field {f!r} uses "
                                             f"unknown field {name!r}")
                    if isinstance(factor, Derivative) and factor.axis >= scene.dim:
                        raise SceneError(f"operator {data['operator']!r}: term {term} differentiates along axis "
                                         f"{factor.axis} in a {scene.dim}-D scene")
        dom, part = data["domain"], data["particles"]
        self.kernel = reg.get("kernels", part["kernel"], "particles.kernel")
        self.particles = sph.lattice(part["n"], dom["lower"], dom["upper"], dom["periodic"], part["h_factor"])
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
        self.wall_axes = [not per and dom["walls"] == "dirichlet" for per in dom["periodic"]]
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
                params = {k: v for k, v in table.items() if k != "dist"}
                dist = make_distribution(f"stochastic.inputs.{name}", table)
                self.germ_dims[name] = (len(self.germs),)
                self.germs.append(basis_builder(name, dist, params))
        self.unused_inputs = [n for n in self.input_names + self.field_names if n not in used]
        self.kl: dict[str, KLExpansion] = {}
        for name in self.field_names:
            if name in used:
                kl = self.kl_expansion(name)
                start = len(self.germs)
                self.germs += [standard_normal_germ(f"{name}[{k + 1}]") for k in range(kl.modes.shape[1])]
                self.germ_dims[name] = tuple(range(start, len(self.germs)))
        self.caps = [UNCAPPED] * len(self.germs)   # per-germ degree caps (stochastic.max_degree)
        for name, cap in sto["max_degree"].items():
            for d in self.germ_dims.get(name, ()):
                self.caps[d] = min(self.caps[d], int(cap))
        self.coefficients = {p: self._coefficient(p) for p in sorted(used_params)}

    # ------------------------------------------------------------------ random data
    def dims_of(self, names) -> tuple:
        """Germ indices that a set of names (inputs, fields) depends on."""
        return tuple(sorted({d for n in names for d in self.germ_dims.get(n, ())}))

    def kl_expansion(self, name: str) -> KLExpansion:
        """The KL expansion of random field ``name`` (Eq. 29–30), solved once."""
        if name not in self.kl:
            f = self.scene.data["stochastic"]["fields"][name]
            p = self.particles
            if f["covariance"] == "fourier":
                self.kl[name] = fourier_field(p.x, p.volume, f["variance"], f["wavenumbers"], modes=f["modes"],
                                              energy=f["energy"], key=f"stochastic.fields.{name}")
                self.built.append(f"fourier:{name}")
                return self.kl[name]
            self.kl[name] = karhunen_loeve(p.x, p.volume, f["variance"], f["length"], f["covariance"],
                                           modes=f["modes"], energy=f["energy"], key=f"stochastic.fields.{name}",
                                           lattice=tuple(self.scene.data["particles"]["n"]))
            self.built.append(f"kl:{name}")
        return self.kl[name]

    def field_mean_expr(self, name: str) -> Expression:
        """The mean of random field ``name`` as an expression of the coordinates."""
        key = ("mean_expr", name)
        if key not in self._cache:
            f = self.scene.data["stochastic"]["fields"][name]
            self._cache[key] = parse(f["mean"], f"stochastic.fields.{name}.mean", self.coords)
        return self._cache[key]

    def field_mean(self, name: str) -> np.ndarray:
        """The mean of random field ``name`` at the particles, shape (N,)."""
        key = ("mean", name)
        if key not in self._cache:
            value = np.asarray(self.field_mean_expr(name)(**self.coordinates()), float)
            self._cache[key] = np.broadcast_to(value, (self.particles.n, 1))[:, 0].copy()
        return self._cache[key]

    def coordinates(self) -> dict:
        """Names an expression may use besides inputs and fields: coordinates, h, dx."""
        out = {c: self.particles.x[:, a][:, None] for a, c in enumerate(self.coords)}
        out.update(self.discretisation_names())
        return out

    def discretisation_names(self) -> dict:
        p = self.particles
        return {"h": p.h, "dx": float((p.upper[0] - p.lower[0]) / self.scene.data["particles"]["n"][0])}

    def evaluate(self, expr: Expression, xi: np.ndarray, dims, x: np.ndarray | None = None,
                 t: float | None = None) -> np.ndarray:
        """Evaluate an expression at germ samples ``xi`` (Q, len(dims)) → (N, Q).

        ``x`` (K, d): other points than the particles (then the result is
        (K, Q); random fields are known at the particles only); ``t``: the
        time, for boundary data and forcing.
        """
        col = {d: c for c, d in enumerate(dims)}
        values = self.coordinates() if expr.names & (set(self.coords) | set(DISCRETISATION)) else {}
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
                kl = self.kl_expansion(name)
                cols = [col[d] for d in self.germ_dims[name]]
                values[name] = self.field_mean(name)[:, None] + kl.modes @ xi[:, cols].T
        out = np.asarray(expr(**values), float)
        if out.shape == (rows, xi.shape[0]) and out.flags.writeable and out.base is None:
            return out
        return np.broadcast_to(out, (rows, xi.shape[0])).copy()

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
            return Coefficient("field", expr.text.strip(), dims=self.germ_dims[expr.text.strip()])
        if not names - set(self.coords):
            value = np.asarray(expr(**self.coordinates()), float)
            if space:
                return Coefficient("spatial", pname, value=np.broadcast_to(value, (self.particles.n, 1))[:, 0].copy())
            return Coefficient("constant", pname, value=float(value))
        if space:
            raise SceneError(f"parameters.{pname} = {expr.text!r}: a coefficient may depend on x or on random "
                             f"inputs, not on both (declare a random field instead)")
        return Coefficient("random", pname, expr=expr, dims=self.dims_of(names))

    # ----------------------------------------------------------------- operators
    def ghosts(self) -> GhostLayer | None:
        """The ghost particles of the Dirichlet walls (None without walls)."""
        if not any(self.wall_axes):
            return None
        if "ghosts" not in self._cache:
            radius = self.kernel.support * self.particles.h
            self._cache["ghosts"] = ghost_layer(self.particles, self.scene.data["particles"]["n"],
                                                self.wall_axes, radius)
            self.built.append("ghosts")
        return self._cache["ghosts"]

    def pairs(self):
        """Neighbour pairs (of real particles with real and ghost particles, where there are walls)."""
        if "pairs" not in self._cache:
            ghosts = self.ghosts()
            parts = self.particles if ghosts is None else with_ghosts(self.particles, ghosts)
            self._cache["pairs"] = sph.rows_of(sph.pairs_for(parts, self.kernel),
                                               None if ghosts is None else self.particles.n)
            self.built.append("neighbours")
        return self._cache["pairs"]

    def _walled(self, full):
        """Split an operator over real + ghost particles into a :class:`WallOperator`."""
        ghosts = self.ghosts()
        return full if ghosts is None else WallOperator.split(full, self.particles.n, ghosts.mirror, ghosts.sign)

    def _all_particles(self):
        ghosts = self.ghosts()
        return self.particles if ghosts is None else with_ghosts(self.particles, ghosts)

    def _full_gradient(self) -> list[sp.csr_matrix]:
        """Gradient rows of the real particles over real + ghost particles."""
        if "grad_full" not in self._cache:
            corr = self.scene.data["particles"]["correction"]
            self._cache["grad_full"] = sph.gradient(self._all_particles(), self.kernel, corr, self.pairs(),
                                                    n_rows=self.particles.n)
            self.built.append("gradient")
        return self._cache["grad_full"]

    def gradient(self) -> list:
        """Per-axis gradient operators (CSR, or :class:`WallOperator` with walls)."""
        if "grad" not in self._cache:
            self._cache["grad"] = [self._walled(g) for g in self._full_gradient()]
        return self._cache["grad"]

    def derivative_matrix(self, factor):
        """The sparse operator of a derivative factor (built on first use)."""
        if isinstance(factor, Derivative):
            return self.gradient()[factor.axis]
        if isinstance(factor, Laplacian):
            if "laplacian" not in self._cache:
                kind = self.scene.data["particles"]["laplacian"]
                if kind == "brookshaw":
                    full = sph.laplacian_brookshaw(self._all_particles(), self.kernel, self.pairs(),
                                                   n_rows=self.particles.n)
                elif self.ghosts() is None:
                    full = sph.laplacian_gradient_twice(self._full_gradient())
                else:
                    # inner gradient through the ghosts, outer one corrected over the real particles (App. B)
                    outer = self._outer_gradient()
                    full = sum((o @ g for o, g in zip(outer[1:], self._full_gradient()[1:])),
                               outer[0] @ self._full_gradient()[0]).tocsr()
                self._cache["laplacian"] = self._walled(full)
                self.built.append(f"laplacian:{kind}")
            return self._cache["laplacian"]
        raise TypeError(factor)

    def _outer_gradient(self) -> list[sp.csr_matrix]:
        """The outer gradient of the gradient-twice Laplacian: over the real particles only where there are walls."""
        if self.ghosts() is None:
            return self._full_gradient()
        if "grad_outer" not in self._cache:
            corr = self.scene.data["particles"]["correction"]
            self._cache["grad_outer"] = sph.gradient(self.particles, self.kernel, corr)
            self.built.append("gradient:outer")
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
        if "laplacian:gradient_twice" not in self.built:
            self.built.append("laplacian:gradient_twice")   # no product matrix: two steps (and stability.py)
        key = ("outer_operators", float(scale))  # shared by Δu, Δv, ...
        if key not in self._cache:
            from ..particles.spmm import SparseOperator
            self._cache[key] = [SparseOperator((scale * g).tocsr()) for g in self._outer_gradient()]
        return [(Derivative(factor.fields, a), op) for a, op in enumerate(self._cache[key])]

    def fast_operator(self, factor, scale: float = 1.0):
        """``scale ×`` the derivative operator of a factor, wrapped for the numba SpMM kernels."""
        key = ("fast", factor, float(scale))
        if key not in self._cache:
            from ..particles.spmm import SparseOperator
            mat = self.derivative_matrix(factor)
            if scale != 1.0:
                mat = mat.scaled(scale) if isinstance(mat, WallOperator) else (scale * mat).tocsr()
            if isinstance(mat, WallOperator):
                mat = WallOperator(SparseOperator(mat.interior), SparseOperator(mat.raw), SparseOperator(mat.ghost),
                                   mat.rows, mat.mirror)
            else:
                mat = SparseOperator(mat)
            self._cache[key] = mat
        return self._cache[key]

    def needs_product(self) -> bool:
        """Whether any term multiplies two field factors (needs the triple tensor)."""
        return any(sum(len(f.fields) for f in t.factors) >= 2 for terms in self.terms.values() for t in terms)

    # --------------------------------------------------------------------- basis
    def basis(self, order: int | None = None) -> PolynomialBasis:
        """The PC basis at ``order`` (default: the scene's), capped per germ."""
        order = self.scene.data["stochastic"]["order"] if order is None else int(order)
        key = ("basis", order)
        if key not in self._cache:
            caps = [min(c, order) for c in self.caps]
            idx = multi_indices(len(self.germs), order, caps)
            self._cache[key] = PolynomialBasis(self.germs, idx)
        return self._cache[key]

    def describe(self) -> dict:
        """What the scene resolved to, for metadata."""
        return {
            "particles": self.particles.n,
            "h": self.particles.h,
            "germs": [{"name": g.name, "family": g.family} for g in self.germs],
            "unused_inputs": self.unused_inputs,
            "kl": {n: {"modes": int(k.modes.shape[1]), "captured_energy": k.captured}
                   for n, k in self.kl.items()},
            "built": list(self.built),
        }


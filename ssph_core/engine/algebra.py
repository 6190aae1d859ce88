"""How terms multiply: on PC coefficients (Galerkin) or pointwise on samples.

The same assembled right-hand side runs on a state of shape
(fields, particles, columns).  The columns are

* PC coefficients — :class:`GalerkinAlgebra`: a random coefficient acts as the
  matrix ``E[a Φ_i Φ_l]`` (Eq. 19–23, Alg. 4), a KL coefficient as
  ``ā(x) + Σ_m √λ_m ψ_m(x) E[ξ_m Φ_i Φ_l]``, a product of fields through the
  triple tensor ``E[Φ_i Φ_j Φ_l]``; or
* samples of the germs — :class:`SampleAlgebra`: every product is pointwise.
  Monte Carlo and stochastic collocation use it, so comparisons between the
  three methods run through one code path.
"""
from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp

from ..stochastic import generated
from ..stochastic.basis import PolynomialBasis
from ..errors import SceneError, SSPHError
from .problem import Coefficient, Problem
from ..stochastic.products import PARALLEL_MIN_PARTICLES, FieldCoupling, RandomCoupling, TripleProduct


#: Steps × particles × triple-tensor non-zeros from which a run generates its product kernels
#: (1-D Burgers, J = 512, 500 steps: 3.1e7 at order 3, 8.7e7 at order 4, 2.1e8 at order 5).
GENERATED_MIN_WORK = 2e7


class _BoundaryAndForcing:
    """Wall data and forcing of a scene, in an algebra's columns (its ``_data`` projects or samples)."""

    problem: Problem

    def boundary(self, field: str, t: float):
        """The ghosts' data terms ``Σ_s coef_s ĝ(P_s m)`` (:mod:`ssph_core.particles.walls`, Eq. 26); None if g = 0."""
        expr = self.problem.boundary_exprs.get(field)
        if expr is None:
            return None
        g = self.problem.ghosts()
        values = self._data(expr, t, g.points.reshape(-1, g.points.shape[-1]))        # (S·G, C)
        return np.einsum("gs,sgc->gc", g.coef, values.reshape(g.points.shape[0], g.n, -1))

    def forcing(self, field: str, t: float) -> np.ndarray:
        """The forcing f(x, t; ξ) at the particles."""
        return self._data(self.problem.forcing_exprs[field], t)


class GalerkinAlgebra(_BoundaryAndForcing):
    """Galerkin products on PC coefficients of ``basis``."""

    def __init__(self, problem: Problem, basis: PolynomialBasis):
        self.problem, self.basis = problem, basis
        self.columns = basis.size
        self._apply = {}
        self.triple = None
        if problem.needs_product():
            i, j, k, v = basis.triple_tensor()
            self.triple = TripleProduct(i, j, k, v, basis.size)
            problem.built.append("triple_tensor")

    def _matrix(self, c: Coefficient) -> np.ndarray:
        key = ("matrix", c.name)
        if key not in self._apply:
            self._apply[key] = self.basis.coupling_matrix(lambda values, e=c.expr: e(**values), c.dims)
            self.problem.built.append(f"coupling:{c.name}")
        return self._apply[key]

    def _prepare(self, c: Coefficient, scale: float):
        b = self.basis
        if c.kind == "constant":
            return lambda X, a=scale * c.value: a * X
        if c.kind == "spatial":
            return lambda X, a=scale * c.value[:, None]: a * X
        if c.kind == "random":
            mat = scale * self._matrix(c)
            big = np.abs(mat) > 1e-14 * max(np.abs(mat).max(), 1e-300)
            if np.count_nonzero(big) < 0.25 * mat.size:
                mat = sp.csr_matrix(np.where(big, mat, 0.0)).T.tocsr()
                return lambda X, m=mat: (m @ X.T).T
            return RandomCoupling(mat)
        if c.kind == "field":
            key = ("linear", c.name)
            if key not in self._apply:
                self._apply[key] = [b.linear_coupling(d) for d in c.dims]        # E[ξ_m Φ_i Φ_j], symmetric
                self.problem.built.append(f"coupling:{c.name}")
            return FieldCoupling(scale * self.problem.field_mean(c.name), scale * self.problem.kl_expansion(c.name).modes,
                                 self._apply[key])
        raise ValueError(c.kind)

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · (a X)`` for coefficient ``name``, the scale folded into its coupling."""
        key = (name, float(scale))
        if key not in self._apply:
            if name in self.problem.operator.positive:
                self.check_positive(name)
            self._apply[key] = self._prepare(self.problem.coefficients[name], float(scale))
        return self._apply[key]

    def coefficient_bound(self, name: str) -> float:
        """An upper bound of the largest |eigenvalue| of ``E[a Φ_i Φ_j]`` over the particles."""
        key = ("bound", name)
        if key not in self._apply:
            p, c = self.problem, self.problem.coefficients[name]
            if c.kind == "constant":
                bound = abs(float(c.value))
            elif c.kind == "spatial":
                bound = float(np.abs(c.value).max())
            elif c.kind == "random":
                mat = self._matrix(c)
                bound = float(np.abs(np.linalg.eigvalsh(0.5 * (mat + mat.T))).max())
            else:
                # |ā_n| + Σ_m |c_nm| ρ_m bounds each particle's matrix; the largest bounds are replaced by
                # exact eigenvalues until no remaining bound can exceed the largest exact one
                mean, modes = p.field_mean(c.name), p.kl_expansion(c.name).modes
                mats = np.stack([self.basis.linear_coupling(d).toarray() for d in c.dims])
                rho = np.abs(np.linalg.eigvalsh(mats)).max(axis=1)
                rough = np.abs(mean) + np.abs(modes) @ rho
                bound = 0.0
                for n in np.argsort(-rough):
                    if rough[n] <= bound:
                        break
                    eig = np.linalg.eigvalsh(mean[n] * np.eye(self.basis.size) + np.tensordot(modes[n], mats, 1))
                    bound = max(bound, float(np.abs(eig).max()))
            self._apply[key] = bound
        return self._apply[key]

    def check_positive(self, name: str) -> float:
        """Refuse a coefficient whose Galerkin matrix ``E[a Φ_i Φ_j]`` is not positive definite.

        For a KL field the matrix at particle n is ``ā_n I + Σ_m c_nm E[ξ_m ΦΦ]``;
        its smallest eigenvalue is bounded below by ``ā_n − Σ_m |c_nm| ρ_m``
        (ρ_m the spectral radius of ``E[ξ_m ΦΦ]``, the largest Gauss node), and
        computed exactly where that bound is not positive.  Returns the
        smallest eigenvalue found (or the bound, when it suffices).
        """
        key = ("positive", name)
        if key in self._apply:
            return self._apply[key]
        p, c = self.problem, self.problem.coefficients[name]
        where = ""
        if c.kind == "constant":
            low = float(c.value)
        elif c.kind == "spatial":
            k = int(np.argmin(c.value))
            low, where = float(c.value[k]), f" at particle {k} (x = {p.particles.x[k].round(4).tolist()})"
        elif c.kind == "random":
            mat = self._matrix(c)
            low = float(np.linalg.eigvalsh(0.5 * (mat + mat.T)).min())
        else:
            mean = p.field_mean(c.name)
            modes = p.kl_expansion(c.name).modes
            mats = [self.basis.linear_coupling(d).toarray() for d in c.dims]
            rho = np.array([np.abs(np.linalg.eigvalsh(m)).max() if m.size else 0.0 for m in mats])
            bound = mean - np.abs(modes) @ rho
            low, k = float(bound.min()), int(np.argmin(bound))
            doubt = np.flatnonzero(bound <= 0)
            if doubt.size:
                exact = np.empty(doubt.size)
                for s0 in range(0, doubt.size, 512):
                    part = doubt[s0:s0 + 512]
                    stack = mean[part, None, None] * np.eye(self.basis.size) + np.einsum("nm,mij->nij",
                                                                                         modes[part], np.stack(mats))
                    exact[s0:s0 + 512] = np.linalg.eigvalsh(stack)[:, 0]
                low, k = float(exact.min()), int(doubt[np.argmin(exact)])
            where = f" at particle {k} (x = {p.particles.x[k].round(4).tolist()})"
        if not low > 0:
            raise SceneError(
                f"parameters.{name}: must stay positive, but its Galerkin matrix E[{name} Φ_i Φ_j] has the "
                f"eigenvalue {low:.3g}{where} with P = {self.basis.size} basis functions — the coupled system "
                f"would have growing modes.  Lower the field's variance, use a lower order, or a positive "
                f"(e.g. lognormal) model of {name}")
        self._apply[key] = low
        p.built.append(f"positivity:{name}")
        return low

    def product(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return self.triple(X, Y)

    def product_sum(self, pairs, scales, out=None) -> np.ndarray:
        """``Σ_q scales[q] · Galerkin(X_q Y_q)`` in one pass of the triple-product kernel."""
        return self.triple.sum(pairs, scales, out=out)

    def product_sums(self, xs, ys, scales, outs) -> list:
        """``outs[f] = Σ_q scales[f][q] · Galerkin(xs[q] ys[f][q])`` for several fields in one kernel pass."""
        return self.triple.sums(xs, ys, scales, outs)

    def one(self) -> np.ndarray:
        out = np.zeros((self.problem.particles.n, self.columns))
        out[:, 0] = 1.0
        return out

    def initial(self, field: str) -> np.ndarray:
        """Project the initial condition onto the basis (Eq. 25)."""
        p, b = self.problem, self.basis
        expr = p.initial_exprs[field]
        name = expr.text.strip()
        if name in p.field_names:   # a KL field is linear in its germs: exact coefficients
            out = np.zeros((p.particles.n, b.size))
            out[:, 0] = p.field_mean(name)
            modes = p.kl_expansion(name).modes
            for m, d in enumerate(p.germ_dims[name]):
                unit = np.zeros(b.dim, int)
                unit[d] = 1
                hit = np.flatnonzero((b.indices == unit).all(axis=1))
                if hit.size:
                    out[:, hit[0]] = modes[:, m]
            return out
        key = ("initial", expr.text)          # fields with the same initial expression share one projection
        if key not in self._apply:
            dims = p.dims_of(expr.names)
            self._apply[key] = b.project_adaptive(lambda nodes: p.evaluate(expr, nodes, dims), dims)[0]
        return self._apply[key].copy()

    def _data(self, expr, t, x=None):
        """``E[e(x, t; ξ) Φ_l]`` of an expression (cached when it does not depend on t), Eq. 25–26."""
        p, b = self.problem, self.basis
        key = ("projected", expr.text, x is None)
        if "t" not in expr.names and key in self._apply:
            return self._apply[key]
        dims = p.dims_of(expr.names)
        if "t" not in expr.names:
            out = b.project_adaptive(lambda nodes: p.evaluate(expr, nodes, dims, x=x), dims)[0]
            self._apply[key] = out
            return out
        # time-dependent data: one rule for the whole run, the largest that t = 0, T/2 and T need
        # (a rule chosen at the first call would depend on where a resumed run starts)
        rule = ("rule", expr.text, x is None)
        if rule not in self._apply:
            t_end = float(p.scene.data["time"]["t_end"])
            self._apply[rule] = max(b.project_adaptive(lambda nodes, s=s: p.evaluate(expr, nodes, dims, x=x, t=s),
                                                       dims)[1] for s in (0.0, 0.5 * t_end, t_end))
        nodes, weights = b.tensor_rule(dims, self._apply[rule])
        return b.project(p.evaluate(expr, nodes, dims, x=x, t=t), dims, nodes, weights)

    def generated_products(self) -> bool:
        """Whether this run's Galerkin products use kernels generated for its tensor (:mod:`.generated`).

        Only for serial-sized products (fewer particles than
        ``products.PARALLEL_MIN_PARTICLES``).  ``$SSPH_GENERATED_KERNELS``:
        ``0`` never, ``1`` whenever the basis is small enough (P ≤
        ``generated.MAX_SIZE``), ``auto`` (default; not with ``time.dt =
        "auto"``, whose step count is not known yet) when the run's product work —
        steps × particles × tensor non-zeros ≥ :data:`GENERATED_MIN_WORK` —
        repays a first compile of a few seconds (cached on disk after it):
        e.g. 1-D Burgers at the paper's discretisation from order 3 on.
        """
        if self.triple is None:
            return False
        mode = os.environ.get("SSPH_GENERATED_KERNELS", "auto").strip().lower() or "auto"
        if mode not in ("auto", "0", "1"):
            raise SSPHError(f"SSPH_GENERATED_KERNELS = {mode!r}: allowed: auto (the default), 0 (never), 1 (always "
                            f"for bases up to {generated.MAX_SIZE} functions); unset it or pick one")
        if mode == "0":
            return False
        if self.problem.particles.n >= PARALLEL_MIN_PARTICLES:
            return False                  # such calls take the generic kernel's parallel form
        if mode == "auto":
            tim = self.problem.scene.data["time"]
            if not isinstance(tim["dt"], (int, float)):       # "auto": the step count is not known yet
                return False
            if tim["t_end"] / tim["dt"] * self.problem.particles.n * self.triple.nnz < GENERATED_MIN_WORK:
                return False
        if self.triple.specialise():
            if "generated_products" not in self.problem.built:
                self.problem.built.append("generated_products")
            return True
        return False

    def compile(self) -> None:
        """Compile (or load from cache) every kernel this problem's right-hand side uses."""
        from .rhs import warm_up
        self.generated_products()
        warm_up(self.problem, self)


class SampleAlgebra(_BoundaryAndForcing):
    """Pointwise products on samples ``xi`` (S, p) of all germs."""

    def __init__(self, problem: Problem, xi: np.ndarray):
        self.problem = problem
        xi = np.asarray(xi, float)
        self.xi = xi if xi.ndim == 2 else xi.reshape(-1, len(problem.germs))
        self.columns = self.xi.shape[0]
        self._values = {name: self._prepare(c) for name, c in problem.coefficients.items()}
        self._fns = {}

    def _prepare(self, c: Coefficient):
        p = self.problem
        if c.kind == "constant":
            return c.value
        if c.kind == "spatial":
            return c.value[:, None]
        if c.kind == "random":
            vals = {p.germs[d].name: p.germs[d].to_value(self.xi[:, d]) for d in c.dims}
            return np.broadcast_to(np.asarray(c.expr(**vals), float), (self.columns,))[None, :]
        if c.kind == "field":
            kl = p.kl_expansion(c.name)
            return p.field_mean(c.name)[:, None] + kl.modes @ self.xi[:, list(c.dims)].T
        raise ValueError(c.kind)

    def coefficient_bound(self, name: str) -> float:
        """The largest |a| over particles and samples."""
        return float(np.abs(self._values[name]).max())

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · a X`` pointwise."""
        key = (name, float(scale))
        if key not in self._fns:
            if name in self.problem.operator.positive:
                a = np.broadcast_to(np.asarray(self._values[name], float), (self.problem.particles.n, self.columns))
                if not np.all(a > 0):
                    n, s = np.unravel_index(int(np.argmin(a)), a.shape)
                    raise SceneError(f"parameters.{name}: must stay positive, but it is {a.min():.3g} in sample "
                                     f"{int(s)} of this batch at particle {int(n)}; lower the field's variance "
                                     f"or use a positive (e.g. lognormal) model of {name}")
            a = scale * self._values[name]
            self._fns[key] = lambda X, a=a: a * X
        return self._fns[key]

    @staticmethod
    def product(X, Y):
        return X * Y

    @staticmethod
    def product_sum(pairs, scales, out=None) -> np.ndarray:
        """``Σ_q scales[q] · X_q Y_q`` pointwise."""
        (x0, y0), rest = pairs[0], pairs[1:]
        out = np.multiply(x0, y0, out=out)
        if scales[0] != 1.0:
            out *= scales[0]
        for (x, y), s in zip(rest, scales[1:]):
            out += s * (x * y)
        return out

    @classmethod
    def product_sums(cls, xs, ys, scales, outs) -> list:
        """One :meth:`product_sum` per output (the Galerkin algebra's fused form, pointwise)."""
        return [cls.product_sum(list(zip(xs, row)), s, out=o) for row, s, o in zip(ys, scales, outs)]

    def one(self) -> np.ndarray:
        return np.ones((self.problem.particles.n, self.columns))

    def initial(self, field: str) -> np.ndarray:
        dims = tuple(range(len(self.problem.germs)))
        return self.problem.evaluate(self.problem.initial_exprs[field], self.xi, dims)

    def _data(self, expr, t, x=None):
        """An expression of (x, t, inputs) at the samples (cached when it does not depend on t)."""
        key = ("evaluated", expr.text, x is None)
        if "t" not in expr.names and key in self._fns:
            return self._fns[key]
        out = self.problem.evaluate(expr, self.xi, tuple(range(len(self.problem.germs))), x=x, t=t)
        if "t" not in expr.names:
            self._fns[key] = out
        return out

    def compile(self) -> None:
        """Compile (or load from cache) every kernel this problem's right-hand side uses."""
        from .rhs import warm_up
        warm_up(self.problem, self)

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

import numpy as np
import scipy.sparse as sp

from .basis import PolynomialBasis
from .problem import Coefficient, Problem
from .products import TripleProduct


class GalerkinAlgebra:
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
            return lambda X, m=mat: X @ m
        if c.kind == "field":
            mean = scale * self.problem.field_mean(c.name)[:, None]
            modes = scale * self.problem.kl_expansion(c.name).modes
            key = ("linear", c.name)
            if key not in self._apply:
                self._apply[key] = [b.linear_coupling(d).T.tocsr() for d in c.dims]
                self.problem.built.append(f"coupling:{c.name}")
            mats = self._apply[key]

            def apply(X):
                out = mean * X
                for m, e in enumerate(mats):
                    out += modes[:, m:m + 1] * (e @ X.T).T
                return out
            return apply
        raise ValueError(c.kind)

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · (a X)`` for coefficient ``name``, the scale folded into its coupling."""
        key = (name, float(scale))
        if key not in self._apply:
            self._apply[key] = self._prepare(self.problem.coefficients[name], float(scale))
        return self._apply[key]

    def product(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return self.triple(X, Y)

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
        dims = p.dims_of(expr.names)
        nodes, weights = b.tensor_rule(dims)
        return b.project(p.evaluate(expr, nodes, dims), dims, nodes, weights)

    def compile(self) -> None:
        if self.triple is not None:
            self.triple.compile()


class SampleAlgebra:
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

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · a X`` pointwise."""
        key = (name, float(scale))
        if key not in self._fns:
            a = scale * self._values[name]
            self._fns[key] = lambda X, a=a: a * X
        return self._fns[key]

    @staticmethod
    def product(X, Y):
        return X * Y

    def one(self) -> np.ndarray:
        return np.ones((self.problem.particles.n, self.columns))

    def initial(self, field: str) -> np.ndarray:
        dims = tuple(range(len(self.problem.germs)))
        return self.problem.evaluate(self.problem.initial_exprs[field], self.xi, dims)

    def compile(self) -> None:
        pass

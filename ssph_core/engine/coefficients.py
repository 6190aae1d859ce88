"""How a bound parameter enters a term: one class per kind of coefficient.

A scene binds each :class:`~ssph_core.contract.terms.Param` of an operator to
a constant, a deterministic function of x, an expression of random inputs, or
a Karhunen–Loève random field.  Each kind knows how it acts

* on PC coefficients (:meth:`Coefficient.galerkin`): the Galerkin coupling
  ``E[a Φ_i Φ_l]`` of Eq. 19–23 (a P×P matrix for a random input, ``ā(x) +
  Σ_m √λ_m ψ_m(x) E[ξ_m Φ_i Φ_l]`` for a field), a scalar or a per-particle
  factor otherwise;
* on samples of the germs (:meth:`Coefficient.sampled`): its values,
  broadcastable to (particles, samples);

and gives the bounds the stability estimate and the positivity checks need:
:meth:`Coefficient.galerkin_lowest` (the smallest eigenvalue of ``± E[a Φ_i Φ_j]``
over the particles) for a parameter the operator declares ``positive`` and for
every diffusion term ``a · Δu`` (:mod:`.algebra`), and :func:`input_law` for
their messages.
Random data that is not finite (at a sample, at a quadrature node, in a
field's mean) is refused with a SceneError naming the scene key.
A new kind of coefficient is a new subclass here; the algebras do not change.
"""
from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, ClassVar

import numpy as np
import scipy.sparse as sp

from ..errors import SceneError
from ..scene.expressions import Expression
from ..stochastic.basis import make_distribution
from ..stochastic.products import FieldCoupling, RandomCoupling

if TYPE_CHECKING:      # annotations only: the algebras import this module
    from .algebra import GalerkinAlgebra, SampleAlgebra


class Coefficient(ABC):
    """A bound parameter of a term (see the module docstring).

    Attributes
    ----------
    name : str
        The parameter's name, or for a random field the field's name.
    random : bool
        Whether it depends on the germs (counts towards a term's degree in ξ).
    kind : str
        A short label of the kind (``constant``, ``spatial``, ``random``, ``field``), for inspection.
    """

    name: str
    random: ClassVar[bool] = False
    kind: ClassVar[str] = ""

    @abstractmethod
    def galerkin(self, algebra: "GalerkinAlgebra", scale: float) -> Callable[[np.ndarray], np.ndarray]:
        """The map ``X ↦ scale · Galerkin(a X)`` on PC coefficients ``X`` (N, P).

        Parameters
        ----------
        algebra : GalerkinAlgebra
            Gives the basis, the problem and its cached coupling matrices.
        scale : float
            A constant folded into the coupling (no extra pass over ``X``).

        Returns
        -------
        callable
            ``fn(X) -> array (N, P)``; coupling objects also take ``out=``.
        """

    @abstractmethod
    def galerkin_bound(self, algebra: "GalerkinAlgebra") -> float:
        """An upper bound of the largest ``|eigenvalue|`` of ``E[a Φ_i Φ_j]`` over the particles."""

    @abstractmethod
    def galerkin_lowest(self, algebra: "GalerkinAlgebra", sign: float = 1.0) -> tuple[float, str]:
        """The smallest eigenvalue of ``sign · E[a Φ_i Φ_j]`` over the particles (or a positive lower bound of it).

        Parameters
        ----------
        algebra : GalerkinAlgebra
        sign : float
            1 for ``E[a Φ_i Φ_j]`` itself, −1 for its negative (the largest eigenvalue, negated).

        Returns
        -------
        low : float
            The eigenvalue (or bound) found.
        where : str
            Where it occurs, for an error message (``""`` where that means nothing).
        """

    @abstractmethod
    def sampled(self, algebra: "SampleAlgebra"):
        """The coefficient's values at the samples: a float or an array broadcastable to (N, S)."""


@dataclass(frozen=True)
class ConstantCoefficient(Coefficient):
    """A deterministic constant ``a``: a scalar factor (folded into a term's scalar by the plan where all
    of the term's coefficients are constant)."""

    name: str
    value: float
    kind: ClassVar[str] = "constant"

    def galerkin(self, algebra, scale):
        """``scale · a · X`` (see :meth:`Coefficient.galerkin`)."""
        return lambda X, a=scale * self.value: a * X

    def galerkin_bound(self, algebra):
        """``|a|``."""
        return abs(float(self.value))

    def galerkin_lowest(self, algebra, sign=1.0):
        """``sign · a`` itself."""
        return float(sign * self.value), ""

    def sampled(self, algebra):
        """``a``, the same in every sample."""
        return self.value


@dataclass(frozen=True, eq=False)
class SpatialCoefficient(Coefficient):
    """A deterministic function of x, ``a(x_n)`` at the particles: one factor per particle row."""

    name: str
    value: np.ndarray
    kind: ClassVar[str] = "spatial"

    def galerkin(self, algebra, scale):
        """``scale · a(x_n) · X`` row by row (see :meth:`Coefficient.galerkin`)."""
        return lambda X, a=scale * self.value[:, None]: a * X

    def galerkin_bound(self, algebra):
        """``max_n |a(x_n)|``."""
        return float(np.abs(self.value).max())

    def galerkin_lowest(self, algebra, sign=1.0):
        """``min_n sign · a(x_n)`` and the particle where it occurs."""
        k = int(np.argmin(sign * self.value))
        x = algebra.problem.particles.x[k].round(4).tolist()
        return float(sign * self.value[k]), f" at particle {k} (x = {x})"

    def sampled(self, algebra):
        """``a(x_n)`` as a column (N, 1), the same in every sample."""
        return self.value[:, None]


@dataclass(frozen=True)
class RandomCoefficient(Coefficient):
    """An expression of random inputs ``a(ξ)`` over germs ``dims``: the matrix ``E[a Φ_i Φ_l]`` (Eq. 19–23).

    The matrix is tridiagonal for a Gaussian input in its own Hermite germ and
    dense for, e.g., a lognormal one; a mostly-zero matrix is applied as a
    sparse product, a dense one by :class:`~ssph_core.stochastic.products.RandomCoupling`.
    """

    name: str
    expr: Expression
    dims: tuple
    random: ClassVar[bool] = True
    kind: ClassVar[str] = "random"

    def matrix(self, algebra: "GalerkinAlgebra") -> np.ndarray:
        """``E[a Φ_i Φ_j]`` (the algebra's cached matrix), checked to be finite.

        Parameters
        ----------
        algebra : GalerkinAlgebra

        Returns
        -------
        ndarray, shape (P, P)

        Raises
        ------
        SceneError
            Naming ``parameters.<name>`` where the expression is not finite at some Gauss node of its inputs.
        """
        mat = algebra.coupling_matrix(self)
        if not np.isfinite(mat).all():
            raise SceneError(f"parameters.{self.name} = {self.expr.text!r} is not finite at some Gauss node of "
                             f"its inputs (E[{self.name} Φ_i Φ_j] is not finite); change it so that it is finite "
                             f"for every value of the inputs")
        return mat

    def galerkin(self, algebra, scale):
        """``scale · X E[a Φ_i Φ_l]``: a sparse product where the matrix is mostly zero, else a RandomCoupling."""
        mat = scale * self.matrix(algebra)
        big = np.abs(mat) > 1e-14 * max(np.abs(mat).max(), 1e-300)
        if np.count_nonzero(big) < 0.25 * mat.size:
            mat = sp.csr_matrix(np.where(big, mat, 0.0)).T.tocsr()
            return lambda X, m=mat: (m @ X.T).T
        return RandomCoupling(mat)

    def galerkin_bound(self, algebra):
        """The spectral radius of the symmetric part of ``E[a Φ_i Φ_j]``."""
        mat = self.matrix(algebra)
        return float(np.abs(np.linalg.eigvalsh(0.5 * (mat + mat.T))).max())

    def galerkin_lowest(self, algebra, sign=1.0):
        """The smallest eigenvalue of the symmetric part of ``sign · E[a Φ_i Φ_j]``."""
        mat = sign * self.matrix(algebra)
        return float(np.linalg.eigvalsh(0.5 * (mat + mat.T)).min()), ""

    def sampled(self, algebra):
        """``a(ξ_s)`` per sample, a row (1, S)."""
        p = algebra.problem
        vals = {p.germs[d].name: p.germs[d].to_value(algebra.xi[:, d]) for d in self.dims}
        out = np.broadcast_to(np.asarray(self.expr(**vals), float), (algebra.columns,))[None, :]
        bad = np.flatnonzero(~np.isfinite(out[0]))
        if bad.size:
            s = int(bad[0])
            at = ", ".join(f"{name} = {float(np.broadcast_to(v, (algebra.columns,))[s]):.4g}"
                           for name, v in vals.items())
            raise SceneError(f"parameters.{self.name} = {self.expr.text!r} is not finite ({out[0, s]}) at sample {s}"
                             f"{f' ({at})' if at else ''}; change it so that it is finite for every value of the "
                             f"inputs")
        return out


@dataclass(frozen=True)
class FieldCoefficient(Coefficient):
    """A KL random field ``ā(x) + Σ_m √λ_m ψ_m(x) ξ_m`` (Eq. 29–30) over germs ``dims``.

    On PC coefficients it acts per particle as ``ā_n I + Σ_m c_nm E[ξ_m Φ_i Φ_l]``
    (:class:`~ssph_core.stochastic.products.FieldCoupling`).
    """

    name: str
    dims: tuple = field(default=())
    random: ClassVar[bool] = True
    kind: ClassVar[str] = "field"

    def mean(self, problem) -> np.ndarray:
        """The field's mean ``ā(x_n)`` at the particles, checked to be finite.

        Parameters
        ----------
        problem : Problem

        Returns
        -------
        ndarray, shape (N,)

        Raises
        ------
        SceneError
            Naming ``stochastic.fields.<name>.mean`` and the particle where it is not finite.
        """
        mean = problem.operators.field_mean(self.name)
        bad = np.flatnonzero(~np.isfinite(mean))
        if bad.size:
            k = int(bad[0])
            text = problem.scene.data["stochastic"]["fields"][self.name]["mean"]
            raise SceneError(f"stochastic.fields.{self.name}.mean = {text!r} is not finite ({mean[k]}) at particle "
                             f"{k} (x = {problem.particles.x[k].round(4).tolist()}); change it so that it is "
                             f"finite everywhere")
        return mean

    def galerkin(self, algebra, scale):
        """``scale · (ā_n X + Σ_m c_nm X E[ξ_m Φ_i Φ_l])`` per particle (a FieldCoupling)."""
        ops = algebra.problem.operators
        return FieldCoupling(scale * self.mean(algebra.problem), scale * ops.kl_expansion(self.name).modes,
                             algebra.linear_couplings(self))

    def _per_mode(self, algebra):
        """The mean, the KL modes (N, M) and the dense ``E[ξ_m Φ_i Φ_j]`` (M, P, P)."""
        ops = algebra.problem.operators
        mats = np.stack([algebra.basis.kl_coupling(d).toarray() for d in self.dims])
        return self.mean(algebra.problem), ops.kl_expansion(self.name).modes, mats

    def galerkin_bound(self, algebra):
        """A bound of the largest |eigenvalue| over the particles, exact where it could be the largest.

        ``|ā_n| + Σ_m |c_nm| ρ_m`` bounds each particle's matrix; the largest bounds
        are replaced by exact eigenvalues until no remaining bound can exceed the
        largest exact one.
        """
        mean, modes, mats = self._per_mode(algebra)
        rho = np.abs(np.linalg.eigvalsh(mats)).max(axis=1)
        rough = np.abs(mean) + np.abs(modes) @ rho
        bound = 0.0
        order = np.argsort(-rough)
        for s0 in range(0, order.size, 256):          # exact eigenvalues, 256 particles at a time, largest bounds first
            part = order[s0:s0 + 256]
            if rough[part[0]] <= bound:
                break
            stack = mean[part, None, None] * np.eye(algebra.basis.size) + np.einsum("nm,mij->nij", modes[part], mats)
            bound = max(bound, float(np.abs(np.linalg.eigvalsh(stack)).max()))
        return bound

    def galerkin_lowest(self, algebra, sign=1.0):
        """The bound ``sign · ā_n − Σ_m |c_nm| ρ_m`` per particle (ρ_m the largest Gauss node), exact where ≤ 0."""
        mean, modes, mats = self._per_mode(algebra)
        mean, modes = sign * mean, sign * modes
        rho = np.array([np.abs(np.linalg.eigvalsh(m)).max() for m in mats])
        bound = mean - np.abs(modes) @ rho
        low, k = float(bound.min()), int(np.argmin(bound))
        doubt = np.flatnonzero(bound <= 0)
        if doubt.size:
            exact = np.empty(doubt.size)
            for s0 in range(0, doubt.size, 512):
                part = doubt[s0:s0 + 512]
                stack = mean[part, None, None] * np.eye(algebra.basis.size) + np.einsum("nm,mij->nij",
                                                                                        modes[part], mats)
                exact[s0:s0 + 512] = np.linalg.eigvalsh(stack)[:, 0]
            low, k = float(exact.min()), int(doubt[np.argmin(exact)])
        return low, f" at particle {k} (x = {algebra.problem.particles.x[k].round(4).tolist()})"

    def sampled(self, algebra):
        """``ā(x_n) + Σ_m c_nm ξ_{s,m}``: an (N, S) array."""
        modes = algebra.problem.operators.kl_expansion(self.name).modes
        return self.mean(algebra.problem)[:, None] + modes @ kl_values(algebra.problem, self.name, algebra.xi).T


def kl_values(problem, name: str, xi: np.ndarray, col: dict | None = None) -> np.ndarray:
    """The KL variables ξ_m of random field ``name`` at germ samples ``xi``: (Q, M).

    Each column is its germ's value (``Germ.to_value``): the germ itself for Hermite germs, the standard
    normal's inverse CDF of a bounded germ (``stochastic.basis = "uniform"``).  ``col`` maps germ indices to
    columns of ``xi`` (default: column d is germ d).
    """
    dims = problem.germ_dims[name]
    return np.stack([problem.germs[d].to_value(xi[:, d if col is None else col[d]]) for d in dims], axis=1)


def input_law(problem, name: str) -> dict:
    """The law of the random input ``name`` as the scene gives it, for messages.

    Parameters
    ----------
    problem : Problem
        Its scene holds ``stochastic.inputs.<name>``.
    name : str
        A random input of the scene.

    Returns
    -------
    dict
        ``text`` (e.g. ``"Uniform(-0.01, 0.01)"``), ``lower`` and ``upper`` (the range of
        its values; ``lower`` is None for a law unbounded below, such as a Normal, and
        ``upper`` None for one unbounded above) and ``known`` (False where chaospy
        cannot bound the law: then both are None).
    """
    table = dict(problem.scene.data["stochastic"]["inputs"][name])
    kind = table.pop("dist")
    dist = make_distribution(f"stochastic.inputs.{name}", dict(table, dist=kind))
    try:       # positional where the keys are the law's leading parameters, in order: Uniform(-0.01, 0.01)
        order = list(inspect.signature(type(dist)).parameters)
    except (TypeError, ValueError):
        order = []
    keys = sorted(table, key=lambda k: order.index(k) if k in order else len(order))
    if keys == order[:len(keys)]:
        text = f"{kind}({', '.join(f'{table[k]:g}' for k in keys)})"
    else:
        text = f"{kind}({', '.join(f'{k}={v:g}' for k, v in table.items())})"
    try:
        lo, hi = (float(np.ravel(b)[0]) for b in (dist.lower, dist.upper))
        # chaospy truncates an unbounded law far out in its tails: there its cdf is not 0 (or 1)
        below = float(np.ravel(dist.cdf(lo))[0]) == 0.0
        above = float(np.ravel(dist.cdf(hi))[0]) == 1.0
    except Exception:           # a law chaospy cannot bound: say nothing about its range
        return {"text": text, "lower": None, "upper": None, "known": False}
    return {"text": text, "lower": lo if below else None, "upper": hi if above else None, "known": True}

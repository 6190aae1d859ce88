"""How terms multiply: the algebra contract, on PC coefficients (Galerkin) or pointwise on samples.

The same right-hand side (:mod:`.rhs`) runs on a state of shape
(fields, particles, columns), through an :class:`Algebra`.  The columns are

* PC coefficients — :class:`GalerkinAlgebra`: a random coefficient acts as the
  matrix ``E[a Φ_i Φ_l]`` (Eq. 19–23, Alg. 4), a KL coefficient as
  ``ā(x) + Σ_m √λ_m ψ_m(x) E[ξ_m Φ_i Φ_l]``, a product of fields through the
  triple tensor ``E[Φ_i Φ_j Φ_l]``; or
* samples of the germs — :class:`SampleAlgebra`: every product is pointwise.
  Monte Carlo and stochastic collocation use it, so comparisons between the
  three methods run through one code path.

How each kind of coefficient acts is its own class (:mod:`.coefficients`).

Before time stepping, both algebras refuse a diffusion term whose diffusivity
can be negative (:class:`~.diffusion.DiffusionCheck`, their shared mixin).
"""
from __future__ import annotations

import copy

import os
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from ..errors import SceneError, SSPHError
from ..stochastic import generated
from ..stochastic.basis import KL_POINTS, PolynomialBasis
from ..stochastic.products import PARALLEL_MIN_PARTICLES, TripleProduct, overlaps
from .coefficients import Coefficient, RandomCoefficient
from .diffusion import DiffusionCheck
from .problem import Problem


#: Steps × particles × triple-tensor non-zeros from which a run generates its product kernels
#: (1-D Burgers, J = 512, 500 steps: 3.1e7 at order 3, 8.7e7 at order 4, 2.1e8 at order 5).
GENERATED_MIN_WORK = 2e7


@runtime_checkable
class Algebra(Protocol):
    """The algebra contract: how a right-hand side's terms act on a state's columns.

    A state is an array (fields, particles, columns); one field's block is
    (particles, columns).  Everything the right-hand side executor
    (:mod:`.rhs`) asks of the stochastic method goes through these members, so
    a new stochastic method is a new class with them.  The executor also
    allocates and adds numpy arrays and applies the particle operators
    (:mod:`ssph_core.particles.spmm`) directly: another array backend (a GPU)
    implements this protocol and operators with the same ``apply`` /
    ``apply_right`` / ``@`` methods, and the executor's numpy allocations
    become the backend's.  Implementations: :class:`GalerkinAlgebra` (columns
    are PC coefficients), :class:`SampleAlgebra` (columns are samples of the germs).

    Attributes
    ----------
    problem : Problem
        The scene's definition and its operator cache.
    columns : int
        Columns per particle: the basis size P, or the number of samples S.
    """

    problem: Problem
    columns: int

    def coefficient_fn(self, name: str, scale: float = 1.0) -> Callable[[np.ndarray], np.ndarray]:
        """The map ``X ↦ scale · (a X)`` for coefficient ``name`` (its checks, e.g. positivity, run first).

        Parameters
        ----------
        name : str
            A parameter of the operator bound in the scene.
        scale : float
            A constant folded into the map.

        Returns
        -------
        callable
            ``fn(X) -> ndarray`` on a block (N, C).

        Raises
        ------
        SceneError
            For a coefficient the operator declares positive that is not.
        """

    def check_diffusion(self) -> None:
        """Refuse a declared diffusion term ``a · Δu`` whose diffusivity can be negative (once per algebra).

        The diffusivity is the term's constant times its parameters.  Galerkin:
        ``sign · E[a Φ_i Φ_j]`` positive semidefinite at every particle for each
        random or field parameter (its sign that of the rest); samples: the same
        of the values.  ``a = 0`` is allowed.

        Raises
        ------
        SceneError
            Naming the parameter (``parameters.<name>``), or the operator for a term
            that is anti-diffusion by its declared sign, the cause (a law whose range
            or Gauss nodes reach below 0, a negative constant) and the remedy.
        """

    def lowest(self, name: str, sign: float = 1.0) -> tuple[float, str]:
        """The lowest value of ``sign · a`` as this algebra sees it, and where.

        Parameters
        ----------
        name : str
            A bound parameter of the operator.
        sign : float
            1 or −1.

        Returns
        -------
        low : float
            Galerkin: the smallest eigenvalue of ``sign · E[a Φ_i Φ_j]`` over the
            particles (or a positive lower bound of it); samples: the smallest value.
        where : str
            Where it occurs, for a message.
        """

    def coefficient_bound(self, name: str) -> float:
        """An upper bound of ``|a|`` as this algebra sees it (the stability estimate's diffusivity).

        Parameters
        ----------
        name : str
            A bound parameter of the operator.

        Returns
        -------
        float
            Galerkin: of the eigenvalues of ``E[a Φ_i Φ_j]``; samples: of the values.
        """

    def product(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The product of two blocks (Galerkin: through ``E[Φ_i Φ_j Φ_l]``; samples: pointwise).

        Parameters
        ----------
        x, y : ndarray, shape (N, C)

        Returns
        -------
        ndarray, shape (N, C)
        """

    def product_sum(self, pairs: Sequence, scales: Sequence[float], out: np.ndarray | None = None) -> np.ndarray:
        """``Σ_q scales[q] · product(*pairs[q])`` in one pass.

        Parameters
        ----------
        pairs : sequence of (ndarray, ndarray)
            Blocks (N, C).
        scales : sequence of float
            One per pair.
        out : ndarray, optional
            Written in place when given.

        Returns
        -------
        ndarray, shape (N, C)
        """

    def product_sums(self, xs: Sequence, ys: Sequence, scales: Sequence, outs: Sequence) -> list:
        """``outs[f] = Σ_q scales[f][q] · product(xs[q], ys[f][q])`` for several outputs sharing ``xs``.

        Parameters
        ----------
        xs : sequence of ndarray
            The shared left operands (N, C).
        ys : sequence of sequence of ndarray
            Per output, the right operands.
        scales : sequence of sequence of float
            Per output, one scale per product.
        outs : sequence of ndarray
            The outputs, written in place.

        Returns
        -------
        list of ndarray
            ``outs``.
        """

    def derivative_product_sums(self, xs: Sequence, derivatives: Sequence, operators, slots: Sequence,
                                scales: Sequence, outs: Sequence, keep: bool = False) -> list | None:
        """:meth:`product_sums` whose right operands are SPH derivatives ``D_d = A_d @ f_d`` of fields.

        ``outs[f] = Σ_q scales[f][q] · product(xs[q], D[slots[f][q]])``.  An algebra may compute
        the derivatives block by block inside the product instead of storing them
        (:class:`GalerkinAlgebra`); :class:`_DerivativeProducts` is the plain form.

        Parameters
        ----------
        xs : sequence of ndarray
            The shared left operands (N, C).
        derivatives : sequence of (ndarray, int)
            Each derivative's field block (N, C) and the index of its matrix in ``operators``.
        operators : FusedOperator
            The matrices (:class:`~ssph_core.particles.spmm.FusedOperator`; fused: on one pattern).
        slots : sequence of sequence of int
            Per output, for each left operand, the derivative it multiplies.
        scales : sequence of sequence of float
            Per output, one scale per product.
        outs : sequence of ndarray
            The outputs, written in place.
        keep : bool
            Return the derivatives (each (N, C)).

        Returns
        -------
        list of ndarray or None
            The derivatives where ``keep``, else None.
        """

    def one(self) -> np.ndarray:
        """The block of the constant 1.

        Returns
        -------
        ndarray, shape (N, C)
        """

    def initial(self, field: str) -> np.ndarray:
        """The initial condition of ``field`` in this algebra's columns (Eq. 25).

        Parameters
        ----------
        field : str
            One of the operator's fields (its ``initial.<field>`` expression is used).

        Returns
        -------
        ndarray, shape (N, C)
            Projected coefficients (Galerkin) or values at the samples.
        """

    def boundary(self, field: str, t: float) -> np.ndarray | None:
        """The ghosts' wall-data terms of ``field`` at time ``t`` (Eq. 26).

        Parameters
        ----------
        field : str
        t : float

        Returns
        -------
        ndarray of shape (ghosts, C), or None
            None for zero wall data.
        """

    def forcing(self, field: str, t: float) -> np.ndarray:
        """The forcing ``f(x, t; ξ)`` of ``field`` (a str) at the particles at time ``t`` (Eq. 23's right-hand side).

        Returns an array (N, C): projected on the basis (Galerkin) or evaluated at the samples.
        """

    def prepare_kernels(self) -> None:
        """Choose and compile the kernels this algebra will call (before a run's timer starts)."""

    def moved(self, problem: Problem, column: int | None = None) -> "Algebra":
        """The same algebra on moved particles (``problem`` from :meth:`Problem.moved`), for moving runs.

        ``column``: where each column moves on its own (:meth:`transport` keeps the columns), the one column
        to keep; the Galerkin algebra's columns move together and take no ``column``.
        """

    def transport(self, arr: np.ndarray) -> np.ndarray:
        """The velocity the particles move with, from a velocity's array (N, C) in this algebra.

        (N, 1) for one shared motion (the Galerkin mean), (N, C) for one per column (samples).
        """


class _BoundaryAndForcing:
    """Wall data and forcing of a scene, in an algebra's columns (its ``_data`` projects or samples)."""

    problem: Problem

    def boundary(self, field: str, t: float):
        """The ghosts' data terms ``Σ_s coef_s ĝ(P_s m)`` (:mod:`ssph_core.particles.walls`, Eq. 26).

        None where the field's wall data is zero (see :meth:`Algebra.boundary`).
        """
        expr = self.problem.boundary_exprs.get(field)
        if expr is None:
            return None
        g = self.problem.operators.ghosts()
        values = self._data(expr, t, g.points.reshape(-1, g.points.shape[-1]))        # (S·G, C)
        return np.einsum("gs,sgc->gc", g.coef, values.reshape(g.points.shape[0], g.n, -1))

    def forcing(self, field: str, t: float) -> np.ndarray:
        """The forcing f(x, t; ξ) at the particles."""
        return self._data(self.problem.forcing_exprs[field], t)


class _DerivativeProducts:
    """:meth:`Algebra.derivative_product_sums` in its plain form: the derivatives first, then the products."""

    def derivative_product_sums(self, xs, derivatives, operators, slots, scales, outs, keep=False):
        """See :meth:`Algebra.derivative_product_sums`."""
        values = [operators.ops[m].apply(f) for f, m in derivatives]
        self.product_sums(xs, [[values[d] for d in row] for row in slots], scales, outs)
        return values if keep else None


class GalerkinAlgebra(_BoundaryAndForcing, _DerivativeProducts, DiffusionCheck):
    """Galerkin products on PC coefficients of ``basis`` (implements :class:`Algebra`).

    Parameters
    ----------
    problem : Problem
        The scene's definition and its operator cache.
    basis : PolynomialBasis
        The PC basis whose coefficients are the state's columns.
    """

    def __init__(self, problem: Problem, basis: PolynomialBasis):
        self.problem, self.basis = problem, basis
        self.columns = basis.size
        self._apply = {}
        self.triple = None
        self.node_algebra = None
        if problem.scene.data["stochastic"]["products"] == "quadrature":
            self._quadrature_products()
        elif problem.needs_product():
            i, j, k, v = basis.triple_tensor()
            self.triple = TripleProduct(i, j, k, v, basis.size)
            problem.operators.record("triple_tensor")

    def _quadrature_products(self) -> None:
        """``stochastic.products = "quadrature"``: the right-hand side at tensor Gauss nodes, projected.

        ``rhs_G(U) = Σ_q w_q rhs(u(ξ_q)) Φ(ξ_q)`` with ``u(ξ_q) = Σ_α û_α Φ_α(ξ_q)``:
        the pointwise right-hand side (a :class:`SampleAlgebra` at the nodes) projected onto the basis.
        Each germ gets ``⌊(m + 1) q_d / 2⌋ + 1`` points, q_d the basis' degree in it and m a term's largest
        degree in the fields and random coefficients (:meth:`~.problem.Problem.product_degree`), so every
        polynomial nonlinearity with coefficients linear in the germs (normal inputs, KL fields) is
        projected exactly, with no intermediate product truncated to the basis (the
        pairwise Galerkin products truncate ``u·u`` before multiplying it by ``Δu``).  Every node is a
        sample of the pointwise scheme, and ``Σ_q w_q u_q · rhs_q`` is the basis' energy rate: a term that
        dissipates for every sample (a viscosity ν(u) ≥ 0) dissipates in the projected system too.
        """
        from ..stochastic.basis import tensor_grid
        points = self.problem.quadrature_points(self.basis.degree)
        nodes, weights = tensor_grid([g.gauss(n) for g, n in zip(self.basis.germs, points)]) \
            if self.basis.dim else (np.zeros((1, 0)), np.ones(1))
        self.quadrature_points = points
        self.node_algebra = SampleAlgebra(self.problem, nodes)
        self.node_values = np.ascontiguousarray(self.basis.evaluate(nodes).T)        # (P, Q): U @ it → nodes
        self.node_projection = np.ascontiguousarray(weights[:, None] * self.basis.evaluate(nodes))   # (Q, P)
        self.problem.operators.record("quadrature_products")

    #: ``_apply`` keys kept by :meth:`moved`: values that do not depend on the particles, and the positivity
    #: checks (``"positive"``) of random inputs and fields: a moved random field's modes are interpolated
    #: linearly from the checked particles (:meth:`Problem.field_modes_at`), and a convex combination of
    #: positive definite Galerkin matrices is positive definite (a spatial coefficient is checked again).
    PARTICLE_FREE = ("matrix", "linear", "rule", "positive")

    def moved(self, problem: Problem) -> "GalerkinAlgebra":
        """This algebra for the same basis on moved particles (``problem`` from :meth:`Problem.moved`).

        The triple tensor and the random inputs' couplings ``E[a Φ_i Φ_j]``,
        ``E[ξ_m Φ_i Φ_j]`` are kept; whatever depends on the positions (a field's or a
        spatial coefficient's coupling, projected data, positivity checks) is rebuilt on request.
        """
        new = copy.copy(self)
        new.problem = problem
        new._apply = self._particle_free()
        if self.node_algebra is not None:
            new.node_algebra = self.node_algebra.moved(problem)
        return new

    def _particle_free(self) -> dict:
        """The cached entries that do not depend on the particles (:attr:`PARTICLE_FREE`)."""
        kinds = {n: c.kind for n, c in self.problem.coefficients.items()}
        return {k: v for k, v in self._apply.items()
                if isinstance(k, tuple) and k and k[0] in self.PARTICLE_FREE
                and not (k[0] == "positive" and kinds.get(k[1]) == "spatial")}    # re-checked where it moved

    def release(self) -> None:
        """Forget what was built at this algebra's particles (a moved algebra whose stage is over)."""
        self._apply = self._particle_free()

    @staticmethod
    def transport(arr: np.ndarray) -> np.ndarray:
        """The velocity particles move with, from a velocity's PC coefficients (N, P): its mean, (N, 1)."""
        return arr[:, :1]

    def _memo(self, key, tag, build):
        """``build()`` once per ``key``; ``tag`` recorded as built when it runs."""
        if key not in self._apply:
            self._apply[key] = build()
            if tag is not None:
                self.problem.operators.record(tag)
        return self._apply[key]

    def coupling_matrix(self, c: Coefficient) -> np.ndarray:
        """``E[a Φ_i Φ_j]`` of a random coefficient, by Gauss quadrature (cached, recorded as built).

        ``c`` is a :class:`~.coefficients.RandomCoefficient`; its expression of the inputs is
        integrated against the basis.  Returns a (P, P) array, symmetric up to round-off.
        """
        return self._memo(("matrix", c.name), f"coupling:{c.name}",
                          lambda: self.basis.coupling_matrix(lambda values, e=c.expr: e(**values), c.dims))

    def linear_couplings(self, c: Coefficient) -> list:
        """``E[ξ_m Φ_i Φ_j]`` for each germ of a random field (cached, recorded as built).

        Parameters
        ----------
        c : FieldCoefficient
            A KL random field bound as a coefficient.

        Returns
        -------
        list of scipy.sparse matrices
            Symmetric, (P, P), one per KL germ.
        """
        return self._memo(("linear", c.name), f"coupling:{c.name}",
                          lambda: [self.basis.kl_coupling(d) for d in c.dims])

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · Galerkin(a X)`` for coefficient ``name``, the scale folded into its coupling.

        Raises
        ------
        SceneError
            For a coefficient the operator declares positive whose Galerkin
            matrix is not positive definite (:meth:`check_positive`).
        """
        key = (name, float(scale))
        if key not in self._apply:
            if name in self.problem.operator.positive:
                self.check_positive(name)
            self._apply[key] = self.problem.coefficients[name].galerkin(self, float(scale))
        return self._apply[key]

    def lowest(self, name: str, sign: float = 1.0) -> tuple[float, str]:
        """The smallest eigenvalue of ``sign · E[a Φ_i Φ_j]`` over the particles, and where (cached).

        See :meth:`Algebra.lowest`; the per-kind computation is
        :meth:`~.coefficients.Coefficient.galerkin_lowest` (for a KL field a
        positive lower bound where that suffices).
        """
        return self._memo(("lowest", name, float(sign)), None,
                          lambda: self.problem.coefficients[name].galerkin_lowest(self, float(sign)))

    def _witness(self, name: str, value: float, where: str) -> str:
        """Where ``E[a Φ_i Φ_j]`` has the eigenvalue ``value``, in words (for :meth:`check_diffusion`)."""
        p, order = self.problem, int(self.basis.indices.sum(axis=1).max()) if self.basis.size else 0
        c = p.coefficients[name]
        if isinstance(c, RandomCoefficient) and p.param_exprs[name].text.strip() in p.input_names:
            return (f"at stochastic.order = {order} its Gauss nodes reach {name} = {value:.3g}, an eigenvalue of "
                    f"E[{name} Φ_i Φ_j]: the Galerkin system would have growing modes")
        if c.kind in ("constant", "spatial"):
            return f"it is {value:.3g}{where}"
        return (f"E[{name} Φ_i Φ_j] has the eigenvalue {value:.3g}{where} with P = {self.basis.size} basis "
                f"functions (stochastic.order = {order}): the Galerkin system would have growing modes")

    def coefficient_bound(self, name: str) -> float:
        """The largest |eigenvalue| of ``E[a Φ_i Φ_j]`` over the particles, or a bound of it (cached).

        See :meth:`Algebra.coefficient_bound`; the per-kind bound is :meth:`~.coefficients.Coefficient.galerkin_bound`.
        """
        return self._memo(("bound", name), None, lambda: self.problem.coefficients[name].galerkin_bound(self))

    def check_positive(self, name: str) -> float:
        """Refuse a coefficient whose Galerkin matrix ``E[a Φ_i Φ_j]`` is not positive definite.

        For a KL field the matrix at particle n is ``ā_n I + Σ_m c_nm E[ξ_m ΦΦ]``;
        its smallest eigenvalue is bounded below by ``ā_n − Σ_m |c_nm| ρ_m``
        (ρ_m the spectral radius of ``E[ξ_m ΦΦ]``, the largest Gauss node), and
        computed exactly where that bound is not positive.

        Returns
        -------
        float
            The smallest eigenvalue found (or the bound, when it suffices).

        Raises
        ------
        SceneError
            Naming ``parameters.<name>``, the eigenvalue and where it occurs.
        """
        key = ("positive", name)
        if key in self._apply:
            return self._apply[key]
        low, where = self.lowest(name)
        if not low > 0:
            raise SceneError(
                f"parameters.{name}: must stay positive, but its Galerkin matrix E[{name} Φ_i Φ_j] has the "
                f"eigenvalue {low:.3g}{where} with P = {self.basis.size} basis functions — the coupled system "
                f"would have growing modes.  Lower the field's variance, use a lower order, or a positive "
                f"(e.g. lognormal) model of {name}")
        self._apply[key] = low
        self.problem.operators.record(f"positivity:{name}")
        return low

    def product(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Galerkin product through the triple tensor (see :meth:`Algebra.product`)."""
        return self.triple(X, Y)

    def product_sum(self, pairs, scales, out=None) -> np.ndarray:
        """``Σ_q scales[q] · Galerkin(X_q Y_q)`` in one triple-product kernel pass (:meth:`Algebra.product_sum`)."""
        return self.triple.sum(pairs, scales, out=out)

    def product_sums(self, xs, ys, scales, outs) -> list:
        """Several outputs sharing their left operands in one kernel pass (see :meth:`Algebra.product_sums`)."""
        return self.triple.sums(xs, ys, scales, outs)

    def derivative_product_sums(self, xs, derivatives, operators, slots, scales, outs, keep=False):
        """The derivatives computed inside the product's pass over blocks of particles where the sizes call
        for the threaded kernel and the matrices share one pattern (see :meth:`Algebra.derivative_product_sums`;
        :meth:`~ssph_core.stochastic.products.TripleProduct.derivative_sums`); else the plain form."""
        n_products = sum(len(row) for row in slots)
        inputs = list(xs) + [f for f, _ in derivatives]
        if operators.fused and self.triple.fuses(outs[0].shape[0], n_products) and not overlaps(outs, inputs):
            # (an output written over a field would feed later blocks' derivatives: the plain form then)
            indptr, indices = operators.pattern
            return self.triple.derivative_sums(xs, derivatives, indptr, indices, operators.datas, slots, scales,
                                               outs, keep)
        return super().derivative_product_sums(xs, derivatives, operators, slots, scales, outs, keep)

    def one(self) -> np.ndarray:
        """The constant 1: coefficient 1 on Φ_0 (see :meth:`Algebra.one`)."""
        out = np.zeros((self.problem.particles.n, self.columns))
        out[:, 0] = 1.0
        return out

    def initial(self, field: str) -> np.ndarray:
        """Project the initial condition onto the basis (Eq. 25); a KL field's coefficients exactly.

        See :meth:`Algebra.initial`.  Fields with the same initial expression share one projection.
        """
        p, b = self.problem, self.basis
        expr = p.initial_exprs[field]
        name = expr.text.strip()
        if name in p.field_names:   # a KL field is a sum of one-germ terms: exact (or 1-D) coefficients
            out = np.zeros((p.particles.n, b.size))
            out[:, 0] = p.operators.field_mean(name)
            modes = p.operators.kl_expansion(name).modes
            for m, d in enumerate(p.germ_dims[name]):
                germ, degree = p.germs[d], int(b.degree[d])
                if germ.affine:            # ξ_m is the germ itself: coefficient 1 on its degree-1 polynomial
                    coef = {1: 1.0}
                else:                      # ξ_m = to_value(g): its 1-D projection E[ξ_m φ_k(g)], k ≤ degree
                    nodes, weights = germ.gauss(degree + KL_POINTS)
                    proj = (weights * germ.to_value(nodes)) @ germ.evaluate(nodes, degree)
                    coef = dict(enumerate(proj))
                for k, c in coef.items():
                    unit = np.zeros(b.dim, int)
                    unit[d] = k
                    hit = np.flatnonzero((b.indices == unit).all(axis=1))
                    if hit.size:
                        out[:, hit[0]] += modes[:, m] * c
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
            self.problem.operators.record("generated_products")
            return True
        return False

    def prepare_kernels(self) -> None:
        """Choose the generated product kernels where they repay their compile (:meth:`generated_products`)."""
        self.generated_products()


class SampleAlgebra(_BoundaryAndForcing, _DerivativeProducts, DiffusionCheck):
    """Pointwise products on samples ``xi`` (S, p) of all germs (implements :class:`Algebra`).

    Parameters
    ----------
    problem : Problem
        The scene's definition and its operator cache.
    xi : ndarray, shape (S, p)
        Samples (or quadrature nodes) of the p germs, in the germs' standardised variables.
    """

    def __init__(self, problem: Problem, xi: np.ndarray):
        self.problem = problem
        xi = np.asarray(xi, float)
        self.xi = xi if xi.ndim == 2 else xi.reshape(-1, len(problem.germs))
        self.columns = self.xi.shape[0]
        self._values = {name: c.sampled(self) for name, c in problem.coefficients.items()}
        self._fns = {}

    def moved(self, problem: Problem, column: int | None = None) -> "SampleAlgebra":
        """The same samples on moved particles (``problem`` from :meth:`Problem.moved`); only ``column``'s if given."""
        return SampleAlgebra(problem, self.xi if column is None else self.xi[column:column + 1])

    @staticmethod
    def transport(arr: np.ndarray) -> np.ndarray:
        """The velocity particles move with, from a velocity's samples (N, S): each sample's own."""
        return arr

    def coefficient_bound(self, name: str) -> float:
        """The largest |a| over particles and samples (see :meth:`Algebra.coefficient_bound`)."""
        return float(np.abs(self._values[name]).max())

    def lowest(self, name: str, sign: float = 1.0) -> tuple[float, str]:
        """The smallest value of ``sign · a`` over particles and samples, and where (see :meth:`Algebra.lowest`)."""
        a = sign * np.asarray(self._values[name], float)
        if a.ndim == 0:
            return float(a), ""
        n, s = (int(i) for i in np.unravel_index(int(np.argmin(a)), a.shape))
        where = f" in sample {s if a.shape[1] > 1 else 0} of this batch"
        if a.shape[0] > 1:
            where += f" at particle {n} (x = {self.problem.particles.x[n].round(4).tolist()})"
        return float(a[n, s]), where

    def _witness(self, name: str, value: float, where: str) -> str:
        """Where the samples of ``a`` take ``value``, in words (for :meth:`check_diffusion`)."""
        return f"it is {value:.3g}{where}"

    def coefficient_fn(self, name: str, scale: float = 1.0):
        """``X ↦ scale · a X`` pointwise (see :meth:`Algebra.coefficient_fn`).

        Raises
        ------
        SceneError
            For a positive parameter that is not positive in some sample of the batch.
        """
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
        """Pointwise product (see :meth:`Algebra.product`)."""
        return X * Y

    @staticmethod
    def product_sum(pairs, scales, out=None) -> np.ndarray:
        """``Σ_q scales[q] · X_q Y_q`` pointwise (see :meth:`Algebra.product_sum`)."""
        (x0, y0), rest = pairs[0], pairs[1:]
        out = np.multiply(x0, y0, out=out)
        if scales[0] != 1.0:
            out *= scales[0]
        for (x, y), s in zip(rest, scales[1:]):
            out += s * (x * y)
        return out

    @classmethod
    def product_sums(cls, xs, ys, scales, outs) -> list:
        """One :meth:`product_sum` per output (see :meth:`Algebra.product_sums`)."""
        return [cls.product_sum(list(zip(xs, row)), s, out=o) for row, s, o in zip(ys, scales, outs)]

    def one(self) -> np.ndarray:
        """Ones (see :meth:`Algebra.one`)."""
        return np.ones((self.problem.particles.n, self.columns))

    def initial(self, field: str) -> np.ndarray:
        """The initial condition evaluated at the samples (see :meth:`Algebra.initial`)."""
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

    def prepare_kernels(self) -> None:
        """Nothing to choose: pointwise products use numpy (see :meth:`Algebra.prepare_kernels`)."""

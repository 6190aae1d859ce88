"""Execute a right-hand side plan: ``rhs(t, U)`` for a state U of shape (fields, particles, columns).

:func:`build_rhs` plans a problem's terms (:mod:`.plan`) and returns the
function that evaluates them through an :class:`~.algebra.Algebra`.  Factors
are fields, or SPH derivatives of fields applied as one sparse product to all
columns; a derivative that several terms use is applied once per evaluation.  With
Dirichlet walls a derivative sees the ghost particles' values ``±u_mirror +
d(t)`` (the odd extension and its wall-data terms,
:mod:`ssph_core.particles.walls`, Eq. 26); a scene's forcing ``f(x, t; ξ)`` is
added projected (Eq. 23's right-hand side).

The executor's own run-time steps, beside the plan's (:mod:`.plan`): the
first term of a field is written straight into the output (``D u`` and
``a(x, ξ) · D u``; walls with zero data use the interior operator), the right
operands of a product group are summed scaled once by the first one's scalar,
and products of plain fields (``u·u``, ``u·u·u``) are computed once per call
and reused as prefixes.
"""
from __future__ import annotations

import itertools
from typing import Callable, Mapping, Sequence

import numpy as np

from ..contract.terms import Derivative, Term
from ..memory import aligned_empty
from ..particles import spmm
from ..particles.spmm import SparseOperator, narrow_right_kernel
from ..particles.walls import WallOperator
from ..stochastic.products import RandomCoupling
from .plan import PARTS, RhsPlan, SingleTerm, TwoStepLaplacian, plan_rhs
from .problem import Problem

__all__ = ["PARTS", "build_rhs", "execute", "splits", "warm_up"]


def build_rhs(problem: Problem, algebra, part: str = "all",
              terms: Mapping[str, Sequence[Term]] | None = None) -> Callable[[float, np.ndarray], np.ndarray]:
    """The right-hand side ``rhs(t, U)`` of a problem's terms (or of ``terms``) in ``algebra``.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
        :class:`~.algebra.GalerkinAlgebra` (PC coefficients) or
        :class:`~.algebra.SampleAlgebra` (samples).
    part : {"all", "diffusion", "rest"}
        Which terms (see :func:`~.plan.plan_rhs`): the halves of a split step.
    terms : mapping, optional
        ``{field: [Term, ...]}``: a subset of the declared terms (e.g. one term, to
        measure it); the problem's coefficients and couplings are those of all its terms.

    Returns
    -------
    callable
        ``rhs(t, U, out=None, derivatives=None) -> ndarray`` of U's shape; a new array
        (integrators update it in place), or ``out`` (C-contiguous float64, U's shape) written
        and returned.  ``derivatives``, a dict, receives ``(k, a) → ∂_a U[k]`` (wall data
        included) for every plain field's unscaled first derivative the terms computed, to be
        read, not changed (moving particles' ALE term reuses them).

    Raises
    ------
    ValueError
        For an unknown ``part``.
    SceneError
        From a coefficient's checks (e.g. a viscosity that is not positive).
    """
    nodes = getattr(algebra, "node_algebra", None)
    if nodes is not None:            # stochastic.products = "quadrature": pointwise at the nodes, projected
        inner = execute(plan_rhs(problem, nodes, part, terms), problem, nodes)
        to_nodes, projection = algebra.node_values, algebra.node_projection

        def projected(t, U, out=None, derivatives=None):
            return np.matmul(inner(t, U @ to_nodes), projection, out=out)
        return projected
    return execute(plan_rhs(problem, algebra, part, terms), problem, algebra)


def execute(plan: RhsPlan, problem: Problem, algebra) -> Callable[[float, np.ndarray], np.ndarray]:
    """The function that evaluates ``plan`` (the one-kernel path where the plan has one)."""
    if plan.single is not None:
        return _single_term_rhs([_applier(s) for s in plan.single])
    return _general_rhs(plan, problem, algebra)


def _applier(single: SingleTerm):
    """``apply(U, into, checked)`` for one field's ``D u`` or ``a · D u`` (~3 µs at 512 particles, P = 3)."""
    op, i, fn = single.operator, single.field, single.coupling
    if fn is None:
        return lambda U, into, checked: op.apply(U[i], out=into)
    if isinstance(fn, RandomCoupling):
        m = fn.matrix
        kernel = narrow_right_kernel(op, m.shape[0])
        if kernel is not None:     # a C-contiguous float64 state needs none of apply_right's checks
            return lambda U, into, checked: (kernel(U[i], m, into) if checked and U.shape[2] == m.shape[0]
                                             else op.apply_right(U[i], m, out=into))
        return lambda U, into, checked: op.apply_right(U[i], m, out=into)
    return lambda U, into, checked: fn(op.apply(U[i]), out=into)       # a FieldCoupling


def _single_term_rhs(appliers):
    def rhs_lean(t, U, out=None, derivatives=None):
        if out is None:
            out = aligned_empty(U.shape)      # C-contiguous float64, whatever U's layout
        checked = U.dtype == np.float64 and U.flags.c_contiguous
        for k, apply in enumerate(appliers):
            apply(U, out[k], checked)
        return out
    return rhs_lean


def _general_rhs(plan: RhsPlan, problem: Problem, algebra):
    ghosts = problem.operators.ghosts()
    one = algebra.one() if plan.needs_one else None
    shared = plan.shared
    joint = plan.joint
    fused = plan.fused
    fusions = {}      # FusedOperator per tuple of matrices (ids), for this right-hand side's lifetime

    def rhs(t, U, out=None, derivatives=None):
        products = {}     # plain-field products by field-index tuple (prefixes reused)
        derived = {}      # derivative factors used by several terms
        wall_values, ghost_values = {}, {}

        def field_product(idx):
            if len(idx) == 1:
                return U[idx[0]]
            if idx not in products:
                products[idx] = algebra.product(field_product(idx[:-1]), U[idx[-1]])
            return products[idx]

        def wall_data(k):
            """The ghosts' data terms for field k (None: zero data)."""
            if k not in wall_values:
                wall_values[k] = algebra.boundary(problem.fields[k], t)
            return wall_values[k]

        def ghost_product(idx):
            if idx not in ghost_values:
                if len(idx) == 1:
                    k = idx[0]
                    g = ghosts.sign[:, None] * U[k][ghosts.mirror]
                    if wall_data(k) is not None:
                        g += wall_data(k)
                    ghost_values[idx] = g
                else:
                    ghost_values[idx] = algebra.product(ghost_product(idx[:-1]), ghost_product(idx[-1:]))
            return ghost_values[idx]

        def array(key, idx, mat):
            """An operand's array: a field, a product of fields, or a derivative (walls included)."""
            if key is not None and key in derived:
                return derived[key]
            if isinstance(mat, TwoStepLaplacian):
                arr = None
                for d, inner, outer in mat.parts:
                    term = outer @ array(d, idx, inner)
                    arr = term if arr is None else arr.__iadd__(term)
            elif mat is None:
                arr = field_product(idx)
            elif not isinstance(mat, WallOperator):
                arr = mat @ field_product(idx)
            elif len(idx) == 1:
                arr = mat.apply(U[idx[0]], wall_data(idx[0]))
            else:
                arr = mat.apply_product(field_product(idx), ghost_product(idx))
            if key in shared:
                derived[key] = arr
            if derivatives is not None and len(idx) == 1 and isinstance(key, Derivative) and \
                    mat is problem.operators.fast_operator(key):
                derivatives[idx[0], key.axis] = arr
            return arr

        def operand(o):
            return array(o.key, o.fields, o.operator)

        def term_value(term, into=None):
            """A general term's array; ``into``: an output ``D u`` or ``a(x, ξ) · D u`` writes into."""
            fns = term.coefficients
            if into is not None and term.writes_into_output:
                o = term.factors[0]
                mat, idx = o.operator, o.fields
                plain = mat.interior if isinstance(mat, WallOperator) and wall_data(idx[0]) is None else mat
                direct = len(idx) == 1 and isinstance(plain, SparseOperator) and o.key not in shared
                if fns and direct and isinstance(fns[0], RandomCoupling):
                    return plain.apply_right(U[idx[0]], fns[0].matrix, out=into)
                if fns:
                    return fns[0](operand(o), out=into)
                if direct:
                    return plain.apply(U[idx[0]], out=into)
            value = field_product(term.lead) if term.lead else None
            for o in term.factors:
                arr = operand(o)
                value = arr if value is None else algebra.product(value, arr)
            if value is None:
                value = one
            for fn in fns:
                value = fn(value)
            return term.scalar * value if term.scalar != 1.0 else value

        def right_sum(rights):
            """``Σ c_q y_q`` of the right operands sharing one left operand, and the scale to apply."""
            (c0, r0), rest = rights[0], rights[1:]
            if not rest:
                return operand(r0), c0
            scale = c0 if c0 != 0.0 else 1.0        # c0 · (y0 + Σ (c/c0) y): one scaling fewer
            y = None
            for c, r in rest:
                term = operand(r) * (c / scale)
                y = term if y is None else y.__iadd__(term)
            y += operand(r0) if c0 != 0.0 else c0 * operand(r0)
            return y, scale

        def fused_products(calls, outs):
            """One product call whose right operands are plain derivatives (plan step 8), through
            ``algebra.derivative_product_sums``; False (nothing done) where a wall carries data."""
            matrices, derivs, operands, slots, scales = [], [], [], [], []
            matrix_of, derivative_of, blocks = {}, {}, {}
            for groups in calls:
                slots.append([])
                scales.append([])
                for g in groups:
                    c, o = g.rights[0]
                    mat, k = o.operator, o.fields[0]
                    if isinstance(mat, WallOperator):
                        if wall_data(k) is not None:
                            return False
                        mat = mat.interior
                    m = matrix_of.setdefault(id(mat), len(matrices))
                    if m == len(matrices):
                        matrices.append(mat)
                    d = derivative_of.setdefault((k, m), len(derivs))
                    if d == len(derivs):
                        derivs.append((blocks.setdefault(k, U[k]), m))      # one array object per field
                        operands.append(o)
                    slots[-1].append(d)
                    scales[-1].append(c)
            key = tuple(id(m) for m in matrices)
            if key not in fusions:
                fusions[key] = spmm.fused(matrices)
            values = algebra.derivative_product_sums([operand(g.left) for g in calls[0]], derivs, fusions[key],
                                                     slots, scales, outs, keep=derivatives is not None)
            for o, arr in zip(operands, values or ()):
                if isinstance(o.key, Derivative) and o.operator is problem.operators.fast_operator(o.key):
                    derivatives[o.fields[0], o.key.axis] = arr
            return True

        if out is None:
            out = (aligned_empty(U.shape) if type(U) is np.ndarray and U.dtype == np.float64 and U.flags.c_contiguous
                   else np.empty_like(U))
        if joint and not ("joint" in fused and fused_products([plan.fields[k].products for k in joint],
                                                              [out[k] for k in joint])):
            sums = [[right_sum(g.rights) for g in plan.fields[k].products] for k in joint]
            algebra.product_sums([operand(g.left) for g in plan.fields[joint[0]].products],
                                 [[y for y, _ in row] for row in sums], [[c for _, c in row] for row in sums],
                                 [out[k] for k in joint])
        for fp in plan.fields:
            k = fp.index
            dest, started = out[k], bool(fp.products)
            if fp.products and k not in joint and not (k in fused and fused_products([fp.products], [dest])):
                sums = [(operand(g.left), right_sum(g.rights)) for g in fp.products]
                algebra.product_sum([(x, y) for x, (y, _) in sums], [c for _, (_, c) in sums], out=dest)
            values = (term_value(term, into=None if started or n else dest) for n, term in enumerate(fp.terms))
            if fp.forced:
                values = itertools.chain(values, [algebra.forcing(fp.field, t)])
            for value in values:             # the first one is written or copied in, the rest added: one pass each
                if started:
                    dest += value
                else:
                    if value is not dest:
                        dest[...] = value
                    started = True
            if not started:
                dest[...] = 0.0
        return out

    return rhs


def splits(problem: Problem) -> bool:
    """``time.splitting = "diffusion"`` and both parts (diffusion terms, the rest) are present."""
    if problem.scene.data["time"]["splitting"] != "diffusion":
        return False
    kinds = {term.is_diffusion for terms in problem.terms.values() for term in terms}
    return kinds == {True, False}


def warm_up(problem: Problem, algebra) -> None:
    """Prepare the algebra's kernels and evaluate each right-hand side part once on a zero state.

    numba compiles (or loads from its disk cache) one specialisation per
    kernel signature — e.g. per number of products a triple-product call
    sums, per narrow column count — so this runs every kernel a run will
    call before its solve timer starts.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
    """
    algebra.prepare_kernels()
    if getattr(algebra, "node_algebra", None) is not None:
        algebra.node_algebra.prepare_kernels()
    zero = np.zeros((len(problem.fields), problem.particles.n, algebra.columns))
    for part in ("diffusion", "rest") if splits(problem) else ("all",):      # the parts engine.run builds
        build_rhs(problem, algebra, part)(0.0, zero)

"""Turn a problem's declared terms into one right-hand side ``R(t, U)``.

For each field f: ``R_f = Σ_terms constant · (coefficients applied to
Π factors)`` (the Galerkin form is Eq. 23; Alg. 3 lines 9–10).  Factors are
fields, or SPH derivatives of fields applied as one sparse product to all
columns.  Only the derivative matrices the terms use are built, and each
distinct derivative is applied once per evaluation.  With Dirichlet walls a
derivative sees the ghost particles' values ``±u_mirror + d(t)`` (the odd
extension and its wall-data terms, :mod:`ssph_core.particles.walls`, Eq. 26); a scene's
forcing ``f(x, t; ξ)`` is added projected (Eq. 23's right-hand side).
"""
from __future__ import annotations

import itertools

import numpy as np

from .problem import Problem
from ..stochastic.products import FieldCoupling, RandomCoupling
from ..particles.spmm import SparseOperator
from ..contract.terms import FieldFactor, Laplacian
from ..particles.walls import WallOperator


PARTS = ("all", "diffusion", "rest")


def build_rhs(problem: Problem, algebra, part: str = "all"):
    """Return ``rhs(t, U)`` for a state ``U`` of shape (fields, particles, columns).

    ``part``: all terms (and the forcing); only the diffusion terms ``a·Δu``
    (:attr:`~ssph_core.contract.terms.Term.is_diffusion`); or the rest and the forcing
    — the two halves of a split step (``time.splitting = "diffusion"``).

    A term's constant is folded into its first coefficient's coupling (so
    ``−c ∂u/∂x`` costs one matrix product, not two); the quadratic terms of a
    field (products of two operands, constant coefficients folded into
    scalars) are summed in one fused product call, those sharing a left
    operand summed on the right first (``−u ∂x u − ½ν u Δ(u²)`` is one
    Galerkin product); within one call every product of plain fields (``u·u``,
    ``u·u·u``) and every derivative used by several terms is computed once.
    The result is always a new array (integrators update it in place).
    """
    index = {f: k for k, f in enumerate(problem.fields)}
    plan = []
    uses = {}
    if part not in PARTS:
        raise ValueError(f"part = {part!r}: allowed: {', '.join(PARTS)}")
    for f in problem.fields:
        quadratic, others = [], []
        for term in problem.terms[f]:
            if part != "all" and term.is_diffusion != (part == "diffusion"):
                continue
            factors = list(term.factors)
            lead = []
            while factors and isinstance(factors[0], FieldFactor):
                lead.append(index[factors.pop(0).field])
            params, constant = list(term.params), term.constant
            if all(problem.coefficients[p].kind == "constant" for p in params):
                for p in params:                       # constant coefficients become a scalar factor
                    algebra.coefficient_fn(p)          # their checks (e.g. positivity) still apply
                    constant *= problem.coefficients[p].value
                params = []
            # c · D(u) with constant c: one pre-scaled operator, no extra pass
            fold = not params and not lead and len(factors) == 1 and not isinstance(factors[0], FieldFactor)
            derivs = []
            for factor in factors:
                scale = constant if fold else 1.0
                parts = problem.laplacian_parts(factor, scale) if isinstance(factor, Laplacian) else None
                if isinstance(factor, FieldFactor):
                    mat = None
                elif parts is not None:         # gradient twice, through the first derivatives
                    mat = _TwoStep([(d, problem.fast_operator(d), outer) for d, outer in parts])
                    for d, _ in parts:
                        uses[d] = uses.get(d, 0) + 1
                else:
                    mat = problem.fast_operator(factor, scale)
                derivs.append((factor if not fold else (factor, constant), tuple(index[name] for name in factor.fields),
                               mat))
                uses[derivs[-1][0]] = uses.get(derivs[-1][0], 0) + 1
            if fold:
                constant = 1.0
            pair = None if params else _as_pair(lead, derivs)
            if pair is not None:
                left, right = pair
                for group in quadratic:          # bilinearity: c1 x⊛y1 + c2 x⊛y2 = x⊛(c1 y1 + c2 y2)
                    if group[0] == left:
                        group[1].append((constant, right))
                        break
                else:
                    quadratic.append((left, [(constant, right)]))
                continue
            fns = [algebra.coefficient_fn(p, constant if n == 0 else 1.0) for n, p in enumerate(params)]
            leftover = 1.0 if params else constant
            others.append((leftover, fns, tuple(lead), derivs))
        plan.append((quadratic, others))
    # fields whose quadratic terms share their left operands (u, v in −u ∂x f − v ∂y f): one kernel pass
    lefts = [[left for left, _ in quadratic] for quadratic, _ in plan]
    joint = [k for k, left in enumerate(lefts) if left]
    if len(joint) < 2 or any(lefts[k] != lefts[joint[0]] for k in joint):
        joint = []
    one = algebra.one() if any(not lead and not derivs for _, others in plan for _, _, lead, derivs in others) \
        else None
    shared = {factor for factor, n in uses.items() if n > 1}
    forced = [f in problem.forcing_exprs and part != "diffusion" for f in problem.fields]
    ghosts = problem.ghosts()
    lean = _single_terms(plan, forced, shared)
    if lean is not None:
        def rhs_lean(t, U):
            out = np.empty(U.shape)               # C-contiguous float64, whatever U's layout
            checked = U.dtype == np.float64 and U.flags.c_contiguous
            for k, apply in enumerate(lean):
                apply(U, out[k], checked)
            return out
        return rhs_lean

    def rhs(t, U):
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

        def operand(factor, idx, mat):
            """A factor's array: a field, a product of fields, or a derivative (walls included)."""
            if factor is not None and factor in derived:
                return derived[factor]
            if isinstance(mat, _TwoStep):
                arr = None
                for d, inner, outer in mat.parts:
                    term = outer @ operand(d, idx, inner)
                    arr = term if arr is None else arr.__iadd__(term)
            elif mat is None:
                arr = field_product(idx)
            elif not isinstance(mat, WallOperator):
                arr = mat @ field_product(idx)
            elif len(idx) == 1:
                arr = mat.apply(U[idx[0]], wall_data(idx[0]))
            else:
                arr = mat.apply_product(field_product(idx), ghost_product(idx))
            if factor in shared:
                derived[factor] = arr
            return arr

        def term_value(constant, fns, lead, derivs, into=None):
            """A term's array; ``into``: an output the simplest terms (``D u``, ``a(x, ξ) · D u``) write into."""
            if into is not None and not lead and len(derivs) == 1 and constant == 1.0 and len(fns) <= 1 and \
                    (not fns or isinstance(fns[0], (FieldCoupling, RandomCoupling))):
                factor, idx, mat = derivs[0]
                plain = mat.interior if isinstance(mat, WallOperator) and wall_data(idx[0]) is None else mat
                direct = len(idx) == 1 and isinstance(plain, SparseOperator) and factor not in shared
                if fns and direct and isinstance(fns[0], RandomCoupling):
                    return plain.apply_right(U[idx[0]], fns[0].matrix, out=into)
                if fns:
                    return fns[0](operand(factor, idx, mat), out=into)
                if direct:
                    return plain.apply(U[idx[0]], out=into)
            value = field_product(lead) if lead else None
            for factor, idx, mat in derivs:
                arr = operand(factor, idx, mat)
                value = arr if value is None else algebra.product(value, arr)
            if value is None:
                value = one
            for fn in fns:
                value = fn(value)
            return constant * value if constant != 1.0 else value

        def right_sum(rights):
            """``Σ c_q y_q`` of the right operands sharing one left operand, and the scale to apply."""
            (c0, r0), rest = rights[0], rights[1:]
            if not rest:
                return operand(*r0), c0
            scale = c0 if c0 != 0.0 else 1.0        # c0 · (y0 + Σ (c/c0) y): one scaling fewer
            y = None
            for c, r in rest:
                term = operand(*r) * (c / scale)
                y = term if y is None else y.__iadd__(term)
            y += operand(*r0) if c0 != 0.0 else c0 * operand(*r0)
            return y, scale

        out = np.empty_like(U)
        if joint:
            sums = [[right_sum(rights) for _, rights in plan[k][0]] for k in joint]
            algebra.product_sums([operand(*left) for left, _ in plan[joint[0]][0]],
                                 [[y for y, _ in row] for row in sums], [[c for _, c in row] for row in sums],
                                 [out[k] for k in joint])
        for k, (quadratic, others) in enumerate(plan):
            dest, started = out[k], bool(quadratic)
            if quadratic and k not in joint:
                sums = [(operand(*left), right_sum(rights)) for left, rights in quadratic]
                algebra.product_sum([(x, y) for x, (y, _) in sums], [c for _, (_, c) in sums], out=dest)
            values = (term_value(*term, into=None if started or n else dest) for n, term in enumerate(others))
            if forced[k]:
                values = itertools.chain(values, [algebra.forcing(problem.fields[k], t)])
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


def _as_pair(lead, derivs):
    """A product term as (left, right) operand descriptors for one Galerkin product, or None.

    ``u·v`` → (u, v); ``u·u·u`` → (u·u, u); ``u·D w`` → (u, D w); ``u·u·D w``
    → (u·u, D w); ``D a · D b`` → (D a, D b).  The left operand of a longer
    product is its (cached) Galerkin product prefix, evaluated in the same
    left-to-right order as the general path.
    """
    if not derivs and len(lead) >= 2:
        return (None, tuple(lead[:-1]), None), (None, (lead[-1],), None)
    if len(derivs) == 1 and lead:
        return (None, tuple(lead), None), derivs[0]
    if len(derivs) == 2 and not lead:
        return derivs[0], derivs[1]
    return None


def splits(problem: Problem) -> bool:
    """``time.splitting = "diffusion"`` and both parts (diffusion terms, the rest) are present."""
    if problem.scene.data["time"]["splitting"] != "diffusion":
        return False
    kinds = {term.is_diffusion for terms in problem.terms.values() for term in terms}
    return kinds == {True, False}


def warm_up(problem: Problem, algebra) -> None:
    """Evaluate each right-hand side part once on a zero state.

    numba compiles (or loads from its disk cache) one specialisation per
    kernel signature — e.g. per number of products a triple-product call
    sums, per narrow column count — so this runs every kernel a run will
    call before its solve timer starts.
    """
    zero = np.zeros((len(problem.fields), problem.particles.n, algebra.columns))
    for part in ("diffusion", "rest") if splits(problem) else ("all",):      # the parts solvers._run builds
        build_rhs(problem, algebra, part)(0.0, zero)


def _single_terms(plan, forced, shared):
    """Per field, ``apply(U, into)`` when every field's right-hand side is one term
    ``D u`` or ``a · D u`` (a random or field coefficient, a plain derivative of one
    field, no walls, forcing or shared factors) — e.g. linear advection; else None.

    Such a right-hand side is evaluated without the general machinery: one
    kernel call per field (~3 µs at 512 particles and P = 3 instead of ~10 µs).
    """
    from ..particles.spmm import narrow_right_kernel
    appliers = []
    for k, (quadratic, others) in enumerate(plan):
        if quadratic or forced[k] or len(others) != 1:
            return None
        constant, fns, lead, derivs = others[0]
        if lead or len(derivs) != 1 or constant != 1.0 or len(fns) > 1:
            return None
        factor, idx, mat = derivs[0]
        if len(idx) != 1 or not isinstance(mat, SparseOperator) or factor in shared:
            return None
        i = idx[0]
        if not fns:
            appliers.append(lambda U, into, checked, op=mat, i=i: op.apply(U[i], out=into))
        elif isinstance(fns[0], RandomCoupling):
            m = fns[0].matrix
            kernel = narrow_right_kernel(mat, m.shape[0])
            if kernel is not None:     # a C-contiguous float64 state needs none of apply_right's checks
                appliers.append(lambda U, into, checked, op=mat, i=i, m=m, kernel=kernel:
                                kernel(U[i], m, into) if checked and U.shape[2] == m.shape[0]
                                else op.apply_right(U[i], m, out=into))
            else:
                appliers.append(lambda U, into, checked, op=mat, i=i, m=m: op.apply_right(U[i], m, out=into))
        elif isinstance(fns[0], FieldCoupling):
            appliers.append(lambda U, into, checked, op=mat, i=i, fn=fns[0]: fn(op.apply(U[i]), out=into))
        else:
            return None
    return appliers


class _TwoStep:
    """A gradient-twice Laplacian applied as ``Σ_a outer_a (∂_a f)``, the ∂_a f shared with other terms."""

    def __init__(self, parts):
        self.parts = parts

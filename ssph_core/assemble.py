"""Turn a problem's declared terms into one right-hand side ``R(t, U)``.

For each field f: ``R_f = Σ_terms constant · (coefficients applied to
Π factors)`` (the Galerkin form is Eq. 23; Alg. 3 lines 9–10).  Factors are
fields, or SPH derivatives of fields applied as one sparse product to all
columns.  Only the derivative matrices the terms use are built, and each
distinct derivative is applied once per evaluation.  With Dirichlet walls a
derivative sees the ghost particles' values ``2ĝ(t) − u_mirror``
(:mod:`ssph_core.walls`, Eq. 26); a scene's forcing ``f(x, t; ξ)`` is added
projected (Eq. 23's right-hand side).
"""
from __future__ import annotations

import numpy as np

from .problem import Problem
from .terms import FieldFactor
from .walls import WallOperator


def build_rhs(problem: Problem, algebra):
    """Return ``rhs(t, U)`` for a state ``U`` of shape (fields, particles, columns).

    A term's constant is folded into its first coefficient's coupling (so
    ``−c ∂u/∂x`` costs one matrix product, not two); within one call every
    product of plain fields (``u·u``, ``u·u·u``) and every derivative used by
    several terms is computed once; the result is always a new array
    (integrators update it in place).
    """
    index = {f: k for k, f in enumerate(problem.fields)}
    plan = []
    uses = {}
    for f in problem.fields:
        terms = []
        for term in problem.terms[f]:
            factors = list(term.factors)
            lead = []
            while factors and isinstance(factors[0], FieldFactor):
                lead.append(index[factors.pop(0).field])
            derivs = []
            for factor in factors:
                mat = None if isinstance(factor, FieldFactor) else problem.derivative_matrix(factor)
                derivs.append((factor, tuple(index[name] for name in factor.fields), mat))
                uses[factor] = uses.get(factor, 0) + 1
            fns = [algebra.coefficient_fn(p, term.constant if n == 0 else 1.0) for n, p in enumerate(term.params)]
            leftover = 1.0 if term.params else term.constant
            terms.append((leftover, fns, tuple(lead), derivs))
        plan.append(terms)
    one = algebra.one() if any(not lead and not derivs for terms in plan for _, _, lead, derivs in terms) else None
    shared = {factor for factor, n in uses.items() if n > 1}
    forced = [problem.fields[k] in problem.forcing_exprs for k in range(len(problem.fields))]
    ghosts = problem.ghosts()

    def rhs(t, U):
        products = {}     # plain-field products by field-index tuple (prefixes reused)
        derived = {}      # derivative factors used by several terms
        data2, ghost_values = {}, {}

        def field_product(idx):
            if len(idx) == 1:
                return U[idx[0]]
            if idx not in products:
                products[idx] = algebra.product(field_product(idx[:-1]), U[idx[-1]])
            return products[idx]

        def wall_data(k):
            """2ĝ at the ghosts for field k (None: zero data)."""
            if k not in data2:
                data2[k] = algebra.boundary(problem.fields[k], t)
            return data2[k]

        def ghost_product(idx):
            if idx not in ghost_values:
                if len(idx) == 1:
                    k = idx[0]
                    g = -U[k][ghosts.mirror]
                    if wall_data(k) is not None:
                        g += wall_data(k)
                    ghost_values[idx] = g
                else:
                    ghost_values[idx] = algebra.product(ghost_product(idx[:-1]), ghost_product(idx[-1:]))
            return ghost_values[idx]

        def derivative(mat, idx):
            if not isinstance(mat, WallOperator):
                return mat @ field_product(idx)
            if len(idx) == 1:
                return mat.apply(U[idx[0]], wall_data(idx[0]))
            return mat.apply_product(field_product(idx), ghost_product(idx))

        results = []
        for terms in plan:
            acc, fresh = None, False      # fresh: acc is a new array that rhs may hand out
            for constant, fns, lead, derivs in terms:
                value, new = (field_product(lead), False) if lead else (None, False)
                for factor, idx, mat in derivs:
                    if factor in derived:
                        arr = derived[factor]
                    else:
                        arr = field_product(idx) if mat is None else derivative(mat, idx)
                        if factor in shared:
                            derived[factor] = arr
                    if value is None:
                        value, new = arr, mat is not None and factor not in shared
                    else:
                        value, new = algebra.product(value, arr), True
                if value is None:
                    value = one
                for fn in fns:
                    value, new = fn(value), True
                if constant != 1.0:
                    value, new = constant * value, True
                if acc is None:
                    acc, fresh = value, new
                elif fresh:
                    acc += value
                else:
                    acc, fresh = acc + value, True
            if forced[len(results)]:
                force = algebra.forcing(problem.fields[len(results)], t)
                if acc is None:
                    acc, fresh = force.copy(), True
                elif fresh:
                    acc += force
                else:
                    acc, fresh = acc + force, True
            if acc is None:
                acc, fresh = np.zeros_like(U[0]), True
            results.append(acc if fresh else acc.copy())
        return results[0][None] if len(results) == 1 else np.stack(results)

    return rhs

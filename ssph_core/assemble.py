"""Turn a problem's declared terms into one right-hand side ``R(t, U)``.

For each field f: ``R_f = Σ_terms constant · (coefficients applied to
Π factors)`` (the Galerkin form is Eq. 23; Alg. 3 lines 9–10).  Factors are
fields, or SPH derivatives of fields applied as one sparse product to all
columns.  Only the derivative matrices the terms use are built, and each
distinct derivative is applied once per evaluation.
"""
from __future__ import annotations

import numpy as np

from .problem import Problem
from .terms import FieldFactor


def build_rhs(problem: Problem, algebra):
    """Return ``rhs(t, U)`` for a state ``U`` of shape (fields, particles, columns).

    A term's constant is folded into its first coefficient's coupling (so
    ``−c ∂u/∂x`` costs one matrix product, not two); each distinct derivative
    used by several terms is applied once per call; the result is always a
    new array (integrators update it in place).
    """
    index = {f: k for k, f in enumerate(problem.fields)}
    plan = []
    uses = {}
    for f in problem.fields:
        terms = []
        for term in problem.terms[f]:
            mats = []
            for factor in term.factors:
                mat = None if isinstance(factor, FieldFactor) else problem.derivative_matrix(factor)
                mats.append((factor, tuple(index[name] for name in factor.fields), mat))
                uses[factor] = uses.get(factor, 0) + 1
            fns = [algebra.coefficient_fn(p, term.constant if n == 0 else 1.0) for n, p in enumerate(term.params)]
            leftover = 1.0 if term.params else term.constant
            terms.append((leftover, fns, mats))
        plan.append(terms)
    one = algebra.one() if any(not mats for terms in plan for _, _, mats in terms) else None
    shared = {factor for factor, n in uses.items() if n > 1}

    def rhs(t, U):
        cache = {}
        results = []
        for terms in plan:
            acc, fresh = None, False      # fresh: acc is a new array that rhs may hand out
            for constant, fns, mats in terms:
                value, new = None, False
                for factor, fi, mat in mats:
                    if factor in cache:
                        arr, made = cache[factor], False
                    else:
                        inner, made = U[fi[0]], False
                        for other in fi[1:]:                 # a product inside a derivative
                            inner, made = algebra.product(inner, U[other]), True
                        if mat is not None:
                            inner, made = mat @ inner, True
                        arr = inner
                        if factor in shared:
                            cache[factor], made = arr, False
                    if value is None:
                        value, new = arr, made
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
            if acc is None:
                acc, fresh = np.zeros_like(U[0]), True
            results.append(acc if fresh else acc.copy())
        return results[0][None] if len(results) == 1 else np.stack(results)

    return rhs
